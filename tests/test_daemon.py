"""The daemon as users run it: `gearwatch run` in a subprocess, and in-process fault cases."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest
import zenoh
from disks import fill, small_disk
from scpi_server import ScopeServer

from drivers import source_class
from monitor.net import free_port
from monitor.outputs.can import database
from monitor.outputs.zenoh import peer_config
from monitor.runtime.config import from_dict, load_config
from monitor.runtime.daemon import Daemon
from monitor.runtime.rig import MERGE_SECONDS, RigMonitor

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"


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


# -- what can never work stops the start; what may mend is a sensor fault ---------------

def replay_rig(tmp_path: Path, path: Path = REPLAY_DATA / "healthy.npz", channel: str = "vs",
               table: str = "", top: str = "") -> Path:
    """A rig file of one channel replayed from ``path``; ``table`` adds to the channel's
    table, ``top`` adds tables."""
    config = tmp_path / "rig.toml"
    config.write_text(f"""
[rig]
name = "r"
state_dir = "{tmp_path / 'state'}"
{top}
[sources.rec]
driver = "replay"
options = {{ path = "{path}" }}

[channels.{channel}]
source = "rec"
{table}
""")
    return config


NEVER = {  # case: (replay_rig options, the key named, what the message says)
    "missing recording": ({"path": Path("nowhere.npz")}, "sources.rec",
                          "nowhere.npz: file not found"),
    "channel the source lacks": ({"channel": "ae"}, "channels.ae.source",
                                 "source 'rec' has no channel 'ae'; it has vs"),
    "unknown profile channel": ({"table": 'profile_channel = "zz"'}, "channels.vs",
                                "no channel 'zz'"),
    "profile of another rate": ({"table": 'profile_channel = "ae"'}, "channels.vs",
                                "the profile's sampling rate (Hz) is 100000.0"),
    "garbage baseline": ({"top": '[thresholds]\nbaseline_file = "garbage.json"'}, None,
                         "garbage.json: not valid JSON"),
    "levels too deep for fs": ({"table": "levels = 20"}, "channels.vs",
                               "too short for 20 levels at fs = 10000 Hz"),
    "window too short": ({"table": "window = 0.005\nhop = 0.005"}, "channels.vs",
                         "window 0.005 s is too short for 6 levels"),
}


@pytest.mark.parametrize("case", NEVER)
def test_a_config_that_can_never_work_stops_the_start_with_exit_2(tmp_path, monkeypatch, case):
    options, key, message = NEVER[case]
    monkeypatch.chdir(tmp_path)  # relative files are found from here
    (tmp_path / "garbage.json").write_text("not json")
    config = replay_rig(tmp_path, **options)
    proc = subprocess.run([sys.executable, "-m", "monitor", "run", "--forever", "--config",
                           str(config)], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("gearwatch: error: ") and message in last, last
    if key is not None:
        assert last.startswith(f"gearwatch: error: {config}: key '{key}': "), last
    assert "Traceback" not in proc.stderr and " ERROR " not in proc.stderr


def journaled(state: Path) -> list[dict]:
    """The whole alarm records of the journal in ``state``."""
    path = state / "alarms.jsonl"
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line)["alarm"])
        except (ValueError, KeyError):
            pass
    return out


def test_an_unreachable_scope_is_a_sensor_fault_until_it_answers(tmp_path):
    port = free_port()  # nothing listens there yet
    state, log = tmp_path / "state", tmp_path / "daemon.log"
    config = tmp_path / "rig.toml"
    config.write_text(f"""
[rig]
name = "lab"
state_dir = "{state}"

[thresholds]
profile = "baseline"

[health]
detect_gaps = false                  # scope frames are separate segments

[sources.scope]
driver = "mtx1054"
options = {{ resource = "tcp://127.0.0.1:{port}", channels = {{ vs = 1 }}, fs = 10000.0, \
record_length = 2000, timeout = 1.0 }}

