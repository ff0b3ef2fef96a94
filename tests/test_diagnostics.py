"""The diagnostic algorithm: simulated cases through the monitor's pipeline to a profile."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from monitor.detection.profile import builtin_profile, load_profile
from monitor.errors import ConfigError
from offline_model.diagnostics import (
    HEALTHY,
    CaseRun,
    ChannelSetup,
    Settings,
    Study,
    build_profile,
    grid_points,
    ranking,
    resolved,
    run_study,
    thresholds,
)
from offline_model.rig import PAPER_RIG, load_rig

SHORT = Settings(duration=0.5, grid_duration=0.5, transient=0.2, window=0.1, hop=0.05)
VS = {"vs": ChannelSetup("vs", 10_000.0, 6)}


@pytest.fixture(scope="module")
def short_study() -> Study:
    """The paper's rig at its nominal point, healthy and both tip removals, 0.5 s each, VS."""
    return run_study(None, ("tip_1mm", "tip_2mm"), VS, SHORT, workers=1, grid=False)


@pytest.fixture(scope="module")
def speed_grid_study(tmp_path_factory) -> Study:
    """The paper's rig with a grid of two speeds and no load axis, healthy and 1 mm tip."""
    text = PAPER_RIG.read_text(encoding="utf-8")
    text = text.replace("grid_speed_rpm = [1041.0, 1264.0, 1487.0]",
                        "grid_speed_rpm = [1041.0, 1487.0]")
    text = text.replace("grid_load_torque_Nm = [1.01, 1.26, 1.51]\n", "")
    rig = tmp_path_factory.mktemp("rig") / "two_speeds.toml"
    rig.write_text(text, encoding="utf-8")
    done = []
    study = run_study(rig, ("tip_1mm",), VS, SHORT, workers=1,
                      progress=lambda what, n, total: done.append((what, n, total)))
    study.progress = done
    return study


def handmade_study() -> Study:
    """A two-level study whose levels are written out, to check the threshold rule."""
    ones = np.ones((3, 3))
    healthy = 2.0 * ones
    extreme = np.full((3, 3), 1.05)
    extreme[1, 2] = 1.3  # the healthy d2 RMS wanders by 30 % between windows
    tip1, tip2 = healthy.copy(), healthy.copy()
    tip1[0, 0], tip2[0, 0] = 2.0 * 1.44, 2.0 * 1.69  # d1 peak sees both defects
    tip1[1, 1], tip2[1, 1] = 2.0 * 1.05, 2.0 * 1.15  # d2 p2p sees only the larger
    tip1[1, 2], tip2[1, 2] = 2.0 * 1.2, 2.0 * 1.25   # d2 rms rises, but within its extreme
    healthy[2] = 1e-3  # a2 lies 72 dB below the signal: no digitiser would show it
    tip1[2], tip2[2] = 5e-3, 8e-3
    raw = {HEALTHY: [4.0, 8.0, 1.0], "tip_1mm": [4.4, 8.8, 1.0], "tip_2mm": [5.0, 10.0, 1.0]}
    runs = {c: CaseRun(c, {"vs": lv}, {"vs": extreme}, {"vs": 4.0}, {"vs": np.zeros(10)},
                       {"vs": np.array(raw[c])})
            for c, lv in ((HEALTHY, healthy), ("tip_1mm", tip1), ("tip_2mm", tip2))}
    return Study("hand rig", "0" * 64, {"vs": ChannelSetup("vs", 10_000.0, 2)},
                 ("tip_1mm", "tip_2mm"), Settings(), runs)


def test_tip_removal_raises_peak_in_d1_and_d2(short_study):
    ratios = short_study.ratios("vs", "tip_2mm")
    assert ratios[0, 0] > 1.0 and ratios[1, 0] > 1.0   # X1 in d1 and d2
    assert short_study.levels("vs").shape == (7, 3)
    assert np.all(short_study.levels("vs") > 0)


def test_same_seed_makes_runs_repeatable(short_study):
    again = run_study(None, ("tip_2mm",), VS, SHORT, workers=1)
    np.testing.assert_array_equal(again.levels("vs", "tip_2mm"),
                                  short_study.levels("vs", "tip_2mm"))


