"""`gearwatch demo`: a simulated rig turns healthy, then grows a tooth-tip defect.

Nothing else needs to run: the simulated source drives the offline model; the monitor learns
the healthy baseline, raises the alarms, publishes them on an embedded Zenoh peer (loopback
only) and a virtual CAN bus, and writes a rerun recording. A second Zenoh session and a CAN
receiver, opened here like any client would, count what really arrived; a live table shows
every channel in the terminal.
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path

import can
import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table

from monitor.errors import ConfigError
from monitor.net import free_port
from monitor.outputs.can import database
from monitor.outputs.zenoh import peer_config

from .config import Config, from_dict
from .daemon import Daemon

#: stream time of each case, s, in a demo of `DURATION` s
SCHEDULE = [[0.0, "healthy"], [14.0, "tip_1mm"], [22.0, "tip_2mm"]]
DURATION = 30.0
BASELINE = 8.0
MIN_DURATION = 3.0  # a baseline of 8 windows, then two defects of 4 windows or more each
CAN_CHANNEL = "gearwatch-demo"


def check_duration(duration: float) -> float:
    """``duration`` if the demo can run that long (s); a `ConfigError` naming ``--duration``."""
    if not (math.isfinite(duration) and duration >= MIN_DURATION):
        raise ConfigError(f"expected at least {MIN_DURATION:g} s of simulated rig (a baseline, "
                          f"then two defects), got {duration:g}", key="--duration")
    return duration


def schedule(duration: float = DURATION) -> list[list]:
    """`SCHEDULE` scaled to a demo of ``duration`` s: the same share of it for each case."""
    return [[t * duration / DURATION, case] for t, case in SCHEDULE]


def demo_config(out_dir: Path, port: int, duration: float = DURATION, seed: int = 0,
                web: bool = False) -> Config:
    """The demo rig: VS at 10 kHz and AE at 100 kHz from the simulated paper rig, its
    schedule and baseline scaled to ``duration`` s; ``web``: rerun's web viewer too."""
    check_duration(duration)
    return from_dict({
        "rig": {"name": "demo", "state_dir": str(out_dir / "state")},
        "thresholds": {"profile": "builtin", "mode": "learned",
                       "baseline_seconds": BASELINE * duration / DURATION},
        "detector": {"features": ["peak", "p2p"], "on_delay": 2, "off_delay": 3},
        "sources": {"rig": {"driver": "simulated", "options": {
            "schedule": schedule(duration), "duration": duration, "seed": seed,
            "channels": {"vs": {"noise": 0.05}, "ae": {}}}}},
        "channels": {
            "vs": {"source": "rig", "levels": 6, "band_signal": "reconstructed"},
            "ae": {"source": "rig", "levels": 9, "band_signal": "reconstructed"},
        },
        "outputs": {
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False},
            "can": {"interface": "virtual", "channel": CAN_CHANNEL},
            "rerun": {"path": str(out_dir / "gearwatch-demo.rrd"), "serve_web": web},
        },
    })


@dataclass
class Received:
    """What the demo's own Zenoh and CAN clients saw."""

    zenoh_alarms: list[dict] = field(default_factory=list)
    can_alarm_frames: int = 0
    can_frames: int = 0
    can_frames_by_name: dict[str, int] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)


def _view(daemon: Daemon, received: Received) -> Group:
    rig = daemon.rig
    states = {s.channel: s for s in rig.channel_states()}
    table = Table(title=f"gearwatch demo — rig {rig.rig!r}", expand=True)
    for col in ("channel", "stream t [s]", "state", "health", "detector", "active alarms"):
        table.add_column(col)
    for name, st in rig.stats.items():
        s = states.get(name)
        if s is None:
            table.add_row(name, "-", "starting", "-", "-", "")
            continue
        th = rig.detector.thresholds(name)
        armed = s.summary + (f" ({th.source})" if s.mode == "armed" and th else "")
        colour = {"normal": "green", "alert": "yellow", "danger": "red"}.get(s.level, "magenta")
        active = ", ".join(f"{k} {v}" for k, v in sorted(s.active.items())) or "—"
        table.add_row(name, f"{st.t:7.2f}", f"[{colour}]{s.level}[/]", s.health, armed, active)
    alarms = Table(title="latest alarms", expand=True)
    for col in ("id", "t [s]", "band", "feature", "level", "value / threshold", "likely defect"):
        alarms.add_column(col)
    for a in rig.journal.history(None, 6):
        defect = a.defect["case"] if a.defect else ""
        vt = "" if a.value is None else f"{a.value:.3g} / {a.threshold:.3g}"
        alarms.add_row(a.id, f"{a.t:.2f}", a.band or "", a.feature or "",
                       f"{a.previous} → {a.level}", vt, defect)
    with received.lock:
        counts = (f"received by a separate Zenoh session: {len(received.zenoh_alarms)} alarms; "
                  f"on the virtual CAN bus: {received.can_alarm_frames} alarm frames "
                  f"among {received.can_frames} frames of every kind")
    return Group(table, alarms, counts)


