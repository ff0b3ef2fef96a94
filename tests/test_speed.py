"""Shaft speed from a tachometer's pulses, from the mesh line of a vibration, and from the
lines of its spectrum against a reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.io import wavfile

from monitor.dsp.speed import MeshSpeed, SpectrumSpeed, TachoSpeed

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"


def pulses(rpm, fs=10_000.0, ppr=1, duty=0.3, noise=0.05, seed=0):
    """A 0/5 V tachometer signal of a shaft whose speed follows ``rpm`` (one per sample)."""
    rpm = np.asarray(rpm, dtype=float)
    phase = np.cumsum(rpm / 60.0 * ppr / fs)
    rng = np.random.default_rng(seed)
    return np.where(phase % 1.0 < duty, 5.0, 0.0) + noise * rng.standard_normal(rpm.size)


def push_in_blocks(est, x, fs, sizes):
    t, rpm, start, k = [], [], 0, 0
    while start < x.size:
        n = sizes[k % len(sizes)]
        out = est.push(x[start:start + n], start / fs)
        t.append(out.t)
        rpm.append(out.rpm)
        start, k = start + n, k + 1
    return np.concatenate(t), np.concatenate(rpm)


def test_a_steady_shaft_is_read_to_a_fraction_of_an_rpm():
    fs = 10_000.0
    out = TachoSpeed(fs).push(pulses(np.full(int(5 * fs), 1487.0)), 0.0)
    assert out.t.tolist() == pytest.approx(0.1 * np.arange(1, 51))  # one per hop, from the
    # first: two pulses (a period) come within its 0.1 s
    assert np.abs(out.rpm[5:] - 1487.0).max() < 0.5


def test_pulses_per_revolution_and_blocks_of_any_size_give_the_same_speed():
    fs = 10_000.0
    rpm = np.full(int(4 * fs), 1200.0)
    one = TachoSpeed(fs, pulses_per_rev=4).push(pulses(rpm, ppr=4), 0.0)
    t, many = push_in_blocks(TachoSpeed(fs, pulses_per_rev=4), pulses(rpm, ppr=4), fs,
                             [7, 333, 1000, 61])
    assert t.tolist() == pytest.approx(one.t.tolist())
    assert np.abs(many[10:] - one.rpm[10:]).max() < 0.05  # once its level has settled
    assert np.abs(one.rpm[5:] - 1200.0).max() < 1.0


def test_a_ramp_is_followed_and_a_stopping_shaft_falls_to_zero():
    fs = 10_000.0
    t = np.arange(int(12 * fs)) / fs
    rpm = np.clip(1487.0 - 100.0 * np.maximum(t - 2.0, 0.0), 0.0, None)  # stops at 16.9 s …
    rpm[t >= 8.0] = 0.0  # … or at once at 8 s
    out = TachoSpeed(fs).push(pulses(rpm), 0.0)
    ramp = (out.t > 2.5) & (out.t < 7.5)
    expected = np.interp(out.t - 0.25, t, rpm)  # the speed over the last half second
    assert np.abs(out.rpm[ramp] - expected[ramp]).max() < 5.0
    after = out.rpm[out.t > 8.2]
    assert (np.diff(after) <= 1e-9).all()  # at most as fast as the time since a pulse allows
    assert after[-1] == 0.0  # and stopped after the timeout


def test_noise_without_pulses_tells_no_speed_then_a_stopped_shaft():
    noise = 0.05 * np.random.default_rng(1).standard_normal(30_000)
    out = TachoSpeed(10_000.0, timeout=2.0).push(noise, 0.0)
    assert out.t.min() > 2.0 and (out.rpm == 0.0).all()  # nothing to tell, then no pulse


def test_the_mesh_line_of_the_model_gives_its_nominal_speed():
    x = np.load(REPLAY_DATA / "healthy.npz")["vs"].astype(np.float64)
    out = MeshSpeed(10_000.0, teeth=30, nominal_rpm=1487.0).push(x, 0.0)
    assert np.abs(out.rpm - 1487.0).max() < 1.0
    # from the first whole half second on, each estimate stands for its middle
    assert out.t[0] == pytest.approx(0.5 - 0.25) and len(out.t) == 76


def test_the_mesh_line_is_tracked_through_a_speed_ramp_in_blocks_of_any_size():
    fs, teeth = 10_000.0, 30
    t = np.arange(int(10 * fs)) / fs
    rpm = np.interp(t, [0, 2, 8, 10], [1487.0, 1487.0, 1100.0, 1100.0])
    phase = np.cumsum(teeth * rpm / 60.0 / fs) * 2 * np.pi
    rng = np.random.default_rng(2)
    x = np.sin(phase) + 0.4 * np.sin(2 * phase + 1.0) + 0.5 * rng.standard_normal(t.size)
    times, est = push_in_blocks(MeshSpeed(fs, teeth, 1487.0), x, fs, [1000, 17, 4096])
    assert not np.isnan(est).any()
    assert np.abs(est - np.interp(times, t, rpm)).max() < 6.0  # within 0.5 %


def test_a_fast_channel_is_averaged_down_and_still_finds_the_line():
    fs = 500_000.0
    t = np.arange(int(1.0 * fs)) / fs
    x = np.sin(2 * np.pi * 30 * 24.0 * t) + 0.2 * np.random.default_rng(3).standard_normal(t.size)
    est = MeshSpeed(fs, 30, 1487.0)
    assert est.step > 20 and est.n < 20_000  # the analysis does not grow with the rate
    assert abs(est.push(x).rpm[-1] - 1440.0) < 4.0  # 0.3 %: a bin is 5 %


def test_each_mesh_harmonic_s_amplitude_is_told_and_the_level_is_their_root_sum_square():
    fs = 10_000.0
    t = np.arange(int(2.0 * fs)) / fs
    mesh = 2 * np.pi * 30 * 1487.0 / 60.0 * t
    x = 0.8 * np.sin(mesh) + 0.3 * np.sin(2 * mesh + 1.0) + 0.1 * np.sin(3 * mesh + 2.0)
    x += 0.01 * np.random.default_rng(5).standard_normal(t.size)
    out = MeshSpeed(fs, 30, 1487.0).push(x)
    np.testing.assert_allclose(out.lines, np.broadcast_to([0.8, 0.3, 0.1], out.lines.shape),
                               rtol=0.02)
    np.testing.assert_allclose(out.level, np.sqrt(np.sum(out.lines ** 2, axis=1)))


def test_noise_or_silence_has_no_mesh_line():
    est = MeshSpeed(10_000.0, 30, 1487.0)
    rng = np.random.default_rng(4)
    assert np.isnan(est.push(rng.standard_normal(20_000)).rpm).all()
    assert np.isnan(MeshSpeed(10_000.0, 30, 1487.0).push(np.zeros(20_000)).rpm).all()


def test_the_measured_spectraquest_gearbox_turns_at_29_6_hz(shared_data):
    path = shared_data / "spectraquest-gfd" / "gfd_healthy_30hz_load90_a1.wav"
    if not path.exists():
        pytest.skip(f"{path} is not here")
    fs, x = wavfile.read(path)
    out = MeshSpeed(float(fs), teeth=32, nominal_rpm=1800.0).push(x.astype(np.float64))
    # the 32-tooth input pinion under a 30 Hz drive that slips: 29.6 Hz
    assert np.nanmedian(out.rpm) / 60.0 == pytest.approx(29.6, abs=0.05)
    assert np.nanstd(out.rpm) < 2.0


def machine(rpm, fs=12_800.0, seed=0, mesh_from=None):
    """A machine whose speed follows ``rpm`` (one per sample): shaft harmonics 1–4, a
    27-tooth mesh and two harmonics with their ±1 shaft-order sidebands, a structural
    resonance at 2.2 kHz that does not move, and noise. ``mesh_from``: from that sample on
    the mesh line itself is gone (a broken tooth spreads it into its sidebands)."""
    rpm = np.asarray(rpm, dtype=float)
    phase = 2 * np.pi * np.cumsum(rpm / 60.0 / fs)
    rng = np.random.default_rng(seed)
    x = sum(0.5 / k * np.sin(k * phase + k) for k in range(1, 5))
    for h in (1, 2, 3):
        mesh = np.sin(27 * h * phase + h) / h
        if mesh_from is not None:
            mesh[mesh_from:] = 0.0
        x = x + mesh + 0.3 / h * (np.sin((27 * h - 1) * phase) + np.sin((27 * h + 1) * phase))
    b, a = signal.iirpeak(2200.0, 8.0, fs)
    return x + 3.0 * signal.lfilter(b, a, rng.standard_normal(rpm.size)) \
        + 0.3 * rng.standard_normal(rpm.size)


def test_the_spectrum_lines_follow_a_speed_ramp_in_blocks_of_any_size():
    fs = 12_800.0
    t = np.arange(int(16 * fs)) / fs
    rpm = np.interp(t, [0, 4, 10, 16], [1500.0, 1500.0, 1050.0, 1050.0])
    x = machine(rpm, fs)
    one = SpectrumSpeed(fs, nominal_rpm=1500.0).push(x, 0.0)
    times, est = push_in_blocks(SpectrumSpeed(fs, nominal_rpm=1500.0), x, fs, [1000, 17, 4096])
    assert np.array_equal(times, one.t) and np.array_equal(est, one.rpm)
    # from the first whole 2 s on, each estimate stands for its middle
    assert one.t[0] == pytest.approx(1.0) and not np.isnan(est).any()
    error = np.abs(est / np.interp(times, t, rpm) - 1.0)
    assert error[(times < 3.0) | (times > 11.0)].max() < 0.003
    # on the ramp, within the 7.5 % a 2 s span of it sweeps; at its bends, half of that
    assert error.max() < 0.04


def test_the_speed_holds_when_the_mesh_line_itself_is_lost():
    fs = 12_800.0
    n = int(8 * fs)
    x = machine(np.full(n, 1500.0), fs, mesh_from=n // 2)
    est = SpectrumSpeed(fs, nominal_rpm=1500.0).push(x, 0.0)
    assert np.abs(est.rpm - 1500.0).max() < 3.0


def test_a_kept_reference_measures_a_new_stream_against_the_first():
    fs = 12_800.0
    first = SpectrumSpeed(fs, nominal_rpm=1500.0)
    first.push(machine(np.full(int(3 * fs), 1500.0), fs), 0.0)
    # started again on a rig already at 0.8 × speed: that is not the nominal
    again = SpectrumSpeed(fs, nominal_rpm=1500.0, reference=first.reference)
    est = again.push(machine(np.full(int(3 * fs), 1200.0), fs, seed=1), 0.0)
    assert np.abs(est.rpm - 1200.0).max() < 4.0
    # with a reference, from the first second on (standing for its middle), not the first 2 s
    assert est.t[0] == pytest.approx(0.5)
    fresh = SpectrumSpeed(fs, nominal_rpm=1500.0).push(machine(np.full(int(3 * fs), 1200.0), fs))
    assert np.abs(fresh.rpm - 1500.0).max() < 4.0  # without it, the first span is the nominal
    assert fresh.t[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="reference must be"):
        SpectrumSpeed(10_000.0, nominal_rpm=1500.0, reference=first.reference)


def test_the_lines_height_above_the_floor_follows_the_lines_and_not_a_band_grown_whole():
    """A load change lifts or lowers a gear's lines over a floor that stays: 4 s of lines
    in noise, then the lines at 0.8 ×, then lines and noise both at 1.25 × (a band grown
    as a whole)."""
    fs, n = 12_800.0, int(4 * 12_800)
    t = np.arange(n) / fs
    lines = sum(np.sin(2 * np.pi * f * t + f) / k for k, f in
                enumerate((675.0, 1350.0, 2025.0, 2700.0, 337.5), start=1))
    noise = 0.05 * np.random.default_rng(2).standard_normal((3, n))
    x = np.concatenate([lines + noise[0], 0.8 * lines + noise[1], 1.25 * (lines + noise[2])])
    est = SpectrumSpeed(fs, nominal_rpm=1500.0).push(x)
    for (a, b), ratio in (((1.0, 3.0), 1.0), ((5.0, 7.0), 0.8), ((9.0, 11.0), 1.0)):
        got = est.line_ratio[(est.t >= a) & (est.t <= b)]
        assert np.median(got) == pytest.approx(ratio, abs=0.03), (a, b)


def test_silence_has_no_spectrum_speed():
    assert np.isnan(SpectrumSpeed(10_000.0, 1500.0).push(np.zeros(30_000)).rpm).all()


def test_the_broken_spectraquest_gear_turns_as_fast_as_the_healthy_one(shared_data):
    folder = shared_data / "spectraquest-gfd"
    if not (folder / "gfd_broken_30hz_load90_a1.wav").exists():
        pytest.skip(f"{folder} is not here")
    fs, healthy = wavfile.read(folder / "gfd_healthy_30hz_load90_a1.wav")
    _, broken = wavfile.read(folder / "gfd_broken_30hz_load90_a1.wav")
    est = SpectrumSpeed(float(fs), nominal_rpm=1776.0)
    est.push(healthy.astype(np.float64))
    est.reset()  # the next recording: the reference stays
    out = est.push(broken.astype(np.float64))
    # the same 29.6 Hz drive under the broken tooth, whose mesh line the break spreads, from
    # the broken file's first second on
    assert out.t[0] == pytest.approx(0.5) and len(out.rpm) > 70
    assert np.abs(out.rpm / 1776.0 - 1.0).max() < 0.003


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="pulses_per_rev"):
        TachoSpeed(10_000.0, pulses_per_rev=0)
    with pytest.raises(ValueError, match="octave|lo < hi"):
        MeshSpeed(10_000.0, 30, 1487.0, search=(0.5, 1.2))
    with pytest.raises(ValueError, match="above 0.45"):
        MeshSpeed(1000.0, 30, 1487.0)
    with pytest.raises(ValueError, match="1-D"):
        TachoSpeed(10_000.0).push(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="hold 1|0 < lo < 1"):
        SpectrumSpeed(10_000.0, 1500.0, search=(1.05, 1.5))
    with pytest.raises(ValueError, match="two octaves"):
        SpectrumSpeed(500.0, 1500.0, f_lo=100.0)
    with pytest.raises(ValueError, match="least must be"):
        SpectrumSpeed(10_000.0, 1500.0, least=3.0)


def test_a_gap_starts_the_pulses_afresh_and_the_hops_follow_stream_time():
    fs = 10_000.0
    est = TachoSpeed(fs)
    before = est.push(pulses(np.full(int(2 * fs), 1487.0)), 0.0)
    after = est.push(pulses(np.full(int(2 * fs), 1200.0), seed=1), 5.0, new_segment=True)
    assert before.t[-1] == pytest.approx(2.0) and after.t[0] > 5.0  # no hop in the gap
    assert np.abs(after.rpm - 1200.0).max() < 1.0  # no period spans the gap
    fresh = TachoSpeed(fs)
    fresh.push(pulses(np.full(int(2 * fs), 1487.0)), 0.0)
    fresh.reset()  # as if it were new
    assert fresh.push(pulses(np.full(int(fs), 1200.0)), 0.0).rpm[-1] == pytest.approx(1200.0,
                                                                                     abs=1)
