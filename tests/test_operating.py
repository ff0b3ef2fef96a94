"""The rig's operating state: bins, steadiness, and how a configuration sets it up."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.detection.operating import SPEC, Bins, OperatingState, operating_state
from monitor.dsp.speed import SpeedEstimate
from monitor.errors import ConfigError
from monitor.schema import check


def speeds(t, rpm) -> SpeedEstimate:
    return SpeedEstimate(np.asarray(t, dtype=float), np.asarray(rpm, dtype=float))


def test_bins_are_a_grid_around_the_nominal_point():
    bins = Bins(nominal_rpm=1487.0, speed_bin=0.05, nominal_load=1.26, load_bin=0.1)
    assert bins.key(1487.0, 1.26) == (0, 0)
    assert bins.key(1100.0, 1.5) == (-5, 2)
    b = bins.bin((-5, 2))
    assert (b.speed_rpm, b.load, b.label) == (pytest.approx(1115.25), pytest.approx(1.512),
                                              "1115 rpm, 1.51 N·m")
    assert Bins().bin(Bins().key(None, None)).label == "any" and not Bins().binned


def test_a_speed_on_a_bin_edge_keeps_its_bin():
    bins = Bins(nominal_rpm=1000.0, speed_bin=0.05)  # bins 50 rpm wide
    assert bins.key(1026.0, None) == (1, None)  # nearest centre: 1050
    assert bins.key(1024.0, None, current=(1, None)) == (1, None)  # held …
    assert bins.key(1012.0, None, current=(1, None)) == (0, None)  # … until well past


def test_a_steady_speed_is_steady_and_a_ramp_is_not():
    state = OperatingState(Bins(nominal_rpm=1487.0), "tacho", settle=1.0)
    t = 0.1 * np.arange(1, 31)
    rpm = np.where(t < 2.0, 1487.0, 1487.0 - 150.0 * (t - 2.0))  # ramps from 2 s on
    points = state.add_speed(speeds(t, rpm))
    # a young stream is steady from its third estimate (the rig was running already)
    assert [p.steady for p in points[:3]] == [False, False, True]
    assert all(p.steady for p in points[2:20]) and points[15].bin == "1487 rpm"
    assert not any(p.steady for p in points[23:])  # moved more than half a bin
    regime = state.regime(1.55)
    assert regime.bin is not None and regime.point.t == pytest.approx(1.5)
    assert state.regime(2.95).bin is None  # during the ramp: no bin


def test_a_stopped_rig_and_an_unknown_speed_are_never_steady():
    state = OperatingState(Bins(nominal_rpm=1487.0), "mesh", settle=0.5, min_speed=0.3)
    points = state.add_speed(speeds(0.1 * np.arange(1, 21), [300.0] * 10 + [np.nan] * 10))
    assert not any(p.steady for p in points)
    assert points[5].speed_rpm == 300.0 and points[-1].speed_rpm is None
    assert points[-1].speed_source == "none"


def test_a_rig_without_speed_or_load_is_one_steady_bin():
    state = OperatingState(Bins(), "none")
    regime = state.regime(12.0)
    assert state.fixed and regime.bin.label == "any" and regime.point.steady
    assert regime.point.bin == ""  # not binned: no label to show


def test_a_load_channel_bins_the_load_and_paces_the_points_without_a_speed():
    state = OperatingState(Bins(nominal_load=10.0, load_bin=0.1), "none", settle=0.5,
                           measured_load=True)
    points = [state.add_load(0.1 * i, 10.0 if i < 20 else 12.0)[0] for i in range(1, 40)]
    assert points[10].steady and points[10].bin == "10 N·m"
    assert not points[20].steady  # a load step of two bins
    assert points[-1].steady and points[-1].bin == "12 N·m" and points[-1].load == 12.0


def table(**kw) -> dict:
    return check(kw, SPEC, "rig.toml", "operating")


def test_the_speed_source_follows_what_the_rig_has():
    known = {"teeth": 30, "nominal_rpm": 1487.0, "nominal_load": None}
    assert operating_state(table(), **known, speed_kind="vs").speed_source == "mesh"
    assert operating_state(table(), **known, speed_kind="tacho").speed_source == "tacho"
    none = operating_state(table(), teeth=None, nominal_rpm=None, nominal_load=None,
                           speed_kind="vs")
    assert none.speed_source == "none" and none.fixed
    # the nominal speed but no teeth: the spectrum's lines give the speed, and the load is
    # the bands' common factor
    lines = operating_state(table(), teeth=None, nominal_rpm=1776.0, nominal_load=None,
                            speed_kind="vs")
    assert lines.speed_source == "spectrum" and lines.bins.nominal_rpm == 1776.0
    assert lines.common_bound > 0 and not lines.fixed
    # and without it, asked for: ratios to the first seconds' speed, wherever in the
    # search range the rig started
    ratio = operating_state(table(speed="spectrum"), teeth=None, nominal_rpm=None,
                            nominal_load=None, speed_kind="vs")
    assert ratio.bins.relative_speed and ratio.bins.bin((-5, None)).label == "×0.75 speed"
    assert ratio.search == pytest.approx((0.6 / 1.15, 1.15 / 0.6))
    assert ratio.bins.to_dict()["speed"] == "relative"
    point = ratio.add_speed(SpeedEstimate(np.array([1.0, 1.1, 1.2]), np.full(3, 0.75)))[-1]
    assert point.speed_rpm is None and point.bin == "×0.75 speed"  # no rpm to tell
    const = operating_state(table(load=1.5, nominal_load=1.26), **known, speed_kind="vs")
    assert const.constant_load == 1.5 and const.bins.nominal_load == 1.26


@pytest.mark.parametrize(("kw", "known", "kind", "key", "message"), [
    ({"speed": "mesh"}, {"teeth": None}, "vs", "operating.teeth", "tooth count"),
    ({"speed": "tacho"}, {"nominal_rpm": None}, "tacho", "operating.nominal_rpm", "nominal"),
    ({"speed": "tacho"}, {}, "vs", "operating.speed_channel", "tachometer channel"),
    ({"speed": "mesh"}, {}, "tacho", "operating.speed_channel", "vibration channel"),
    ({"speed": "mesh"}, {}, None, "operating.speed_channel", "needs a speed channel"),
    ({"load_channel": "torque"}, {}, "vs", "operating.nominal_load", "nominal load"),
    ({"search": [0.5, 1.2]}, {}, "vs", "operating.search", "0 < lo < hi < 2 lo"),
    ({"speed": "spectrum"}, {}, "tacho", "operating.speed_channel", "vibration channel"),
    ({"speed": "spectrum", "search": [1.05, 1.5]}, {}, "vs", "operating.search", "hold 1"),
])
def test_a_setup_that_cannot_work_is_refused_with_its_key(kw, known, kind, key, message):
    known = {"teeth": 30, "nominal_rpm": 1487.0, "nominal_load": None, **known}
    with pytest.raises(ConfigError, match=message) as err:
        operating_state(table(**kw), **known, speed_kind=kind, file="rig.toml")
    assert (err.value.file, err.value.key) == ("rig.toml", key)


def test_a_load_estimated_from_the_mesh_level_is_binned_as_a_ratio():
    """Log bins 10 % apart, anchored on the first level met: a level 21 % up is two bins up,
    whatever the signal's scale."""
    bins = Bins(nominal_rpm=1487.0, load_bin=0.1, load_units="mesh level", load_scale="log")
    assert bins.floating and bins.key(1487.0, 0.3) == (0, None)  # no anchor yet: no load bin
    bins.anchor(0.3)
    bins.anchor(5.0)  # anchored once
    assert bins.key(1487.0, 0.3) == (0, 0) and bins.key(1487.0, 0.3 * 1.21) == (0, 2)
    assert bins.key(1487.0, 0.3 / 1.1) == (0, -1)
    assert bins.bin((0, 2)).label == "1487 rpm, mesh level 0.363"
    assert bins.to_dict()["load_scale"] == "log" and bins.to_dict()["nominal_load"] == 0.3