[channels.vs]
source = "scope"
""")
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "monitor", "run", "--forever",
                                 "--config", str(config)], stdout=out, stderr=subprocess.STDOUT)
    try:
        assert wait_for(lambda: journaled(state), 30, proc), log.read_text()
        fault = journaled(state)[0]
        assert (fault["level"], fault["reason"], fault["channel"]) == (
            "sensor_fault", "source_error", "vs")
        time.sleep(4.0)  # retried after 0.5, 1 and 2 s: still one line, no traceback
        text = log.read_text()
        assert proc.poll() is None, text
        assert text.count("source scope:") == 1 and "Connection refused" in text
        assert "Traceback" not in text and len(journaled(state)) == 1
        with ScopeServer(port=port):
            assert wait_for(lambda: any(a["previous"] == "sensor_fault"
                                        for a in journaled(state)), 60, proc), log.read_text()
        back = journaled(state)[1]
        assert back["level"] == "normal" and back["reason"] == "sensor ok again after source_error"
        assert "source scope: open now (was: tcp://127.0.0.1" in log.read_text()
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    assert proc.returncode == 0, log.read_text()


def test_a_source_that_never_opens_faults_its_channels_until_it_does(tmp_path, dta, caplog):
    caplog.set_level(logging.INFO, logger="monitor.runtime.daemon")
    later = tmp_path / "aewin.DTA"  # AEwin has not started writing it
    daemon = Daemon(from_dict({
        "rig": {"name": "ae", "state_dir": str(tmp_path / "state")},
        "thresholds": {"profile": "baseline"},
        # the whole file comes at once, late: on a busy machine its blocks may lag past the
        # default 5 s, an overload that is not what this test is about
        "health": {"detect_gaps": False, "max_lag": 60.0},
        "sources": {"aewin": {"driver": "pocket_ae2", "options": {
            "path": str(later), "follow": True, "poll": 0.05, "idle_timeout": 30.0}}},
        "channels": {"ae5": {"source": "aewin", "levels": 9}},
    }), stall_seconds=1.0)
    thread = run_in_thread(daemon)
    journal = daemon.rig.journal
    try:
        assert wait_for(lambda: journal.history("ae5"), 20)
        (fault,) = journal.history("ae5")
        assert (fault.level, fault.reason, fault.previous) == ("sensor_fault", "source_error",
                                                               "normal")
        assert "not open after" in daemon.rig.source_errors["aewin"]
        (state,) = daemon.rig.channel_states()
        assert (state.level, state.health) == ("sensor_fault", "source_error")
        later.write_bytes(dta.read_bytes())
        assert wait_for(lambda: len(journal.history("ae5")) == 2, 30)
        back = journal.history("ae5")[1]
        assert (back.seq, back.previous, back.level) == (1, "sensor_fault", "normal")
        (state,) = daemon.rig.channel_states()
        assert (state.level, state.health) == ("normal", "ok")
        said = [r.getMessage() for r in caplog.records if r.getMessage().startswith("source")]
        assert len(said) == 2, said  # one line per change of state
        assert said[0].startswith("source aewin: not open after")
        assert said[1].startswith("source aewin: open now (was: not open after")
    finally:
        daemon.stop_event.set()
        thread.join(timeout=30)
    assert not thread.is_alive()


def test_a_channel_whose_source_opens_late_leaves_the_others_latches_alone(tmp_path):
    """vs latches an alarm while the scope is still down; the scope's channel, set up when
    it answers at last, must not bring back what vs was at start."""
    port = free_port()

    def rig(recording: str) -> Daemon:
        return Daemon(from_dict({
            "rig": {"name": "late", "state_dir": str(tmp_path / "state")},
            "thresholds": {"baseline_seconds": 2.0},
            "detector": {"features": ["peak"], "latch": True},
            "health": {"detect_gaps": False},
            "sources": {
                "rec": {"driver": "replay", "options": {"path": str(REPLAY_DATA / recording)}},
                "scope": {"driver": "mtx1054", "options": {
                    "resource": f"tcp://127.0.0.1:{port}", "channels": {"hall": 1},
                    "fs": 10000.0, "record_length": 2000, "timeout": 1.0}}},
            "channels": {"vs": {"source": "rec"},
                         "hall": {"source": "scope", "profile_channel": "vs"}},
        }))

    first = rig("healthy.npz")  # learns vs, and leaves detector.json with vs normal
    thread = run_in_thread(first)
    assert wait_for(lambda: first.rig.stats["vs"].ended, 60)
    first.stop_event.set()
    thread.join(timeout=30)

    daemon = rig("onset_tip_2mm.npz")  # the tip breaks at 4 s: vs latches
    thread = run_in_thread(daemon)
    try:
        assert wait_for(lambda: daemon.rig.stats["vs"].ended, 60)
        vs, hall = daemon.rig.channel_states()
        assert vs.active and set(vs.active.values()) <= {"alert", "danger"}
        assert (hall.level, hall.health) == ("sensor_fault", "source_error")
        with ScopeServer(port=port):
            assert wait_for(lambda: "hall" in daemon.rig.monitors, 30)
        vs_now, _ = daemon.rig.channel_states()
        assert vs_now.active == vs.active
    finally:
        daemon.stop_event.set()
        thread.join(timeout=30)


# -- falling behind real time ---------------------------------------------------------------

def slow_recording(path: Path, fs: float = 200_000.0) -> Path:
    """0.2 s of noise, a pause of 19.8 s, then 1 ms more (short enough to be judged within
    max_lag itself), as CSV with a time column."""
    rng = np.random.default_rng(1)
    t = np.concatenate([np.arange(round(0.2 * fs)),
                        round(20 * fs) + np.arange(round(0.001 * fs))]) / fs
    with open(path, "w") as f:
        f.write(f"# fs = {fs:g}\nt,vs\n")
        np.savetxt(f, np.column_stack([t, rng.standard_normal(t.size)]), fmt="%.6f,%.5f")
    return path


def test_a_channel_slower_than_real_time_is_overloaded_until_it_catches_up(tmp_path, caplog):
    """Judging 100 000 windows a second takes the worker ten times real time or more here:
    a real-time replay of 0.2 s of them falls 2 s behind or more, and catches up in the
    pause of the recording (on a machine busy with other work too: 0.5 s of them once took
    longer than the pause)."""
    bus = f"gw-lag-{os.getpid()}"
    daemon = Daemon(from_dict({
        "rig": {"name": "lag", "state_dir": str(tmp_path / "state")},
        "thresholds": {"profile": "baseline", "baseline_seconds": 0.1},
        "health": {"max_lag": 0.25, "detect_gaps": False},
        "sources": {"rec": {"driver": "replay", "options": {
            "path": str(slow_recording(tmp_path / "slow.csv")), "speed": 1.0,
            "block_size": 2000}}},
        "channels": {"vs": {"source": "rec", "levels": 1, "window": 5e-5, "hop": 1e-5,
                            "queue_blocks": 1000}},
        "outputs": {"can": {"interface": "virtual", "channel": bus, "cycle": 0.05}},
    }), stall_seconds=60.0)  # the pause is no stall here
    health, lags = [], []

    def watch(state):
        if not health or health[-1] != state.health:
            health.append(state.health)
        lags.append(state.lag)

    db = database()
    state_frame = db.get_message_by_name("GW_State")
    with can.Bus(interface="virtual", channel=bus) as rx:
        caplog.set_level(logging.INFO, logger="monitor.runtime.rig")
        thread = threading.Thread(target=daemon.run, kwargs={
            "state_interval": 0.05,
            "tick": lambda: [watch(s) for s in daemon.rig.channel_states()]}, daemon=True)
        thread.start()
        on_bus = set()
        end = time.monotonic() + 60
        while thread.is_alive() and time.monotonic() < end:
            msg = rx.recv(timeout=0.5)
            if msg is not None and msg.arbitration_id == state_frame.frame_id:
                on_bus.add(str(db.decode_message(msg.arbitration_id, msg.data)["Health"]))
        thread.join(timeout=30)
    assert not thread.is_alive()
    assert health == ["ok", "overload", "ok"], health
    assert max(lags) > 0.25 and lags[-1] < 0.25, (max(lags), lags[-1])
    assert "overload" in on_bus  # the CAN state frame, decoded with the shipped DBC
    lines = [r for r in caplog.records if "max_lag" in r.getMessage()]
    assert [r.levelname for r in lines] == ["WARNING", "INFO"], [r.getMessage() for r in lines]
    assert daemon.rig.stats["vs"].dropped_samples == 0


def test_an_on_demand_source_has_no_lag(tmp_path):
    daemon = Daemon(from_dict({
        "rig": {"name": "fast", "state_dir": str(tmp_path / "state")},
        "thresholds": {"profile": "baseline", "baseline_seconds": 100.0},
        "health": {"detect_gaps": False},
        "sources": {"rec": {"driver": "replay", "options": {
            "path": str(slow_recording(tmp_path / "slow.csv"))}}},
        "channels": {"vs": {"source": "rec", "levels": 1, "window": 5e-5, "hop": 5e-5}},
    }))
    daemon.run()
    (state,) = daemon.rig.channel_states()
    assert (state.lag, state.health) == (0.0, "ok")


def test_a_source_running_ahead_of_real_time_is_not_late(tmp_path):
    """A replay at 1000 x speed brings 100 s of stream in a tenth of a second, as a file that
    is written all at once does. Each block is judged by the clock as it stood when the block
    came in, not by the blocks that came after it: they are further ahead of real time, and
    would put the queued blocks up to a minute behind it."""
    path = tmp_path / "fast.npz"
    np.savez(path, vs=np.random.default_rng(2).standard_normal(2_560_000).astype(np.float32))
    Path(f"{path}.toml").write_text('fs = 25600.0\n[[channels]]\ncolumn = 0\nname = "vs"\n'
                                    'kind = "vs"\nunits = "m/s2"\n')
    daemon = Daemon(from_dict({
        "rig": {"name": "ahead", "state_dir": str(tmp_path / "state")},
        "thresholds": {"profile": "baseline", "baseline_seconds": 100.0},
        "health": {"detect_gaps": False},
        "sources": {"rec": {"driver": "replay", "options": {
            "path": str(path), "speed": 1000.0, "block_size": 2560}}},
        "channels": {"vs": {"source": "rec", "levels": 5, "queue_blocks": 2000}},
    }))
    health, lags = set(), []

    def watch():
        (state,) = daemon.rig.channel_states()
        health.add(state.health)
        lags.append(state.lag)

    start = time.monotonic()
    daemon.run(state_interval=0.01, tick=watch)
    wall = time.monotonic() - start
    st = daemon.rig.stats["vs"]
    assert (st.samples, st.dropped_samples) == (2_560_000, 0)
    assert health == {"ok"}, (health, max(lags))
    assert max(lags) < wall  # no block waited longer than the whole run took


@pytest.mark.parametrize("realtime", [False, True])
def test_on_demand_sources_are_read_in_turns(tmp_path, realtime):
    """Replays as fast as they are taken are read one at a time, each reader holding the
    interpreter's lock while it reads; real-time sources are read side by side."""
    sources = {}
    for i in range(3):
        path = tmp_path / f"vs{i}.npz"
        np.savez(path, vs=np.zeros(25_600, np.float32))
        Path(f"{path}.toml").write_text(f'fs = 25600.0\n[[channels]]\ncolumn = 0\n'
                                        f'name = "vs{i}"\nkind = "vs"\nunits = "m/s2"\n')
        sources[f"rec{i}"] = {"driver": "replay", "options": {
            "path": str(path), "block_size": 1280, "speed": 50.0 if realtime else None}}
    daemon = Daemon(from_dict({
        "rig": {"name": "turns", "state_dir": str(tmp_path / "state")},
        "thresholds": {"profile": "baseline", "baseline_seconds": 100.0},
        "sources": sources,
        "channels": {f"vs{i}": {"source": f"rec{i}", "levels": 3} for i in range(3)},
    }))
    lock, reading, most = threading.Lock(), [0], [0]

    def counted(blocks):
        def read():
            inner = blocks()
            while True:
                with lock:
                    reading[0] += 1
                    most[0] = max(most[0], reading[0])
                time.sleep(0.002)  # a slow read: the other readers run meanwhile
                block = next(inner, None)
                with lock:
                    reading[0] -= 1
                if block is None:
                    return
                yield block
        return read

    for source in daemon._sources.values():
        source._blocks = counted(source._blocks)
    assert daemon.run() == 0
    assert sum(st.blocks for st in daemon.rig.stats.values()) == 3 * 20
    assert most[0] > 1 if realtime else most[0] == 1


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
    assert "RestartPreventExitStatus=2" in unit  # a config that can never work: no loop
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