def run_demo(out_dir: Path, duration: float = DURATION, console: Console | None = None,
             web: bool = False) -> dict:
    """Run the demo (``web``: served to browsers as it runs); return a summary (alarms raised
    and received, recording path)."""
    console = console or Console()
    port = free_port()
    config = demo_config(out_dir, port, duration, web=web)  # checked before anything is made
    out_dir.mkdir(parents=True, exist_ok=True)
    # a fresh state each run: the demo learns its baseline again
    for f in (out_dir / "state").glob("*"):
        f.unlink()
    daemon = Daemon(config)
    daemon.install_signal_handlers()
    received = Received()
    db = database()
    alarm_id = db.get_message_by_name("GW_Alarm").frame_id
    names = {m.frame_id: m.name for m in db.messages}

    def on_frame(msg: can.Message) -> None:
        name = names.get(msg.arbitration_id, hex(msg.arbitration_id))
        with received.lock:
            received.can_frames += 1
            received.can_alarm_frames += msg.arbitration_id == alarm_id
            received.can_frames_by_name[name] = received.can_frames_by_name.get(name, 0) + 1

    def on_alarm(sample) -> None:
        with received.lock:
            received.zenoh_alarms.append(json.loads(sample.payload.to_bytes()))

    with zenoh.open(peer_config(connect=[f"tcp/127.0.0.1:{port}"])) as session, \
            can.Bus(interface="virtual", channel=CAN_CHANNEL) as bus:
        sub = session.declare_subscriber("gearwatch/demo/*/alarm", on_alarm)
        notifier = can.Notifier(bus, [on_frame])
        try:
            with Live(console=console, refresh_per_second=4, transient=False) as live:
                shown: list[str] = []

                def tick() -> None:
                    for o in daemon.rig.outputs.outputs:  # once the web viewer is up
                        url = o.web.url if getattr(o, "web", None) is not None else None
                        if url and url not in shown:
                            shown.append(url)
                            live.console.print(f"rerun's web viewer, while the demo runs: "
                                               f"{url}", soft_wrap=True)
                    live.update(_view(daemon, received))

                daemon.run(tick=tick)
                live.update(_view(daemon, received))
            console.print()
            # the last alarms travel while the daemon closes
            daemon.stop_event.wait(0.5)
        finally:
            notifier.stop()
            sub.undeclare()
    raised = daemon.rig.journal.history(None, None)
    return {"alarms": len(raised),
            "band_alarms": sum(a.band is not None and a.level in ("alert", "danger")
                               for a in raised),
            "zenoh_received": len(received.zenoh_alarms),
            "can_alarm_frames": received.can_alarm_frames,
            "recording": str(out_dir / "gearwatch-demo.rrd"),
            "can_frames": dict(received.can_frames_by_name),
            "defect_guesses": defect_guesses(raised)}


def defect_guesses(alarms) -> list[dict]:
    """What the rising alarms named as the likely defect, in the order first named:
    ``{"case", "alarms", "t_first", "t_last"}`` (t in stream s)."""
    out: dict[str, dict] = {}
    for a in alarms:
        if a.defect and a.previous == "normal":
            g = out.setdefault(a.defect["case"], {"case": a.defect["case"], "alarms": 0,
                                                  "t_first": a.t, "t_last": a.t})
            g["alarms"] += 1
            g["t_last"] = a.t
    return list(out.values())

