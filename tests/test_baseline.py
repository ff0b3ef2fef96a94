"""Learning the healthy baseline, and storing it so that it survives a restart and a SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from monitor.detection.baseline import Baseline, BaselineLearner, load_baseline
from monitor.dsp.bands import band_table
from monitor.dsp.features import BandFeatures, FeatureBatch
from monitor.errors import ConfigError

BANDS = band_table(1000.0, 2)


def learner(seconds=1.0) -> BaselineLearner:
    return BaselineLearner("vs", fs=1000.0, levels=2, mode="reconstructed", window=0.2,
                           seconds=seconds)


def windows(t, peak) -> FeatureBatch:
    """Windows ending at ``t`` whose d1 peak is ``peak`` (other features: 1, 2, 0.5)."""
    t = np.asarray(t, dtype=float)
    n = t.size
    p = np.ones((n, 3))
    p[:, 0] = peak
    return FeatureBatch(t, p, np.full((n, 3), 2.0), np.full((n, 3), 0.5), BANDS)


def test_learning_ends_after_the_given_stream_time_and_ignores_later_windows():
    ln = learner(seconds=1.0)
    t = 0.2 + 0.1 * np.arange(20)
    assert not ln.push(windows(t[:6], 1.0))
    assert ln.progress == pytest.approx(0.5)
    assert ln.push(windows(t[6:], 1.0))  # the window at t = 1.2 completes it
    b = ln.result()
    assert (b.n_windows, b.t_start, b.t_end) == (11, 0.2, pytest.approx(1.2))
    assert b.seconds == pytest.approx(1.0)
    assert ln.push(windows([5.0], 100.0))  # ignored once done
    assert ln.result().n_windows == 11


def test_median_and_spread_shrug_off_an_outlier():
    ln = learner(seconds=1.0)
    rng = np.random.default_rng(1)
    peaks = 1.0 + 0.01 * rng.standard_normal(11)
    peaks[4] = 50.0  # one knock on the rig
    ln.push(windows(0.2 + 0.1 * np.arange(11), peaks))
    b = ln.result()
    assert b.median["peak"][0] == pytest.approx(1.0, abs=0.02)
    assert 0.002 < b.spread["peak"][0] < 0.03
    assert b.median["p2p"].tolist() == [2.0, 2.0, 2.0] and b.spread["rms"].tolist() == [0] * 3


def test_learns_from_real_windowed_features():
    rng = np.random.default_rng(2)
    x = [rng.standard_normal(3000) for _ in BANDS]
    feats = BandFeatures(1000.0, BANDS, window=0.2, hop=0.1)
    ln = learner(seconds=2.0)
    for start in range(0, 3000, 100):
        if ln.push(feats.push([s[start:start + 100] for s in x])):
            break
    b = ln.result()
    assert ln.done and b.n_windows == 21
    assert b.median["rms"] == pytest.approx(np.ones(3), abs=0.15)  # unit-variance noise


def test_bands_that_do_not_match_are_refused():
    with pytest.raises(ConfigError, match="do not match"):
        learner().push(FeatureBatch(np.array([0.2]), *(np.ones((1, 4)),) * 3,
                                    band_table(1000.0, 3)))
    with pytest.raises(ConfigError, match="> 0 s"):
        learner(seconds=0.0)
    with pytest.raises(ConfigError, match="no feature windows"):
        learner().result()


def _learned() -> Baseline:
    ln = learner(seconds=0.3)
    ln.push(windows([0.2, 0.3, 0.4, 0.5], [1.0, 1.1, 0.9, 1.0]))
    return ln.result()


def test_save_and_load_round_trip(tmp_path):
    b = _learned()
    path = tmp_path / "vs.baseline.json"
    b.save(path)
    back = load_baseline(path)
    assert back.to_dict() == b.to_dict()
    assert json.loads(path.read_text())["schema"] == "gearwatch.baseline/1"
    assert [p.name for p in tmp_path.iterdir()] == ["vs.baseline.json"]  # no temp file left
    back.require("vs", 1000.0, 2, "reconstructed", 0.2)
    with pytest.raises(ConfigError, match="mode") as err:
        back.require("vs", 1000.0, 2, "coefficients", 0.2, file=str(path))
    assert err.value.file == str(path)


def test_saving_again_replaces_the_file(tmp_path):
    path = tmp_path / "b.json"
    _learned().save(path)
    ln = learner(seconds=0.1)
    ln.push(windows([0.2, 0.3], 3.0))
    ln.result().save(path)
    assert load_baseline(path).median["peak"][0] == 3.0


_WRITER = """
import sys
import numpy as np
from monitor.detection.baseline import Baseline
path = sys.argv[1]
stats = lambda v: {f: np.full(21, v) for f in ("peak", "p2p", "rms")}
i = 0
while True:
    Baseline("ae", 2e6, 20, "coefficients", 0.2, 10.0, 100, 0.2, 10.2,
             stats(float(i)), stats(0.0)).save(path)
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
    b = load_baseline(path)  # complete and valid: the last finished save
    assert b.channel == "ae" and b.median["peak"][0] >= 0
    assert b.median["peak"].tolist() == [b.median["peak"][0]] * 21


@pytest.mark.parametrize(("text", "message"), [
    ("{", "not valid JSON at line 1 column 2 (byte 1)"),
    ('{"schema": "gearwatch.baseline/0"}', "schema 'gearwatch.baseline/0' is not supported"),
])
def test_a_broken_file_is_a_clear_error(tmp_path, text, message):
    path = tmp_path / "b.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_baseline(path)


def test_invalid_content_names_the_key(tmp_path):
    d = _learned().to_dict()
    d["bands"][1]["peak"]["median"] = -1.0
    path = tmp_path / "b.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ConfigError) as err:
        load_baseline(path)
    assert err.value.key == "bands[1].peak.median" and err.value.file == str(path)
    d = _learned().to_dict()
    d["bands"] = d["bands"][:2]
    path.write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="expected bands d1, d2, a2"):
        load_baseline(path)
    with pytest.raises(ConfigError, match="not found"):
        load_baseline(tmp_path / "missing.json")


def test_windows_with_non_finite_features_are_left_out():
    ln = learner(seconds=0.3)
    ln.push(windows([0.2, 0.3, 0.4, 0.5], [1.0, np.nan, 3.0, 2.0]))
    assert ln.result().median["peak"][0] == 2.0
    ln = learner(seconds=0.1)
    ln.push(windows([0.2, 0.3], np.nan))
    with pytest.raises(ConfigError, match="no finite peak window in band d1"):
        ln.result()
