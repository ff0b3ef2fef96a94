"""Replay validation over the shipped recordings and over faulty signals."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from gearsignal import lift_band

from drivers import ChannelSpec
from drivers.replay import ReplaySource
from monitor.detection.baseline import load_baselines
from monitor.detection.profile import builtin_profile
from monitor.dsp.pipeline import ChannelPipeline
from monitor.events import Alarm
from monitor.outputs.can import database
from monitor.runtime.validation import default_config, describe, replay, score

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


def test_judged_time_is_the_union_of_the_windows_judged_before_the_onset():
    from drivers.manifest import Labels

    labels = Labels("defect", "spall", None, onset=4.0)  # from 14 s of stream
    # two channels judged 11–12.5 s between them, one 13–15 s across the onset, one after it
    judged = np.array([[11.0, 12.0], [11.5, 12.5], [13.0, 15.0], [15.0, 16.0]])
    s = score("f.npz", 10.0, 20.0, labels, [alarm(11.0), alarm(16.0)], judged)
    assert s.healthy_seconds == 4.0 and s.judged_seconds == pytest.approx(1.5 + 1.0)
    assert (s.false_alarms, s.detected) == (1, True)
    assert score("f.npz", 10.0, 20.0, labels, []).judged_seconds == 0.0  # none given


def recordings_manifest(path: Path, recordings: list[tuple[Path, str]]) -> Path:
    """A manifest of the shipped recordings' VS channel: ``(file, labels)`` pairs."""
    lines = ['[[channels]]\ncolumn = "vs"\nname = "vs"\nkind = "vs"\nunits = "m/s^2"\n']
    lines += [f'[[recordings]]\nfile = "{f.as_posix()}"\nlabels = {{ {labels} }}\n'
              for f, labels in recordings]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def test_a_defect_of_any_name_or_none_is_scored_as_a_defect(tmp_path):
    path = recordings_manifest(tmp_path / "named.toml", [
        (REPLAY_DATA / "healthy.npz", 'condition = "healthy"'),
        (REPLAY_DATA / "tip_2mm.npz", 'condition = "defect", defect = "broken tooth"'),
        (REPLAY_DATA / "crack.npz", 'condition = "defect"')])
    cfg = default_config("builtin", VS, builtin_profile(), 4.0, str(tmp_path / "state"))
    healthy, broken, unnamed = replay([path], cfg).recordings
    assert healthy.false_alarms == 0 and healthy.detected is None
    assert broken.labels.defect == "broken tooth" and broken.detected and broken.delay < 2.0
    assert describe(broken).startswith("broken tooth, 1487 rpm, mesh level ")
    assert ": detected after" in describe(broken)
    assert unnamed.labels.defect is None and unnamed.detected
    assert describe(unnamed, result=False).startswith("defect, 1487 rpm, mesh level ")


def test_a_baseline_learns_over_exactly_the_seconds_asked_inside_its_recording(tmp_path):
    path = recordings_manifest(tmp_path / "two.toml", [
        (REPLAY_DATA / "healthy.npz", 'condition = "healthy"'),
        (REPLAY_DATA / "tip_1mm.npz", 'condition = "defect", defect = "tip", size = 0.001')])
    cfg = default_config("builtin", VS, builtin_profile(), 3.0, str(tmp_path / "state"))
    report = replay([path], cfg)
    (learned,) = report.learning["vs"]
    healthy = report.recordings[0]
    assert learned.done and learned.file == healthy.file
    assert learned.bin.startswith("1487 rpm, mesh level ")
    assert learned.t_end - learned.t_start == pytest.approx(3.0, abs=0.05) == learned.seconds
    assert healthy.t_start <= learned.t_start and learned.t_end <= healthy.t_end
    a, b = learned.t_start - healthy.t_start, learned.t_end - healthy.t_start
    assert learned.where == f"{a:.1f}–{b:.1f} s of healthy.npz"
    (stored,) = load_baselines(tmp_path / "state" / "baseline-vs.json").baselines.values()
    assert abs(stored.n_windows - 3.0 / stored.hop) <= 1 and stored.seconds == pytest.approx(3)
    assert report.recordings[1].detected


