"""``gearwatch demo``: the whole monitor on a simulated rig, no hardware needed."""

from __future__ import annotations

from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo", help="run the monitor on a simulated rig that develops a tooth-tip defect",
        description="A simulated paper rig runs healthy, then loses 1 mm and 2 mm of a tooth "
                    "tip. The monitor learns the baseline, raises alarms on an embedded Zenoh "
                    "peer (127.0.0.1) and a virtual CAN bus, and writes a rerun recording.")
    p.add_argument("--out", default="gearwatch-demo", metavar="DIR",
                   help="folder for the recording and the monitor's state (default: %(default)s)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds (default: 30)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rich.console import Console

    from monitor.runtime.demo import DURATION, SCHEDULE, run_demo

    console = Console()
    steps = ", ".join(f"{case} from {t:g} s" for t, case in SCHEDULE)
    console.print(f"[bold]gearwatch demo[/]: simulated paper rig, {steps}; compiling the model "
                  "and the DSP kernels on first run …", soft_wrap=True)
    summary = run_demo(Path(args.out), args.duration or DURATION, console)
    console.print(
        f"{summary['band_alarms']} band alarms raised ({summary['alarms']} journal entries); "
        f"a separate Zenoh session received {summary['zenoh_received']}, the CAN bus carried "
        f"{summary['can_alarm_frames']} alarm frames. Likely defect: "
        f"{', '.join(summary['defect_guesses']) or 'none'}.", soft_wrap=True)
    console.print(f"Recording: [bold]{summary['recording']}[/] — open it with "
                  f"'gearwatch view {summary['recording']}'.", soft_wrap=True)
    return 0
