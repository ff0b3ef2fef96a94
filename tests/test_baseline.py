"""Learning the healthy baseline per operating bin, and storing it so that it survives a
restart and a SIGKILL."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from monitor.detection.baseline import BaselineLearner, BaselineSet, load_baselines
from monitor.detection.operating import Bins
from monitor.dsp.bands import band_table
from monitor.dsp.features import BandFeatures, FeatureBatch
from monitor.errors import ConfigError

BANDS = band_table(1000.0, 2)
GRID = Bins(nominal_rpm=1487.0).to_dict()
PEAK, P2P, RMS = 0, 1, 2


def learner(seconds=1.0, key=(None, None), label="any") -> BaselineLearner:
    return BaselineLearner("vs", fs=1000.0, levels=2, mode="reconstructed", window=0.2,
                           hop=0.1, seconds=seconds, key=key, label=label)


def windows(t, peak) -> FeatureBatch:
    """Windows ending at ``t`` whose d1 peak is ``peak`` (other features: 1, 2, 0.5)."""
    t = np.asarray(t, dtype=float)
    n = t.size
    p = np.ones((n, 3))
    p[:, 0] = peak
    return FeatureBatch(t, p, np.full((n, 3), 2.0), np.full((n, 3), 0.5), BANDS)


def test_learning_ends_after_the_given_stream_time_and_ignores_later_windows():
    ln = learner(seconds=1.0)
    t = 0.2 + 0.1 * np.arange(20)  # windows [0, 0.2], [0.1, 0.3], …
    assert not ln.push(windows(t[:6], 1.0))
    assert ln.progress == pytest.approx(0.7)  # 0 to 0.7 s covered
    assert ln.push(windows(t[6:], 1.0))  # the window ending at t = 1.0 completes it
    b = ln.result()
    assert (b.n_windows, b.t_start, b.t_end) == (9, 0.2, pytest.approx(1.0))
    assert b.t_end - (b.t_start - b.window) == pytest.approx(1.0)  # 0 to 1 s, no more
    assert b.seconds == pytest.approx(1.0) and b.n_independent == pytest.approx(5.0)
    assert ln.push(windows([5.0], 100.0))  # ignored once done
    assert ln.result().n_windows == 9


def test_a_learning_time_within_half_a_hop_rounds_and_one_shorter_than_a_window_is_refused():
    ln = learner(seconds=1.04)
    ln.push(windows(0.2 + 0.1 * np.arange(20), 1.0))
    assert ln.result().t_end == pytest.approx(1.0)
    with pytest.raises(ConfigError, match=r"at least one window \(0.2 s\), got 0.1") as err:
        learner(seconds=0.1)
    assert err.value.key == "thresholds.baseline_seconds"


def test_windows_with_a_non_finite_feature_are_left_out_of_the_statistics():
    rng = np.random.default_rng(7)
    t = 0.2 + 0.1 * np.arange(40)
    peaks = np.exp(0.1 * rng.standard_normal(t.size))
    clean, gappy = learner(seconds=10.0), learner(seconds=10.0)
    keep = np.ones(t.size, bool)
    keep[[3, 17, 30]] = False
    clean.push(windows(t[keep], peaks[keep]))
    peaks[~keep] = np.nan  # windows holding a non-finite sample
    gappy.push(windows(t, peaks))
    a, b = clean.result(), gappy.result()
    for name in ("median", "spread", "tail_up", "tail_down"):
        assert np.allclose(getattr(a, name), getattr(b, name)), name


def test_a_bin_learns_across_visits():
    """Windows need not be contiguous: the rig passes through a bin now and then."""
    ln = learner(seconds=0.8, key=(-3, None), label="1264 rpm")
    for start in (0.2, 30.0, 95.5):  # two windows a visit: 0.3 s of stream each
        ln.push(windows(start + 0.1 * np.arange(2), 1.0))
    b = ln.result()
    assert ln.done and b.n_windows == 5 and (b.key, b.label) == ((-3, None), "1264 rpm")
    assert b.seconds == pytest.approx(0.8) and b.t_end == pytest.approx(95.5)


def test_a_bin_s_last_visit_and_the_ones_before_are_learned_apart():
    ln = learner(seconds=10.0)
    ln.push(windows(0.2 + 0.1 * np.arange(12), 1.0))  # 0–1.3 s
    assert ln.visits(gap=2.0, least=10) is None  # one visit
    ln.push(windows(4.0 + 0.1 * np.arange(5), 3.0))  # a short visit: 3.8–4.4 s
    assert ln.visits(gap=2.0, least=10) is None  # too few windows after the pause
    ln.push(windows(9.0 + 0.1 * np.arange(12), 2.0))  # 8.8–10.1 s
    before, last = ln.visits(gap=2.0, least=10)
    assert (before.n_windows, before.t_end, last.n_windows, last.t_start) == (
        17, pytest.approx(4.4), 12, pytest.approx(9.0))
    assert last.seconds == pytest.approx(1.3) and before.seconds == pytest.approx(1.3 + 0.6)
    assert last.median[0, PEAK] == pytest.approx(2.0) and before.median[0, PEAK] == 1.0
    assert ln.result().n_windows == 29  # the bin's baseline is all of them still


def test_median_spread_and_tails_are_in_log_space_and_shrug_off_an_outlier():
    ln = learner(seconds=20.2)  # all 201 windows: [0, 0.2] to [20.0, 20.2]
    rng = np.random.default_rng(1)
    peaks = np.exp(0.05 * rng.standard_normal(201))
    peaks[4] = 50.0  # one knock on the rig
    ln.push(windows(0.2 + 0.1 * np.arange(201), peaks))
    b = ln.result()
    assert b.median[0, PEAK] == pytest.approx(1.0, abs=0.01)
    assert b.spread[0, PEAK] == pytest.approx(0.05, rel=0.2)  # the log's scatter, robustly
    # both tails normal: the knock does not lengthen the upper one
    assert b.tail_down[0, PEAK] == pytest.approx(0.6865 * 0.05, rel=0.3)
    assert b.tail_up[0, PEAK] == pytest.approx(0.6865 * 0.05, rel=0.3)
    assert b.median[:, P2P].tolist() == [2.0, 2.0, 2.0]
    assert b.spread[:, RMS].tolist() == [0.0] * 3


def test_learns_from_real_windowed_features():
    rng = np.random.default_rng(2)
    x = [rng.standard_normal(3000) for _ in BANDS]
    feats = BandFeatures(1000.0, BANDS, window=0.2, hop=0.1)
    ln = learner(seconds=2.0)
    for start in range(0, 3000, 100):
        if ln.push(feats.push([s[start:start + 100] for s in x])):
            break
    b = ln.result()
    assert ln.done and b.n_windows == 19  # 0 to 2 s: (2 - 0.2) / 0.1 + 1
    assert b.median[:, RMS] == pytest.approx(np.ones(3), abs=0.15)  # unit-variance noise


def test_bands_that_do_not_match_are_refused():
    with pytest.raises(ConfigError, match="do not match"):
        learner().push(FeatureBatch(np.array([0.2]), *(np.ones((1, 4)),) * 3,
                                    band_table(1000.0, 3)))
    with pytest.raises(ConfigError, match="at least one window"):
        learner(seconds=0.0)
    with pytest.raises(ConfigError, match="no feature windows"):
        learner().result()


def _set(*bins) -> BaselineSet:
    s = BaselineSet("vs", 1000.0, 2, "reconstructed", 0.2, 0.1, GRID)
    for key, label, peak in bins:
        ln = learner(seconds=0.5, key=key, label=label)  # 0 to 0.5 s: all four windows
        ln.push(windows([0.2, 0.3, 0.4, 0.5], [peak, 1.1 * peak, 0.9 * peak, peak]))
        s.add(ln.result())
    return s


def test_save_and_load_round_trip_of_several_bins(tmp_path):
    s = _set(((0, None), "1487 rpm", 1.0), ((-5, None), "1115 rpm", 0.4))
    path = tmp_path / "baseline-vs.json"
    s.save(path)
    back = load_baselines(path)
    assert back.to_dict() == s.to_dict()
    assert json.loads(path.read_text())["schema"] == "gearwatch.baseline/2"
    assert [p.name for p in tmp_path.iterdir()] == ["baseline-vs.json"]  # no temp file left
    assert back.get((-5, None)).median[0, PEAK] == pytest.approx(0.4)
    back.require("vs", 1000.0, 2, "reconstructed", 0.2, GRID)
    with pytest.raises(ConfigError, match="mode") as err:
        back.require("vs", 1000.0, 2, "coefficients", 0.2, GRID, file=str(path))
    assert err.value.file == str(path)
    other = Bins(nominal_rpm=1487.0, speed_bin=0.1).to_dict()
    with pytest.raises(ConfigError, match="learn them again"):
        back.require("vs", 1000.0, 2, "reconstructed", 0.2, other)


def test_a_bin_s_mesh_harmonics_are_kept_with_it(tmp_path):
    s = _set(((0, 0), "1487 rpm, mesh level 1", 1.0))
    (b,) = s.baselines.values()
    s.add(dataclasses.replace(b, lines=np.array([1.2, 0.3, 0.05])))
    path = tmp_path / "baseline-vs.json"
    s.save(path)
    assert load_baselines(path).get((0, 0)).lines.tolist() == [1.2, 0.3, 0.05]
    d = json.loads(path.read_text())
    d["bins"][0]["lines"] = [1.2, -0.3]
    path.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="amplitudes >= 0") as err:
        load_baselines(path)
    assert err.value.key == "bins[0].lines[1]"


def test_forgetting_bins(tmp_path):
    s = _set(((0, None), "1487 rpm", 1.0), ((1, None), "1561 rpm", 1.2))
    assert s.forget((1, None)) == 1 and s.forget((1, None)) == 0 and len(s) == 1
    assert s.forget() == 1 and len(s) == 0


def test_a_single_bin_file_of_the_first_schema_loads_as_the_nominal_bin(tmp_path):
    old = {"schema": "gearwatch.baseline/1", "channel": "vs", "fs": 1000.0, "levels": 2,
           "mode": "reconstructed", "window": 0.2, "seconds": 10.0, "n_windows": 100,
           "t_start": 0.2, "t_end": 10.2,
           "bands": [{"band": b.name, "f_lo": b.f_lo, "f_hi": b.f_hi,
                      **{f: {"median": 2.0, "spread": 0.1} for f in ("peak", "p2p", "rms")}}
                     for b in BANDS]}
    path = tmp_path / "b.json"
    path.write_text(json.dumps(old))
    s = load_baselines(path, GRID, hop=0.1)
    (b,) = s.baselines.values()
    assert b.key == (0, None)  # learned where the rig ran: at its nominal speed
    assert b.spread[0, PEAK] == pytest.approx(0.05)  # a linear spread, as a relative one
    assert b.tail_up[0, PEAK] == pytest.approx(0.6865 * 0.05)


_WRITER = """
import sys
import numpy as np
from monitor.detection.baseline import Baseline, BaselineSet
from monitor.detection.operating import Bins
path = sys.argv[1]
s = BaselineSet("ae", 2e6, 20, "coefficients", 0.2, 0.1, Bins().to_dict())
i = 0
while True:
    v = np.full((21, 3), float(i))
    s.add(Baseline("ae", 2e6, 20, "coefficients", 0.2, 0.1, 10.0, 100, 0.2, 10.2, v,
                   0 * v, 0 * v, 0 * v))
    s.save(path)
    if i == 0:
        print("saved", flush=True)
    i += 1
