"""Sensor transfer functions: the analog models and their discretisation."""

import numpy as np
import pytest
from scipy import signal

from offline_model.sensors import Accelerometer, AESensor, SosStream

FS = 1e6  # the integrator's rate at dt = 1 µs


def test_accelerometer_is_flat_with_3_db_corners_at_1_hz_and_15_khz():
    acc = Accelerometer()
    gain = np.abs(acc.response([1.0, 100.0, 1000.0, 15000.0]))
    assert gain[1:3] == pytest.approx(1.0, abs=2e-3)
    assert gain[[0, 3]] == pytest.approx(1 / np.sqrt(2), abs=2e-3)


def test_accelerometer_discretisation_matches_the_analog_response():
    acc = Accelerometer()
    f = np.array([10.0, 743.5, 3000.0, 15000.0])
    _, h = signal.sosfreqz(acc.sos(FS), worN=f, fs=FS)
    assert np.abs(h) == pytest.approx(np.abs(acc.response(f)), rel=5e-3)


def test_ae_sensor_peaks_at_its_resonance_with_its_velocity_sensitivity():
    ae = AESensor()
    f = np.linspace(20e3, 150e3, 2601)
    velocity_gain = np.abs(ae.response(f)) * f  # per m/s of surface velocity, up to 2π
    assert f[np.argmax(velocity_gain)] == pytest.approx(75e3, rel=1e-3)
    # V per m/s at resonance: |H| (V per m/s²) × ω
    v_sens = np.abs(ae.response(75e3)) * 2 * np.pi * 75e3
    assert 20 * np.log10(v_sens) == pytest.approx(69.0, abs=0.01)
    # below resonance it is an accelerometer of much lower sensitivity
    low = np.abs(ae.response([1e3, 5e3]))
    assert low[0] == pytest.approx(low[1], rel=0.01)
    assert low[0] < np.abs(ae.response(75e3)) / 3


def test_ae_discretisation_keeps_the_resonance_where_it_belongs():
    ae = AESensor()
    f = np.array([5e3, 40e3, 75e3])
    _, h = signal.sosfreqz(ae.sos(FS), worN=f, fs=FS)
    assert np.abs(h) == pytest.approx(np.abs(ae.response(f)), rel=0.02)
    with pytest.raises(ValueError, match="resonance"):
        ae.sos(100e3)


def test_stream_filter_in_chunks_equals_one_pass():
    sos = Accelerometer().sos(FS)
    x = np.random.default_rng(1).standard_normal(10_000)
    whole = SosStream(sos).push(x)
    stream = SosStream(sos)
    parts = np.concatenate([stream.push(c) for c in np.array_split(x, [3, 500, 4097])])
    assert parts == pytest.approx(whole, rel=1e-12, abs=1e-12)
    stream.reset()
    assert stream.push(x) == pytest.approx(whole)
