"""Channel health from the signal: non-finite samples, flatline, clipping, gaps."""

from __future__ import annotations

import numpy as np
import pytest

from monitor.detection.health import ChannelHealth, HealthSettings
from monitor.errors import ConfigError

FS = 1000.0
RANGE = 1.0
LSB = 2 * RANGE / 2**10  # a 10-bit digitiser
rng = np.random.default_rng(0)


def noise(n=100, scale=0.1):
    return scale * rng.standard_normal(n)


def feed(h, blocks, t0=0.0):
    """Push contiguous blocks from ``t0``; return the state after each."""
    states = []
    for x in blocks:
        states.append(h.update(x, t0))
        t0 += x.size / FS
    return states


def health(**settings) -> ChannelHealth:
    return ChannelHealth(FS, RANGE, LSB, HealthSettings(**settings))


def test_a_healthy_signal_is_ok():
    assert set(feed(health(), [noise() for _ in range(50)])) == {"ok"}


def test_non_finite_samples_fault_until_clean_for_the_recovery_time():
    h = health(recover_seconds=0.25)
    bad = noise()
    bad[10] = np.inf
    states = feed(h, [noise(), bad] + [noise() for _ in range(4)])
    assert states == ["ok", "nonfinite", "nonfinite", "nonfinite", "ok", "ok"]
    h2 = health()
    h2.update(np.array([np.nan, 0.1, 0.2]), 0.0)
    assert (h2.state, h2.detail) == ("nonfinite", "1 of 3 samples not finite")


def test_a_disconnected_sensor_is_a_flatline_after_the_flatline_time():
    h = health(flatline_seconds=1.0, recover_seconds=0.0)
    flat = [np.full(100, 0.003) + LSB * 0.1 * rng.standard_normal(100) for _ in range(15)]
    states = feed(h, [noise() for _ in range(5)] + flat)
    # flat from block 5 on; judged per quarter of the flatline time, so within 1.25 s
    first = states.index("flatline")
    assert 5 + 10 <= first <= 5 + 13 and set(states[first:]) == {"flatline"}
    assert h.detail.startswith("signal flat for")
    assert h.update(noise(), 2.0) == "ok"  # one lively block ends it


def test_tiny_blocks_of_a_live_signal_are_not_flat():
    h = health(flatline_seconds=0.2)
    x = noise(2000)
    assert set(feed(h, [x[i:i + 1] for i in range(2000)])) == {"ok"}


def test_without_a_known_resolution_only_a_constant_signal_is_flat():
    h = ChannelHealth(FS, settings=HealthSettings(flatline_seconds=0.4))
    assert feed(h, [np.full(100, 0.25) for _ in range(6)])[-1] == "flatline"
    h = ChannelHealth(FS, settings=HealthSettings(flatline_seconds=0.4))
    assert set(feed(h, [1e-6 * noise() for _ in range(6)])) == {"ok"}


def test_clipping_at_the_input_range():
    h = health(recover_seconds=0.0)
    clipped = np.clip(noise(scale=0.6), -RANGE, RANGE - LSB)  # the ADC's top code
    assert feed(h, [noise(), clipped, noise()]) == ["ok", "clipping", "ok"]
    h.update(clipped, 1.0)
    assert "input range" in h.detail
    # one sample in a thousand at the rail is tolerated
    x = noise(1000)
    x[0] = RANGE
    assert health().update(x, 0.0) == "ok"


def test_clipping_at_the_top_code_of_a_coarse_converter():
    lsb = 2 * RANGE / 2**8  # 8 bits: the top code lies 0.8 % below the range
    h = ChannelHealth(FS, RANGE, lsb)
    x = np.clip(noise(scale=0.6), -RANGE, RANGE - lsb)
    x[x < 0] = 0.0  # only the positive rail is hit
    assert h.update(x, 0.0) == "clipping"


def test_no_clipping_test_without_an_input_range():
    assert ChannelHealth(FS).update(np.full(10, 1e9), 0.0) == "ok"


