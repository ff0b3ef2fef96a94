"""The thresholds profile: schema round trip, validation errors, thresholds and classifier."""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import numpy as np
import pytest

from monitor.detection.channel_profile import (
    SIGNATURE_ERROR,
    ChannelProfile,
    OperatingGrid,
    OperatingPoint,
    RatioEnvelope,
    Sensitivity,
    Signature,
    Threshold,
)
from monitor.detection.profile import (
    SCHEMA,
    Operation,
    Profile,
    ProfileError,
    Provenance,
    builtin_profile,
    from_dict,
    load_profile,
)
from monitor.dsp.bands import band_names
from monitor.errors import ConfigError
from monitor.events import FEATURES

LEVELS = 2
NAMES = band_names(LEVELS)  # d1, d2, a2
CASES = ("tip_1mm", "tip_2mm")


def small_profile() -> Profile:
    """A two-level VS profile with two tip-removal cases, written out by hand."""
    healthy = {b: {"peak": 3.0, "p2p": 6.0, "rms": 1.0} for b in NAMES}
    ratios = {
        "tip_1mm": {b: {"peak": 1.2, "p2p": 1.1, "rms": 1.0} for b in NAMES},
        "tip_2mm": {b: {"peak": 1.5, "p2p": 1.4, "rms": 1.05} for b in NAMES},
    }
    keys = ("d1.peak", "d2.peak")
    vs = ChannelProfile(
        name="vs", kind="vs", fs=10_000.0, levels=LEVELS, units="m/s^2", features=FEATURES,
        healthy=healthy, ratios=ratios,
        thresholds=(Threshold("d1", "peak", 1.2, 1.5, 3.6, 4.5),
                    Threshold("d2", "p2p", 1.1, 1.4, 6.6, 8.4)),
        ranking=(Sensitivity("d1", "peak", 0.4), Sensitivity("d2", "p2p", 0.3)),
        signature_keys=keys,
        signatures=(Signature("tip_1mm", "tip_removal", 1e-3, "m", (math.log(1.2), math.log(1.2))),
                    Signature("tip_2mm", "tip_removal", 2e-3, "m", (math.log(1.5), math.log(1.5)))),
        signature_error=0.1,  # a model good to 10 % tells the two sizes apart
    )
    prov = Provenance(rig="paper_rig", rig_sha256="0" * 64, package_version="0.1.0", seed=0,
                      date="2026-01-01T00:00:00Z", duration=2.0, transient=0.5, dt=1e-6,
                      aggregate="median", noise_margin=1.1,
                      dynamic_range_db=40.0)
    return Profile(prov, "db5", "reconstructed", 0.2, 0.1, CASES, {"vs": vs})


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "profile.json"
    small_profile().save(path)
    return path


def write(tmp_path, d) -> str:
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(d))
    return str(path)


def test_round_trip_gives_the_same_profile(saved):
    loaded = load_profile(saved)
    assert loaded == small_profile()
    assert json.loads(saved.read_text())["schema"] == SCHEMA


def test_arrays_are_in_band_and_feature_order():
    vs = small_profile().channel("vs")
    assert vs.healthy_array().shape == (3, 3)
    assert vs.ratio_array("tip_2mm")[0].tolist() == [1.5, 1.4, 1.05]
    alert = vs.threshold_array("alert_ratio")
    assert alert[0, 0] == 1.2 and alert[1, 1] == 1.1
    assert np.isnan(alert[2]).all()  # a2 is not monitored
    assert [b.name for b in vs.bands] == list(NAMES)
    assert vs.bands[0].f_lo == 2500.0


def test_classifier_picks_the_nearest_signature():
    vs = small_profile().channel("vs")
    d = vs.classify({"d1.peak": 1.45, "d2.peak": 1.6})
    assert (d.case, d.type, d.size) == ("tip_2mm", "tip_removal", 2e-3)
    assert d.distance == pytest.approx(math.hypot(math.log(1.45 / 1.5), math.log(1.6 / 1.5)))
    grid = np.ones((3, 3))
    grid[0, 0] = grid[1, 0] = 1.18
    assert vs.classify(grid).case == "tip_1mm"
    assert set(d.to_dict()) == {"case", "type", "size", "distance", "confidence"}
    assert d.confidence > 0.99
    with pytest.raises(KeyError, match="d2.peak"):
        vs.classify({"d1.peak": 1.2})