def test_sensitivity_table_lists_every_band(short_study):
    table = short_study.sensitivity("vs")
    assert [b["band"] for b in table["bands"]] == ["d1", "d2", "d3", "d4", "d5", "d6", "a6"]
    d2 = table["bands"][1]
    assert (d2["f_lo"], d2["f_hi"]) == (1250.0, 2500.0)
    assert set(d2["ratios"]) == {"tip_1mm", "tip_2mm"}
    expected = short_study.ratios("vs", "tip_2mm")[1, 0]
    assert d2["ratios"]["tip_2mm"]["peak"] == pytest.approx(expected)


def test_threshold_rule():
    th = {(t.band, t.feature): t for t in thresholds(handmade_study(), "vs", 1.1)}
    assert set(th) == {("d1", "peak"), ("d2", "p2p")}
    d1 = th["d1", "peak"]
    assert d1.alert_ratio == pytest.approx(1.2)          # halfway (log) to the 1 mm defect
    assert d1.danger_ratio == pytest.approx(1.2 * 1.3)   # halfway from 1 mm to 2 mm
    assert d1.alert == pytest.approx(2.4) and d1.danger == pytest.approx(2 * 1.56)
    d2 = th["d2", "p2p"]
    assert d2.alert_ratio == pytest.approx(1.1)          # the noise margin holds it up
    assert d2.danger_ratio == pytest.approx(1.15)


def test_bands_below_the_dynamic_range_are_neither_ranked_nor_monitored():
    study = handmade_study()
    assert resolved(study, "vs").tolist() == [True, True, False]
    assert resolved(study, "vs", dynamic_range_db=80.0).tolist() == [True, True, True]
    assert {t.band for t in thresholds(study, "vs", 1.1, dynamic_range_db=80.0)} == {
        "d1", "d2", "a2"}
    assert study.sensitivity("vs")["bands"][2]["resolved"] is False


def test_ranking_puts_the_most_sensitive_first():
    r = ranking(handmade_study(), "vs")
    assert len(r) == 6  # d1 and d2; a2 is not resolved
    assert (r[0].band, r[0].feature) == ("d1", "peak")
    assert r[0].score == pytest.approx((math.log(1.44) + math.log(1.69)) / 2)


def test_profile_signatures_name_the_type_when_the_sizes_lie_within_the_model_error(tmp_path):
    profile = build_profile(handmade_study(), noise_margin=1.1)
    path = tmp_path / "profile.json"
    profile.save(path)
    vs = load_profile(path).channel("vs")
    assert vs.signature_keys == ("d1.peak", "d2.p2p")
    assert vs.signature_error == pytest.approx(0.25) and vs.predicted
    for case in ("tip_1mm", "tip_2mm"):
        # the two sizes differ by 0.18 in log ratio, less than the model's error
        d = vs.classify(vs.ratio_array(case))
        assert (d.case, d.type, d.distance) == ("unknown", "tip_removal", 0.0)
        assert 0.5 < d.confidence < 0.6
    assert vs.signatures[1].size == pytest.approx(2e-3) and vs.signatures[1].unit == "m"
    assert load_profile(path).provenance.rig_sha256 == "0" * 64
    assert vs.detectable == {"tip_1mm": ("d1.peak",), "tip_2mm": ("d1.peak", "d2.p2p")}


def test_short_study_gives_a_valid_profile(short_study, tmp_path):
    profile = build_profile(short_study)
    profile.save(tmp_path / "p.json")
    p = load_profile(tmp_path / "p.json")
    assert p.provenance.rig_sha256 == short_study.rig_sha256 and len(p.provenance.rig_sha256) == 64
    assert p.cases == ("tip_1mm", "tip_2mm")
    for t in p.channel("vs").thresholds:
        assert t.alert_ratio >= 1.2 and t.danger_ratio >= t.alert_ratio


def test_bad_requests_are_config_errors():
    with pytest.raises(ConfigError, match="unknown defect case 'tip_9mm'"):
        run_study(None, ("tip_9mm",), VS, SHORT, workers=1)
    with pytest.raises(ConfigError, match="noise margin"):
        build_profile(handmade_study(), noise_margin=0.5)
    with pytest.raises(ConfigError, match="no whole 0.5 s feature window"):
        run_study(None, (), VS, Settings(duration=0.1, transient=0.0, window=0.5, hop=0.25),
                  workers=1)


def test_builtin_profile_was_computed_from_the_shipped_rig():
    """Regenerate it with `gearwatch model thresholds --out monitor/data/paper_rig_profile.json`
    whenever the paper rig file changes."""
    assert builtin_profile().provenance.rig_sha256 == load_rig().digest


