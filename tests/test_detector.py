"""The detector: levels with hysteresis, delays, latching, sensor faults, falls, the CUSUM,
contexts (operating bins) and restart state."""

from __future__ import annotations

import json
import time
from collections import Counter

import numpy as np
import pytest

from monitor.detection.baseline import BaselineLearner
from monitor.detection.common_factor import LoadResponse
from monitor.detection.detector import Context, Detector, DetectorSettings
from monitor.detection.profile import builtin_profile, from_dict
from monitor.detection.thresholds import LimitSettings, build_thresholds
from monitor.dsp.bands import band_table, indicator_bands
from monitor.dsp.features import FeatureBatch
from monitor.dsp.pipeline import ChannelPipeline
from monitor.errors import ConfigError
from monitor.events import Alarm, OperatingPoint
from offline_model.defects import CASES
from offline_model.rig import load_rig
from offline_model.simulate import Simulator

BANDS = band_table(1000.0, 2)  # d1, d2, a2
HEALTHY = np.array([1.0, 2.0, 0.5])  # peak, p2p, rms in every band of the tiny profile


def model_thresholds(profile_dict, **limits):
    return build_thresholds(from_dict(profile_dict), "vs", fs=1000.0, levels=2,
                            mode="reconstructed", window=0.2, hop=0.1,
                            settings=LimitSettings(**limits))


@pytest.fixture
def thresholds(tiny_profile_dict):
    """Model thresholds of the tiny profile: d1/d2 peak alert 1.2, danger 1.5."""
    return model_thresholds(tiny_profile_dict)


def make_detector(thresholds, seq=0, clock=lambda: 1234.5, **settings) -> Detector:
    det = Detector("rig", DetectorSettings(**settings), clock=clock)
    det.add_channel("vs", BANDS, window=0.2, hop=0.1, thresholds=thresholds, seq=seq)
    return det


def batch(d1_peak, t0=0.1, hop=0.1) -> FeatureBatch:
    """Windows with healthy features except d1's peak, which takes the given values."""
    d1_peak = np.atleast_1d(np.asarray(d1_peak, dtype=float))
    n = d1_peak.size
    peak, p2p, rms = (np.tile(HEALTHY[i], (n, len(BANDS))) for i in range(3))
    peak[:, 0] = d1_peak
    return FeatureBatch(t0 + hop * np.arange(n), peak, p2p, rms, BANDS)


def run(det, values, health="ok"):
    """Push ``values`` of d1 peak one window per push; return (window index, alarm) pairs."""
    out = []
    for i, v in enumerate(values):
        out += [(i, a) for a in det.update("vs", batch(v, t0=0.1 * (i + 1)), health)]
    return out


def levels(pairs):
    return [(i, a.level) for i, a in pairs]


def test_alert_and_danger_carry_band_limits_threshold_and_source(thresholds):
    det = make_detector(thresholds, on_delay=1)
    (_, alert), = run(det, [1.0, 1.3])
    assert (alert.level, alert.previous, alert.band, alert.feature) == ("alert", "normal",
                                                                        "d1", "peak")
    assert (alert.f_lo, alert.f_hi) == (250.0, 500.0)
    assert alert.value == 1.3 and alert.threshold == pytest.approx(1.2)
    assert alert.source == "model" and alert.window == 0.2
    assert alert.t == pytest.approx(0.2) and alert.id == "rig/vs/0" and alert.seq == 0
    assert alert.wall_time == 1234.5
    (danger,) = det.update("vs", batch(1.7, t0=0.3))
    assert (danger.level, danger.previous, danger.threshold) == ("danger", "alert", 1.5)


def test_hysteresis_holds_the_level_until_below_threshold_times_one_minus_h(
        tiny_profile_dict):
    det = make_detector(model_thresholds(tiny_profile_dict, hysteresis=0.1), on_delay=1,
                        off_delay=1)
    # alert at 1.2; clears only below 1.2 × 0.9 = 1.08
    pairs = run(det, [1.25, 1.15, 1.10, 1.09, 1.07, 1.19, 1.21])
    assert levels(pairs) == [(0, "alert"), (4, "normal"), (6, "alert")]
    assert pairs[1][1].threshold == pytest.approx(1.08)


