"""The channel pipeline end to end, against features computed from pywt.wavedec / waverec."""

from __future__ import annotations

import copy
import tracemalloc

import numpy as np
import pytest
import pywt

from monitor.dsp.dwt import StreamingDWT
from monitor.dsp.pipeline import MIN_COEFFICIENTS, ChannelPipeline

FS, LEVELS = 1000.0, 3


def pushed(p, x, sizes, **kw):
    """Push ``x`` in blocks of ``sizes`` (cycled); return the concatenated features."""
    out, i, k = [], 0, 0
    while i < len(x):
        n = sizes[k % len(sizes)]
        out.append(p.push(x[i : i + n], **(kw if i == 0 else {})))
        i, k = i + n, k + 1
    return tuple(np.concatenate([getattr(b, f) for b in out]) for f in ("t", "peak", "p2p", "rms"))


def window_features(signal_at, t, window, fs):
    """Peak, p2p, RMS of ``signal_at(lo, hi)`` (input samples lo..hi-1) for windows ending at t."""
    rows = []
    for te in t:
        hi = round(te * fs)
        s = signal_at(hi - round(window * fs), hi)
        rows.append((np.abs(s).max(), np.ptp(s), np.sqrt(np.mean(s * s))))
    return np.array(rows).T


def band_alone(x, wavelet, levels, b):
    """Band ``b`` (0 = d1 … levels = aL) synthesised alone by pywt, aligned with ``x``."""
    c = pywt.wavedec(x, wavelet, mode="zero", level=levels)
    keep = 0 if b == levels else levels - b
    return pywt.waverec(
        [a if i == keep else np.zeros_like(a) for i, a in enumerate(c)], wavelet, mode="zero"
    )[: len(x)]


def test_reconstructed_mode_matches_pywt_waverec_per_band():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(6000)
    p = ChannelPipeline(FS, LEVELS, mode="reconstructed", window=0.2, hop=0.05)
    t, peak, p2p, rms = pushed(p, x[:5000], [1, 17, 256, 1000, 3])
    assert len(t) > 50
    np.testing.assert_allclose(np.diff(t), 0.05)
    for b in range(LEVELS + 1):
        ref = band_alone(x, "db5", LEVELS, b)  # x runs on past the pushed part: all interior
        want = window_features(lambda lo, hi, r=ref: r[lo:hi], t, 0.2, FS)
        scale = np.abs(ref).max()
        for got, w in zip((peak[:, b], p2p[:, b], rms[:, b]), want, strict=True):
            np.testing.assert_allclose(got, w, rtol=0, atol=1e-10 * scale)