def test_the_classifier_says_unknown_when_the_nearest_is_not_clearly_nearer():
    vs = small_profile().channel("vs")
    # halfway (in log) between the two sizes: equally likely
    mid = math.sqrt(1.2 * 1.5)
    d = vs.classify({"d1.peak": mid, "d2.peak": mid})
    assert (d.case, d.type, d.size) == ("unknown", "tip_removal", 0.0)
    assert d.confidence == pytest.approx(0.5)
    # the same observation with a model ten times as exact names the nearer one
    sharp = dataclasses.replace(vs, signature_error=0.01)
    assert sharp.classify({"d1.peak": mid * 1.01, "d2.peak": mid * 1.01}).case == "tip_2mm"
    # odds of 3 to 1 against the next are the edge: a shade nearer is still unknown
    loose = dataclasses.replace(vs, signature_error=0.5)
    assert loose.classify({"d1.peak": 1.5, "d2.peak": 1.5}).case == "unknown"
    # signatures of different types about as near: neither type is named
    crack = Signature("crack", "crack", 1e-3, "m", (math.log(1.5), math.log(1.2)))
    mixed = dataclasses.replace(vs, signatures=(*vs.signatures, crack))
    d = mixed.classify({"d1.peak": 1.5, "d2.peak": 1.35})
    assert (d.case, d.type) == ("unknown", "unknown") and d.confidence < 0.75


def test_a_feature_that_scatters_by_itself_decides_little():
    vs = small_profile().channel("vs")
    crack = Signature("crack", "crack", 1e-3, "m", (math.log(1.5), math.log(1.2)))
    mixed = dataclasses.replace(vs, signature_error=0.1, signatures=(*vs.signatures, crack))
    seen = {"d1.peak": 1.5, "d2.peak": 1.5}  # d1 as both, d2 as the 2 mm tip
    assert mixed.classify(seen).case == "tip_2mm"
    # d2 strays by ×e^0.5 in one healthy window: the guess can no longer rest on it
    scatter = np.zeros((vs.levels + 1, len(vs.features)))
    scatter[[b.name for b in vs.bands].index("d2"), vs.features.index("peak")] = 0.5
    assert mixed.classify(seen, scatter=scatter).case == "unknown"


def test_optional_keys_round_trip_and_old_files_load_without_them(tmp_path):
    vs = dataclasses.replace(
        small_profile().channel("vs"), predicted=False, detectable={"tip_2mm": ("d1.peak",)},
        envelope=RatioEnvelope(8, *({c: {b: {"peak": r, "p2p": r, "rms": 1.0} for b in NAMES}
                                     for c in CASES} for r in (1.05, 1.9))))
    p = dataclasses.replace(small_profile(), channels={"vs": vs})
    p.save(tmp_path / "p.json")
    back = load_profile(tmp_path / "p.json").channel("vs")
    assert back == vs and back.envelope.low["tip_1mm"]["d2"]["peak"] == 1.05
    d = small_profile().to_dict()
    for key in ("predicted", "envelope", "detectable", "signature_error"):
        d["channels"]["vs"].pop(key, None)
    old = from_dict(d).channel("vs")
    assert old.predicted and old.envelope is None and old.detectable == {}
    assert old.signature_error == SIGNATURE_ERROR
    d["channels"]["vs"]["detectable"] = {"tip_1mm": ["d9.peak"]}
    with pytest.raises(ProfileError) as exc:
        from_dict(d, "p.json")
    assert exc.value.key == "channels.vs.detectable.tip_1mm[0]"
    d["channels"]["vs"]["detectable"] = {}
    d["provenance"]["uncertainty"] = {"samples": 4, "duration": 1.0,
                                      "parameters": {"housing.mass_kg": [3.0, float("inf")]}}
    with pytest.raises(ProfileError) as exc:
        from_dict(d, "p.json")
    assert exc.value.key == "provenance.uncertainty.parameters.housing.mass_kg"