def test_a_first_recording_shorter_than_the_learning_time_learns_nothing_from_the_next(
        tmp_path):
    path = recordings_manifest(tmp_path / "two.toml", [
        (REPLAY_DATA / "healthy.npz", 'condition = "healthy"'),
        (REPLAY_DATA / "tip_1mm.npz", 'condition = "defect", defect = "tip", size = 0.001')])
    cfg = default_config("builtin", VS, builtin_profile(), 9.0, str(tmp_path / "state"))
    report = replay([path], cfg)
    healthy, tip = report.recordings
    spans = report.learning["vs"]
    assert [(x.file, x.done) for x in spans] == [(healthy.file, False), (tip.file, False)]
    assert all(r.t_start <= x.t_start and x.t_end <= r.t_end
               for x, r in zip(spans, report.recordings, strict=True))
    assert spans[0].seconds < 8.0 and report.judged["vs"] == 0.0
    assert report.summary["false_alarms_per_hour"] is None  # nothing judged: no rate


def test_false_alarms_are_per_hour_judged_not_per_hour_learning(tmp_path):
    """8 s labelled healthy, half of it spent learning; in truth its last 2 s are the 2 mm
    tip, so the monitor raises what the labels call false alarms."""
    with np.load(REPLAY_DATA / "healthy.npz") as h, np.load(REPLAY_DATA / "tip_2mm.npz") as t:
        np.savez(tmp_path / "run.npz", fs=h["fs"],
                 vs=np.concatenate([h["vs"][:60_000], t["vs"][:20_000]]))
    path = recordings_manifest(tmp_path / "run.toml",
                               [(tmp_path / "run.npz", 'condition = "healthy"')])
    cfg = default_config("builtin", VS, builtin_profile(), 4.0, str(tmp_path / "state"))
    report = replay([path], cfg)
    (run,) = report.recordings
    (learned,) = report.learning["vs"]
    assert run.false_alarms >= 1 and run.healthy_seconds == pytest.approx(8.0)
    # judged: from the end of learning on, not the tracker's settling and the 4 s learning
    assert run.judged_seconds == pytest.approx(run.t_end - learned.t_end, abs=0.2)
    assert run.judged_seconds < 0.5 * run.healthy_seconds
    s = report.summary
    assert s["judged_hours"] == pytest.approx(run.judged_seconds / 3600)
    assert s["false_alarms_per_hour"] == pytest.approx(run.false_alarms / s["judged_hours"])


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

    from monitor.net import free_port
    from monitor.outputs.zenoh import peer_config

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


# -- what a rig really does: speed and load changes, small shifts, a real gearbox --------------

SPEED, LOAD = 1487.0, 1.2629  # the paper rig's nominal point on its speed-controlled drive
CHANNELS = """
[[channels]]
column = "vs"
name = "vs"
kind = "vs"
units = "m/s^2"

[[channels]]
column = "tacho"
name = "tacho"
kind = "tacho"
units = "V"
pulses_per_rev = 1

[[channels]]
column = "torque"
name = "torque"
kind = "load"
units = "N·m"
"""


def simulate(path: Path, seconds: float, schedule, operation=None, seed: int = 0) -> Path:
    """A recording of the simulated rig: VS, tachometer and torque at 10 kHz, as .npz."""
    from drivers.simulated import SimulatedSource

    channels = {"vs": {"noise": 0.01}, "tacho": {}, "torque": {}}
    src = SimulatedSource(schedule=schedule, channels=channels, seed=seed, duration=seconds,
                          operation=operation)
    out: dict[str, list] = {name: [] for name in channels}
    with src:
        for block in src:
            out[block.channel].append(block.samples.astype(np.float32))
    np.savez(path, fs=np.float64(10_000.0), **{k: np.concatenate(v) for k, v in out.items()})
    return path


def manifest(folder: Path, recordings: list[tuple[str, str]]) -> Path:
    """A manifest of ``(file, labels)`` pairs with the simulated rig's channels."""
    lines = [CHANNELS] + [f'[[recordings]]\nfile = "{f}"\nlabels = {{ {labels} }}\n'
                          for f, labels in recordings]
    path = folder / "manifest.toml"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def at(t: float, speed: float | None = None, load: float | None = None,
       ramp: float = 0.0) -> dict:
    entry = {"at": t, "ramp": ramp}
    if speed is not None:
        entry["speed_rpm"] = speed * SPEED
    if load is not None:
        entry["load_torque_Nm"] = load * LOAD
    return entry


