"""No crash on an alarm's way out loses a latch, repeats an alarm or loses one.

`gearwatch run` replays a recording whose tooth tip breaks at 4 s; its first band alarms are
latched. `crash_worker.py` kills it with SIGKILL right after each step of their way out in
turn: the journal record written and synced, each output's send and its delivery record,
``detector.json`` written, renamed over and its folder synced, and ``RigMonitor._write_state``
returning. After each kill the monitor is restarted on the same state and must hold every
latched alarm it journaled, number its alarms on without a gap or a repeat, raise again no
latched alarm, raise the ones the crash kept from being journaled, and hand every alarm to
Zenoh and CAN.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from drivers.replay import ReplaySource
from monitor.net import free_port
from monitor.outputs import Journal
from monitor.outputs.zenoh import peer_config
from monitor.runtime.config import load_config
from monitor.runtime.daemon import Daemon
from monitor.runtime.rig import RigMonitor

TESTS = Path(__file__).resolve().parent
RECORDING = TESTS.parent / "replay_data" / "onset_tip_2mm.npz"


def rig_file(folder: Path, receiver: int) -> Path:
    """A rig named as ``folder`` that learns 2 s of the recording, then latches its band
    peaks; its Zenoh peer connects to ``receiver``."""
    folder.mkdir()
    config = folder / "rig.toml"
    config.write_text(f"""
[rig]
name = "{folder.name}"
state_dir = "state"

[thresholds]
baseline_seconds = 2.0

[detector]
features = ["peak"]
latch = true

[sources.rec]
driver = "replay"
options = {{ path = "{RECORDING}" }}

[channels.vs]
source = "rec"

[outputs.zenoh]
listen = ["tcp/127.0.0.1:{free_port()}"]
connect = ["tcp/127.0.0.1:{receiver}"]

[outputs.can]
interface = "virtual"
channel = "{folder.name}-{os.getpid()}"
""")
    return config


def run_until_killed(config: Path, step: int) -> list[str]:
    """Run the monitor, killed right after ``step`` (0: never); the steps it went through."""
    trace = config.with_name("trace")
    proc = subprocess.run([sys.executable, str(TESTS / "crash_worker.py"), str(step),
                           str(trace), "run", "--config", str(config)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == (-signal.SIGKILL if step else 0), proc.stderr
    return trace.read_text().split()


def journaled(config: Path) -> list[dict]:
    """The journal's whole alarm records (a kill may tear the last line)."""
    out = []
    for line in (config.parent / "state" / "alarms.jsonl").read_text().splitlines():
        try:
            out.append(json.loads(line)["alarm"])
        except (ValueError, KeyError):
            pass
    return out


def held(config: Path) -> dict[str, str]:
    """The band features the restarted monitor holds, before a block: ``{band.feature:
    level}``."""
    rig = RigMonitor(load_config(config))
    try:
        rig.channel(ReplaySource(RECORDING).channels[0])
        (state,) = rig.channel_states()
        return state.active
    finally:
        rig.journal.close()


def wait_for(predicate, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        time.sleep(0.05)
    return predicate()


def latched(alarms: list[dict]) -> dict[str, str]:
    """The level each band feature is latched at, after ``alarms``."""
    return {f"{a['band']}.{a['feature']}": a["level"] for a in alarms
            if a["latched"] and a["band"] is not None}


def test_every_crash_point_on_an_alarms_way_out_keeps_its_latch(tmp_path):
    port = free_port()
    received: set[str] = set()
    with zenoh.open(peer_config(listen=[f"tcp/127.0.0.1:{port}"])) as session:
        sub = session.declare_subscriber(
            "gearwatch/*/*/alarm",
            lambda s: received.add(json.loads(s.payload.to_bytes())["id"]))
        reference = rig_file(tmp_path / "whole", port)
        steps = run_until_killed(reference, 0)
        expected = journaled(reference)
        assert len(expected) >= 2, "the recording must latch more than one alarm"
        assert steps[0] == "os.write" and steps[-1] == "RigMonitor._write_state"
        assert {"zenoh.publish_alarm", "can.publish_alarm", "os.replace"} <= set(steps)
        for step in range(1, len(steps) + 1):
            config = rig_file(tmp_path / f"step-{step}", port)
            assert run_until_killed(config, step) == steps[:step]
            before = journaled(config)
            assert before, f"killed after {steps[step - 1]} (step {step}): nothing journaled"
            where = f"killed after {steps[step - 1]} (step {step})"

            with Journal(config.parent / "state" / "alarms.jsonl") as journal:
                owed = {a.id for a in journal.undelivered("zenoh")}
            assert held(config) == latched(before), where
            Daemon(load_config(config)).run()
            after = journaled(config)
            assert [a["seq"] for a in after] == list(range(len(after))), where
            assert after[:len(before)] == before, where
            again = [a for a in after[len(before):] if a["previous"] == "normal"
                     and f"{a['band']}.{a['feature']}" in latched(before)]
            assert not again, f"{where}: raised again {[a['id'] for a in again]}"
            assert latched(after) == latched(expected), where
            with Journal(config.parent / "state" / "alarms.jsonl") as journal:
                assert journal.pending("zenoh") == journal.pending("can") == 0, where
            # a put in flight when the kill came may never leave: a receiver fetches it
            # from the history when the monitor reappears (README, Outputs)
            sent = owed | {a["id"] for a in after[len(before):]}
            assert wait_for(lambda sent=sent: sent <= received), f"{where}: {sent - received} lost"
        sub.undeclare()