def test_wrong_schema_version_is_refused(tmp_path, saved):
    d = json.loads(saved.read_text())
    d["schema"] = "gearwatch.thresholds/0"
    with pytest.raises(ProfileError, match="key 'schema'.*gearwatch.thresholds/2") as exc:
        load_profile(write(tmp_path, d))
    assert isinstance(exc.value, ConfigError)
    assert exc.value.file.endswith("edited.json")


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d["provenance"].pop("seed"), "provenance.seed"),
        (lambda d: d.update(colour="red"), "colour"),
        (lambda d: d.update(band_signal="wavelets"), "band_signal"),
        (lambda d: d["channels"]["vs"].update(fs=-1), "channels.vs.fs"),
        (lambda d: d["channels"]["vs"]["bands"][1].update(f_lo=1000.0),
         "channels.vs.bands[1].f_lo"),
        (lambda d: d["channels"]["vs"]["healthy"]["d2"].pop("rms"), "channels.vs.healthy.d2.rms"),
        (lambda d: d["channels"]["vs"]["ratios"].pop("tip_2mm"), "channels.vs.ratios.tip_2mm"),
        (lambda d: d["channels"]["vs"]["thresholds"][0].update(danger_ratio=1.1),
         "channels.vs.thresholds[0].danger_ratio"),
        (lambda d: d["channels"]["vs"]["thresholds"][1].update(band="d7"),
         "channels.vs.thresholds[1].band"),
        (lambda d: d["channels"]["vs"]["signatures"][0]["vector"].append(0.1),
         "channels.vs.signatures[0].vector"),
        (lambda d: d["channels"]["vs"]["signature_keys"].append("d1.kurtosis"),
         "channels.vs.signature_keys[2]"),
    ],
)
def test_a_bad_value_names_its_key(tmp_path, saved, edit, key):
    d = copy.deepcopy(json.loads(saved.read_text()))
    edit(d)
    with pytest.raises(ProfileError) as exc:
        load_profile(write(tmp_path, d))
    assert exc.value.key == key
    assert f"key '{key}'" in str(exc.value)