def test_a_jump_in_stream_time_at_a_new_segment_is_a_gap():
    h = health(recover_seconds=0.1)
    assert feed(h, [noise(), noise()]) == ["ok", "ok"]
    assert h.update(noise(), 0.2, new_segment=True) == "ok"  # contiguous restart
    assert h.update(noise(), 0.8, new_segment=True) == "gap"
    assert "+0.5 s jump" in h.detail
    assert h.update(noise(), 0.9) == "ok"  # 0.1 s of clean signal
    assert h.update(noise(), 0.5, new_segment=True) == "gap"  # backwards too


def test_gaps_can_be_tolerated_or_ignored():
    h = health(max_gap=1.0)
    h.update(noise(), 0.0)
    assert h.update(noise(), 0.9, new_segment=True) == "ok"
    h = health(detect_gaps=False)
    h.update(noise(), 0.0)
    assert h.update(noise(), 100.0, new_segment=True) == "ok"  # hit-driven acoustic emission


def test_the_first_fault_in_health_order_is_reported():
    h = health()
    x = np.full(100, RANGE)
    x[0] = np.nan
    assert h.update(x, 0.0) == "nonfinite"
    h.reset()
    assert h.update(noise(), 0.0) == "ok"


def test_settings_from_a_config_table():
    s = HealthSettings.from_table({"flatline_seconds": 5, "detect_gaps": False})
    assert (s.flatline_seconds, s.detect_gaps, s.clip_fraction) == (5.0, False, 0.001)
    with pytest.raises(ConfigError) as err:
        HealthSettings.from_table({"clip_tolerance": 2.0}, "rig.toml", "health")
    assert err.value.key == "health.clip_tolerance" and err.value.file == "rig.toml"
    with pytest.raises(ConfigError, match="unknown key"):
        HealthSettings.from_table({"flat": 1})


def test_max_lag_is_a_positive_time_of_the_health_table():
    assert HealthSettings.from_table({}).max_lag == 5.0
    assert HealthSettings.from_table({"max_lag": 0.5}).max_lag == 0.5
    with pytest.raises(ConfigError) as err:
        HealthSettings.from_table({"max_lag": 0}, "rig.toml", "health")
    assert err.value.key == "health.max_lag"


@pytest.mark.parametrize("lsb", [2.0 / 1024, None])
def test_a_run_of_blocks_is_judged_as_each_block_one_after_the_other(lsb):
    rng = np.random.default_rng(3)
    fs, size = 1000.0, 50
    live = rng.normal(0, 0.1, 200 * size)
    x = live.copy()
    x[30 * size: 34 * size] = 0.0  # flat for a while
    x[60 * size + 7] = np.nan  # a bad sample
    x[90 * size: 91 * size] = 0.999  # clipped
    x[150 * size:] = 0.0  # dead from here on
    one = ChannelHealth(fs, 1.0, lsb)
    expected, after = [], []  # each block's state, and (state, detail, t) after it
    for i in range(200):
        expected.append(one.update(x[i * size:(i + 1) * size], i * size / fs, i == 0))
        after.append((one.state, one.detail, one.t))
    assert {"nonfinite", "clipping", "flatline", "ok"} <= set(expected)
    for run in (1, 5, 20):  # blocks per run
        many, got = ChannelHealth(fs, 1.0, lsb), []
        for i in range(0, 200, run):
            got += many.update_run(x[i * size:(i + run) * size], np.arange(run + 1) * size,
                                   (i + np.arange(run)) * size / fs, i == 0)
            assert (many.state, many.detail, many.t) == after[i + run - 1]
        assert got == expected


def test_float32_blocks_are_judged_as_their_float64_values():
    x = np.random.default_rng(4).normal(0, 0.1, 6000).astype(np.float32)
    x[100] = np.nan
    x[700:720] = 0.999  # clipped
    x[1500:] = 0.0  # dead
    size = 50
    ref, f32 = ChannelHealth(FS, RANGE, LSB), ChannelHealth(FS, RANGE, LSB)
    states = []
    for i in range(0, x.size, size):
        states.append(ref.update(x[i:i + size].astype(np.float64), i / FS))
        assert f32.update(x[i:i + size], i / FS) == states[-1]
        assert (f32.state, f32.detail) == (ref.state, ref.detail)
    assert {"nonfinite", "clipping", "flatline", "ok"} <= set(states)
