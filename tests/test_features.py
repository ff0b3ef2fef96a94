"""Windowed band features against a direct numpy computation on the same band signals."""

from __future__ import annotations

import numpy as np
import pytest

from monitor.dsp.bands import band_table
from monitor.dsp.features import BandFeatures, FeatureBatch, hop_samples


def direct(signals, fs, window, hop, steps, delays, scales=None, settle=0, t0=0.0):
    """Features of every whole window, straight from the definitions (one segment)."""
    h, m = hop_samples(fs, window, hop)
    scales = np.ones(len(signals)) if scales is None else np.asarray(scales)
    pos = [np.arange(len(s)) * st - d for s, st, d in zip(signals, steps, delays, strict=True)]
    covered = min(len(s) * st - d for s, st, d in zip(signals, steps, delays, strict=True))
    first = -(-settle // h)
    rows = []
    for k in range(first + m - 1, covered // h):
        lo, hi = (k - m + 1) * h, (k + 1) * h
        row = []
        for s, p, g in zip(signals, pos, scales, strict=True):
            w = s[(p >= lo) & (p < hi)]
            row.append((np.abs(w).max() * g, np.ptp(w) * g, np.sqrt(np.mean(w * w)) * g))
        rows.append((t0 + hi / fs, row))
    t = np.array([r[0] for r in rows])
    f = np.array([r[1] for r in rows]).reshape(len(rows), len(signals), 3)
    return t, f[..., 0], f[..., 1], f[..., 2]


def push_in_blocks(feat, signals, steps, cuts):
    """Push the band signals in blocks cut at input samples ``cuts``; concatenate the batches."""
    out, prev = [], 0
    for c in [*cuts, None]:
        parts = []
        for s, st in zip(signals, steps, strict=True):
            a = prev // st
            b = len(s) if c is None else c // st
            parts.append(s[a:b])
        out.append(feat.push(parts))
        prev = c
    return concat(out)


def concat(batches):
    return FeatureBatch(
        np.concatenate([b.t for b in batches]),
        *(np.concatenate([getattr(b, f) for b in batches]) for f in ("peak", "p2p", "rms")),
        batches[0].bands,
        np.concatenate([b.fresh for b in batches]),
    )


def assert_same(got, want):
    t, peak, p2p, rms = want
    assert len(got.t) == len(t) > 0
    np.testing.assert_allclose(got.t, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.peak, peak, rtol=1e-12)
    np.testing.assert_allclose(got.p2p, p2p, rtol=1e-12)
    np.testing.assert_allclose(got.rms, rms, rtol=1e-12)


def coefficient_like(rng, n, levels):
    """Random streams shaped like one channel's coefficients: level j has n / 2^j samples."""
    steps = [2**j for j in range(1, levels + 1)] + [2**levels]
    return [rng.standard_normal(n // st) * (1 + b) for b, st in enumerate(steps)], steps


@pytest.mark.parametrize("seed", range(6))
def test_random_window_hop_and_blocks_match_numpy(seed):
    rng = np.random.default_rng(seed)
    fs = 1000.0
    hop = int(rng.integers(5, 40)) / fs
    window = hop * int(rng.integers(1, 6))
    levels = 3
    sig, steps = coefficient_like(rng, 4000, levels)
    delays = rng.integers(0, 60, len(sig)).tolist()
    settle = int(rng.integers(0, 100))
    bands = band_table(fs, levels)
    feat = BandFeatures(fs, bands, window, hop, steps, delays, settle=settle)
    cuts = np.sort(rng.integers(0, 4000, 12)).tolist()
    got = push_in_blocks(feat, sig, steps, cuts)
    assert_same(got, direct(sig, fs, window, hop, steps, delays, settle=settle))
    assert got.bands == bands


def test_block_boundaries_on_hop_boundaries_and_hop_equal_window():
    rng = np.random.default_rng(1)
    fs = 100.0
    sig = [rng.standard_normal(3000), rng.standard_normal(3000)]
    bands = band_table(fs, 1)
    feat = BandFeatures(fs, bands, window=0.5, hop=0.5)
    got = push_in_blocks(feat, sig, [1, 1], list(range(50, 3000, 50)))
    assert_same(got, direct(sig, fs, 0.5, 0.5, [1, 1], [0, 0]))
    assert len(got.t) == 3000 // 50
    np.testing.assert_allclose(got.t, np.arange(1, 61) * 0.5)


def test_tiny_and_empty_blocks():
    rng = np.random.default_rng(2)
    fs = 200.0
    sig, steps = coefficient_like(rng, 1600, 2)
    delays = [3, 9, 9]
    feat = BandFeatures(fs, band_table(fs, 2), window=0.2, hop=0.05, steps=steps, delays=delays)
    cuts = [c for c in range(0, 1600, 4) for _ in (0, 1)]  # every block of 4 and an empty one
    got = push_in_blocks(feat, sig, steps, cuts)
    assert_same(got, direct(sig, fs, 0.2, 0.05, steps, delays))


def test_whole_stream_in_one_push_emits_every_window():
    rng = np.random.default_rng(3)
    fs = 1000.0
    sig = [rng.standard_normal(100_000)]
    feat = BandFeatures(fs, band_table(fs, 1)[:1], window=0.02, hop=0.01, delays=[500])
    got = feat.push(sig)
    assert_same(got, direct(sig, fs, 0.02, 0.01, [1], [500]))
    assert len(got.t) == (100_000 - 500) // 10 - 1
    t, peak, p2p, rms, bands, fresh, lead = got  # a plain NamedTuple
    assert got._replace(t=t + 5.0).rms is rms
    assert fresh.all() and lead is None  # one band: nothing ever leads


def test_scales_multiply_every_feature():
    rng = np.random.default_rng(4)
    sig = [rng.standard_normal(1000), rng.standard_normal(500)]
    bands = band_table(100.0, 1)
    plain = BandFeatures(100.0, bands, 1.0, 0.5, steps=[1, 2]).push(sig)
    scaled = BandFeatures(100.0, bands, 1.0, 0.5, steps=[1, 2], scales=[2.0, 0.25]).push(sig)
    for f in ("peak", "p2p", "rms"):
        np.testing.assert_allclose(getattr(scaled, f), getattr(plain, f) * [2.0, 0.25])


def test_segment_reset_drops_partial_window_and_reanchors_time():
    fs = 100.0
    bands = band_table(fs, 1)[:1]
    feat = BandFeatures(fs, bands, window=0.2, hop=0.1)
    first = feat.push([np.ones(35)])  # windows end at 0.2 and 0.3 s; 5 samples left open
    assert np.allclose(first.t, [0.2, 0.3])
    feat.reset(t0=10.0)
    second = feat.push([np.full(20, 3.0)])
    np.testing.assert_allclose(second.t, [10.2])
    np.testing.assert_allclose(second.rms, [[3.0]])  # nothing of the old segment leaks in
    np.testing.assert_allclose(second.p2p, [[0.0]])


def test_settle_skips_the_segment_start():
    fs = 100.0
    x = np.r_[np.full(35, 100.0), np.ones(65)]
    feat = BandFeatures(fs, band_table(fs, 1)[:1], window=0.2, hop=0.1, settle=25)
    got = feat.push([x])
    np.testing.assert_allclose(got.t, [0.5, 0.6, 0.7, 0.8, 0.9, 1.0])  # first hop kept: 0.3 s
    assert got.peak[0, 0] == 100.0 and got.peak[1, 0] == 1.0


def test_memory_is_bounded_over_a_long_stream():
    rng = np.random.default_rng(5)
    fs = 1000.0
    sig, steps = coefficient_like(rng, 2048, 3)
    feat = BandFeatures(fs, band_table(fs, 3), 0.1, 0.05, steps, [0, 10, 30, 30])
    size = feat.state_bytes
    n = 0
    for _ in range(400):
        n += len(feat.push(sig).t)
    assert feat.state_bytes == size < 2000
    assert n == 400 * 2048 // 50 - 2  # no window lost across 400 pushes


def test_rms_does_not_drift_over_a_long_stream():
    fs = 10_000.0
    i = np.arange(100_000)
    x = np.sqrt(2) * 0.7 * np.sin(2 * np.pi * 50 * i / fs + 0.3)
    feat = BandFeatures(fs, band_table(fs, 1)[:1], window=0.2, hop=0.1)
    for _ in range(200):  # 2000 s of stream
        last = feat.push([x])
    assert last.t[-1] == pytest.approx(2000.0)
    assert last.rms[-1, 0] == pytest.approx(0.7, rel=1e-12)
    assert last.peak[-1, 0] == pytest.approx(0.7 * np.sqrt(2), rel=2e-4)  # sampled crest


def test_a_non_finite_sample_gives_nan_for_its_band_and_windows_only():
    fs = 100.0
    x = np.ones(100)
    x[15] = np.nan
    y = np.ones(100)
    got = BandFeatures(fs, band_table(fs, 1), 0.2, 0.1).push([x, y])
    assert np.isnan(got.rms[:2, 0]).all() and np.isnan(got.peak[:2, 0]).all()  # [0, .2], [.1, .3]
    assert np.isfinite(got.rms[2:, 0]).all() and np.isfinite(got.rms[:, 1]).all()


def test_effective_hop_is_whole_samples():
    feat = BandFeatures(3333.0, band_table(3333.0, 1), window=0.3, hop=0.1)
    assert feat.hop == 333 / 3333.0 and feat.window == 3 * 333 / 3333.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"window": 0.25, "hop": 0.1}, "whole multiple of hop"),
        ({"window": -1.0}, "window must be a positive"),
        ({"hop": 0.0}, "hop must be a positive"),
        ({"hop": 1e-4, "window": 1e-4}, "shorter than one sample"),
        ({"steps": [1]}, "one value per band"),
        ({"steps": [0, 1]}, "steps must be >= 1"),
        ({"scales": [1.0, -1.0]}, "scales must be > 0"),
        ({"settle": -3}, "settle must be"),
    ],
)
def test_bad_arguments_say_what_is_wrong(kwargs, message):
    args = {"fs": 1000.0, "bands": band_table(1000.0, 1), "window": 0.2, "hop": 0.1, **kwargs}
    with pytest.raises(ValueError, match=message):
        BandFeatures(**args)


