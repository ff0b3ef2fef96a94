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
                   help="simulated seconds, 3 or more; the defects come at the same share of "
                        "it (default: 30, defects from 14 s and 22 s)")
    p.add_argument("--web", action="store_true",
                   help="also serve rerun's web viewer on 127.0.0.1:9090 while the demo runs")
    p.set_defaults(func=run)


def run(args) -> int:
    from rich.console import Console

    from monitor.portable import has_desktop
    from monitor.runtime.demo import DURATION, check_duration, run_demo, schedule

    duration = check_duration(DURATION if args.duration is None else args.duration)
    console = Console()
    steps = ", ".join(f"{case} from {t:.3g} s" for t, case in schedule(duration))
    console.print(f"[bold]gearwatch demo[/]: simulated paper rig for {duration:g} s, {steps}",
                  soft_wrap=True)
    summary = run_demo(Path(args.out), duration, console, web=args.web)
    frames = ", ".join(f"{n} {name}" for name, n in sorted(summary["can_frames"].items(),
                                                         key=lambda kv: -kv[1]))
    console.print(
        f"{summary['band_alarms']} band alarms raised ({summary['alarms']} journal entries); "
        f"a separate Zenoh session received {summary['zenoh_received']}, the CAN bus carried "
        f"{summary['can_alarm_frames']} alarm frames among {sum(summary['can_frames'].values())} "
        f"frames ({frames}).", soft_wrap=True)
    named = "; ".join(
        f"{g['case']} by {g['alarms']} ({g['t_first']:.1f}–{g['t_last']:.1f} s)"
        if g["alarms"] > 1 else f"{g['case']} by 1 ({g['t_first']:.1f} s)"
        for g in summary["defect_guesses"])
    console.print(f"Likely defect, as the VS alarms named it: {named or 'none'} — the rig had "
                  f"{steps}.", soft_wrap=True)
    display = has_desktop()
    console.print(f"Recording: [bold]{summary['recording']}[/] — open it with "
                  f"'gearwatch view {'' if display else '--web '}{summary['recording']}'"
                  f"{'' if display else ' (no display here: in a browser)'}.", soft_wrap=True)
    return 0