def test_coefficients_mode_matches_scaled_pywt_wavedec():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(5000)
    p = ChannelPipeline(FS, LEVELS, mode="coefficients", window=0.2, hop=0.05)
    t, peak, p2p, rms = pushed(p, x, [333, 64, 1])
    c = pywt.wavedec(x, "db5", mode="zero", level=LEVELS)
    steps = [2, 4, 8, 8]
    coeffs = [c[LEVELS - b] if b < LEVELS else c[0] for b in range(LEVELS + 1)]
    for b, (cb, step, delay) in enumerate(zip(coeffs, steps, p.delays, strict=True)):
        cb = cb[: len(x) // step] / np.sqrt(step)  # orthonormal: 2^(−j/2) gives band RMS
        pos = np.arange(len(cb)) * step - delay
        want = window_features(
            lambda lo, hi, cb=cb, pos=pos: cb[(pos >= lo) & (pos < hi)], t, 0.2, FS
        )
        for got, w in zip((peak[:, b], p2p[:, b], rms[:, b]), want, strict=True):
            np.testing.assert_allclose(got, w, rtol=1e-12)


def test_coefficients_mode_is_the_per_level_transform_fed_to_the_features():
    rng = np.random.default_rng(2)
    x = rng.standard_normal(20_000)
    p = ChannelPipeline(FS, LEVELS, mode="coefficients", window=0.2, hop=0.05)
    features = copy.deepcopy(p._features)  # the same windows, fed from StreamingDWT.push
    dwt = StreamingDWT("db5", LEVELS)
    features.reset(0.0)
    for lo, hi in [(0, 1), (1, 5000), (5000, 5000), (5000, 5333), (5333, 20_000)]:
        got = p.push(x[lo:hi])
        out = dwt.push(x[lo:hi])
        want = features.push((*out.details, out.approx))
        for field in ("t", "peak", "p2p", "rms"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    assert len(want.t) > 100


@pytest.mark.parametrize("mode", ["reconstructed", "coefficients"])
def test_bands_of_one_window_describe_the_same_stretch(mode):
    fs, levels = 8000.0, 5
    n = 16000
    tc = 1.2  # a short tone burst in every detail band, all centred at tc
    t = np.arange(n) / fs
    env = np.exp(-0.5 * ((t - tc) / 0.004) ** 2)
    x = sum(env * np.sin(2 * np.pi * 0.75 * fs / 2**j * t) for j in range(1, levels + 1))
    p = ChannelPipeline(fs, levels, mode=mode, window=0.02, hop=0.005)
    batch = p.push(x)
    ends = batch.t[np.argmax(batch.rms[:, :levels], axis=0)]
    # the window that holds most of each burst is the same one, the one centred on tc
    assert np.all(np.abs(ends - 0.01 - tc) <= 0.005 + 1e-9), ends


@pytest.mark.parametrize("j", [1, 3, 5])
def test_a_sinusoid_gives_about_the_same_peak_and_rms_in_both_modes(j):
    fs, levels = 10_000.0, 6
    f = 0.75 * fs / 2**j  # middle of band dj
    x = 2.0 * np.sin(2 * np.pi * f * np.arange(30_000) / fs)
    got = {
        m: ChannelPipeline(fs, levels, mode=m).push(x) for m in ("reconstructed", "coefficients")
    }
    rec, coef = got["reconstructed"], got["coefficients"]
    assert rec.rms[-1, j - 1] == pytest.approx(coef.rms[-1, j - 1], rel=0.05)
    assert rec.peak[-1, j - 1] == pytest.approx(coef.peak[-1, j - 1], rel=0.25)
    assert rec.rms[-1, j - 1] > 0.8 * np.sqrt(2)  # most of the tone is in its own band


def test_new_segment_restarts_transform_windows_and_time():
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal(3000), rng.standard_normal(4000)
    p = ChannelPipeline(FS, LEVELS, window=0.2, hop=0.1)
    p.push(a)
    after_break = p.push(b, t0=50.0, new_segment=True)
    fresh = ChannelPipeline(FS, LEVELS, window=0.2, hop=0.1).push(b, t0=50.0)
    for f in ("t", "peak", "p2p", "rms"):
        np.testing.assert_array_equal(getattr(after_break, f), getattr(fresh, f))
    assert after_break.t[0] > 50.2  # the new segment's first window waits for the warm-up


@pytest.mark.parametrize("mode", ["reconstructed", "coefficients"])
def test_the_first_windows_of_a_segment_are_free_of_its_zero_padded_start(mode):
    x = np.random.default_rng(7).standard_normal(8000)
    whole = ChannelPipeline(FS, LEVELS, mode=mode, window=0.1, hop=0.05).push(x)
    late = ChannelPipeline(FS, LEVELS, mode=mode, window=0.1, hop=0.05).push(x[2000:], t0=2.0)
    # the late start sees zeros where the whole stream saw signal; after the warm-up both
    # windows hold the same band samples
    assert late.t[0] > 2.1
    same = np.isin(whole.t.round(9), late.t.round(9))
    assert same.sum() == len(late.t)
    for f in ("peak", "p2p", "rms"):
        np.testing.assert_allclose(getattr(late, f), getattr(whole, f)[same], rtol=1e-9)


def test_a_time_jump_is_a_new_segment_and_reset_keeps_time():
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(3000), rng.standard_normal(4000)
    p, q = ChannelPipeline(FS, LEVELS), ChannelPipeline(FS, LEVELS)
    p.push(a)
    jumped = p.push(b, t0=7.0)
    q.push(a)
    flagged = q.push(b, t0=7.0, new_segment=True)
    np.testing.assert_array_equal(jumped.rms, flagged.rms)
    following = p.push(b, t0=11.0)  # 7 s + 4000 samples: follows on, no break
    assert following.t[0] == pytest.approx(jumped.t[-1] + 0.1)
    p.reset()
    restarted = p.push(b)
    assert restarted.t[0] > 15.0 + 0.2


@pytest.mark.parametrize("mode", ["reconstructed", "coefficients"])
def test_band_signals_are_placed_in_stream_time(mode):
    rng = np.random.default_rng(4)
    x = rng.standard_normal(4096)
    whole = ChannelPipeline(FS, LEVELS, mode=mode)
    whole.push(x, t0=3.0)
    ref = whole.band_signals
    p = ChannelPipeline(FS, LEVELS, mode=mode)
    parts = []
    for i in range(0, 4096, 1000):
        p.push(x[i : i + 1000], t0=3.0 + i / FS)
        parts.append(p.band_signals)
    for b, r in enumerate(ref):
        assert r.band == p.bands[b]
        step = 1 if mode == "reconstructed" else min(2 ** (b + 1), 2**LEVELS)
        assert r.fs == FS / step
        assert r.t0 == pytest.approx(3.0 - p.delays[b] / FS)
        np.testing.assert_allclose(
            np.concatenate([s[b].samples for s in parts]), r.samples, atol=1e-12
        )
        for s in parts:  # each push's piece starts where the previous one ended
            n_before = round((s[b].t0 - r.t0) * r.fs)
            np.testing.assert_allclose(
                s[b].samples[:5], r.samples[n_before : n_before + 5], atol=1e-12
            )
    if mode == "coefficients":
        c1 = pywt.wavedec(x, "db5", mode="zero", level=LEVELS)[-1][: 4096 // 2]
        np.testing.assert_allclose(ref[0].samples, c1 / np.sqrt(2), atol=1e-12)


@pytest.mark.parametrize("mode", ["reconstructed", "coefficients"])
def test_memory_stays_bounded_over_a_long_stream(mode):
    x = np.random.default_rng(5).standard_normal(4000)
    p = ChannelPipeline(FS, LEVELS, mode=mode, window=0.2, hop=0.1)
    for _ in range(5):
        p.push(x)
    tracemalloc.start()
    try:
        p.push(x)
        before = tracemalloc.get_traced_memory()[0]
        n = sum(len(p.push(x).t) for _ in range(300))  # 1200 s of stream
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert n == 300 * 40
    assert growth < 2 * x.nbytes * (LEVELS + 2)  # at most the last push's outputs, kept


def test_feature_batch_shape_and_bands():
    p = ChannelPipeline(10_000.0, levels=6)
    batch = p.push(np.zeros(10_000))
    assert [b.name for b in batch.bands] == ["d1", "d2", "d3", "d4", "d5", "d6", "a6"]
    assert batch.peak.shape == batch.p2p.shape == batch.rms.shape == (len(batch.t), 7)
    assert np.all(batch.rms == 0.0)
    empty = p.push(np.zeros(0))
    assert empty.t.shape == (0,) and empty.rms.shape == (0, 7)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fs": 0.0}, "fs must be > 0"),
        ({"levels": 0}, "levels must be"),
        ({"mode": "wrcoef"}, "mode must be one of"),
        ({"window": 0.25, "hop": 0.1}, "whole multiple of hop"),
        ({"hop": -0.1}, "hop must be a positive"),
        (
            {"levels": 9, "window": 0.01, "hop": 0.01},
            rf"at least {MIN_COEFFICIENTS} level-9 coefficients, i.e. window >= 2.048 s",
        ),
        ({"wavelet": "db99"}, "db99"),
    ],
)
def test_bad_arguments_say_what_is_wrong(kwargs, message):
    args = {"fs": FS, "levels": LEVELS, **kwargs}
    with pytest.raises(ValueError, match=message):
        ChannelPipeline(**args)


def test_a_2d_block_is_refused():
    with pytest.raises(ValueError, match=r"1-D array of samples, got shape \(2, 3\)"):
        ChannelPipeline(FS, LEVELS).push(np.zeros((2, 3)))


def test_a_non_finite_block_is_refused_and_the_stream_restarts_after_it():
    rng = np.random.default_rng(6)
    a, b = rng.standard_normal(3000), rng.standard_normal(3000)
    p = ChannelPipeline(FS, LEVELS)
    assert len(p.band_signals) == 0
    p.push(a)
    bad = a.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        p.push(bad)
    assert len(p.band_signals) == 0
    resumed = p.push(b, t0=6.0)  # the refused block's 3 s are a gap: a new segment
    fresh = ChannelPipeline(FS, LEVELS).push(b, t0=6.0)
    np.testing.assert_array_equal(resumed.rms, fresh.rms)
    np.testing.assert_array_equal(resumed.t, fresh.t)


def _first_fresh(pipe, x, sizes):
    """``{(t, band): input samples pushed}`` when each band's window first came out."""
    seen, pos = {}, 0
    for size in sizes:
        batch = pipe.push(x[pos:pos + size])
        pos += size
        for part in (batch, batch.lead):
            for k, b in zip(*np.nonzero(part.fresh), strict=True) if part is not None else ():
                seen[part.t[k], b] = pos
    return seen


@pytest.mark.parametrize("mode", ["coefficients", "reconstructed"])
def test_every_band_finishes_its_window_within_its_lags(mode):
    fs = 1000.0
    pipe = ChannelPipeline(fs, levels=4, mode=mode, window=0.2, hop=0.1)
    x = np.random.default_rng(5).standard_normal(3000)
    seen = _first_fresh(pipe, x, [1] * x.size)  # sample by sample: the exact moment
    lags = pipe.lags
    assert len(seen) > 5 * len(pipe.bands)
    for (t, b), n in seen.items():
        assert lags[b, 0] <= n - round(t * fs) <= lags[b, 1]
    assert lags[0, 1] < lags[-1, 0]  # d1 is out well before a4


@pytest.mark.parametrize("mode", ["coefficients", "reconstructed"])
def test_trailing_names_windows_already_finished_whatever_the_blocks(mode):
    fs = 1000.0
    pipe = ChannelPipeline(fs, levels=4, mode=mode, window=0.2, hop=0.05)
    rng = np.random.default_rng(6)
    x = rng.standard_normal(6000)
    seen = _first_fresh(pipe, x, rng.integers(1, 80, 300))
    trailing, hop = pipe.trailing, 0.05
    assert trailing.max() >= 1 and np.all(np.diag(trailing) == 0)
    for (t, a), n in seen.items():
        for c in range(len(pipe.bands)):
            earlier = [k for (tc, bc), k in seen.items()
                       if bc == c and abs(tc - (t - trailing[a, c] * hop)) < 1e-9]
            if earlier:
                assert earlier[0] <= n
            else:  # only before the first window of the stream
                assert t - trailing[a, c] * hop < min(tt for tt, _ in seen) + 1e-9


@pytest.mark.parametrize("mode", ["coefficients", "reconstructed"])
def test_no_block_ending_before_next_row_at_hands_out_a_row(mode):
    # what lets a real-time channel's blocks wait and go through as one
    # (`monitor.runtime.daemon`): a block that ends before the time gives no row, and one
    # that ends a sample past it does
    fs = 1000.0
    pipe = ChannelPipeline(fs, levels=4, mode=mode, window=0.2, hop=0.05)
    rng = np.random.default_rng(7)
    x = rng.standard_normal(6000)
    assert pipe.next_row_at == -np.inf  # nothing known before the first block
    pos, rows, due = 0, 0, None
    for size in rng.integers(1, 40, 250):  # 5000 samples at most
        block = x[pos : pos + size]
        if due is not None:
            last_due = pipe.next_row_at
        batch = pipe.push(block)
        pos += size
        out = len(batch.t) + (0 if batch.lead is None else len(batch.lead.t))
        if due is not None:
            end = pos / fs
            if end < last_due - 0.5 / fs:
                assert out == 0, (pos, last_due)
            elif end >= last_due + 1.5 / fs:
                assert out > 0, (pos, last_due)
        rows += out
        due = pipe.next_row_at
    assert rows > 50
