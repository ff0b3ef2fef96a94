"""The validation recordings of replay_data/: made by the model as make.py says, and showing
the operating points their manifests describe."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from drivers import ChannelSpec
from drivers.manifest import load_manifest, load_sidecar
from drivers.replay import ReplaySource
from monitor.detection.profile import builtin_profile
from monitor.runtime.validation import default_config, replay

DATA = Path(__file__).resolve().parents[1] / "replay_data"
SPECTRAQUEST = DATA / "spectraquest.toml"


@pytest.fixture(scope="module")
def make():
    """replay_data/make.py as a module."""
    spec = importlib.util.spec_from_file_location("replay_data_make", DATA / "make.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def channels(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files if k != "fs"}


def rpm(tacho: np.ndarray, fs: float = 10_000.0) -> tuple[np.ndarray, np.ndarray]:
    """(time of each rising edge after the first, s; speed since the edge before, rpm)."""
    edges = np.flatnonzero((tacho[1:] > 2.5) & (tacho[:-1] <= 2.5)) + 1
    return edges[1:] / fs, 60.0 * fs / np.diff(edges)


def torque_at(torque: np.ndarray, t0: float, t1: float, fs: float = 10_000.0) -> float:
    return float(torque[round(t0 * fs):round(t1 * fs)].mean())


@pytest.mark.parametrize("name", ["healthy.npz", "onset_tip_2mm.npz", "speed_ramp.npz"])
def test_committed_recordings_are_what_the_model_makes(make, name):
    with make.source(name, seconds=0.3) as src:
        blocks = list(src)
    stored = channels(DATA / name)
    assert list(stored) == [c.name for c in src.channels]
    for c in src.channels:
        again = np.concatenate([b.samples for b in blocks if b.channel == c.name])
        np.testing.assert_array_equal(again.astype(np.float32), stored[c.name][:again.size])


def test_manifests_are_what_make_writes(make):
    assert (DATA / "manifest.toml").read_text(encoding="utf-8") == make.manifest()
    assert (DATA / "operating.toml").read_text(encoding="utf-8") == make.operating_manifest()
    for name in (*make.RECORDINGS, *make.OPERATING):
        assert (DATA / f"{name}.toml").read_text(encoding="utf-8") == make.sidecar(name)


def test_a_recording_alone_reads_as_its_manifest_lists_it():
    """Its sidecar gives the channels and labels the manifest does."""
    for manifest in ("manifest.toml", "operating.toml"):
        for listed in load_manifest(DATA / manifest):
            alone = load_sidecar(listed.path)
            assert (alone.channels, alone.labels) == (listed.channels, listed.labels)


def replay_alone(path: Path, state: Path, baseline_seconds: float | None = None):
    """``gearwatch replay <path>``: the built-in profile, its model thresholds unless a
    baseline is learned."""
    with ReplaySource(path) as src:
        cfg = default_config("builtin", src.channels, builtin_profile(), baseline_seconds,
                             str(state))
    return replay([path], cfg)


@pytest.mark.parametrize("name", ["healthy.npz", "speed_075.npz", "load_120.npz",
                                  "load_080.npz", "speed_ramp.npz"])
def test_a_healthy_recording_raises_no_alarm_under_the_models_thresholds(name, tmp_path):
    report = replay_alone(DATA / name, tmp_path)
    (run,) = report.recordings
    raised = [(a.t, a.band, a.feature, a.level, a.reason) for a in report.alarms
              if a.level != "normal"]
    assert run.labels.condition == "healthy" and run.alarms == 0, raised
    assert run.judged_seconds > 5.0  # its windows were judged, not skipped as unsteady


def test_the_defect_recordings_are_caught_under_the_models_thresholds(tmp_path):
    nominal = replay([DATA / "manifest.toml"],
                     default_config("builtin", [ChannelSpec("vs", "vs", 1e4, "m/s^2")],
                                    builtin_profile(), None, str(tmp_path / "nominal")))
    with ReplaySource(DATA / "operating.toml") as src:
        cfg = default_config("builtin", src.channels, builtin_profile(), None,
                             str(tmp_path / "operating"))
    operating = replay([DATA / "operating.toml"], cfg)
    runs = {Path(r.file).name: r for r in (*nominal.recordings, *operating.recordings)}
    assert {n for n, r in runs.items() if r.detected} == {
        "tip_1mm.npz", "tip_2mm.npz", "crack.npz", "onset_tip_2mm.npz",
        "changes_then_tip_1mm.npz"}
    assert {n: r.false_alarms for n, r in runs.items() if r.false_alarms} == {}


def test_operating_manifest_replays_vs_tacho_and_torque_with_labels():
    with ReplaySource(DATA / "operating.toml") as src:
        vs, tacho, torque = src.channels
        recordings = src.recordings
    assert (vs.kind, vs.units, vs.fs, vs.input_range, vs.adc_bits) == ("vs", "m/s^2", 1e4,
                                                                       8.0, 16)
    assert (tacho.kind, tacho.units, tacho.pulses_per_rev) == ("tacho", "V", 1)
    assert (torque.kind, torque.units) == ("load", "N.m")
    labels = {r.path.name: r.labels for r in recordings}
    assert [n for n, lab in labels.items() if lab.condition == "healthy"] == [
        "speed_075.npz", "load_120.npz", "load_080.npz", "speed_ramp.npz"]
    tip = labels["changes_then_tip_1mm.npz"]
    assert (tip.defect, tip.size, tip.onset) == ("tip", 1e-3, 28.0)
    total = sum((DATA / n).stat().st_size for n in labels)
    assert total < 4e6  # small enough to commit


def test_steady_recordings_run_at_their_operating_points(make):
    nominal, load = make.SPEED, make.LOAD
    slow = channels(DATA / "speed_075.npz")
    assert rpm(slow["tacho"])[1].mean() == pytest.approx(0.75 * nominal, rel=2e-3)
    for name, k in (("load_120.npz", 1.2), ("load_080.npz", 0.8)):
        got = channels(DATA / name)
        assert torque_at(got["torque"], 0.0, 8.0) == pytest.approx(k * load, rel=5e-3)
        assert rpm(got["tacho"])[1].mean() == pytest.approx(nominal, rel=2e-3)


def test_the_ramp_recording_slows_to_0_74_and_back_while_the_load_steps(make):
    got = channels(DATA / "speed_ramp.npz")
    t, speed = rpm(got["tacho"])
    at = lambda t0, t1: speed[(t > t0) & (t < t1)]  # noqa: E731
    assert at(0.0, 6.0).mean() == pytest.approx(make.SPEED, rel=2e-3)
    assert at(15.0, 24.0).mean() == pytest.approx(0.74 * make.SPEED, rel=2e-3)
    assert at(33.0, 40.0).mean() == pytest.approx(make.SPEED, rel=2e-3)
    ramp = (t > 7.0) & (t < 13.0)  # a linear ramp over 8 s from 6 s
    slope = np.polyfit(t[ramp], speed[ramp], 1)[0]
    assert slope == pytest.approx(-0.26 * make.SPEED / 8.0, rel=0.03)
    # load steps of ±15 %, the mean torque read between them (speed changes add J dω/dt)
    for (t0, t1), k in (((1.0, 6.0), 1.0), ((15.0, 18.0), 1.15), ((18.5, 24.0), 0.85),
                        ((34.5, 40.0), 1.0)):
        assert torque_at(got["torque"], t0, t1) == pytest.approx(k * make.LOAD, rel=0.01)


def test_the_last_recording_changes_operating_point_then_loses_a_tooth_tip(make):
    got = channels(DATA / "changes_then_tip_1mm.npz")
    t, speed = rpm(got["tacho"])
    assert speed[(t > 12.5) & (t < 18.0)].mean() == pytest.approx(0.8 * make.SPEED, rel=2e-3)
    assert speed[t > 22.5].mean() == pytest.approx(make.SPEED, rel=2e-3)
    assert torque_at(got["torque"], 14.5, 17.5) == pytest.approx(1.15 * make.LOAD, rel=0.01)
    # the defect: the peak of the vibration rises once the tip is gone
    vs = got["vs"]
    before, after = np.abs(vs[230_000:280_000]).max(), np.abs(vs[290_000:340_000]).max()
    assert after > 1.1 * before


def test_spectraquest_manifest_points_at_the_measured_pair_beside_the_checkout():
    wavs = [DATA / f for f in ("../../shared/data/spectraquest-gfd/"
                               "gfd_healthy_30hz_load90_a1.wav",)]
    if not wavs[0].is_file():
        pytest.skip(f"the measured recordings are not at {wavs[0].parent.resolve()}")
    healthy, broken = load_manifest(SPECTRAQUEST)
    assert healthy.labels.condition == "healthy"
    assert (broken.labels.condition, broken.labels.defect, broken.labels.onset) == (
        "defect", "broken tooth", 0.0)
    with ReplaySource(SPECTRAQUEST, block_size=50_000) as src:
        (vs,) = src.channels
        n = sum(b.samples.size for b in src)
    assert (vs.name, vs.kind, vs.fs, vs.units) == ("vs", "vs", 12_800.0, "unknown")
    assert n == 106_752 + 105_728  # both files, as their README counts them