def test_band_streams_out_of_step_are_refused():
    feat = BandFeatures(1000.0, band_table(1000.0, 1), 0.02, 0.01)
    with pytest.raises(ValueError, match="band streams out of step"):
        for _ in range(10):  # d1 runs on while a1 never comes
            feat.push([np.ones(100), np.ones(0)])


def test_bad_pushes_say_what_is_wrong():
    feat = BandFeatures(1000.0, band_table(1000.0, 1), 0.2, 0.1)
    with pytest.raises(ValueError, match="expected 2 band signals"):
        feat.push([np.ones(4)])
    with pytest.raises(ValueError, match="d1 signal must be 1-D"):
        feat.push([np.ones((2, 2)), np.ones(4)])


def test_push_flat_of_streams_back_to_back_is_push():
    rng = np.random.default_rng(11)
    bands = band_table(1000.0, 4)
    signals, steps = coefficient_like(rng, 6000, 4)
    kw = dict(steps=steps, delays=[3, 9, 20, 50, 40], scales=[1.0, 0.5, 2.0, 1.0, 3.0], settle=30)
    by_band = BandFeatures(1000.0, bands, 0.2, 0.05, **kw)
    flat = BandFeatures(1000.0, bands, 0.2, 0.05, **kw)
    for lo, hi in [(0, 64), (64, 1000), (1000, 1001), (1001, 6000)]:
        parts = [s[lo // st : hi // st] for s, st in zip(signals, steps, strict=True)]
        bounds = np.cumsum([0] + [len(p) for p in parts])
        want = by_band.push(parts)
        got = flat.push_flat(np.concatenate(parts), bounds)
        for field in ("t", "peak", "p2p", "rms"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    assert len(want.t) > 10


def test_batches_keep_their_values_after_later_pushes():
    rng = np.random.default_rng(12)
    feat = BandFeatures(1000.0, band_table(1000.0, 2), 0.1, 0.05)
    x = [rng.standard_normal(3000) for _ in range(3)]
    first = feat.push([s[:1000] for s in x])
    kept = first.rms.copy()
    later = feat.push([s[1000:] for s in x])  # more windows than any push before
    assert len(later.t) > len(first.t) > 0
    np.testing.assert_array_equal(first.rms, kept)
    assert not np.shares_memory(first.rms, later.rms)


def _handed_out(feat, signals, steps, cuts):
    """Push in blocks cut at input samples ``cuts``; return ``{(t, band): (features, cut)}``
    for every value a batch marked fresh (whole rows and lead rows), the input sample count
    ``cut`` at which it came, and the whole rows."""
    handed, rows, prev = {}, [], 0
    for c in [*cuts, None]:
        batch = feat.push([s[prev // st:(len(s) if c is None else c // st)]
                           for s, st in zip(signals, steps, strict=True)])
        rows.append(batch)
        for part in (batch, batch.lead):
            if part is None:
                continue
            for k, t in enumerate(part.t):
                for b in range(len(signals)):
                    value = (part.peak[k, b], part.p2p[k, b], part.rms[k, b])
                    if part.fresh[k, b]:
                        assert (t, b) not in handed, "a value is handed out once"
                        handed[t, b] = (value, c)
                    elif not np.isnan(value[0]):  # held before: the same value again
                        assert handed[t, b][0] == value
        prev = c
    return handed, concat(rows)


@pytest.mark.parametrize("seed", range(4))
def test_each_band_hands_out_each_window_once_as_soon_as_it_covers_it(seed):
    rng = np.random.default_rng(200 + seed)
    fs, n = 1000.0, 30_000
    signals, steps = coefficient_like(rng, n, 4)
    delays = rng.integers(0, 400, len(steps))
    feat = BandFeatures(fs, band_table(fs, 4), 0.2, 0.05, steps=steps, delays=delays)
    cuts = np.sort(rng.choice(np.arange(1, n), 400, replace=False)).tolist()
    handed, rows = _handed_out(feat, signals, steps, cuts)
    t, *features = direct(signals, fs, 0.2, 0.05, steps, delays)
    assert_same(rows, (t, *features))  # whole rows as before
    assert rows.fresh.sum() < rows.fresh.size  # some values came ahead, in lead rows
    ends = [*cuts, n]
    for k, tk in enumerate(t):
        end = round(tk * fs)  # window end, input samples
        for b, (st, d) in enumerate(zip(steps, delays, strict=True)):
            value, cut = handed.pop((tk, b))
            np.testing.assert_allclose(value, [f[k, b] for f in features], rtol=1e-12)
            i = ends.index(n if cut is None else cut)
            assert ends[i] // st * st - d >= end  # this push covered the window ...
            assert i == 0 or ends[i - 1] // st * st - d < end  # ... the one before did not
    assert all(tt > t[-1] for tt, _ in handed)  # the rest lead the last whole row
