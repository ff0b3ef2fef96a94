"""The simulated rig: the offline model as a source, with schedule, noise and digitiser."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from drivers import open_source
from drivers.base import G, SourceConfigError
from drivers.simulated import SimulatedSource

# Short runs: the model integrates at 1 µs, so every simulated second costs wall time.
SHORT = dict(duration=0.05, block=0.01, transient=0.0)


def _run(**options) -> dict[str, np.ndarray]:
    """Every channel of a run, concatenated."""
    with SimulatedSource(**{**SHORT, **options}) as src:
        blocks = list(src)
    return {c.name: np.concatenate([b.samples for b in blocks if b.channel == c.name])
            for c in src.channels}


@pytest.fixture(scope="module")
def healthy() -> dict[str, np.ndarray]:
    return _run(duration=0.08, seed=3)


def test_blocks_stream_both_channels():
    with SimulatedSource(**SHORT) as src:
        blocks = list(src)
        vs, ae = src.channels
    assert (vs.name, vs.units, vs.fs, vs.sensitivity) == ("vs", "m/s^2", 10_000.0, 0.1 / G)
    assert (ae.name, ae.units, ae.fs, ae.sensitivity) == ("ae", "V", 100_000.0, None)
    assert [(b.channel, b.seq) for b in blocks[:4]] == [("vs", 0), ("ae", 0), ("vs", 1),
                                                        ("ae", 1)]
    for b in blocks:
        assert b.samples.size == round(0.01 * b.fs) and b.samples.dtype == np.float64
        assert b.t0 == pytest.approx(b.seq * 0.01) and b.new_segment == (b.seq == 0)
        assert b.n_nonfinite == 0 and np.any(b.samples != 0.0)
    assert len(blocks) == 2 * 5  # duration / block, for each channel


def test_iterating_again_continues_the_stream():
    with SimulatedSource(channels=("vs",), **SHORT) as src:
        first = []
        for block in src:
            first.append(block)
            if len(first) == 2:
                break
        rest = list(src)
    assert [b.seq for b in first + rest] == [0, 1, 2, 3, 4]
    assert rest[0].t0 == pytest.approx(first[-1].t_end) and not rest[0].new_segment


def test_schedule_as_tables_from_a_config_file(healthy):
    switched = _run(duration=0.08, seed=3, schedule=[{"at": 0.0, "case": "healthy"},
                                                     {"at": 0.02, "case": "tip_2mm"}])
    assert np.array_equal(switched["vs"][:200], healthy["vs"][:200])
    assert not np.allclose(switched["vs"][200:], healthy["vs"][200:])


def test_same_seed_same_stream_other_seed_other_noise():
    noisy = {"vs": {"noise": 0.05}}
    a = _run(channels=noisy, seed=7)
    b = _run(channels=noisy, seed=7)
    c = _run(channels=noisy, seed=8)
    assert np.array_equal(a["vs"], b["vs"])
    assert not np.array_equal(a["vs"], c["vs"])


def test_schedule_switches_at_its_time(healthy):
    # The 2 mm tip removal starts at 20 ms; one shaft turn (40 ms) later the defective tooth
    # has meshed, so the signals must part then and not before.
    switched = _run(duration=0.08, seed=3, schedule=[(0.0, "healthy"), (0.02, "tip_2mm")])
    for name, fs in (("vs", 10_000), ("ae", 100_000)):
        before = round(0.02 * fs)
        assert np.array_equal(switched[name][:before], healthy[name][:before])
        assert not np.allclose(switched[name][before:], healthy[name][before:])


def test_digitiser_clips_and_quantises(healthy):
    ideal = healthy["vs"]
    rng, bits = 0.5 * np.abs(ideal).max(), 10  # the paper's 10-bit digitiser, overdriven
    # the same channels as `healthy`: the model's own randomness is shared by its channels
    got = _run(duration=0.08, seed=3,
               channels={"vs": {"input_range": rng, "adc_bits": bits}, "ae": {}})
    lsb = 2 * rng / 2**bits
    codes = np.round(got["vs"] / lsb)
    assert np.allclose(got["vs"], codes * lsb, rtol=0, atol=1e-12)  # every sample on a step
    assert codes.min() == -(2 ** (bits - 1)) and codes.max() == 2 ** (bits - 1) - 1  # clipped
    assert np.array_equal(codes, np.clip(np.floor(ideal / lsb + 0.5), -512, 511))
    with SimulatedSource(channels={"vs": {"input_range": rng, "adc_bits": bits}}) as src:
        assert src.channels[0].lsb == pytest.approx(lsb)


def test_clip_without_quantising(healthy):
    rng = 0.25 * np.abs(healthy["ae"]).max()
    got = _run(duration=0.08, seed=3, channels={"vs": {}, "ae": {"input_range": rng}})["ae"]
    assert np.array_equal(got, np.clip(healthy["ae"], -rng, rng))


def test_memory_does_not_grow_with_run_length():
    src = SimulatedSource(channels=("vs",), duration=None, block=0.002, transient=0.0)
    with src:
        it = iter(src)
        for _ in range(5):
            next(it)  # warm up: compiled code, first allocations
        tracemalloc.start()
        try:
            for _ in range(10):
                next(it)
            early = tracemalloc.get_traced_memory()[0]
            for _ in range(40):
                next(it)
            late = tracemalloc.get_traced_memory()[0]
        finally:
            tracemalloc.stop()
    assert late - early < 64 * 1024, f"grew by {late - early} bytes over 40 blocks"


def test_realtime_pacing_is_not_faster_than_real_time():
    arrivals = []
    t_start = time.monotonic()
    with SimulatedSource(channels=("vs",), realtime=True, duration=0.1, block=0.02,
                         transient=0.0) as src:
        for block in src:
            arrivals.append((time.monotonic() - t_start, block.t_end))
    assert len(arrivals) == 5
    for arrived, t_end in arrivals:
        assert arrived >= t_end - 1e-3


def test_registry_and_rig_file():
    from offline_model.rig import PAPER_RIG

    src = open_source("simulated", rig=str(PAPER_RIG), channels=("vs",), **SHORT)
    try:
        assert src.rig.pair.teeth == (30, 30)
        assert sum(b.samples.size for b in src) == 500
    finally:
        src.close()


def rpm_from_tacho(tacho: np.ndarray, fs: float, pulses: int = 1) -> np.ndarray:
    """Shaft speed between successive rising edges of a tacho, rpm."""
    edges = np.flatnonzero((tacho[1:] > 2.5) & (tacho[:-1] <= 2.5)) + 1
    return 60.0 * fs / (pulses * np.diff(edges))


def test_tacho_and_torque_channels_describe_themselves():
    src = SimulatedSource(channels={"vs": {}, "tacho": {"pulses_per_rev": 2}, "torque": {}})
    vs, tacho, torque = src.channels
    assert (tacho.kind, tacho.units, tacho.fs, tacho.pulses_per_rev) == ("tacho", "V", 10_000.0,
                                                                         2)
    assert (torque.kind, torque.units, torque.pulses_per_rev) == ("load", "N.m", None)
    assert vs.pulses_per_rev is None


def test_operation_schedule_moves_speed_and_load_as_tacho_and_torque_show():
    # a ramp from 1487 to 1200 rpm over 0.2 s from 0.1 s, a load step at 0.5 s
    got = _run(duration=0.8, block=0.05, transient=0.2,
               channels={"tacho": {"pulses_per_rev": 4}, "torque": {}},
               operation=[{"at": 0, "speed_rpm": 1487, "load_torque_Nm": 1.0},
                          {"at": 0.1, "speed_rpm": 1200, "ramp": 0.2},
                          {"at": 0.5, "load_torque_Nm": 1.5}])
    rpm = rpm_from_tacho(got["tacho"], 10_000.0, pulses=4)
    edges = np.cumsum(10_000.0 * 60.0 / (4 * rpm))  # samples, roughly where each speed is
    assert rpm[edges < 900].mean() == pytest.approx(1487.0, rel=5e-3)
    assert rpm[edges > 4000].mean() == pytest.approx(1200.0, rel=5e-3)
    torque = got["torque"]
    assert torque[4000:4900].mean() == pytest.approx(1.0, rel=0.01)
    assert torque[7000:].mean() == pytest.approx(1.5, rel=0.01)


def test_a_run_starts_at_the_first_operating_point_when_it_is_at_zero_and_steady():
    tacho = {"tacho": {"pulses_per_rev": 8}}
    steady = _run(channels=tacho, operation=[{"at": 0, "speed_rpm": 1300, "load_torque_Nm": 2}])
    ramped = _run(channels=tacho, operation=[{"at": 0, "speed_rpm": 1300, "ramp": 1.0}])
    plain = _run(channels=tacho)
    assert rpm_from_tacho(steady["tacho"], 10_000.0, 8).mean() == pytest.approx(1300, rel=0.01)
    for got in (ramped, plain):  # from the rig file's point (the ramp has hardly begun)
        assert rpm_from_tacho(got["tacho"], 10_000.0, 8).mean() == pytest.approx(1487, rel=0.01)
    assert SimulatedSource().operation == ()


def test_a_scheduled_defect_too_sharp_for_the_top_speed_is_refused_at_open():
    src = SimulatedSource(schedule=[(0.0, "healthy"), (1.0, "tip_2mm")],
                          operation=[{"at": 0.5, "speed_rpm": 3500, "ramp": 0.5}], **SHORT)
    with pytest.raises(SourceConfigError, match=r"option dt: .*at 3500 rpm"):
        src.open()


@pytest.mark.parametrize("options, message", [
    (dict(schedule="tip_3mm"), r"schedule\[0\]: unknown case 'tip_3mm'; known cases are"),
    (dict(schedule=[(0, "healthy"), (5, "tip_1mm"), (5, "tip_2mm")]),
     r"schedule\[2\]: start 5.0 s must be .* after the previous entry"),
    (dict(schedule=[(-1, "tip_1mm")]), r"schedule\[0\]: start -1.0 s must be"),
    (dict(schedule=[("soon", "tip_1mm")]),
     r"expected a case name, \(start s, case\) pairs or \{at, case\}"),
    (dict(channels=("vs", "temperature")), r"unknown channel 'temperature'"),
    (dict(channels={"vs": {"adc_bits": 10}}), r"channels.vs.adc_bits: adc_bits needs "
                                               r"input_range"),
    (dict(channels={"vs": {"gain": 2}}), r"option channels.vs.gain: unknown key"),
    (dict(channels={"ae": {"fs": 0}}), r"channels.ae.fs: expected a number > 0"),
    (dict(block=0.00015), r"block: 0.00015 s is not a whole number of samples"),
    (dict(duration=-1.0), r"option duration: expected"),
    (dict(realtime="yes"), r"option realtime: expected true or false"),
    (dict(rig="no_such_rig.toml"), r"rig: no_such_rig.toml: file not found"),
    (dict(operation={"at": 0, "speed_rpm": 1000}), r"option operation: expected a list"),
    (dict(operation=[{"speed_rpm": 1000}]), r"option operation\[0\].at: missing"),
    (dict(operation=[{"at": 1.0}]), r"option operation\[0\]: give speed_rpm, load_torque_Nm"),
    (dict(operation=[{"at": 1.0, "speed_rpm": 0}]), r"operation\[0\].speed_rpm: expected"),
    (dict(operation=[{"at": 1.0, "load_torque_Nm": 1, "rpm": 9}]),
     r"operation\[0\].rpm: unknown key"),
    (dict(operation=[{"at": 2.0, "speed_rpm": 1000}, {"at": 2.0, "load_torque_Nm": 1.0}]),
     r"operation\[1\].at: must come after the previous entry's 2 s"),
    (dict(operation=[{"at": 0.0, "load_torque_Nm": 30.0}]),
     r"operation\[0\].load_torque_Nm: 30 N·m stalls the motor"),
    (dict(operation=[{"at": float("inf"), "speed_rpm": 1000}]),
     r"operation\[0\].at: expected a finite number"),
    (dict(channels={"tacho": {"pulses_per_rev": 0}}), r"channels.tacho.pulses_per_rev"),
])
def test_bad_options(options, message):
    with pytest.raises(SourceConfigError, match=message) as err:
        SimulatedSource(**options)
    assert str(err.value).startswith("simulated source: ")


@pytest.mark.parametrize("options, message", [
    (dict(dt=2e-6), r"option dt: expected a step in \(0, 1e-06\] s"),
    (dict(channels={"ae": {"fs": 300_000}}), r"option rates.ae: expected a rate in"),
])
def test_options_the_model_refuses_fail_at_open(options, message):
    src = SimulatedSource(**options, **SHORT)
    with pytest.raises(SourceConfigError, match=message):
        src.open()
