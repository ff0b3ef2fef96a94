"""Simulated sensor signals: rates, streaming, determinism, step convergence, defects."""

import dataclasses

import numpy as np
import pytest

from monitor.dsp.pipeline import ChannelPipeline
from monitor.errors import ConfigError
from offline_model.defects import CASES, TipRemoval
from offline_model.rig import load_rig
from offline_model.sensors import Accelerometer
from offline_model.simulate import Simulator, simulate

RIG = load_rig()
QUIET = dataclasses.replace(RIG, accelerometer=Accelerometer())  # no sensor noise


def test_channels_come_at_their_rates_after_the_transient():
    sim = simulate(RIG, duration=0.05, transient=0.02)
    assert sim.fs == {"vs": 10_000.0, "ae": 100_000.0}
    assert sim.signals["vs"].shape == (500,) and sim.signals["ae"].shape == (5000,)
    assert sim.t0 == pytest.approx(0.02)
    assert np.isfinite(sim.signals["vs"]).all() and np.std(sim.signals["vs"]) > 0.01
    # the mesh record: 100 kHz point samples of force, stiffness and contact
    assert sim.mesh_fs == 100_000.0
    assert np.diff(sim.mesh["t"]) == pytest.approx(1e-5)
    assert sim.mesh["force"].mean() == pytest.approx(RIG.load_torque / RIG.pair.rb2, rel=0.02)
    assert set(np.unique(sim.mesh["contact"])) == {1.0, 2.0}


def test_any_output_rate_and_the_second_housing():
    sim = simulate(RIG, duration=0.05, rates={"vs": 25_600.0, "vs2": 8_000.0}, transient=0.0)
    assert sim.signals["vs"].shape == (1280,)  # k / 25.6 kHz for t in [0, 0.05) s
    assert sim.signals["vs2"].shape == (400,)
    assert np.std(sim.signals["vs2"]) > 0.01


def test_streaming_in_pieces_equals_one_run_and_is_deterministic_per_seed():
    whole = simulate(RIG, duration=0.03, transient=0.01, seed=3).signals
    stream = Simulator(RIG, transient=0.01, seed=3)
    parts = [stream.advance(d) for d in (0.0105, 0.0007, 0.0188)]
    assert stream.t == pytest.approx(0.03)
    for name in ("vs", "ae"):
        joined = np.concatenate([p[name] for p in parts])
        assert joined == pytest.approx(whole[name], rel=1e-9, abs=1e-12)
    other = simulate(RIG, duration=0.03, transient=0.01, seed=4).signals
    assert not np.array_equal(other["vs"], whole["vs"])
    assert np.corrcoef(other["vs"], whole["vs"])[0, 1] > 0.99  # only the noise differs


def test_defects_can_change_mid_run():
    stream = Simulator(RIG, rates={"vs": 10_000.0}, transient=0.0)
    stream.advance(0.05)
    healthy_min = stream.mesh["stiffness"].min()
    stream.set_defects(CASES["tip_2mm"])
    stream.advance(0.05)
    assert stream.mesh["stiffness"].min() == pytest.approx(1.01e8, rel=0.02)
    assert healthy_min == pytest.approx(1.49e8, rel=0.02)


@pytest.mark.parametrize("kwargs, key", [
    ({"dt": 2e-6}, "dt"),
    ({"rates": {"oil": 100.0}}, "rates.oil"),
    ({"rates": {"vs": 300_000.0}}, "rates.vs"),
    ({"defects": (TipRemoval(2.04),)}, "dt"),  # 2.4 µs of double contact left
])
def test_bad_requests_are_refused(kwargs, key):
    with pytest.raises(ConfigError) as err:
        Simulator(RIG, transient=0.0, **kwargs)
    assert err.value.key == key


def band_features(x, fs=10_000.0):
    """Mean over 0.2 s windows of the paper's X1 Peak, X2 Peak-to-Peak, X3 RMS per band."""
    batch = ChannelPipeline(fs).push(x)
    return {f: getattr(batch, f).mean(axis=0) for f in ("peak", "p2p", "rms")}