def test_on_delay_needs_consecutive_windows_above(thresholds):
    det = make_detector(thresholds, on_delay=3, off_delay=1)
    pairs = run(det, [1.3, 1.3, 1.0, 1.3, 1.3, 1.3, 1.3])
    assert levels(pairs) == [(5, "alert")]


def test_off_delay_needs_consecutive_windows_below(tiny_profile_dict):
    det = make_detector(model_thresholds(tiny_profile_dict, hysteresis=0.0), on_delay=1,
                        off_delay=3)
    pairs = run(det, [1.3, 1.0, 1.0, 1.3, 1.0, 1.0, 1.0])
    assert levels(pairs) == [(0, "alert"), (6, "normal")]


def test_a_rise_straight_to_danger_and_a_fall_straight_to_normal(thresholds):
    det = make_detector(thresholds, on_delay=2, off_delay=2)
    pairs = run(det, [2.0, 2.0, 0.5, 0.5])
    assert [(i, a.previous, a.level) for i, a in pairs] == [(1, "normal", "danger"),
                                                            (3, "danger", "normal")]
    assert pairs[0][1].threshold == pytest.approx(1.5)
    assert pairs[1][1].threshold == pytest.approx(1.2 * 0.95)  # below alert's clear level


def test_latched_levels_hold_until_acknowledged(thresholds):
    det = make_detector(thresholds, on_delay=1, off_delay=1, latch=True)
    pairs = run(det, [1.3, 1.0, 1.0])
    assert levels(pairs) == [(0, "alert")] and pairs[0][1].latched
    assert det.channel_state("vs").active == {"d1.peak": "alert"}
    assert det.acknowledge("vs", band="d2") == []  # nothing latched there
    (ack,) = det.acknowledge("vs", band="d1", feature="peak")
    assert (ack.level, ack.previous, ack.reason, ack.band) == ("normal", "alert",
                                                               "acknowledged", "d1")
    assert ack.value is None and ack.t == pytest.approx(0.3)
    assert det.channel_state("vs").level == "normal"
    assert det.acknowledge() == []  # already released


def test_acknowledge_while_still_high_keeps_the_live_level(thresholds):
    det = make_detector(thresholds, on_delay=1, off_delay=1, latch=True)
    run(det, [1.6, 1.3])  # danger latched, live level back to alert
    (ack,) = det.acknowledge()
    assert (ack.previous, ack.level) == ("danger", "alert")
    assert det.channel_state("vs").active == {"d1.peak": "alert"}


def test_a_sensor_fault_raises_one_alarm_and_holds_band_alarms(thresholds):
    det = make_detector(thresholds, on_delay=1)
    fault = run(det, [1.0, 1.6, 1.6], health="clipping")
    assert len(fault) == 1
    alarm = fault[0][1]
    assert (alarm.level, alarm.previous, alarm.reason, alarm.band) == ("sensor_fault",
                                                                       "normal", "clipping",
                                                                       None)
    state = det.channel_state("vs")
    assert (state.level, state.health, state.active) == ("sensor_fault", "clipping", {})
    # another fault reason while faulted: still the one alarm
    assert det.update("vs", batch(1.6), "flatline") == []
    back = det.update("vs", batch(1.6, t0=0.5), "ok")
    assert [(a.previous, a.level) for a in back] == [("sensor_fault", "normal"),
                                                     ("normal", "danger")]
    assert "flatline" in back[0].reason and back[0].seq + 1 == back[1].seq


def test_a_fault_freezes_levels_and_restarts_pending_delays(thresholds):
    det = make_detector(thresholds, on_delay=2, off_delay=1)
    run(det, [1.6, 1.6])  # danger
    assert det.update("vs", batch(1.0), "nonfinite")[0].previous == "danger"
    state = det.channel_state("vs")  # the band levels are held as they were
    assert (state.level, state.active) == ("sensor_fault", {"d1.peak": "danger"})
    back = det.update("vs", batch(1.3), "ok")
    assert [(a.previous, a.level) for a in back] == [("sensor_fault", "danger"),
                                                     ("danger", "alert")]
    det2 = make_detector(thresholds, on_delay=2)
    run(det2, [1.3])  # one window towards the on-delay …
    det2.update("vs", batch(1.3), "gap")  # … forgotten by the fault
    # without the restart this window would complete the on-delay
    assert [a.level for a in det2.update("vs", batch(1.3), "ok")] == ["normal"]
    assert [a.level for a in det2.update("vs", batch(1.3))] == ["alert"]