def test_the_mesh_tracker_s_level_is_the_load_where_nothing_measures_it():
    state = operating_state(table(), teeth=30, nominal_rpm=1487.0, nominal_load=None,
                            speed_kind="vs")
    assert state.estimated_load and state.bins.load_units == "mesh level"
    t = 0.1 * np.arange(1, 81)
    rng = np.random.default_rng(0)
    # a real mesh line's level scatters by 10 %; a load step at 4 s lifts it a bin, 15 %
    level = np.where(t < 4.0, 0.2, 0.23) * np.exp(0.1 * rng.standard_normal(t.size))
    points = state.add_speed(SpeedEstimate(t, np.full(t.size, 1487.0), level))
    # the grid is anchored on the first level, then on the median of the first 1.5 s
    assert state.bins.nominal_load == pytest.approx(np.median(level[:16]))
    before, after = points[5:38], points[60:]
    assert all(p.steady and p.bin == before[0].bin for p in before)  # the scatter: one bin
    assert not all(p.steady for p in points[38:60])  # the step: the bin changes
    assert all(p.steady and p.bin == after[0].bin for p in after)
    assert after[0].bin != before[0].bin and after[0].load_units == "mesh level"
    assert after[-1].load == pytest.approx(0.23, rel=0.1)  # the median of the last 2 s