def test_validation_page_quotes_the_builtin_profile():
    """docs/validation.md's model column is the built-in profile's VS ratios (1 mm / 2 mm),
    and its detectability table the profile's."""
    page = (Path(__file__).parents[1] / "docs" / "validation.md").read_text()
    rows = re.findall(r"^\| (X\d) [^|]+\| (d\d) [\d.]+–[\d.]+ Hz \| ×([\d.]+) / ×([\d.]+) \|",
                      page, re.MULTILINE)
    assert len(rows) == 6
    vs = builtin_profile().channel("vs")
    feature = {"X1": "peak", "X2": "p2p", "X3": "rms"}
    for x, band, r1, r2 in rows:
        assert float(r1) == pytest.approx(vs.ratios["tip_1mm"][band][feature[x]], abs=0.006)
        assert float(r2) == pytest.approx(vs.ratios["tip_2mm"][band][feature[x]], abs=0.006)
    assert "| tip removal 1 mm | none |" in page and not vs.detectable["tip_1mm"]
    assert "| root crack 1 mm | d1 Peak |" in page and vs.detectable["crack"] == ("d1.peak",)


def test_the_grid_runs_every_case_at_every_operating_point(speed_grid_study):
    study = speed_grid_study
    assert study.progress[-1][1:] == (6, 6)  # healthy and tip_1mm, nominal and 2 points
    assert {what for what, *_ in study.progress} >= {"healthy (nominal)",
                                                      "tip_1mm (1041 rpm, 1.26292 N·m)"}
    grid = study.grid
    assert (grid.speed_rpm, grid.load_torque) == ((1041.0, 1487.0), ())
    slow, fast = grid.points
    assert (slow.operation.speed_rpm, fast.operation.speed_rpm) == (1041.0, 1487.0)
    assert slow.operation.load_torque == study.operation.load_torque  # the nominal load
    # at 0.7 × the mesh line (520 Hz) lies below d3 (625–1250 Hz)
    assert slow.levels("vs")[2, 0] < 0.6 * fast.levels("vs")[2, 0]


def test_the_profile_carries_each_points_own_ratios_and_thresholds(speed_grid_study, tmp_path):
    study = speed_grid_study
    build_profile(study).save(tmp_path / "p.json")
    p = load_profile(tmp_path / "p.json")
    assert p.operation.speed_rpm == 1487.0 and p.provenance.grid_duration == 0.5
    vs = p.channel("vs")
    slow = study.grid.points[0]
    assert vs.ratio_array("tip_1mm", 1041.0) == pytest.approx(slow.ratios("vs", "tip_1mm"))
    assert vs.ratio_array("tip_1mm", 800.0) == pytest.approx(slow.ratios("vs", "tip_1mm"))
    assert vs.healthy_array(1041.0) == pytest.approx(slow.levels("vs"))
    at_slow = {(t.band, t.feature): t for t in thresholds(slow, "vs")}
    assert {(t.band, t.feature) for t in vs.grid.points[0].thresholds} == set(at_slow)
    assert vs.ratio_array("tip_1mm") == pytest.approx(study.ratios("vs", "tip_1mm"))


def test_grid_points_of_the_paper_rig_are_its_speeds_times_its_loads():
    rig = load_rig()
    points = grid_points(rig)
    assert len(points) == 9 and points[0] == (1041.0, 1.01) and points[-1] == (1487.0, 1.51)
    assert grid_points(rig.driven_at(1000.0, 1.0)) == points


@pytest.fixture(scope="module")
def uncertain_study(tmp_path_factory) -> Study:
    """The paper rig with two ranged values, healthy and 2 mm tip, nominal and 3 rigs drawn."""
    text = PAPER_RIG.read_text(encoding="utf-8")
    head, _ = text.split("\n[uncertainty]\n")
    text = head + ('\n[uncertainty]\n"housing.stiffness_N_m" = [1.0e8, 1.0e9]\n'
                   '"operation.load_torque_Nm" = [0.8, 2.0]\n')
    rig = tmp_path_factory.mktemp("rig") / "ranged.toml"
    rig.write_text(text, encoding="utf-8")
    return run_study(rig, ("tip_2mm",), VS, SHORT, workers=1, grid=False, uncertainty=3)


