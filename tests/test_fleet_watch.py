"""`monitor.fleet.watch` on a lab's network: rig daemons and the fleet view through a Zenoh
router on loopback, the router restarted in the middle; no alarm lost, none shown twice."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from test_daemon import wait_for

from monitor.fleet.state import Fleet
from monitor.fleet.watch import Watcher, client_config
from monitor.net import free_port

RIGS = ("rig-a", "rig-b")
DURATION = 17.0  # stream s: healthy 5 s (learning from about 2 s on), then 2 mm tip removal
# and healthy by turns, 4 s each


def rig_toml(name: str, state: Path, router: str) -> str:
    return f"""
[rig]
name = "{name}"
state_dir = "{state}"

[thresholds]
baseline_seconds = 3.0

[sources.sim]
driver = "simulated"

[sources.sim.options]
schedule = [[0.0, "healthy"], [5.0, "tip_2mm"], [9.0, "healthy"], [13.0, "tip_2mm"]]
duration = {DURATION}
realtime = true
seed = {RIGS.index(name)}
channels = {{ vs = {{ noise = 0.05 }} }}

[channels.vs]
source = "sim"

[outputs.zenoh]
mode = "client"
connect = ["{router}"]
listen = []  # a client accepts nothing (the default listens on 127.0.0.1:7447)
"""


def start_router(endpoint: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "monitor", "router", "--listen", endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert "listening on" in proc.stdout.readline()
    return proc


def stop(proc: subprocess.Popen) -> tuple[int, str]:
    """SIGTERM, then SIGKILL after 30 s; the exit status and output."""
    proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=10)
    return proc.returncode, out


def journaled(state: Path) -> dict[str, float]:
    """The id and raise time (Unix s) of every alarm in a rig's journal so far (a line the
    daemon is writing is left for the next read)."""
    text = (state / "alarms.jsonl").read_text()
    lines = text[:text.rfind("\n") + 1].splitlines()
    alarms = [json.loads(line)["alarm"] for line in lines if '"alarm"' in line]
    return {a["id"]: a["wall_time"] for a in alarms}


def test_rigs_through_a_router_that_restarts_reach_the_fleet_once_each(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(endpoint)
    shown: list[tuple[str, float]] = []
    fleet = Fleet(on_alarm=lambda a, received: shown.append((a["id"], received)))
    daemons = {}
    watcher = Watcher(fleet, client_config([endpoint]), poll=0.5, resync=2.0)
    try:
        for name in RIGS:
            config = tmp_path / f"{name}.toml"
            config.write_text(rig_toml(name, tmp_path / name, endpoint))
            daemons[name] = subprocess.Popen(
                [sys.executable, "-m", "monitor", "run", "--config", str(config), "--forever"],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def alarmed(rig: str) -> bool:
            return any(i.startswith(f"{rig}/") for i, _ in shown)

        def raised() -> dict[str, float]:
            # read again each time: the rigs run on, and the last blocks' alarms (the fleet
            # saw the stream's time a poll ago) may be journaled after the stream's end shows
            return {i: t for name in RIGS for i, t in journaled(tmp_path / name).items()}

        assert wait_for(lambda: all(map(alarmed, RIGS)), 120), shown
        # the router goes away while the rigs run on and raise more alarms: it stays away
        # until one is raised (the stream's alarms come at 5, 9 and 13 s)
        assert stop(router)[0] == 0
        gone = time.time()
        assert wait_for(lambda: not any(r.alive for r in fleet.rigs.values()), 10)
        assert wait_for(lambda: any(t > gone for t in raised().values()), DURATION)
        time.sleep(1.0)
        back = time.time()
        router = start_router(endpoint)
        assert wait_for(lambda: all(fleet.rigs[r].alive for r in RIGS), 30)

        def stream_end() -> bool:
            states = fleet.snapshot()["rigs"]
            return all(ch.get("level") for r in states for ch in r["channels"]) and all(
                fleet.rigs[r].channels.get("vs", {}).get("t", 0.0) >= DURATION - 0.5
                for r in RIGS)

        assert wait_for(stream_end, 90)
        assert wait_for(lambda: {i for i, _ in shown} == set(raised()), 20), (
            sorted(set(raised()) ^ {i for i, _ in shown}))
    finally:
        watcher.close()
        ends = {name: stop(proc) for name, proc in daemons.items()}
        stop(router)
    for name, (status, out) in ends.items():
        assert status == 0, f"{name}: {out}"
    ids = [i for i, _ in shown]
    assert len(ids) == len(set(ids)), "an alarm was shown twice"
    times = raised().values()
    print(len(times), "alarms,", sum(gone < t < back for t in times),
          "raised while the router was down")
    assert any(gone < t < back for t in times), "no alarm while the router was down"
    snapshot = fleet.snapshot()
    assert [r["rig"] for r in snapshot["rigs"]] == list(RIGS)
    for rig in snapshot["rigs"]:
        (vs,) = rig["channels"]
        assert vs["mode"] == "armed" and vs["health"] == "ok"