def test_a_fault_on_an_empty_batch_is_stamped_with_the_block_time(thresholds):
    det = make_detector(thresholds)
    empty = batch([])
    (alarm,) = det.update("vs", empty, "source_error", t=12.5)
    assert alarm.t == 12.5 and alarm.level == "sensor_fault"


def test_only_configured_features_and_monitored_bands_alarm(tiny_profile_dict):
    det = make_detector(model_thresholds(tiny_profile_dict, features=("p2p",)), on_delay=1)
    assert run(det, [5.0]) == []  # peak is not a configured feature
    b = batch(1.0)
    b.p2p[:, 2] = 100.0  # a2 is not monitored by the profile
    b.p2p[:, 1] = 2.6  # d2 p2p alert at 2.4
    (alarm,) = det.update("vs", b)
    assert (alarm.band, alarm.feature, alarm.level) == ("d2", "p2p", "alert")


def test_nan_feature_values_change_nothing(thresholds):
    det = make_detector(thresholds, on_delay=1, off_delay=1)
    pairs = run(det, [1.3, np.nan, np.nan, 1.0])
    assert levels(pairs) == [(0, "alert"), (3, "normal")]


def test_rising_alarms_name_the_nearest_defect_signature(thresholds):
    det = make_detector(thresholds, on_delay=1)
    b = batch(1.6)
    b.p2p[:, 0] = 2.0 * 1.6  # d1 up ×1.6, d2 unchanged: the crack signature
    (alarm,) = [a for a in det.update("vs", b) if a.feature == "peak"]
    assert alarm.defect["case"] == "crack" and alarm.defect["type"] == "crack"
    b.peak[:, 1] = 1.6
    b.p2p[:, 1] = 2.0 * 1.6  # d1 and d2 both ×1.6: tip removal 2 mm
    det2 = make_detector(thresholds, on_delay=1)
    alarm = det2.update("vs", b)[0]
    assert alarm.defect["case"] == "tip_2mm"
    assert (alarm.defect["size"], alarm.defect["unit"]) == (2e-3, "m")
    assert alarm.defect["distance"] == pytest.approx(0.0, abs=1e-12)


def test_alarm_ids_continue_from_the_given_sequence(thresholds):
    det = make_detector(thresholds, seq=41, on_delay=1, off_delay=1)
    pairs = run(det, [1.3, 1.0])
    assert [a.id for _, a in pairs] == ["rig/vs/41", "rig/vs/42"]


