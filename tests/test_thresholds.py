"""Alert and danger levels from a thresholds profile: absolute (model) or learned."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from monitor.detection.baseline import Baseline
from monitor.detection.profile import ProfileError, builtin_profile, from_dict, load_profile
from monitor.detection.thresholds import (
    LONGEST_BASELINE,
    LimitSettings,
    build_thresholds,
    check_profile,
)
from monitor.dsp.bands import band_table
from monitor.errors import ConfigError

CONFIG = {"fs": 1000.0, "levels": 2, "mode": "reconstructed", "window": 0.2, "hop": 0.1}
PEAK, P2P, RMS = 0, 1, 2


def baseline(median, spread, n_windows=200, **changes) -> Baseline:
    """A baseline of the tiny profile's configuration with the same levels in every band:
    ``median`` and log ``spread`` per feature (peak, p2p, rms), normal tails."""
    median = np.tile(np.asarray(median, dtype=float), (3, 1))
    spread = np.tile(np.asarray(spread, dtype=float), (3, 1))
    fields = {"channel": "vs", "fs": 1000.0, "levels": 2, "mode": "reconstructed",
              "window": 0.2, "hop": 0.1, "seconds": n_windows * 0.1, "n_windows": n_windows,
              "t_start": 0.2, "t_end": 0.2 + n_windows * 0.1, "median": median,
              "spread": spread, "tail_up": 0.6865 * spread, "tail_down": 0.6865 * spread}
    return Baseline(**{**fields, **changes})


def test_model_thresholds_are_the_profiles_absolute_levels(tiny_profile_dict):
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG)
    assert th.source == "model" and th.bands == band_table(1000.0, 2)
    # rows d1, d2, a2; columns peak, p2p, rms; NaN where the profile does not monitor
    np.testing.assert_allclose(th.alert, [[1.2, 2.4, np.nan], [1.2, 2.4, np.nan],
                                          [np.nan] * 3])
    np.testing.assert_allclose(th.danger[0], [1.5, 3.0, np.nan])
    np.testing.assert_allclose(th.reference, np.tile([1.0, 2.0, 0.5], (3, 1)))
    assert np.isnan(th.alert_low).all() and np.isnan(th.h_up).all()  # no scatter: no falls


def test_learned_thresholds_are_the_baseline_times_the_model_ratios(tiny_profile_dict):
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG,
                          baseline=baseline((0.1, 0.2, 0.05), (0.001, 0.001, 0.001)))
    assert th.source == "learned"
    np.testing.assert_allclose(th.alert[0], [0.12, 0.24, np.nan])
    np.testing.assert_allclose(th.danger[1], [0.15, 0.30, np.nan])
    np.testing.assert_allclose(th.reference[2], [0.1, 0.2, 0.05])
    # the profile's monitored band features also watch falls, and run the CUSUM
    armed = np.isfinite(th.alert)
    assert (np.isfinite(th.alert_low) == armed).all() and (th.alert_low[armed] < 0.2).all()
    assert (np.isfinite(th.scale_up) == armed).all()


def test_the_bands_the_model_does_not_monitor_are_armed_from_the_baseline_alone(
        tiny_profile_dict):
    # the tiny profile monitors d1 and d2: a2 is armed as it is without a model, its limits
    # the baseline's own where its scatter puts them past the profile's least ratio, ×1.2
    # (the same armed features share the false-alarm setting alike)
    learned = baseline((0.1, 0.2, 0.05), (0.05,) * 3)
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG, baseline=learned)
    free = build_thresholds(None, "vs", **CONFIG, baseline=learned)
    assert (th.armed == free.armed).all() and th.armed[2, :2].all()
    for limit in ("alert", "danger", "alert_low", "danger_low", "scale_up", "scale_down"):
        np.testing.assert_allclose(getattr(th, limit)[2], getattr(free, limit)[2])
    assert (th.h_up[2] < free.h_up[2]).all()  # its CUSUM tuned for 10 %, not 5 %
    # the model's bands keep its ratios as a floor over the same statistics
    assert (th.alert[:2, :2] >= 1.2 * th.reference[:2, :2] - 1e-12).all()
    assert (th.alert[:2, :2] >= free.alert[:2, :2] - 1e-12).all()


def test_a_feature_the_model_does_not_rank_keeps_its_cusum_and_the_profiles_least_ratio(
        tiny_profile_dict):
    # the tiny profile ranks d1 and d2 peak and p2p (alert ×1.2), no rms: armed, rms has the
    # baseline's CUSUM (it scatters least: a small lasting change shows there first), tuned
    # for a change of 10 %, half the ratio, and one window of it is held to ×1.2 either
    # way, as the model's features are
    settings = LimitSettings(features=("peak", "p2p", "rms"))
    learned = baseline((0.1, 0.2, 0.05), (0.05, 0.05, 0.005))
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG, baseline=learned,
                          settings=settings)
    free = build_thresholds(None, "vs", **CONFIG, baseline=learned, settings=settings)
    tuned = build_thresholds(None, "vs", **CONFIG, baseline=learned,
                             settings=LimitSettings(features=("peak", "p2p", "rms"),
                                                    min_shift=0.1))
    assert th.armed[:, RMS].all()
    for limit in ("scale_up", "scale_down", "k_up", "k_down", "h_up", "h_down"):
        np.testing.assert_allclose(getattr(th, limit)[:, RMS], getattr(tuned, limit)[:, RMS])
    assert (th.k_up[:, RMS] > free.k_up[:, RMS]).all()  # not min_shift's 5 %
    np.testing.assert_allclose(th.alert[:, RMS], 1.2 * th.reference[:, RMS])
    np.testing.assert_allclose(th.alert_low[:, RMS], th.reference[:, RMS] / 1.2)
    assert (free.alert[:, RMS] < th.alert[:, RMS]).all()  # the scatter alone: closer
    # the features the model ranks keep min_shift's CUSUM
    np.testing.assert_allclose(th.k_up[:2, PEAK], free.k_up[:2, PEAK])


def test_learned_alert_keeps_clear_of_the_healthy_scatter(tiny_profile_dict):
    profile = from_dict(tiny_profile_dict)  # d1 peak: alert ×1.2, danger ×1.5
    # peak scatters by 1.5 % (log) around 0.1: ×1.2 would be inside its own scatter's reach
    some = baseline((0.1, 0.2, 0.05), (0.015, 0.001, 0.001))
    th = build_thresholds(profile, "vs", **CONFIG, baseline=some)
    assert 0.12 < th.alert[0, PEAK] < 0.15 and th.danger[0, PEAK] == pytest.approx(0.15)
    assert th.alert[0, P2P] == pytest.approx(0.24)  # p2p: the model's ratio is the higher
    fewer = build_thresholds(profile, "vs", **CONFIG, baseline=some,
                             settings=LimitSettings(false_alarms_per_hour=100.0))
    assert fewer.alert[0, PEAK] < th.alert[0, PEAK]  # more false alarms allowed: closer
    assert not th.unseen.any()


def test_a_scatter_wider_than_the_model_danger_is_said(tiny_profile_dict):
    wide = baseline((0.1, 0.2, 0.05), (0.2, 0.001, 0.001))  # 20 %: past ×1.5
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG, baseline=wide)
    assert th.alert[0, PEAK] == th.danger[0, PEAK] > 0.15  # its own scatter sets the limit
    assert th.unseen[:2, PEAK].all() and not th.unseen[:, P2P].any()


def test_what_a_longer_baseline_would_see_is_told_from_what_none_would(tiny_profile_dict):
    profile = from_dict(tiny_profile_dict)  # d1 peak: danger ×1.5, a log distance of 0.405
    # 3 % of scatter learned over 2 s: widened for its uncertainty past ×1.5, not once longer
    short = build_thresholds(profile, "vs", **CONFIG,
                             baseline=baseline((0.1, 0.2, 0.05), (0.03, 0.001, 0.001), 20))
    assert short.unseen[0, PEAK]
    assert 2.0 < short.unseen_until[0, PEAK] < LONGEST_BASELINE
    longer = build_thresholds(profile, "vs", **CONFIG, baseline=baseline(
        (0.1, 0.2, 0.05), (0.03, 0.001, 0.001), round(10 * short.unseen_until[0, PEAK])))
    assert not longer.unseen[0, PEAK]  # learned that long, one window sees ×1.5
    # 20 % of scatter: no baseline narrows it to ×1.5
    wide = build_thresholds(profile, "vs", **CONFIG,
                            baseline=baseline((0.1, 0.2, 0.05), (0.2, 0.001, 0.001), 20))
    assert wide.unseen[0, PEAK] and np.isinf(wide.unseen_until[0, PEAK])
    assert np.isnan(wide.unseen_until[0, P2P])  # seen: nothing to say


def test_statistical_limits_widen_for_a_short_baseline_and_a_heavy_tail():
    long, short = (build_thresholds(None, "vs", **CONFIG,
                                    baseline=baseline((1, 1, 1), (0.2, 0.2, 0.2), n))
                   for n in (2000, 40))
    assert short.alert[0, PEAK] > long.alert[0, PEAK]
    assert short.k_up[0, PEAK] > long.k_up[0, PEAK]
    heavy = baseline((1, 1, 1), (0.2, 0.2, 0.2), 2000, tail_up=np.full((3, 3), 0.5))
    th = build_thresholds(None, "vs", **CONFIG, baseline=heavy)
    assert th.alert[0, PEAK] > long.alert[0, PEAK]  # the upper tail only …
    assert th.alert_low[0, PEAK] == long.alert_low[0, PEAK]  # … not the lower one
    assert th.scale_up[0, PEAK] > long.scale_up[0, PEAK]


def test_the_baseline_source_arms_every_band_feature_both_ways_without_a_model():
    th = build_thresholds(None, "vs", **CONFIG, baseline=baseline((1, 2, 0.5), (0.1,) * 3),
                          settings=LimitSettings(features=("peak", "p2p", "rms"),
                                                 danger_ratio=2.0))
    assert th.source == "baseline" and th.profile is None and th.armed.all()
    assert (th.alert > th.reference).all() and (th.alert_low < th.reference).all()
    assert (th.danger >= 2.0 * th.reference - 1e-12).all()
    assert (th.danger_low <= th.reference / 2.0 + 1e-12).all()
    assert th.diagnose(th.reference) is None  # no model, no defect names
    with pytest.raises(ConfigError, match="must learn one first"):
        build_thresholds(None, "vs", **CONFIG)


def test_a_dead_band_is_not_armed():
    b = baseline((1, 2, 0.5), (0.1,) * 3)
    b.median[2] = 0.0  # a2 holds nothing
    th = build_thresholds(None, "vs", **CONFIG, baseline=b)
    assert not th.armed[2].any() and th.armed[:2, :2].all()


@pytest.mark.parametrize(("change", "key"), [
    ({"fs": 2000.0}, "channels.vs.fs"),
    ({"levels": 3}, "channels.vs.levels"),
    ({"mode": "coefficients"}, "band_signal"),
    ({"window": 0.5}, "window"),
    ({"wavelet": "db4"}, "wavelet"),
])
def test_a_profile_for_another_configuration_is_refused(tiny_profile_dict, change, key):
    with pytest.raises(ConfigError) as err:
        build_thresholds(from_dict(tiny_profile_dict), "vs", **{**CONFIG, **change},
                         profile_file="rig.json")
    assert err.value.file == "rig.json" and err.value.key == key
    assert "gearwatch model thresholds" in str(err.value)


def test_learned_levels_do_not_depend_on_the_profiles_window(tiny_profile_dict):
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **{**CONFIG, "window": 0.5},
                          baseline=baseline((1, 1, 1), (0.01,) * 3, window=0.5))
    assert th.source == "learned"


def test_a_profile_can_be_checked_before_learning_starts(tiny_profile_dict):
    profile = from_dict(tiny_profile_dict)
    other_window = {**{k: v for k, v in CONFIG.items() if k != "hop"}, "window": 0.5}
    assert check_profile(profile, "vs", **other_window, absolute=False).name == "vs"
    with pytest.raises(ConfigError, match="feature window"):
        check_profile(profile, "vs", **other_window)


def test_a_baseline_of_another_configuration_is_refused(tiny_profile_dict):
    with pytest.raises(ConfigError) as err:
        build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG,
                         baseline=baseline((1, 1, 1), (0.01,) * 3, window=0.4),
                         baseline_file="vs.baseline.json")
    assert err.value.file == "vs.baseline.json" and err.value.key == "window"


def test_a_channel_missing_from_the_profile_is_refused(tiny_profile_dict):
    with pytest.raises(ProfileError, match="no channel 'ae'") as err:
        build_thresholds(from_dict(tiny_profile_dict), "ae", **CONFIG, profile_file="p.json")
    assert err.value.file == "p.json"


def test_a_profile_from_another_schema_version_is_refused(tiny_profile_dict, tmp_path):
    path = tmp_path / "profile.json"
    path.write_text(json.dumps({**tiny_profile_dict, "schema": "gearwatch.thresholds/3"}))
    with pytest.raises(ProfileError) as err:
        load_profile(path)
    assert err.value.file == str(path) and err.value.key == "schema"


def test_diagnose_names_the_nearest_signature(tiny_profile_dict):
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG)
    values = th.reference.copy()
    values[0, :2] *= 1.55  # d1 peak and p2p up, d2 as healthy
    assert th.diagnose(values)["case"] == "crack"
    values[1, :2] *= 1.3
    guess = th.diagnose(values)
    # between the crack's and the tip removals' signatures, within the model's error of both
    assert guess["case"] == "unknown" and guess["distance"] > 0 and guess["confidence"] < 0.75


def test_diagnose_ignores_bands_without_a_reference(tiny_profile_dict):
    tiny_profile_dict["channels"]["vs"]["healthy"]["d2"]["peak"] = 0.0
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG)
    values = th.reference * np.array([[1.6], [1.0], [1.0]])
    assert th.diagnose(values)["case"] == "crack"


def test_the_builtin_profile_arms_both_channels_of_the_paper_rig():
    profile = builtin_profile()
    for name, fs, levels in (("vs", 10_000.0, 6), ("ae", 100_000.0, 9)):
        th = build_thresholds(profile, name, fs=fs, levels=levels, mode=profile.band_signal,
                              window=profile.window, hop=profile.hop)
        assert th.alert.shape == (levels + 1, 3)
        monitored = np.isfinite(th.alert)
        assert monitored.any() and (th.danger[monitored] >= th.alert[monitored]).all()
        assert (th.alert[monitored] > th.reference[monitored]).all()  # above healthy
        if profile.channel(name).predicted:
            assert th.diagnose(th.reference)["distance"] >= 0  # a guess even at healthy levels
        else:  # AE: the model does not predict its ratios, so it names no defect
            assert th.diagnose(th.reference) is None


def test_a_bin_takes_the_profiles_ratios_at_its_operating_point():
    from monitor.detection.operating import Bins

    profile = builtin_profile()
    ch = profile.channel("vs")
    bins = Bins(nominal_rpm=1487.0, nominal_load=1.2629, load_bin=0.1)
    slow = bins.bin(bins.key(1041.0, 1.2629))  # 0.7 × speed
    b = Baseline("vs", 10_000.0, 6, "reconstructed", 0.2, 0.1, 100.0, 1000, 0.2, 100.2,
                 np.ones((7, 3)), np.full((7, 3), 0.001), np.full((7, 3), 0.0007),
                 np.full((7, 3), 0.0007))
    config = dict(fs=10_000.0, levels=6, mode="reconstructed", window=0.2, hop=0.1)
    th = build_thresholds(profile, "vs", **config, baseline=b, bin=slow)
    assert ch.features == ("peak", "p2p", "rms")  # the arrays line up with th's
    want = ch.threshold_array("alert_ratio", speed_rpm=slow.speed_rpm, load=slow.torque)
    nominal = ch.threshold_array("alert_ratio")
    armed = np.isfinite(th.alert) & np.isfinite(want)
    assert armed.any() and not np.allclose(want[armed], nominal[armed])  # the grid matters
    assert (th.alert[armed] >= want[armed] - 1e-12).all()  # never below the ratio there …
    assert np.isclose(th.alert[armed], want[armed]).any()  # … and at it where it rules


def test_a_band_louder_on_the_rig_than_in_the_model_has_its_ratios_undiluted(
        tiny_profile_dict):
    profile = from_dict(tiny_profile_dict)  # tip_2mm lifts d1 and d2 ×1.6, a crack d1 alone
    # d2 carries a background the model lacks: the rig's healthy d2 is 4× the model's
    median = np.array([[1.0, 2.0, 0.5], [4.0, 8.0, 2.0], [1.0, 2.0, 0.5]])
    learned = dataclasses.replace(baseline((1.0, 2.0, 0.5), (0.01, 0.01, 0.01), 2000),
                                  median=median)
    th = build_thresholds(profile, "vs", **CONFIG, baseline=learned)
    model = np.array([[1.0, 2.0, 0.5]] * 3)
    window = median + 0.6 * model * np.array([[1, 1, 0], [1, 1, 0], [0, 0, 0]])
    # the 2 mm tip's added amplitude lifts d2 by ×1.15 only on this rig, yet it is named
    assert window[1, PEAK] / median[1, PEAK] == pytest.approx(1.15)
    assert th.diagnose(window)["case"] == "tip_2mm"
    crack = median + 0.6 * model * np.array([[1, 1, 0], [0, 0, 0], [0, 0, 0]])
    assert th.diagnose(crack)["case"] == "crack"