# -- channels in parallel --------------------------------------------------------------------

PARALLEL = ("tip_2mm", "tip_1mm", "crack", "healthy")


def parallel_rig(tmp_path: Path, run: str, speed: float | None = None) -> dict:
    """One channel per recording of `PARALLEL` (vs0 …) after a healthy one, each its own
    source replayed as fast as the workers take it (or paced at ``speed`` × real time), at a
    fixed operating point: every channel is on its own."""
    sources, channels = {}, {}
    for i, name in enumerate(PARALLEL):
        manifest = tmp_path / f"vs{i}.toml"
        if not manifest.exists():
            manifest.write_text(f'[[channels]]\ncolumn = "vs"\nname = "vs{i}"\nkind = "vs"\n'
                                f'units = "m/s^2"\n' + "".join(
                                    f'[[recordings]]\nfile = "{REPLAY_DATA / f}.npz"\n'
                                    for f in ("healthy", name)))
        sources[f"vs{i}"] = {"driver": "replay",
                             "options": {"path": str(manifest), "block_size": 250,
                                         "speed": speed}}
        channels[f"vs{i}"] = {"source": f"vs{i}", "profile_channel": "vs"}
    return {"rig": {"name": "par", "state_dir": str(tmp_path / run)},
            "thresholds": {"baseline_seconds": 2.0}, "operating": {"speed": "none"},
            "sources": sources, "channels": channels}