def test_a_load_given_or_no_known_mesh_leaves_the_load_unestimated():
    known = {"teeth": 30, "nominal_rpm": 1487.0, "nominal_load": 1.26}
    assert not operating_state(table(load=1.26), **known, speed_kind="vs").estimated_load
    assert not operating_state(table(load_estimate="none"), **known,
                               speed_kind="vs").estimated_load
    # a tachometer's speed and the teeth put the mesh line where its level is read
    assert operating_state(table(), **known, speed_kind="tacho").estimated_load
    no_teeth = {**known, "teeth": None}
    assert not operating_state(table(), **no_teeth, speed_kind="tacho").estimated_load
    with pytest.raises(ConfigError, match="or a tachometer and teeth") as e:
        operating_state(table(load_estimate="mesh"), **no_teeth, speed_kind="tacho")
    assert e.value.key == "operating.load_estimate"
    with pytest.raises(ConfigError, match="goes without them"):
        operating_state(table(load_estimate="mesh", load_channel="torque"), **known,
                        speed_kind="vs")


def test_without_a_known_mesh_the_bands_common_factor_stands_for_the_load():
    """No load channel, no mesh line to read: nothing is binned by load, and each vibration
    window is judged over its bands' common factor as far as a 15 % load change goes."""
    state = operating_state(table(), teeth=None, nominal_rpm=None, nominal_load=None,
                            speed_kind="vs")
    assert not state.estimated_load and state.bins.load_units != "mesh level"
    assert state.common_bound == pytest.approx(math.log(1.15))
    wide = operating_state(table(load_estimate="common", load_estimate_bin=0.3), teeth=30,
                           nominal_rpm=1487.0, nominal_load=None, speed_kind="vs")
    assert not wide.estimated_load and wide.common_bound == pytest.approx(math.log(1.3))
    # a load measured or given is the load: nothing is taken out
    known = {"teeth": 30, "nominal_rpm": 1487.0, "nominal_load": 1.26}
    assert operating_state(table(load=1.26), **known, speed_kind="vs").common_bound == 0.0
    assert operating_state(table(load_estimate="none"), **known,
                           speed_kind="vs").common_bound == 0.0
    with pytest.raises(ConfigError, match="'common' goes without them"):
        operating_state(table(load_estimate="common", load_channel="torque"), **known,
                        speed_kind="vs")