"""


def test_a_baseline_survives_sigkill_during_saving(tmp_path):
    path = tmp_path / "ae.baseline.json"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "saved"
        time.sleep(0.2)  # many saves in flight
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    (b,) = load_baselines(path).baselines.values()  # complete and valid: the last save
    assert b.channel == "ae" and b.median[0, 0] >= 0
    assert b.median[:, 0].tolist() == [b.median[0, 0]] * 21


@pytest.mark.parametrize(("text", "message"), [
    ("{", "not valid JSON at line 1 column 2 (byte 1)"),
    ('{"schema": "gearwatch.baseline/0"}', "schema 'gearwatch.baseline/0' is not supported"),
])
def test_a_broken_file_is_a_clear_error(tmp_path, text, message):
    path = tmp_path / "b.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_baselines(path)


def test_invalid_content_names_the_key(tmp_path):
    d = _set(((0, None), "1487 rpm", 1.0)).to_dict()
    d["bins"][0]["bands"][1]["peak"]["median"] = -1.0
    path = tmp_path / "b.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ConfigError) as err:
        load_baselines(path)
    assert err.value.key == "bins[0].bands[1].peak.median" and err.value.file == str(path)
    d = _set(((0, None), "1487 rpm", 1.0)).to_dict()
    d["bins"][0]["bands"] = d["bins"][0]["bands"][:2]
    path.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="expected bands d1, d2, a2"):
        load_baselines(path)
    with pytest.raises(ConfigError, match="not found"):
        load_baselines(tmp_path / "missing.json")


def test_windows_with_non_finite_features_are_left_out():
    ln = learner(seconds=0.5)
    ln.push(windows([0.2, 0.3, 0.4, 0.5], [1.0, np.nan, 3.0, 2.0]))
    assert ln.result().median[0, PEAK] == pytest.approx(2.0)
    ln = learner(seconds=0.3)
    ln.push(windows([0.2, 0.3], np.nan))
    with pytest.raises(ConfigError, match="no finite peak window in band d1"):
        ln.result()
