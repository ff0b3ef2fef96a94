"""Shaft speed from a tachometer's pulses and from the mesh line of a vibration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.io import wavfile

from monitor.dsp.speed import MeshSpeed, TachoSpeed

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


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="pulses_per_rev"):
        TachoSpeed(10_000.0, pulses_per_rev=0)
    with pytest.raises(ValueError, match="octave|lo < hi"):
        MeshSpeed(10_000.0, 30, 1487.0, search=(0.5, 1.2))
    with pytest.raises(ValueError, match="above 0.45"):
        MeshSpeed(1000.0, 30, 1487.0)
    with pytest.raises(ValueError, match="1-D"):
        TachoSpeed(10_000.0).push(np.zeros((2, 2)))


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