def test_unreadable_files_are_profile_errors(tmp_path):
    with pytest.raises(ProfileError, match="file not found"):
        load_profile(tmp_path / "absent.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema": ')
    with pytest.raises(ProfileError, match="not valid JSON at line 1"):
        load_profile(bad)


def test_save_into_a_missing_folder_is_a_profile_error(tmp_path):
    with pytest.raises(ProfileError, match="cannot write") as exc:
        small_profile().save(tmp_path / "no" / "such" / "folder.json")
    assert exc.value.file.endswith("folder.json")


def test_save_refuses_an_invalid_profile(tmp_path):
    p = small_profile()
    broken = Profile(p.provenance, p.wavelet, p.band_signal, window=0.1, hop=0.2,
                     cases=p.cases, channels=p.channels)
    with pytest.raises(ProfileError, match="hop"):
        broken.save(tmp_path / "x.json")
    assert not (tmp_path / "x.json").exists()


def test_unknown_channel_is_a_profile_error():
    with pytest.raises(ProfileError, match="no channel 'ae'"):
        small_profile().channel("ae")


def test_from_dict_validates_without_a_file():
    d = small_profile().to_dict()
    assert from_dict(d) == small_profile()
    d["window"] = 0
    with pytest.raises(ProfileError, match=r"^key 'window': expected a number > 0"):
        from_dict(d)


def test_builtin_profile_loads_and_covers_the_paper_channels():
    p = builtin_profile()
    vs, ae = p.channel("vs"), p.channel("ae")
    assert (vs.fs, vs.levels, ae.fs, ae.levels) == (10_000.0, 6, 100_000.0, 9)
    assert set(p.cases) == {"tip_1mm", "tip_2mm", "crack", "pitting"}
    assert p.band_signal == "reconstructed" and p.wavelet == "db5"
    monitored = {(t.band, t.feature) for t in vs.thresholds}
    assert {("d1", "peak"), ("d2", "peak"), ("d1", "p2p"), ("d2", "p2p")} <= monitored
    assert vs.classify(vs.ratio_array("tip_2mm")).case == "tip_2mm"
    assert from_dict(p.to_dict()) == p


def test_uniform_profile_round_trips_and_arms_learned_thresholds(tmp_path):
    import numpy as np

    from monitor.detection.profile import load_profile, uniform_profile
    from monitor.detection.thresholds import build_thresholds

    levels = np.arange(1.0, 22.0).reshape(7, 3)
    p = uniform_profile({"vs": ("vs", 25_600.0, 6, levels)}, seconds=5.0, alert_ratio=1.5,
                        danger_ratio=2.5, band_signal="coefficients", window=0.2, hop=0.1)
    p.save(tmp_path / "p.json")
    ch = load_profile(tmp_path / "p.json").channel("vs")
    assert np.allclose(ch.threshold_array("alert"), 1.5 * levels)
    assert ch.signatures == () and ch.classify(np.ones((7, 3))) is None
    th = build_thresholds(p, "vs", fs=25_600.0, levels=6, mode="coefficients", window=0.2,
                          hop=0.1)
    # armed: the alarm features (peak, p2p by default)
    assert th.source == "model" and np.allclose(th.danger[:, :2], 2.5 * levels[:, :2])
    assert np.isnan(th.danger[:, 2]).all()


def test_a_schema_1_profile_reads_as_before(tiny_profile_dict):
    assert tiny_profile_dict["schema"] == "gearwatch.thresholds/1"
    p = from_dict(tiny_profile_dict)
    assert p.operation is None and p.channel("vs").grid is None
    assert p.to_dict()["schema"] == SCHEMA == "gearwatch.thresholds/2"
    assert from_dict(p.to_dict()) == p


SPEEDS, LOADS = (1000.0, 1500.0), (1.0, 2.0)


def _point(speed: float, load: float) -> OperatingPoint:
    """Ratios linear in speed and load (so bilinear interpolation is exact); d1 peak
    monitored everywhere, its alert rising with speed; d2 p2p monitored at 1500 rpm only."""
    r1 = 1.0 + 0.0004 * speed + 0.1 * load
    healthy = {b: {"peak": 3.0 * speed / 1000, "p2p": 6.0, "rms": 1.0} for b in NAMES}
    ratios = {"tip_1mm": {b: {"peak": r1, "p2p": 1.1, "rms": 1.0} for b in NAMES},
              "tip_2mm": {b: {"peak": r1 + 0.5, "p2p": 1.5, "rms": 1.0} for b in NAMES}}
    alert = 1.2 + 0.0004 * (speed - 1000)
    th = [Threshold("d1", "peak", alert, 2 * alert, alert * 3.0 * speed / 1000,
                    2 * alert * 3.0 * speed / 1000)]
    if speed == 1500.0:
        th.append(Threshold("d2", "p2p", 1.05, 1.3, 6.3, 7.8))
    return OperatingPoint(speed, load, healthy, ratios, tuple(th))


def grid_profile(speeds=SPEEDS, loads=LOADS) -> Profile:
    """`small_profile` with its nominal point (1500 rpm, 1.5 N·m) and a grid around it."""
    p = small_profile()
    nominal = Operation(30, 40, 1500.0, 1.5)
    points = tuple(_point(s, t) for s in speeds or (nominal.speed_rpm,)
                   for t in loads or (nominal.load_torque,))
    vs = dataclasses.replace(p.channel("vs"), grid=OperatingGrid(
        speeds, loads, points, (nominal.speed_rpm, nominal.load_torque)))
    return dataclasses.replace(p, channels={"vs": vs}, operation=nominal)


def test_operation_and_grid_round_trip(tmp_path):
    p = grid_profile()
    p.save(tmp_path / "grid.json")
    assert load_profile(tmp_path / "grid.json") == p
    assert p.operation.mesh_frequency() == 750.0 and p.operation.mesh_frequency(1000) == 500.0
    with pytest.raises(ProfileError, match="not the profile's operation") as exc:
        dataclasses.replace(p, operation=Operation(30, 40, 1400.0, 1.5))
    assert exc.value.key == "channels.vs.grid"


def test_arrays_interpolate_bilinearly_over_the_grid_and_clamp_at_its_edges():
    vs = grid_profile().channel("vs")
    ratio = lambda *at: vs.ratio_array("tip_1mm", *at)[0, 0]  # noqa: E731
    assert ratio(1250.0, 1.5) == pytest.approx(1.0 + 0.5 + 0.15)
    assert ratio(1100.0, 1.2) == pytest.approx(1.0 + 0.44 + 0.12)
    assert ratio(2000.0, 3.0) == pytest.approx(ratio(1500.0, 2.0))  # clamped
    assert ratio(500.0, None) == pytest.approx(1.0 + 0.4 + 0.15)  # load: the nominal 1.5
    assert vs.ratio_array("tip_1mm")[0, 0] == 1.2  # no operating point: the nominal tables
    assert vs.healthy_array(1250.0, 1.0)[0, 0] == pytest.approx(3.75)
    assert vs.threshold_array("alert_ratio", 1250.0, 1.0)[0, 0] == pytest.approx(1.3)
    assert vs.threshold_array("danger", 1500.0, 1.0)[0, 0] == pytest.approx(2 * 1.4 * 4.5)
    d2_p2p = lambda s: vs.threshold_array("alert_ratio", s, 1.0)[1, 1]  # noqa: E731
    assert d2_p2p(1500.0) == 1.05
    assert math.isnan(d2_p2p(1400.0))  # a point it comes from does not monitor it
    assert math.isnan(vs.threshold_array("alert_ratio", 1250.0, 1.0)[2, 0])


def test_a_grid_of_one_axis_interpolates_linearly_along_it():
    vs = grid_profile(loads=()).channel("vs")
    assert len(vs.grid.points) == 2
    assert vs.ratio_array("tip_1mm", 1250.0, 99.0)[0, 0] == pytest.approx(1.0 + 0.5 + 0.15)
    by_load = grid_profile(speeds=(), loads=LOADS).channel("vs")
    assert by_load.ratio_array("tip_1mm", 900.0, 1.25)[0, 0] == pytest.approx(1.725)


def test_classifier_uses_the_signatures_of_the_operating_point():
    vs = grid_profile().channel("vs")
    for case in ("tip_1mm", "tip_2mm"):
        for at in ((1000.0, 1.0), (1250.0, 1.7), (1500.0, 2.0)):
            d = vs.classify(vs.ratio_array(case, *at), *at)
            assert d.case == case and d.distance == pytest.approx(0.0, abs=1e-12)
    # 1.62 in d1 is the 1 mm tip removal at 1000 rpm but nearer the 2 mm one nominally
    observed = {"d1.peak": 1.62, "d2.peak": 1.62}
    assert vs.classify(observed).case == "tip_2mm"
    assert vs.classify({"d1.peak": 1.62}, 1000.0, 1.5).case == "tip_1mm"
    # at 1500 rpm d2 p2p is monitored there too, so the observation must cover it
    with pytest.raises(KeyError, match="d2.p2p"):
        vs.classify({"d1.peak": 1.62}, 1500.0, 1.5)
    with pytest.raises(ValueError, match="finite"):
        vs.ratio_array("tip_1mm", math.nan, 1.0)


def _edited_grid(edit) -> dict:
    d = grid_profile().to_dict()
    edit(d)
    return d


@pytest.mark.parametrize(("edit", "key"), [
    (lambda d: d.pop("operation"), "channels.vs.grid"),
    (lambda d: d["operation"].update(z1=0), "operation.z1"),
    (lambda d: d["channels"]["vs"]["grid"]["points"].pop(), "channels.vs.grid.points"),
    (lambda d: d["channels"]["vs"]["grid"].update(speed_rpm=[1500.0, 1000.0]),
     "channels.vs.grid.speed_rpm[1]"),
    (lambda d: d["channels"]["vs"]["grid"].update(speed_rpm=[], load_torque_Nm=[]),
     "channels.vs.grid.speed_rpm"),
    (lambda d: d["channels"]["vs"]["grid"]["points"][1].update(load_torque_Nm=1.5),
     "channels.vs.grid.points[1].load_torque_Nm"),
    (lambda d: d["channels"]["vs"]["grid"]["points"][2]["ratios"].pop("tip_2mm"),
     "channels.vs.grid.points[2].ratios.tip_2mm"),
    (lambda d: d["channels"]["vs"]["grid"]["points"][3]["thresholds"][0].update(band="d9"),
     "channels.vs.grid.points[3].thresholds[0].band"),
    (lambda d: d.update(schema="gearwatch.thresholds/1"), "operation"),
])
def test_a_bad_grid_names_its_key(edit, key):
    with pytest.raises(ProfileError) as exc:
        from_dict(_edited_grid(edit), "grid.json")
    assert exc.value.key == key and exc.value.file == "grid.json"


def test_builtin_profile_holds_the_paper_rigs_operating_grid():
    p = builtin_profile()
    assert (p.operation.z1, p.operation.z2, p.operation.speed_rpm) == (30, 30, 1487.0)
    assert p.operation.mesh_frequency() == pytest.approx(743.5)
    for name in ("vs", "ae"):
        ch = p.channel(name)
        assert ch.grid.speed_rpm == (1041.0, 1264.0, 1487.0)
        assert ch.grid.load_torque == (1.01, 1.26, 1.51)
    vs, ae = p.channel("vs"), p.channel("ae")
    for pt in vs.grid.points:
        at = (pt.speed_rpm, pt.load_torque)
        for case in p.cases:
            # its own ratios: that case, or (sizes of one type within the model's error of
            # each other) its type with the size unknown
            d = vs.classify(vs.ratio_array(case, *at), *at)
            assert d.case in (case, "unknown") and d.distance == pytest.approx(0.0, abs=1e-9)
            if d.case == "unknown":
                assert d.type in (vs.signatures[p.cases.index(case)].type, "unknown")
    # the model does not predict AE: learned baselines only, no defect named
    assert vs.predicted and not ae.predicted and ae.signatures == ()
    assert ae.classify(ae.ratio_array("tip_2mm")) is None