def test_the_envelope_spans_the_rigs_drawn_from_the_ranges(uncertain_study):
    e = uncertain_study.envelope
    assert e.samples == 3 and len(e.draws) == 3 and e.duration == SHORT.grid_duration
    nominal = uncertain_study.ratios("vs", "tip_2mm")
    drawn = np.array([d.ratios("vs", "tip_2mm") for d in e.draws])
    assert np.all(e.low["vs"]["tip_2mm"] == np.minimum(nominal, drawn.min(axis=0)))
    assert np.all(e.high["vs"]["tip_2mm"] == np.maximum(nominal, drawn.max(axis=0)))
    # a Latin hypercube: one draw in each third of each (log) range
    stiff = sorted(np.log10(v["housing.stiffness_N_m"]) for v in e.values)
    assert [int((s - 8.0) * 3) for s in stiff] == [0, 1, 2]
    loads = sorted(v["operation.load_torque_Nm"] for v in e.values)
    assert 0.8 <= loads[0] and loads[-1] <= 2.0
    assert {d.runs[HEALTHY].levels["vs"][1, 0] for d in e.draws} != {
        uncertain_study.levels("vs")[1, 0]}  # each drawn rig ran on its own


def test_alerts_rest_on_the_lower_envelope(uncertain_study, tmp_path):
    study = uncertain_study
    low, nominal = study.envelope.low["vs"]["tip_2mm"], study.ratios("vs", "tip_2mm")
    floor = np.maximum(1.2, study.runs[HEALTHY].extreme["vs"])
    names = ["d1", "d2", "d3", "d4", "d5", "d6", "a6"]
    th = thresholds(study, "vs")
    assert {(t.band, t.feature) for t in th} == {
        (names[i], f) for i in range(7) for j, f in enumerate(("peak", "p2p", "rms"))
        if nominal[i, j] > floor[i, j]}  # monitored where the defect shows at nominal
    for t in th:
        i, j = names.index(t.band), ("peak", "p2p", "rms").index(t.feature)
        assert t.alert_ratio == pytest.approx(max(floor[i, j], math.sqrt(low[i, j])))
        assert t.danger_ratio == pytest.approx(max(t.alert_ratio, nominal[i, j]))
    build_profile(study).save(tmp_path / "p.json")
    p = load_profile(tmp_path / "p.json")
    vs = p.channel("vs")
    assert vs.envelope.samples == 3 and p.provenance.uncertainty["samples"] == 3
    assert set(p.provenance.uncertainty["parameters"]) == {"housing.stiffness_N_m",
                                                           "operation.load_torque_Nm"}
    assert vs.envelope.low["tip_2mm"]["d2"]["peak"] == pytest.approx(low[1, 0])
    reached = {f"{t.band}.{t.feature}" for t in th
               if low[names.index(t.band), ("peak", "p2p", "rms").index(t.feature)]
               >= t.alert_ratio}
    assert set(vs.detectable["tip_2mm"]) == reached


def test_uncertainty_needs_ranges(tmp_path):
    head, _ = PAPER_RIG.read_text(encoding="utf-8").split("\n[uncertainty]\n")
    path = tmp_path / "plain.toml"
    path.write_text(head, encoding="utf-8")
    with pytest.raises(ConfigError, match=r"no \[uncertainty\] ranges") as err:
        run_study(path, ("tip_2mm",), VS, SHORT, workers=1, grid=False, uncertainty=2)
    assert err.value.file == str(path)


def test_a_channel_the_model_does_not_predict_is_armed_from_learned_baselines_only():
    study = handmade_study()
    study.channels = {"vs": ChannelSetup("ae", 10_000.0, 2)}  # AE: not predicted
    th = thresholds(study, "vs", 1.1)
    assert {(t.band, t.feature) for t in th} == {(b, f) for b in ("d1", "d2")
                                                 for f in ("peak", "p2p", "rms")}
    assert {(t.alert_ratio, t.danger_ratio) for t in th} == {(1.1, 2.0)}
    profile = build_profile(study, noise_margin=1.1).channel("vs")
    assert not profile.predicted and profile.signatures == ()
    assert profile.detectable == {"tip_1mm": (), "tip_2mm": ()}


def test_raw_signal_levels_are_kept_beside_the_bands():
    study = handmade_study()
    assert study.raw_ratios("vs", "tip_2mm") == pytest.approx([1.25, 1.25, 1.0])
    assert study.sensitivity("vs")["raw"]["ratios"]["tip_1mm"]["peak"] == pytest.approx(1.1)