def test_speed_and_load_changes_raise_nothing_and_a_defect_after_them_is_caught(tmp_path):
    """Healthy at nominal, down to 0.7 × speed, +20 % and −20 % load, back; then tip_1mm.
    Each operating point learns its own baseline (4 s) as the rig first holds it."""
    operation = [at(0.0, 1.0, 1.0), at(10.0, 0.7, ramp=6.0), at(24.0, load=1.2),
                 at(32.0, 1.0, ramp=6.0), at(44.0, load=0.8), at(52.0, load=1.0)]
    simulate(tmp_path / "run.npz", 68.0, [[0.0, "healthy"], [62.0, "tip_1mm"]], operation,
             seed=3)
    path = manifest(tmp_path, [("run.npz", 'condition = "defect", defect = "tip", '
                                           'size = 0.001, onset = 62.0')])
    with ReplaySource(path) as src:
        cfg = default_config("builtin", src.channels, builtin_profile(), 4.0,
                             str(tmp_path / "state"))
    report = replay([path], cfg)
    (run,) = report.recordings
    band = [a for a in report.alarms if a.band is not None and a.level != "normal"]
    assert run.false_alarms == 0, [(a.t, a.band, a.feature, a.bin, a.reason) for a in band]
    assert run.detected and run.delay < 3.0
    bins = {p.bin for p in report.operating if p.steady}
    assert {"1487 rpm, 1.26 N·m", "1041 rpm, 1.52 N·m", "1487 rpm, 1.01 N·m"} <= bins
    assert band[0].bin == "1487 rpm, 1.26 N·m" and band[0].speed_rpm == pytest.approx(SPEED,
                                                                                      abs=2)


