"""Replay validation over the shipped recordings and over faulty signals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from drivers import ChannelSpec
from monitor.detection.profile import builtin_profile
from monitor.events import Alarm
from monitor.outputs.can import database
from monitor.runtime.validation import default_config, replay, score

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"
MANIFEST = REPLAY_DATA / "manifest.toml"
VS = [ChannelSpec("vs", "vs", 10_000.0, "m/s^2")]


def alarm(t: float, level: str = "alert", previous: str = "normal", band: str = "d2") -> Alarm:
    return Alarm(id=f"r/vs/{t}", rig="r", channel="vs", seq=0, t=t, window=0.2, level=level,
                 previous=previous, band=band, feature="peak")


def test_score_counts_detection_delay_and_false_alarms():
    from drivers.manifest import Labels

    labels = Labels("defect", "tip", 2e-3, onset=4.0)
    alarms = [alarm(11.0), alarm(12.0, "normal", "alert"), alarm(15.5), alarm(16.0, "danger",
                                                                              "alert")]
    s = score("f.npz", 10.0, 20.0, labels, alarms)
    assert s.false_alarms == 1 and s.healthy_seconds == 4.0
    assert s.detected and s.delay == pytest.approx(1.5)
    assert s.alarms == 3  # the clearing alarm does not count
    healthy = score("h.npz", 0.0, 10.0, Labels("healthy"), alarms)
    assert healthy.alarms == healthy.false_alarms == 0 and healthy.detected is None


@pytest.fixture(scope="module")
def shipped_report(tmp_path_factory):
    cfg = default_config("builtin", VS, builtin_profile(), baseline_seconds=4.0,
                         state_dir=str(tmp_path_factory.mktemp("state")))
    return replay([MANIFEST], cfg)


def test_shipped_recordings_are_scored(shipped_report):
    by_name = {Path(r.file).name: r for r in shipped_report.recordings}
    assert set(by_name) == {"healthy.npz", "tip_1mm.npz", "tip_2mm.npz", "crack.npz",
                            "onset_tip_2mm.npz"}
    assert by_name["healthy.npz"].false_alarms == 0
    assert by_name["tip_2mm.npz"].detected
    onset = by_name["onset_tip_2mm.npz"]
    assert onset.false_alarms == 0 and onset.detected and 0 <= onset.delay < 2.0
    summary = shipped_report.summary
    assert summary["detection_rate"] >= 0.5 and summary["false_alarms"] == 0
    # stream time runs on from one recording to the next
    spans = [(r.t_start, r.t_end) for r in shipped_report.recordings]
    assert all(b[0] == pytest.approx(a[1]) for a, b in zip(spans, spans[1:], strict=False))


def test_replay_is_deterministic(shipped_report, tmp_path):
    cfg = default_config("builtin", VS, builtin_profile(), baseline_seconds=4.0,
                         state_dir=str(tmp_path))
    again = replay([MANIFEST], cfg)
    timeline = [(a.t, a.band, a.feature, a.level, a.value) for a in again.alarms]
    assert timeline == [(a.t, a.band, a.feature, a.level, a.value) for a in shipped_report.alarms]


def faulty_recording(tmp_path: Path) -> Path:
    """10 s of healthy VS with a NaN burst, a flat stretch and a clipped stretch."""
    x = np.load(REPLAY_DATA / "healthy.npz")["vs"].astype(np.float64)
    x = np.concatenate([x, x[: 20_000]])
    x[30_000:30_010] = np.nan
    x[50_000:80_000] = 0.0  # a disconnected sensor
    x[90_000:93_000] = np.clip(x[90_000:93_000] * 500, -20, 20)
    path = tmp_path / "faulty.npy"
    np.save(path, x)
    Path(f"{path}.toml").write_text(
        'fs = 10000.0\n[labels]\ncondition = "healthy"\n'
        '[[channels]]\ncolumn = 0\nname = "vs"\nkind = "vs"\nunits = "m/s^2"\n'
        'input_range = 20.0\nadc_bits = 16\n')
    return path


def test_nonfinite_flat_and_clipped_signals_raise_sensor_faults(tmp_path):
    cfg = default_config("builtin", VS, builtin_profile(), baseline_seconds=2.0,
                         state_dir=str(tmp_path / "state"))
    report = replay([faulty_recording(tmp_path)], cfg, block_size=1000)
    faults = [(round(a.t, 1), a.reason) for a in report.alarms if a.level == "sensor_fault"]
    reasons = [r for _, r in faults]
    assert reasons == ["nonfinite", "flatline", "clipping"], faults
    assert 2.9 <= faults[0][0] <= 3.1 and 5.0 <= faults[1][0] <= 7.5
    assert 8.9 <= faults[2][0] <= 9.4
    # band alarms are held while the sensor is faulty
    assert report.summary["false_alarms"] == 0


def test_cli_replay_writes_json_rrd_and_can_log(tmp_path):
    out, rrd, asc = tmp_path / "out.json", tmp_path / "out.rrd", tmp_path / "out.asc"
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(MANIFEST),
                           "--baseline-seconds", "4", "--json", str(out), "--rrd", str(rrd),
                           "--can-log", str(asc)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "detection rate" in proc.stdout
    doc = json.loads(out.read_text())
    assert {"alarms", "recordings", "summary"} <= set(doc)
    raised = [a for a in doc["alarms"] if a["level"] in ("alert", "danger")]
    assert raised and all({"t", "channel", "band", "feature", "level", "value",
                           "threshold"} <= set(a) for a in raised)
    # the CAN log holds one decodable alarm frame per alarm
    db = database()
    frames = [m for m in can.LogReader(str(asc))
              if m.arbitration_id == db.get_message_by_name("GW_Alarm").frame_id]
    assert len(frames) == len(doc["alarms"])
    seqs = sorted(db.decode_message(m.arbitration_id, m.data)["Seq"] for m in frames)
    assert seqs == sorted(a["seq"] for a in doc["alarms"])
    # the rerun recording reads back
    import rerun as rr

    paths = {c.entity_path for c in rr.chunk.RrdReader(str(rrd)).stream()}
    assert any(str(p).startswith("/vs") or "vs" in str(p) for p in paths)


def test_cli_replay_of_a_missing_file_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(tmp_path / "no.wav")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "no.wav" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_replay_publishes_every_alarm_on_zenoh(tmp_path):
    import zenoh

    from monitor.outputs.zenoh import peer_config
    from monitor.runtime.demo import free_port

    port, out = free_port(), tmp_path / "out.json"
    received: list[dict] = []
    with zenoh.open(peer_config(listen=[f"tcp/127.0.0.1:{port}"])) as session:
        sub = session.declare_subscriber(
            "gearwatch/replay/*/alarm", lambda s: received.append(json.loads(s.payload.to_bytes())))
        proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(MANIFEST),
                               "--baseline-seconds", "4", "--json", str(out), "--zenoh-connect",
                               f"tcp/127.0.0.1:{port}"], capture_output=True, text=True,
                              timeout=600)
        sub.undeclare()
    assert proc.returncode == 0, proc.stderr
    sent = json.loads(out.read_text())["alarms"]
    assert sent and sorted(a["id"] for a in received) == sorted(a["id"] for a in sent)
