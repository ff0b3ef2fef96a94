"""Alert and danger levels from a thresholds profile: absolute (model) or learned."""

from __future__ import annotations

import json

import numpy as np
import pytest

from monitor.detection.baseline import Baseline
from monitor.detection.profile import ProfileError, builtin_profile, from_dict, load_profile
from monitor.detection.thresholds import build_thresholds, check_profile
from monitor.dsp.bands import band_table
from monitor.errors import ConfigError

CONFIG = {"fs": 1000.0, "levels": 2, "mode": "reconstructed", "window": 0.2}


def baseline(median, spread, **changes) -> Baseline:
    """A baseline of the tiny profile's configuration with the same levels in every band."""
    fields = {"channel": "vs", "fs": 1000.0, "levels": 2, "mode": "reconstructed",
              "window": 0.2, "seconds": 10.0, "n_windows": 100, "t_start": 0.2, "t_end": 10.2,
              "median": {f: np.full(3, m) for f, m in zip(("peak", "p2p", "rms"), median,
                                                          strict=True)},
              "spread": {f: np.full(3, s) for f, s in zip(("peak", "p2p", "rms"), spread,
                                                          strict=True)}}
    return Baseline(**{**fields, **changes})


def test_model_thresholds_are_the_profiles_absolute_levels(tiny_profile_dict):
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG)
    assert th.source == "model" and th.bands == band_table(1000.0, 2)
    # rows d1, d2, a2; columns peak, p2p, rms; NaN where the profile does not monitor
    np.testing.assert_allclose(th.alert, [[1.2, 2.4, np.nan], [1.2, 2.4, np.nan],
                                          [np.nan] * 3])
    np.testing.assert_allclose(th.danger[0], [1.5, 3.0, np.nan])
    np.testing.assert_allclose(th.reference, np.tile([1.0, 2.0, 0.5], (3, 1)))


def test_learned_thresholds_are_the_baseline_times_the_model_ratios(tiny_profile_dict):
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG,
                          baseline=baseline((0.1, 0.2, 0.05), (0.001, 0.002, 0.001)))
    assert th.source == "learned"
    np.testing.assert_allclose(th.alert[0], [0.12, 0.24, np.nan])
    np.testing.assert_allclose(th.danger[1], [0.15, 0.30, np.nan])
    np.testing.assert_allclose(th.reference[2], [0.1, 0.2, 0.05])


def test_learned_alert_keeps_clear_of_the_healthy_scatter(tiny_profile_dict):
    # peak scatters by 0.02 around 0.1: ×1.2 would be 0.12, inside 8 spreads (0.26)
    learned = baseline((0.1, 0.2, 0.05), (0.02, 0.002, 0.001))
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG, baseline=learned)
    assert th.alert[0, 0] == pytest.approx(0.26)
    assert th.danger[0, 0] == pytest.approx(0.26)  # never below alert
    assert th.alert[0, 1] == pytest.approx(0.24)  # p2p: 0.2 + 8 × 0.002 < 0.2 × 1.2
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG, baseline=learned,
                          spread_margin=3.0)
    assert th.alert[0, 0] == pytest.approx(0.16)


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
                          baseline=baseline((1, 1, 1), (0, 0, 0), window=0.5))
    assert th.source == "learned"


def test_a_profile_can_be_checked_before_learning_starts(tiny_profile_dict):
    profile = from_dict(tiny_profile_dict)
    other_window = {**CONFIG, "window": 0.5}
    assert check_profile(profile, "vs", **other_window, absolute=False).name == "vs"
    with pytest.raises(ConfigError, match="feature window"):
        check_profile(profile, "vs", **other_window)


def test_a_baseline_of_another_configuration_is_refused(tiny_profile_dict):
    with pytest.raises(ConfigError) as err:
        build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG,
                         baseline=baseline((1, 1, 1), (0, 0, 0), window=0.4),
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
    assert guess["type"] == "tip_removal" and guess["distance"] > 0


def test_diagnose_ignores_bands_without_a_reference(tiny_profile_dict):
    tiny_profile_dict["channels"]["vs"]["healthy"]["d2"]["peak"] = 0.0
    th = build_thresholds(from_dict(tiny_profile_dict), "vs", **CONFIG)
    values = th.reference * np.array([[1.6], [1.0], [1.0]])
    assert th.diagnose(values)["case"] == "crack"


def test_the_builtin_profile_arms_both_channels_of_the_paper_rig():
    profile = builtin_profile()
    for name, fs, levels in (("vs", 10_000.0, 6), ("ae", 100_000.0, 9)):
        th = build_thresholds(profile, name, fs=fs, levels=levels, mode=profile.band_signal,
                              window=profile.window)
        assert th.alert.shape == (levels + 1, 3)
        monitored = np.isfinite(th.alert)
        assert monitored.any() and (th.danger[monitored] >= th.alert[monitored]).all()
        assert (th.alert[monitored] > th.reference[monitored]).all()  # above healthy
        assert th.diagnose(th.reference)["distance"] >= 0  # a guess even at healthy levels