@pytest.fixture(scope="module")
def healthy_70s(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("shift")
    return simulate(folder / "healthy.npz", 70.0, "healthy", seed=5)


def d1_peak(x: np.ndarray) -> float:
    return float(np.median(ChannelPipeline(10_000.0, levels=6).push(x).peak[:, 0]))


@pytest.mark.parametrize("profile", ["builtin", "baseline"])
def test_a_15_percent_shift_of_a_band_peak_is_caught_within_10_s(healthy_70s, tmp_path,
                                                                  profile):
    data = dict(np.load(healthy_70s))
    # the 2.5–5 kHz band grown: a resonance a small defect excites a little more
    shifted = dict(data, vs=lift_band(data["vs"].astype(np.float64), 10_000.0, 1, 1.15, 30.0))
    np.savez(tmp_path / "shifted.npz", **shifted)
    np.savez(tmp_path / "healthy.npz", **data)
    ratio = d1_peak(shifted["vs"][300_000:]) / d1_peak(data["vs"][300_000:].astype(float))
    assert ratio == pytest.approx(1.15, abs=0.005)  # the shift asked for: d1 peak +15 %
    reports = {}
    for name, labels in (("healthy.npz", 'condition = "healthy"'),
                         ("shifted.npz", 'condition = "defect", defect = "tip", '
                                         'onset = 30.0')):
        folder = tmp_path / name.removesuffix(".npz")
        folder.mkdir()
        (folder / name).write_bytes((tmp_path / name).read_bytes())
        path = manifest(folder, [(name, labels)])
        with ReplaySource(path) as src:
            cfg = default_config(profile, src.channels,
                                 builtin_profile() if profile == "builtin" else None, 10.0,
                                 str(folder / "state"))
        assert cfg.detector["false_alarms_per_hour"] == 0.1
        reports[name] = replay([path], cfg)
    (healthy,) = reports["healthy.npz"].recordings
    assert healthy.alarms == 0  # 70 s, the first 10 learned: no alarm without the shift
    (run,) = reports["shifted.npz"].recordings
    assert run.detected and run.delay < 10.0
    first = next(a for a in reports["shifted.npz"].alarms if a.level != "normal")
    assert (first.band, first.direction) == ("d1", "rise")


def test_the_measured_gearbox_without_a_model(shared_data, tmp_path):
    """SpectraQuest, 90 % load: `--profile baseline --baseline-seconds 4` on its manifest."""
    if not (shared_data / "spectraquest-gfd").exists():
        pytest.skip("the SpectraQuest recordings are not here")
    folder = tmp_path / "replay_data"
    folder.mkdir()
    text = (REPLAY_DATA / "spectraquest.toml").read_text()
    (folder / "spectraquest.toml").write_text(  # the shared folder may lie elsewhere here
        text.replace("../../shared/data/", f"{shared_data.as_posix()}/"))
    out = tmp_path / "sq.json"
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay",
                           str(folder / "spectraquest.toml"), "--profile", "baseline",
                           "--baseline-seconds", "4", "--json", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    healthy, broken = json.loads(out.read_text())["recordings"]
    assert healthy["alarms"] == 0  # after the 4 s it learned from
    assert broken["detected"] and broken["delay"] < 3.0
    alarms = [a for a in json.loads(out.read_text())["alarms"] if a["level"] != "normal"]
    assert alarms and all(a["source"] == "baseline" and a["defect"] is None for a in alarms)
    assert any("fell to" in a["reason"] or "sustained fall" in a["reason"] for a in alarms)
    # no gear data given: the 32-tooth input pinion found in the learned span, its TSA watched
    assert "a gear mesh at 947.8 Hz in the first 4 s" in proc.stderr
    assert "32 teeth on a shaft at 29.62 Hz" in proc.stderr
    assert any(a["channel"] == "vs.tsa" and a["t"] > 8.3 for a in alarms)  # in the broken file
    # each channel learned once, in the healthy file (the bin's spectrum lines, taken over
    # 80 windows, are kept with its baseline in the broken file: still the same learning)
    learning = json.loads(out.read_text())["learning"]
    assert {ch: [Path(x["file"]).name for x in spans] for ch, spans in learning.items()} == {
        "vs": ["gfd_healthy_30hz_load90_a1.wav"], "vs.tsa": ["gfd_healthy_30hz_load90_a1.wav"]}


def test_a_bare_wav_with_a_sidecar_replays_as_before(tmp_path):
    from scipy.io import wavfile

    x = np.concatenate([np.load(REPLAY_DATA / f)["vs"] for f in ("healthy.npz",
                                                                   "tip_2mm.npz")])
    wav = tmp_path / "rig.wav"
    wavfile.write(wav, 10_000, x.astype(np.float32))
    Path(f"{wav}.toml").write_text(
        '[labels]\ncondition = "defect"\ndefect = "tip"\nsize = 0.002\nonset = 8.0\n'
        '[[channels]]\ncolumn = 0\nname = "vs"\nkind = "vs"\nunits = "m/s^2"\n')
    out = tmp_path / "out.json"
    proc = subprocess.run([sys.executable, "-m", "monitor", "replay", str(wav),
                           "--baseline-seconds", "4", "--json", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    (run,) = json.loads(out.read_text())["recordings"]
    assert run["false_alarms"] == 0 and run["detected"] and run["delay"] < 2.0
    # no tachometer: the speed comes from the mesh line of the built-in profile's 30 teeth
    speeds = [p["speed_rpm"] for p in json.loads(out.read_text())["operating"]]
    assert speeds and np.nanmedian(np.array(speeds, dtype=float)) == pytest.approx(1487, abs=2)


def test_the_simulated_rig_example_does_not_chatter(tmp_path):
    """`examples/simulated-rig.toml` as fast as it runs: per band feature, nothing while
    healthy and at most a rise and an escalation in each 20 s of a steady defect."""
    import tomllib
    from collections import Counter

    from drivers.simulated import SimulatedSource
    from monitor.runtime.config import from_dict
    from monitor.runtime.rig import RigMonitor

    table = tomllib.loads((REPLAY_DATA.parent / "examples" / "simulated-rig.toml").read_text())
    table["outputs"], table["rig"]["state_dir"] = {}, str(tmp_path)
    options = {**table["sources"]["rig"]["options"], "realtime": False}
    rig = RigMonitor(from_dict(table))
    alarms = []
    with SimulatedSource(**options) as src:
        specs = {s.name: s for s in src.channels}
        for block in src:
            alarms += rig.handle(block, specs[block.channel]).alarms
    alarms += rig.flush()
    rig.close()
    band = [a for a in alarms if a.band is not None]
    assert band and not [a for a in band if a.t < 20.0]
    for lo in (20.0, 40.0):
        changes = Counter((a.channel, a.band, a.feature) for a in band if lo <= a.t < lo + 20)
        assert max(changes.values()) <= 2, changes.most_common(3)