def _rig_signal(seed: int, fs=1000.0, seconds=8.0):
    """A 375 Hz tone (band d1) that grows ×1.6 after 4 s, a steady 180 Hz tone (d2), noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(fs * seconds)) / fs
    return (np.where(t < 4.0, 1.0, 1.6) * np.sin(2 * np.pi * 375.0 * t)
            + np.sin(2 * np.pi * 180.0 * t) + 0.01 * rng.standard_normal(t.size))


def _timeline(profile, seed, clock=time.time, block=250, mode="reconstructed"):
    """The real chain: pipeline → baseline learned over 2 s → learned thresholds → detector."""
    pipeline = ChannelPipeline(1000.0, levels=2, mode=mode, window=0.2, hop=0.1)
    learner = BaselineLearner("vs", 1000.0, 2, mode, 0.2, 0.1, seconds=2.0)
    det = Detector("rig", DetectorSettings(on_delay=2, off_delay=3), clock=clock)
    det.add_channel("vs", pipeline.bands, window=0.2, hop=0.1, trailing=pipeline.trailing)
    x, alarms = _rig_signal(seed), []
    for start in range(0, x.size, block):
        batch = pipeline.push(x[start:start + block], t0=start / 1000.0)
        if det.thresholds("vs") is None and learner.push(batch):
            det.set_thresholds("vs", build_thresholds(
                profile, "vs", fs=1000.0, levels=2, mode=mode, window=0.2, hop=0.1,
                baseline=learner.result()))
        alarms += [(start + block, a) for a in det.update("vs", batch, "ok", t=start / 1000.0)]
    return alarms


def _alarms(pairs):
    return [a for _, a in pairs]


def test_same_input_gives_the_same_alarm_timeline(tiny_profile_dict):
    profile = from_dict(tiny_profile_dict)
    first, second = (_alarms(_timeline(profile, 7, clock)) for clock in (lambda: 1.0,
                                                                           lambda: 2.0))
    assert {a.wall_time for a in first} != {a.wall_time for a in second}
    strip = [{**a.to_dict(), "wall_time": 0} for a in first]
    assert strip == [{**a.to_dict(), "wall_time": 0} for a in second]
    json.dumps([a.to_dict() for a in first], allow_nan=False)  # every alarm is plain JSON


@pytest.mark.parametrize("mode", ["reconstructed", "coefficients"])
def test_the_alarm_timeline_does_not_depend_on_block_sizes(tiny_profile_dict, mode):
    profile = from_dict({**tiny_profile_dict, "band_signal": mode})
    runs = [[{**a.to_dict(), "wall_time": 0}
             for a in _alarms(_timeline(profile, 7, block=block, mode=mode))]
            for block in (250, 64, 7)]
    assert runs[0] and runs[0] == runs[1] == runs[2]
    assert all(a["defect"] for a in runs[0] if a["level"] != "normal")


def test_a_high_band_alarms_without_waiting_for_the_deepest_band(tiny_profile_dict):
    profile = from_dict({**tiny_profile_dict, "band_signal": "coefficients"})
    pairs = _timeline(profile, 7, block=5, mode="coefficients")
    lags = ChannelPipeline(1000.0, levels=2, mode="coefficients").lags
    d1 = [(pushed, a) for pushed, a in pairs if a.band == "d1"]
    assert d1 and d1[0] == pairs[0]  # the high band first
    for pushed, a in d1:  # out with the block that finished d1's window
        waited = pushed - round(a.t * 1000.0)
        assert lags[0, 0] <= waited < lags[0, 1] + 5 < lags[-1, 0]


def test_a_learned_baseline_catches_the_growth_and_names_the_defect(tiny_profile_dict):
    every = _alarms(_timeline(from_dict(tiny_profile_dict), 7))
    assert all(a.t > 4.0 and a.source == "learned" for a in every)  # nothing before the change
    # a2, which the model does not monitor, is armed from the baseline alone: the d1 tone
    # leaks into it, and its CUSUM sees that leakage grow with the tone
    leak = [a for a in every if a.band == "a2"]
    assert all(a.test == "cusum" and a.direction == "rise" and a.ratio < 1.2 for a in leak)
    alarms = [a for a in every if a.band != "a2"]
    assert alarms, "the ×1.6 growth in d1 must raise an alarm"
    assert all(a.band == "d1" for a in alarms)  # d2 steady: nothing there
    assert {(a.previous, a.level) for a in alarms} == {("normal", "alert")}
    assert all(a.value > a.threshold and a.direction == "rise" for a in alarms)
    assert 1.3 < alarms[0].ratio < 1.65  # the first window may straddle the change
    assert alarms[0].t < 4.0 + 0.2 + 3 * 0.1  # within a window and the on-delay
    # d1 up alone: the crack signature, unless the window straddles the change and lies
    # within the model's error of a tip removal too
    assert all(a.defect["case"] in ("crack", "unknown") for a in alarms)


def test_state_dict_restores_latched_alarms_and_sequence_after_restart(thresholds):
    det = make_detector(thresholds, on_delay=1, off_delay=1, latch=True)
    run(det, [1.6, 1.0])
    saved = json.loads(json.dumps(det.state_dict()))
    again = make_detector(thresholds, on_delay=1, off_delay=1, latch=True)
    again.load_state(saved)
    assert again.channel_state("vs") == det.channel_state("vs")
    (ack,) = again.acknowledge()
    assert (ack.previous, ack.level, ack.id) == ("danger", "normal", "rig/vs/1")


def test_load_state_refuses_malformed_or_foreign_state(thresholds):
    det = make_detector(thresholds)
    good = det.state_dict()
    with pytest.raises(ConfigError, match="rig"):
        det.load_state({**good, "rig": "other"}, "state.json")
    bad = json.loads(json.dumps(good))
    bad["channels"]["vs"]["latched"][0][0] = 7
    with pytest.raises(ConfigError) as err:
        det.load_state(bad, "state.json")
    assert err.value.file == "state.json" and err.value.key == "channels.vs.latched"
    bad["channels"]["vs"]["latched"] = [[0, 0]]
    with pytest.raises(ConfigError, match="3 × 3 whole numbers"):
        det.load_state(bad)
    with pytest.raises(ConfigError, match="schema"):
        det.load_state({**good, "schema": "gearwatch.detector/0"})


def test_restored_state_of_other_bands_keeps_only_the_sequence(thresholds):
    det = make_detector(thresholds, on_delay=1)
    run(det, [1.3])
    saved = det.state_dict()
    saved["channels"]["vs"]["bands"] = ["d1", "d2", "d3", "a3"]
    again = make_detector(thresholds)
    again.load_state(saved)
    assert again.channel_state("vs").active == {}
    assert again.update("vs", batch([]), "gap", t=1.0)[0].seq == 1


def test_learning_channel_watches_health_only_until_armed(thresholds):
    det = Detector("rig", DetectorSettings(on_delay=1))
    det.add_channel("vs", BANDS, window=0.2, hop=0.1)
    assert det.thresholds("vs") is None
    assert det.update("vs", batch(5.0)) == []
    assert det.update("vs", batch(5.0), "flatline")[0].level == "sensor_fault"
    det.set_thresholds("vs", thresholds)
    assert [a.level for a in det.update("vs", batch(5.0))] == ["normal", "danger"]


def test_settings_and_inputs_are_checked(thresholds):
    with pytest.raises(ConfigError, match="detector.on_delay"):
        DetectorSettings(on_delay=0)
    with pytest.raises(ConfigError, match="detector.features"):
        LimitSettings(features=("kurtosis",))
    with pytest.raises(ConfigError, match="detector.hysteresis"):
        LimitSettings(hysteresis=1.0)
    det = make_detector(thresholds)
    with pytest.raises(ConfigError, match="no channel 'ae'"):
        det.update("ae", batch(1.0))
    with pytest.raises(ConfigError, match="already"):
        det.add_channel("vs", BANDS, 0.2, 0.1)
    with pytest.raises(ConfigError, match="do not fit"):
        det.update("vs", FeatureBatch(np.array([0.1]), *(np.ones((1, 4)),) * 3,
                                      band_table(1000.0, 3)))
    with pytest.raises(ConfigError, match="no band 'd9'"):
        det.acknowledge("vs", band="d9")


def test_alarm_json_round_trip(thresholds):
    det = make_detector(thresholds, on_delay=1)
    (_, alarm), = run(det, [1.3])
    assert Alarm.from_dict(json.loads(json.dumps(alarm.to_dict()))) == alarm


@pytest.fixture(scope="module")
def paper_rig():
    return load_rig()


@pytest.mark.parametrize("case", ["healthy", "tip_1mm", "tip_2mm", "crack", "pitting"])
def test_the_paper_rig_learns_healthy_then_names_the_defect_that_appears(paper_rig, case):
    """Simulated VS at 10 kHz: 3 s learned healthy, the defect from 3.5 s, built-in profile."""
    profile = builtin_profile()
    sim = Simulator(paper_rig, rates={"vs": 10_000.0}, seed=0)
    sim.advance(0.5)  # start-up transient
    pipeline = ChannelPipeline(10_000.0, levels=6)
    learner = BaselineLearner("vs", 10_000.0, 6, "reconstructed", 0.2, 0.1, seconds=3.0)
    det = Detector("paper-rig")
    det.add_channel("vs", pipeline.bands, window=0.2, hop=0.1)
    alarms = []
    for k in range(60):
        if k == 35:
            sim.set_defects(CASES[case])
        batch = pipeline.push(sim.advance(0.1)["vs"], t0=k * 0.1)
        if det.thresholds("vs") is None and learner.push(batch):
            det.set_thresholds("vs", build_thresholds(
                profile, "vs", fs=10_000.0, levels=6, mode="reconstructed", window=0.2,
                hop=0.1, baseline=learner.result()))
        alarms += det.update("vs", batch)
    if case == "healthy":
        assert alarms == []
        return
    assert alarms and all(a.t > 3.5 for a in alarms)
    assert alarms[0].t < 3.5 + 0.2 + 2 * 0.1 + 1e-9  # a window and the on-delay
    # the case, or "unknown" where a window lies within the model's error of another
    guesses = Counter(a.defect["case"] for a in alarms if a.defect)
    assert set(guesses) <= {case, "unknown"} and guesses[case] > 0


# -- falls, the CUSUM, recent spread, contexts ------------------------------------------------


def learned(tiny_profile_dict, spread=0.02, n_windows=200, profile=True, **limits):
    """Limits of a baseline at the healthy levels of `batch`, with the given log spread."""
    from monitor.detection.baseline import Baseline

    shape = (3, 3)
    b = Baseline("vs", 1000.0, 2, "reconstructed", 0.2, 0.1, n_windows * 0.1, n_windows, 0.2,
                 0.2 + n_windows * 0.1, np.tile(HEALTHY, (3, 1)), np.full(shape, spread),
                 np.full(shape, 0.6865 * spread), np.full(shape, 0.6865 * spread))
    return build_thresholds(from_dict(tiny_profile_dict) if profile else None, "vs",
                            fs=1000.0, levels=2, mode="reconstructed", window=0.2, hop=0.1,
                            baseline=b, settings=LimitSettings(**limits))


def test_a_fall_is_an_alarm_of_its_own_named_as_a_fall(tiny_profile_dict):
    th = learned(tiny_profile_dict, profile=False, cusum=False)
    det = make_detector(th, on_delay=2, off_delay=2)
    pairs = run(det, [1.0, 0.4, 0.4, 0.4, 1.0, 1.0])
    assert [(i, a.previous, a.level, a.direction) for i, a in pairs] == [
        (2, "normal", "danger", "fall"), (5, "danger", "normal", "fall")]
    alarm = pairs[0][1]
    assert alarm.source == "baseline" and alarm.ratio == pytest.approx(0.4)
    assert "peak of d1 0.4 fell to ×0.4 of baseline, past the danger level 0.5" in alarm.reason
    assert alarm.defect is None  # no model: no defect to name


def test_a_dead_band_is_no_fall(tiny_profile_dict):
    det = Detector("rig", DetectorSettings(on_delay=1))
    det.add_channel("vs", BANDS, window=0.2, hop=0.1,
                    thresholds=learned(tiny_profile_dict, profile=False), floor=1e-3)
    assert run(det, [0.0, 0.0, 1e-4, 1e-4]) == []  # at the converter's noise: not measured
    assert [a.direction for _, a in run(det, [0.3, 0.3])] == ["fall"]


def test_the_cusum_catches_a_small_shift_the_window_limits_miss(tiny_profile_dict):
    th = learned(tiny_profile_dict, profile=False, false_alarms_per_hour=0.1)
    assert th.alert[0, 0] > 1.15  # a window alone would need more than +15 %
    det = make_detector(th, on_delay=2, off_delay=3)
    rng = np.random.default_rng(3)
    healthy = np.exp(0.02 * rng.standard_normal(600))
    assert run(det, healthy) == []  # a minute of healthy windows
    shifted = 1.15 * np.exp(0.02 * rng.standard_normal(100))
    pairs = run(det, shifted)
    (i, alarm), = pairs
    assert (alarm.level, alarm.test, alarm.direction) == ("alert", "cusum", "rise")
    assert i * 0.1 < 2.0  # within 2 s of the shift
    assert "has held ×1.1" in alarm.reason and "sustained rise (CUSUM)" in alarm.reason
    back = run(det, np.exp(0.02 * rng.standard_normal(300)))
    assert [(a.previous, a.level, a.test) for _, a in back] == [("alert", "normal", "cusum")]


def test_a_feature_hovering_at_a_limit_changes_level_at_most_once_a_minute(tiny_profile_dict):
    """Stationary windows, correlated as overlapping windows are, their median at different
    places around the alert limit: the level hardly moves once raised."""
    th = learned(tiny_profile_dict, profile=False, cusum=False)
    limit = th.alert[0, 0]
    rng = np.random.default_rng(5)
    minutes = 8
    for offset in (-1.0, -0.5, 0.0, 0.5, 1.0):  # spreads of the windows from the limit
        for scatter in (0.02, 0.1):  # as learned, and five times more (a defect's)
            e = rng.standard_normal(minutes * 600 + 1)
            z = (e[1:] + e[:-1]) / np.sqrt(2)  # neighbours share half a window
            values = limit * np.exp(scatter * (offset + z))
            det = make_detector(th, on_delay=2, off_delay=3)
            changes = run(det, values)
            assert len(changes) <= minutes, (offset, scatter, len(changes))


def test_windows_are_judged_in_their_context_only(tiny_profile_dict):
    th = learned(tiny_profile_dict, profile=False, cusum=False)
    det = Detector("rig", DetectorSettings(on_delay=1, off_delay=1))
    det.add_channel("vs", BANDS, window=0.2, hop=0.1)
    point = OperatingPoint(0.0, 1100.0, None, bin="1115 rpm")
    modes = iter(["learning", "transient", "armed"])

    def context(t):
        mode = next(modes)
        return Context(th if mode == "armed" else None, mode, point, 0.5)

    alarms = []
    for i in range(3):
        alarms += det.update("vs", batch(0.3, t0=0.1 * (i + 1)), context=context)
        state = det.channel_state("vs")
        assert state.mode == ("learning", "transient", "armed")[i] and state.bin == "1115 rpm"
    (alarm,) = alarms  # only the armed window is judged
    assert (alarm.bin, alarm.speed_rpm, alarm.direction) == ("1115 rpm", 1100.0, "fall")
    assert det.channel_state("vs").summary == "armed at 1115 rpm"


def test_new_limits_restart_the_delays_and_a_cusum_alert_holds_across_them(
        tiny_profile_dict):
    th = learned(tiny_profile_dict, profile=False)
    det = make_detector(th, on_delay=2, off_delay=2)
    rng = np.random.default_rng(8)
    run(det, 1.2 * np.exp(0.02 * rng.standard_normal(50)))
    assert det.channel_state("vs").active == {"d1.peak": "alert"}
    other = learned(tiny_profile_dict, profile=False)  # another bin's limits, the same values
    alarms = []
    for i in range(5):
        alarms += det.update("vs", batch(1.2, t0=10.0 + 0.1 * i),
                             context=lambda t: Context(other))
    assert alarms == [] and det.channel_state("vs").active == {"d1.peak": "alert"}


def test_latches_come_back_from_the_journal_whatever_the_saved_state(thresholds):
    det = make_detector(thresholds, on_delay=1, off_delay=1, latch=True)
    (_, raised), = run(det, [1.3])
    stale = make_detector(thresholds, latch=True).state_dict()  # saved before the alarm
    again = make_detector(thresholds, latch=True)
    again.load_state(stale)
    again.restore_latches("vs", [raised])
    assert again.channel_state("vs").active == {"d1.peak": "alert"}
    (ack,) = again.acknowledge()
    assert (ack.previous, ack.level, ack.direction, ack.test) == ("alert", "normal", "rise",
                                                                  "window")


def test_over_the_common_factor_a_lifted_band_is_found_and_a_load_step_is_not():
    """Judged over their common factor (an estimated load), the windows of a steady load
    keep a band that a defect lifted by 15 %: the median's own scatter is no load change.
    A step of every band by ×1.1, which a load makes, raises nothing."""
    rng = np.random.default_rng(7)

    def windows(n, t0, factor=1.0, d1=1.0):
        common = 0.01 * rng.standard_normal(n)
        x = HEALTHY * np.exp(common[:, None, None] + 0.02 * rng.standard_normal((n, 3, 3)))
        x = factor * x
        x[:, 0, :] *= d1
        return FeatureBatch(t0 + 0.1 * np.arange(n), x[..., 0], x[..., 1], x[..., 2], BANDS)

    learner = BaselineLearner("vs", fs=1000.0, levels=2, mode="reconstructed", window=0.2,
                              hop=0.1, seconds=30.0, normalise=True)
    learner.push(windows(300, 0.2))
    th = build_thresholds(None, "vs", fs=1000.0, levels=2, mode="reconstructed", window=0.2,
                          hop=0.1, baseline=learner.result(),
                          settings=LimitSettings(features=("peak", "p2p", "rms")))

    def alarms(batch):
        det = Detector("rig", DetectorSettings())
        det.add_channel("vs", BANDS, window=0.2, hop=0.1, thresholds=th, normalise=0.15)
        return [a for a in det.update("vs", batch, "ok") if a.level != "normal"]

    assert alarms(windows(200, 30.2, factor=1.1)) == []
    found = alarms(windows(200, 30.2, d1=1.15))
    assert found and found[0].band == "d1" and found[0].t < 30.2 + 10.0


def test_a_load_step_that_reaches_one_band_a_window_early_raises_nothing():
    """A load step moves the bands at slightly different moments: here every band falls
    from ×1.15 to ×0.87 over three windows, d1 a window ahead of the others. Each window is
    judged over the factor of the whole window before, which leaves d1 at ×0.87 of what
    that allows for two windows (an alert, before); while the factor moves that fast, it
    is allowed to move as far again."""
    rng = np.random.default_rng(8)

    def windows(n, common):
        return HEALTHY * np.exp(common[:, None, None]
                                + 0.005 * rng.standard_normal((n, 3, 3)))

    learner = BaselineLearner("vs", fs=1000.0, levels=2, mode="reconstructed", window=0.2,
                              hop=0.1, seconds=30.0, normalise=True)
    x = windows(300, np.zeros(300))
    learner.push(FeatureBatch(0.2 + 0.1 * np.arange(300), x[..., 0], x[..., 1], x[..., 2],
                              BANDS))
    th = build_thresholds(None, "vs", fs=1000.0, levels=2, mode="reconstructed", window=0.2,
                          hop=0.1, baseline=learner.result(),
                          settings=LimitSettings(features=("peak", "p2p", "rms")))
    step = np.concatenate([np.full(20, 0.14), [0.09, 0.0], np.full(28, -0.14)])
    x = windows(50, step)
    x[:-1, 0] *= np.exp(step[1:] - step[:-1])[:, None]  # d1 a window ahead
    det = Detector("rig", DetectorSettings())
    det.add_channel("vs", BANDS, window=0.2, hop=0.1, thresholds=th, normalise=0.15)
    batch = FeatureBatch(30.2 + 0.1 * np.arange(50), x[..., 0], x[..., 1], x[..., 2], BANDS)
    assert [a for a in det.update("vs", batch, "ok") if a.level != "normal"] == []


def test_a_tsa_row_is_judged_over_its_own_factor_as_a_load_step_passes():
    """A TSA's indicators come from one average of revolutions, all at once: its row is
    judged over its own factor. Here the load steps from ×1.2 to ×0.8 through two TSAs that
    straddle it (the mesh at ×1.13 and ×0.93), the residual's variance as its square. Judged
    over the factor of the row before, the row at ×0.93 and the first at ×0.8 would each
    stand 7–8 % below what it allows (an alert, before)."""
    names = ("mesh30_1x", "mesh30_2x", "residual_var")
    bands = indicator_bands(names)
    response = LoadResponse(np.array([1.0, 1.0, 2.0]), np.array([True, True, False]))
    rng = np.random.default_rng(9)

    def rows(t0, common):  # a TSA is one number per row: its peak
        x = np.array([1.0, 0.4, 0.02]) * np.exp(response.powers * common[:, None] + 0.005
                                                 * rng.standard_normal((common.size, 3)))
        return FeatureBatch(t0 + 0.4 * np.arange(common.size), x, np.full_like(x, np.nan),
                            np.full_like(x, np.nan), bands)

    learner = BaselineLearner("vs.tsa", fs=10_000.0, levels=0, mode="order", window=0.8,
                              hop=0.4, seconds=30.0, names=names)
    learner.push(rows(0.8, np.zeros(100)))
    th = build_thresholds(None, "vs.tsa", fs=10_000.0, levels=0, mode="order", window=0.8,
                          hop=0.4, baseline=learner.result(), names=names)
    det = Detector("rig", DetectorSettings())
    det.add_channel("vs.tsa", bands, window=0.8, hop=0.4, thresholds=th, normalise=0.15,
                    response=response)
    step = np.log(np.concatenate([np.full(10, 1.2), [1.13, 0.93], np.full(10, 0.8)]))
    assert [a for a in det.update("vs.tsa", rows(41.0, step), "ok") if a.level != "normal"] == []