def test_band_rms_has_converged_at_one_microsecond_even_with_the_contact_sliver():
    rms = []
    for dt in (1e-6, 0.5e-6):
        sim = simulate(QUIET, CASES["tip_2mm"], duration=0.6, rates={"vs": 10_000.0}, dt=dt,
                       transient=0.1)
        rms.append(band_features(sim.signals["vs"])["rms"])
    assert rms[0] == pytest.approx(rms[1], rel=0.02)


def test_peak_rises_with_tip_removal_in_the_sensitive_bands_while_rms_barely_moves():
    feats = {name: band_features(simulate(QUIET, CASES[name], duration=1.0,
                                          rates={"vs": 10_000.0}, transient=0.2).signals["vs"])
             for name in ("healthy", "tip_1mm", "tip_2mm")}
    for band in (0, 1):  # d1 2500–5000 Hz, d2 1250–2500 Hz
        for f in ("peak", "p2p"):
            h, t1, t2 = (feats[c][f][band] for c in ("healthy", "tip_1mm", "tip_2mm"))
            assert h < t1 < t2, (band, f)
        rms = feats["tip_2mm"]["rms"][band] / feats["healthy"]["rms"][band]
        peak = feats["tip_2mm"]["peak"][band] / feats["healthy"]["peak"][band]
        assert abs(rms - 1) < 0.5 * (peak - 1)


def test_many_short_calls_do_not_drift():
    stream = Simulator(RIG, rates={"vs": 25_600.0}, transient=0.0)
    n = sum(stream.advance(1 / 25_600)["vs"].size for _ in range(256))
    assert n == 256 and stream.t == pytest.approx(0.01, abs=1e-6)


def ae_band_rms(rig, case="healthy", fs=200_000.0, levels=10):
    """Median RMS per band of 0.3 s of the AE sensor's output."""
    sim = simulate(rig, CASES[case], duration=0.3, rates={"ae": fs}, transient=0.1)
    batch = ChannelPipeline(fs, levels=levels, window=0.1, hop=0.05).push(sim.signals["ae"])
    return np.median(batch.rms, axis=0)


@pytest.fixture(scope="module")
def ae_healthy():
    return ae_band_rms(RIG)


def test_ae_at_200_khz_resolves_the_sensors_resonance(ae_healthy):
    # d1 50–100 kHz holds the R15a's 75 kHz resonance: the most output of any band
    assert np.argmax(ae_healthy) == 0
    assert ae_healthy[0] > 2 * ae_healthy[1] and ae_healthy[0] > 100 * RIG.ae_sensor.noise_rms


def test_the_emission_follows_the_friction_power_and_stops_without_it(ae_healthy):
    heavier = ae_band_rms(RIG.varied({"operation.load_torque_Nm": 4 * RIG.load_torque}))
    # four times the load, four times the friction power, twice the emission's amplitude
    assert heavier[0] / ae_healthy[0] == pytest.approx(2.0, rel=0.15)
    silent = ae_band_rms(RIG.varied({"acoustic_emission.friction_coefficient": 0.0,
                                     "acoustic_emission.wave_transmission": 0.0}))
    assert silent[0] < 0.02 * ae_healthy[0]


def test_ae_below_the_emission_still_hears_the_housing_vibrate_with_the_defect():
    healthy = ae_band_rms(RIG, fs=100_000.0, levels=9)
    defect = ae_band_rms(RIG, "tip_2mm", fs=100_000.0, levels=9)
    # d5 1562.5–3125 Hz: structure-borne, below the emission's 20 kHz corner
    assert defect[4] > 1.05 * healthy[4]
    assert defect[0] == pytest.approx(healthy[0], rel=0.05)  # 25–50 kHz: emission, unmoved


def rising_edges(tacho: np.ndarray) -> np.ndarray:
    """Sample indices where a TTL pulse train goes high."""
    return np.flatnonzero((tacho[1:] > 2.5) & (tacho[:-1] <= 2.5)) + 1


