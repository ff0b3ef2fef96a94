"""The daemon as users run it: `gearwatch run` in a subprocess, and in-process fault cases."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from monitor.outputs.zenoh import peer_config
from monitor.runtime.config import from_dict, load_config
from monitor.runtime.daemon import Daemon
from monitor.runtime.demo import free_port


def client(port: int) -> zenoh.Session:
    """A second Zenoh session, connecting to the daemon's loopback endpoint."""
    return zenoh.open(peer_config(connect=[f"tcp/127.0.0.1:{port}"]))


def rig_toml(state: Path, port: int, latch: bool = False) -> str:
    return f"""
[rig]
name = "testrig"
state_dir = "{state}"

[thresholds]
mode = "learned"
baseline_seconds = 4.0

[detector]
latch = {str(latch).lower()}

[sources.sim]
driver = "simulated"

[sources.sim.options]
schedule = [[0.0, "healthy"], [6.0, "tip_2mm"]]
duration = 600.0
channels = {{ vs = {{ noise = 0.05 }} }}

[channels.vs]
source = "sim"

[outputs.zenoh]
listen = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false
"""


def start(config: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "monitor", "run", "--config", str(config)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for(predicate, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.1)
    return predicate()


def band_alarms(received: list[dict]) -> list[dict]:
    return [a for a in received if a["band"] is not None and a["level"] in ("alert", "danger")]


def alarm_ids(journal: bytes) -> set[str]:
    """Ids of the whole alarm records of a journal (a torn last line is not one)."""
    ids = set()
    for line in journal.splitlines():
        try:
            ids.add(json.loads(line)["alarm"]["id"])
        except (ValueError, KeyError):
            pass
    return ids


def run_until_alarm(config: Path, port: int, timeout: float = 150.0):
    """Start the daemon, collect alarms on a second session until a band alarm arrives."""
    received: list[dict] = []
    proc = start(config)
    session = client(port)
    sub = session.declare_subscriber(
        "gearwatch/testrig/*/alarm", lambda s: received.append(json.loads(s.payload.to_bytes())))
    ok = wait_for(lambda: band_alarms(received), timeout, proc)
    return proc, session, sub, received, ok


def test_run_publishes_alarms_answers_status_and_stops_on_sigterm(tmp_path):
    port = free_port()
    config = tmp_path / "rig.toml"
    config.write_text(rig_toml(tmp_path / "state", port))
    proc, session, sub, received, ok = run_until_alarm(config, port)
    try:
        assert ok, proc.stdout.read() if proc.poll() is not None else "no alarm in time"
        replies = list(session.get("gearwatch/testrig/status", timeout=5.0))
        status = json.loads(replies[0].ok.payload.to_bytes())
        assert status["channels"]["vs"]["dropped_samples"] == 0
        alive = list(session.liveliness().get("gearwatch/testrig/alive", timeout=5.0))
        assert alive, "liveliness token missing"
        history = json.loads(list(session.get("gearwatch/testrig/alarms", timeout=5.0))[0]
                             .ok.payload.to_bytes())
        assert {a["id"] for a in band_alarms(received)} <= {a["id"] for a in history}
        first = band_alarms(received)[0]
        assert first["t"] > 2.5 and first["defect"] is not None
    finally:
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
        sub.undeclare()
        session.close()
    assert proc.returncode == 0, out
    journal = (tmp_path / "state" / "alarms.jsonl").read_text()
    assert first["id"] in journal


def test_sigkill_then_restart_restores_baseline_latches_and_journal(tmp_path):
    port = free_port()
    state = tmp_path / "state"
    config = tmp_path / "rig.toml"
    config.write_text(rig_toml(state, port, latch=True))
    proc, session, sub, received, ok = run_until_alarm(config, port)
    try:
        assert ok, "no alarm before the kill"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        sub.undeclare()
        session.close()
    before = (state / "alarms.jsonl").read_bytes()
    assert (state / "baseline-vs.json").exists()
    # the journal is the truth for latches: it holds the latched alarm, whatever the cache
    latched = [json.loads(line)["alarm"] for line in before.splitlines()
               if b'"alarm"' in line]
    assert any(a["latched"] and a["level"] in ("alert", "danger") for a in latched)

    # the restart learns nothing again and keeps the latched levels and every journal entry
    restarted = start(config)
    try:
        session = client(port)
        def status():
            try:
                replies = list(session.get("gearwatch/testrig/status", timeout=2.0))
                return json.loads(replies[0].ok.payload.to_bytes()) if replies else None
            except Exception:
                return None
        assert wait_for(lambda: (s := status()) and "level" in s["channels"].get("vs", {}), 120,
                        restarted)
        vs = status()["channels"]["vs"]
        assert vs["learning"] is False
        assert vs["level"] in ("alert", "danger")
        assert alarm_ids(before) <= alarm_ids((state / "alarms.jsonl").read_bytes())
        session.close()
    finally:
        restarted.send_signal(signal.SIGTERM)
        out, _ = restarted.communicate(timeout=30)
    assert restarted.returncode == 0, out
    assert "learned baselines loaded" in out


def test_bad_config_is_one_clear_line(tmp_path):
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "r"\ncolour = "red"\n[sources.s]\ndriver = "simulated"\n'
                      '[channels.vs]\nsource = "s"\n')
    proc = subprocess.run([sys.executable, "-m", "monitor", "run", "--config", str(config)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith(
        f"gearwatch: error: {config}: key 'rig.colour': unknown key")
    assert "Traceback" not in proc.stderr


def test_profile_of_another_schema_version_is_refused(tmp_path):
    from monitor.detection.profile import builtin_profile

    d = builtin_profile().to_dict()
    d["schema"] = "gearwatch.thresholds/99"
    (tmp_path / "old.json").write_text(json.dumps(d))
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "r"\n[thresholds]\nprofile = "old.json"\n'
                      '[sources.s]\ndriver = "simulated"\n[channels.vs]\nsource = "s"\n')
    proc = subprocess.run([sys.executable, "-m", "monitor", "run", "--config", str(config)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "schema" in proc.stderr and "Traceback" not in proc.stderr


# -- faults in one source leave the others running ---------------------------------------

def ae_recording(tmp_path: Path, corrupt: bool) -> Path:
    """An AE channel at 100 kHz as .npz with a sidecar; optionally corrupt mid-data.

    A flipped bit in the data passes the header checks made on opening and fails the
    archive's CRC once the array has been read: the source fails while running.
    """
    path = tmp_path / "ae.npz"
    rng = np.random.default_rng(0)
    np.savez(path, ae=(1e-3 * rng.standard_normal(400_000)).astype(np.float32))
    if corrupt:
        data = bytearray(path.read_bytes())
        data[len(data) // 2] ^= 0x01
        path.write_bytes(bytes(data))
    Path(f"{path}.toml").write_text('fs = 100000.0\n[[channels]]\ncolumn = 0\nname = "ae"\n'
                                    'kind = "ae"\nunits = "V"\n')
    return path


def two_source_config(tmp_path: Path, ae_options: dict) -> dict:
    return {
        "rig": {"name": "faults", "state_dir": str(tmp_path / "state")},
        "thresholds": {"mode": "model"},
        "sources": {
            "sim": {"driver": "simulated", "options": {"duration": 600.0, "channels": ["vs"]}},
            "rec": {"driver": "replay", "options": ae_options},
        },
        "channels": {"vs": {"source": "sim"}, "ae": {"source": "rec", "levels": 9}},
    }


def run_in_thread(daemon: Daemon) -> threading.Thread:
    t = threading.Thread(target=daemon.run, kwargs={"until_sources_end": False,
                                                   "state_interval": 0.2}, daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("case", ["raises", "stalls"])
def test_a_failing_source_faults_its_channel_only(tmp_path, case):
    if case == "raises":
        options = {"path": str(ae_recording(tmp_path, corrupt=True)), "block_size": 4096}
    else:  # a feed that delivers one block, then next to nothing
        options = {"path": str(ae_recording(tmp_path, corrupt=False)), "block_size": 4096,
                   "speed": 1e-4}
    daemon = Daemon(from_dict(two_source_config(tmp_path, options)), stall_seconds=1.0)
    thread = run_in_thread(daemon)
    journal = daemon.rig.journal
    try:
        assert wait_for(lambda: any(a.channel == "ae" and a.level == "sensor_fault"
                                    for a in journal.history(None, None)), 60)
        fault = next(a for a in journal.history(None, None) if a.level == "sensor_fault")
        assert fault.reason == "source_error" and fault.channel == "ae"
        vs_blocks = daemon.rig.stats["vs"].blocks
        assert wait_for(lambda: daemon.rig.stats["vs"].blocks > vs_blocks + 5, 60)
        assert not any(a.channel == "vs" and a.level == "sensor_fault"
                       for a in journal.history(None, None))
        if case == "raises":
            assert "ae.npz" in daemon.rig.source_errors["rec"]
    finally:
        daemon.stop_event.set()
        thread.join(timeout=30)
    assert not thread.is_alive()


def test_example_configs_are_valid():
    examples = Path(__file__).resolve().parents[1] / "examples"
    files = sorted(examples.glob("*.toml"))
    assert len(files) >= 2
    for f in files:
        assert load_config(f).channels


def test_systemd_unit_notifies_and_stops_with_sigterm():
    unit = (Path(__file__).resolve().parents[1] / "examples" / "gearwatch.service").read_text()
    assert "Type=notify" in unit and "WatchdogSec=" in unit and "KillSignal=SIGTERM" in unit
    assert "gearwatch run --forever --config" in unit


def test_watchdog_pings_reach_systemd_socket(tmp_path):
    """READY=1 and WATCHDOG=1 arrive on $NOTIFY_SOCKET while `gearwatch run` works."""
    port = free_port()
    config = tmp_path / "rig.toml"
    config.write_text(rig_toml(tmp_path / "state", port))
    path = str(tmp_path / "notify.sock")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as server:
        server.bind(path)
        server.settimeout(60)
        env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}
        proc = subprocess.Popen([sys.executable, "-m", "monitor", "run", "--config",
                                 str(config)], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        try:
            got = set()
            while not {b"READY=1", b"WATCHDOG=1"} <= got:
                got.add(server.recv(64))
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=30)
    assert proc.returncode == 0