def alarm_sequences(state: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for a in journaled(state):
        out.setdefault(a["channel"], []).append({**a, "wall_time": 0})
    return out


def one_by_one(tmp_path: Path) -> dict[str, list[dict]]:
    """The alarms of `parallel_rig` block by block, one channel after the other: what
    `gearwatch replay` computes."""
    rig = RigMonitor(from_dict(parallel_rig(tmp_path, "one-by-one")))
    rig.outputs.open()
    for table in rig.config.sources.values():
        with source_class(table["driver"])(**table["options"]) as source:
            (spec,) = source.channels
            for block in source:
                rig.handle(block, spec)
    rig.close()
    return alarm_sequences(tmp_path / "one-by-one")


def test_the_alarms_of_each_channel_are_the_same_whatever_the_workers(tmp_path):
    reference = one_by_one(tmp_path)
    assert set(reference) == {"vs0", "vs1", "vs2"}  # the healthy recording raises nothing
    for workers in (1, 2, 4):
        daemon = Daemon(from_dict(parallel_rig(tmp_path, f"workers-{workers}")),
                        workers=workers)
        merged, handle = [], daemon.rig.handle

        def counted(block, spec, handle=handle, merged=merged):
            merged.append(len(getattr(block, "parts", ())))
            return handle(block, spec)

        daemon.rig.handle = counted
        assert daemon.run() == 0
        assert daemon.workers == workers
        assert max(merged) > 1, "no blocks waited: nothing was merged"
        assert alarm_sequences(tmp_path / f"workers-{workers}") == reference, workers


def test_the_workers_take_an_on_demand_channels_blocks_a_whole_run_at_a_time(tmp_path):
    """A replay fills its channel's queue as fast as the workers empty it: an idle worker
    waits for a whole run of its blocks (0.2 s) rather than take a block or two, each paying
    the detector's and the outputs' work."""
    daemon = Daemon(from_dict(parallel_rig(tmp_path, "runs")), workers=2)
    spans, handle = {}, daemon.rig.handle

    def timed(block, spec):
        spans.setdefault(block.channel, []).append(block.t_end - block.t0)
        return handle(block, spec)

    daemon.rig.handle = timed
    assert daemon.run() == 0
    for channel, runs in spans.items():
        short = [s for s in runs if s < MERGE_SECONDS - 1e-6]
        # a run split where the second recording starts a segment, and each recording's end
        assert len(short) <= 3, (channel, len(runs), short)


def test_a_real_time_channels_blocks_wait_for_the_next_row_and_go_through_as_one(tmp_path):
    """Blocks of 10 ms from a real-time source: a worker takes them when they reach the
    stream time of the channel's next feature row (a band's window end past its filter's
    delay), merged, not one by one; the alarms are those of the blocks one by one."""
    reference = one_by_one(tmp_path)
    config = parallel_rig(tmp_path, "paced", speed=4.0)
    for source in config["sources"].values():
        source["options"]["block_size"] = 100  # 10 ms at 10 kHz: ten blocks a hop
    daemon = Daemon(from_dict(config), workers=2)
    runs, handle = {}, daemon.rig.handle

    def counted(block, spec):
        runs[block.channel] = runs.get(block.channel, 0) + 1
        return handle(block, spec)

    daemon.rig.handle = counted
    assert daemon.run() == 0
    for channel, st in daemon.rig.stats.items():
        assert st.dropped_samples == 0
        hops = st.t / 0.1
        # the bands' rows come at a window's end and its deepest band's delay (two or three
        # moments per 0.1 s hop); blocks one by one would be ten per hop
        assert runs[channel] < 5 * hops < st.blocks, (channel, runs[channel], st.blocks)
    assert alarm_sequences(tmp_path / "paced") == reference


DISK_FULL_RIG = """
[rig]
name = "testrig"
state_dir = "{state}"

[thresholds]
mode = "learned"
baseline_seconds = 4.0

[sources.sim]
driver = "simulated"

[sources.sim.options]
schedule = [[0.0, "healthy"], [6.0, "tip_2mm"], [12.0, "healthy"], [16.0, "tip_2mm"],
            [22.0, "healthy"], [28.0, "tip_2mm"], [34.0, "healthy"], [40.0, "tip_2mm"]]
duration = {duration}
realtime = true
channels = {{ vs = {{ noise = 0.05 }} }}

[channels.vs]
source = "sim"

[outputs.zenoh]
listen = ["tcp/127.0.0.1:{port}"]

[outputs.trends]
"""


def test_a_state_disk_full_for_18_s_of_a_45_s_run_loses_no_alarm_and_no_id(tmp_path):
    state = tmp_path / "state"
    unmount = small_disk(state)
    port = free_port()
    config = tmp_path / "rig.toml"
    config.write_text(DISK_FULL_RIG.format(state=state, port=port, duration=45.0))
    lines: list[str] = []
    received: list[dict] = []
    try:
        proc = start(config)
        reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
        reader.start()
        with client(port) as session:
            session.declare_subscriber(
                "gearwatch/testrig/*/alarm",
                lambda s: received.append(json.loads(s.payload.to_bytes())))
            assert wait_for(lambda: any("pipeline ready" in x for x in lines), 150, proc), lines
            time.sleep(8.0)  # stream time 8 s: learned, the first alarms raised
            before = len(received)
            fill(state / "filler")
            time.sleep(17.0)
            status = json.loads(list(session.get("gearwatch/testrig/status", timeout=5.0))[0]
                                .ok.payload.to_bytes())
            time.sleep(1.0)
            during = len(received) - before
            (state / "filler").unlink()  # 18 s later: room again
            proc.wait(timeout=120)
            reader.join(timeout=10)
        assert proc.returncode == 0, "".join(lines)
        log = "".join(lines)
        assert during > 0  # alarms went out while the disk was full
        # the trend history, on the same disk, loses windows meanwhile
        assert status["storage"] == "disk full, history degraded"
        assert status["channels"]["vs"]["storage"] == "disk full, history degraded"
        assert "Traceback" not in log
        assert sum(": disk full: alarms are still sent" in x for x in lines) == 1, log
        assert sum("alarms.jsonl: writable again" in x for x in lines) == 1, log
        # the trend history says it is down once, and back once: no flapping
        trends = [x for x in lines if "trend output" in x]
        assert sum("keeping trends in" in x for x in trends) == 1, trends
        assert sum("writable again" in x for x in trends) == 1, trends
        records = [json.loads(x) for x in (state / "alarms.jsonl").read_text().splitlines()]
        ids = [r["alarm"]["id"] for r in records if "alarm" in r]
        assert len(ids) == len(set(ids))  # every id once
        assert {a["id"] for a in received} <= set(ids)  # every alarm sent is journaled
        assert [int(i.rsplit("/", 1)[1]) for i in ids] == list(range(len(ids)))

        config.write_text(DISK_FULL_RIG.format(state=state, port=port, duration=8.0))
        again = subprocess.run([sys.executable, "-m", "monitor", "run", "--config",
                                str(config)], capture_output=True, text=True, timeout=180)
        assert again.returncode == 0, again.stdout + again.stderr
        assert "damaged" not in again.stderr and "Traceback" not in again.stderr
        records = [json.loads(x) for x in (state / "alarms.jsonl").read_text().splitlines()]
        more = [r["alarm"]["id"] for r in records if "alarm" in r]
        assert more[:len(ids)] == ids and len(more) == len(set(more)) > len(ids)
    finally:
        subprocess.run(unmount, check=False)


def test_a_start_on_a_full_state_disk_says_so_in_one_line_and_protects(tmp_path):
    state = tmp_path / "state"
    unmount = small_disk(state, "1m")
    port = free_port()
    config = tmp_path / "rig.toml"

    def run(duration: float = 14.0) -> tuple[subprocess.CompletedProcess, list[dict]]:
        config.write_text(DISK_FULL_RIG.format(state=state, port=port, duration=duration))
        received: list[dict] = []
        with client(port) as session:
            session.declare_subscriber(
                "gearwatch/testrig/*/alarm",
                lambda s: received.append(json.loads(s.payload.to_bytes())))
            done = subprocess.run([sys.executable, "-m", "monitor", "run", "--config",
                                   str(config)], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout + done.stderr
        assert "Traceback" not in done.stderr
        return done, received

    def journaled() -> list[int]:
        records = [json.loads(x) for x in (state / "alarms.jsonl").read_text().splitlines()]
        return [r["alarm"]["seq"] for r in records if "alarm" in r]

    try:
        run()  # an earlier run, on a disk with room
        before = journaled()
        fill(state / "filler")
        full, received = run(40.0)  # more alarms than the journal's last page holds
        lines = full.stderr.splitlines()
        assert sum("alarms.jsonl: disk full" in x for x in lines) == 1, full.stderr
        assert band_alarms(received), full.stderr  # it protected all the same
        sent = [a["seq"] for a in received]
        assert min(sent) > max(before)
        kept = journaled()  # what the last page of the file had room for, the rest lost
        assert len(kept) - len(before) < len(sent)
        assert "records could not be journaled (disk full) and are lost" in full.stderr
        (state / "filler").unlink()
        run()
        after = journaled()[len(kept):]
        assert after and min(after) > max(sent)  # and no id is given twice
        assert len(set(journaled())) == len(journaled())
    finally:
        subprocess.run(unmount, check=False)