def test_tacho_pulses_at_the_shaft_speed_and_torque_reads_the_load():
    sim = Simulator(RIG, rates={"tacho": 20_000.0, "torque": 10_000.0}, transient=0.1,
                    pulses_per_rev=4)
    out = sim.advance(0.5)
    tacho, torque = out["tacho"], out["torque"]
    assert set(np.unique(tacho)) == {0.0, 5.0}
    assert tacho.mean() == pytest.approx(2.5, rel=0.02)  # high half of every pulse
    period = np.diff(rising_edges(tacho)).mean() / 20_000.0
    assert 60.0 / (4 * period) == pytest.approx(RIG.speed_rpm, rel=1e-3)
    assert torque.mean() == pytest.approx(RIG.load_torque, rel=2e-3)
    assert torque.std() == pytest.approx(RIG.torque_sensor.noise_rms, rel=0.3)


def test_operation_ramps_the_speed_and_steps_the_load_without_a_restart():
    rig = RIG.driven_at(1487.0, RIG.load_torque)
    sim = Simulator(rig, rates={"tacho": 10_000.0, "torque": 10_000.0}, transient=0.1)
    sim.advance(0.1)
    sim.set_operation(speed_rpm=1100.0, ramp=0.5)
    sim.advance(0.25)
    assert sim.operation[0] == pytest.approx((1487 + 1100) / 2, rel=1e-6)  # half way
    sim.set_operation(load_torque=1.5)  # a load step in the middle of the speed ramp
    sim.advance(0.25)
    assert sim.operation == (pytest.approx(1100.0, rel=1e-12), 1.5)  # at the target exactly
    out = sim.advance(0.4)
    edges = rising_edges(out["tacho"])
    assert 60.0 / (np.diff(edges[-4:]).mean() / 10_000.0) == pytest.approx(1100.0, rel=3e-3)
    assert out["torque"][-2000:].mean() == pytest.approx(1.5, rel=0.01)


def test_a_run_through_operating_changes_is_the_same_however_it_is_chunked():
    def run(pieces):
        sim = Simulator(RIG.driven_at(1487.0, 1.2), rates={"vs": 10_000.0}, transient=0.0,
                        seed=2)
        sim.set_operation(speed_rpm=1300.0, load_torque=1.4, ramp=0.03)
        return np.concatenate([sim.advance(d)["vs"] for d in pieces])

    assert run([0.0117, 0.0301, 0.0082]) == pytest.approx(run([0.05]), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("rig, kwargs, key", [
    (RIG, {"speed_rpm": 1200.0}, "speed_rpm"),  # a mains-fed induction motor
    (RIG.driven_at(1487.0, 1.26), {"speed_rpm": -5.0}, "speed_rpm"),
    (RIG.driven_at(1487.0, 1.26), {"load_torque": 40.0}, "load_torque"),  # stalls
    (RIG.driven_at(1487.0, 1.26), {"speed_rpm": 1300.0, "ramp": -1.0}, "ramp"),
])
def test_bad_operating_changes_are_refused(rig, kwargs, key):
    sim = Simulator(rig, rates={"vs": 10_000.0}, transient=0.0)
    with pytest.raises(ConfigError) as err:
        sim.set_operation(**kwargs)
    assert err.value.key == key
    assert sim.operation == (pytest.approx(rig.speed_rpm), pytest.approx(rig.load_torque))


def test_the_step_is_checked_against_the_contact_sliver_at_the_highest_speed():
    sim = Simulator(RIG.driven_at(1487.0, 1.26), CASES["tip_2mm"], rates={"vs": 10_000.0},
                    transient=0.0)
    # 21 µs of double contact at 1487 rpm is 9 µs at 3500 rpm: fewer than 10 steps of 1 µs
    with pytest.raises(ConfigError, match=r"\(9.1 µs at 3500 rpm\) in fewer than 10 steps") as err:
        sim.set_operation(speed_rpm=3500.0, ramp=1.0)
    assert err.value.key == "dt"
    fast = Simulator(RIG.driven_at(1487.0, 1.26), rates={"vs": 10_000.0}, transient=0.0)
    fast.set_operation(speed_rpm=3500.0, ramp=1.0)
    with pytest.raises(ConfigError, match="at 3500 rpm"):
        fast.set_defects(CASES["tip_2mm"])  # the ramp's top speed counts already
