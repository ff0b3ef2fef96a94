"""The streaming DWT and band synthesis against pywt on random signals and block sizes."""

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import pywt

from monitor.dsp.dwt import BandSynthesis, StreamingDWT


def wavedec_zero(x, wavelet, levels):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pywt warns when levels exceed its boundary rule
        return pywt.wavedec(x, wavelet, mode="zero", level=levels)


def random_blocks(rng, x):
    """x cut into pieces of random sizes, including empty, single and odd ones."""
    cuts = np.sort(rng.integers(0, len(x) + 1, size=rng.integers(1, 12)))
    blocks = np.split(x, cuts)
    blocks.insert(int(rng.integers(0, len(blocks) + 1)), x[:0])
    return blocks


def push_all(dwt, blocks):
    outs = [dwt.push(b) for b in blocks]
    details = [np.concatenate([o.details[j] for o in outs]) for j in range(dwt.levels)]
    return details, np.concatenate([o.approx for o in outs])


def assert_matches_pywt(x, details, approx, wavelet, levels):
    n = len(x)
    ref = wavedec_zero(x, wavelet, levels)
    tol = 1e-12 * max(np.max(np.abs(x)), 1e-300)
    for j in range(1, levels + 1):
        assert len(details[j - 1]) == n >> j
        np.testing.assert_allclose(details[j - 1], ref[-j][: n >> j], rtol=0, atol=tol)
    assert len(approx) == n >> levels
    np.testing.assert_allclose(approx, ref[0][: n >> levels], rtol=0, atol=tol)


@pytest.mark.parametrize("wavelet", [f"db{k}" for k in range(1, 11)] + ["sym4"])
def test_any_block_sizes_give_the_first_coefficients_of_wavedec(wavelet):
    rng = np.random.default_rng(abs(hash(wavelet)) % 2**32)
    for levels in range(1, 11):
        x = rng.standard_normal(int(rng.integers(1, 2500))) * 10.0 ** rng.uniform(-3, 3)
        dwt = StreamingDWT(wavelet, levels)
        details, approx = push_all(dwt, random_blocks(rng, x))
        assert dwt.n_samples == len(x)
        assert_matches_pywt(x, details, approx, wavelet, levels)


def test_float32_input_is_transformed_in_float64():
    rng = np.random.default_rng(1)
    x32 = rng.standard_normal(3001).astype(np.float32)
    dwt = StreamingDWT("db5", 6)
    details, approx = push_all(dwt, random_blocks(rng, x32))
    assert approx.dtype == np.float64
    assert_matches_pywt(x32.astype(np.float64), details, approx, "db5", 6)


def test_long_block_crosses_internal_chunks_like_small_blocks():
    x = np.random.default_rng(2).standard_normal(50_001)
    whole = StreamingDWT("db5", 9).push(x)
    details, approx = push_all(StreamingDWT("db5", 9), np.array_split(x, 37))
    assert_matches_pywt(x, whole.details, whole.approx, "db5", 9)
    for a, b in zip(whole.details + (whole.approx,), details + [approx], strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("size", [256, 255, 257, 3])
def test_small_and_odd_blocks_give_the_first_coefficients_of_wavedec(size):
    # small blocks leave the deep levels a coefficient or none per push; odd ones carry a
    # pending sample into the next push at every level
    x = np.random.default_rng(size).standard_normal(20 * size + 1)
    blocks = [x[i : i + size] for i in range(0, len(x), size)]
    details, approx = push_all(StreamingDWT("db5", 9), blocks)
    assert_matches_pywt(x, details, approx, "db5", 9)
    dwt, flat = StreamingDWT("db5", 9), StreamingDWT("db5", 9)
    for block in blocks:  # the pipeline's way: the same coefficients, back to back
        out = dwt.push(block)
        np.testing.assert_array_equal(flat.push_flat(block)[0],
                                      np.concatenate([*out.details, out.approx]))


# db2, db3 and db5: the first and last step fused with the other passes (the first into the
# even or the odd samples); db1: the first only; sym4: the filter bank, neither. (A program
# that reads ahead, as db6's, is equal to rounding only: the zeros it reads ahead of the data
# cancel algebraically, not to the bit.)
@pytest.mark.parametrize("wavelet", ["db1", "db2", "db3", "db5", "sym4"])
def test_every_block_cut_gives_the_same_coefficients_to_the_bit(wavelet):
    x = np.random.default_rng(11).standard_normal(5001)
    whole = StreamingDWT(wavelet, 7).push(x)
    rng = np.random.default_rng(12)
    for blocks in (np.array_split(x, 19), random_blocks(rng, x), [x[i : i + 1] for i in
                                                                  range(300)] + [x[300:]]):
        details, approx = push_all(StreamingDWT(wavelet, 7), blocks)
        for a, b in zip(whole.details + (whole.approx,), details + [approx], strict=True):
            np.testing.assert_array_equal(a, b)
    assert_matches_pywt(x, whole.details, whole.approx, wavelet, 7)


_SYNTHESIS_FIRST = """
import numpy as np
from monitor.dsp.dwt import BandSynthesis, StreamingDWT
BandSynthesis("db5", 3).push_samples(StreamingDWT("db5", 3), np.zeros(100))
"""
_CUTS = """
import numpy as np
from monitor.dsp.dwt import StreamingDWT
x = np.random.default_rng(11).standard_normal(5001)
whole = StreamingDWT("db5", 7).push(x)
dwt = StreamingDWT("db5", 7)
parts = [dwt.push(b) for b in np.array_split(x, 19)]
cut = [np.concatenate([p.details[j] for p in parts]) for j in range(7)]
print(all(np.array_equal(a, b) for a, b in zip(whole.details, cut, strict=True)))
"""


def test_the_coefficients_do_not_depend_on_which_kernel_compiled_first(tmp_path):
    # Compiled into numba's cache first as part of the band synthesis, the analysis once
    # fused a product into a multiply-add in one of its loops and not in another: loaded
    # from that cache, its coefficients depended on the cuts in the last bit.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    for code in (_SYNTHESIS_FIRST, _CUTS):
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "True"


def test_single_samples_and_empty_blocks():
    x = np.random.default_rng(3).standard_normal(70)
    dwt = StreamingDWT("db3", 3)
    outs = [dwt.push(x[i : i + 1]) for i in range(len(x))] + [dwt.push([])]
    assert [len(o.details[0]) for o in outs[:6]] == [0, 1, 0, 1, 0, 1]
    details = [np.concatenate([o.details[j] for o in outs]) for j in range(3)]
    assert_matches_pywt(x, details, np.concatenate([o.approx for o in outs]), "db3", 3)


def test_reset_starts_a_fresh_stream():
    rng = np.random.default_rng(4)
    dwt = StreamingDWT("db5", 4)
    dwt.push(rng.standard_normal(777))
    dwt.reset()
    assert dwt.n_samples == 0
    x = rng.standard_normal(1000)
    details, approx = push_all(dwt, random_blocks(rng, x))
    assert_matches_pywt(x, details, approx, "db5", 4)


@pytest.mark.parametrize("dtype", [np.int16, np.int64, ">f8", "<f4"])
def test_integer_and_non_native_samples_are_accepted(dtype):
    x = np.arange(-50, 50).astype(dtype)
    out = StreamingDWT("db2", 2).push(x[::-1][::-1])
    assert_matches_pywt(x.astype(float), out.details, out.approx, "db2", 2)


def test_strided_block_is_the_same_as_its_copy():
    x = np.random.default_rng(6).standard_normal(2000)
    a = StreamingDWT("db5", 3).push(x[::2])
    b = StreamingDWT("db5", 3).push(x[::2].copy())
    np.testing.assert_array_equal(a.approx, b.approx)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_sample_raises_and_leaves_the_state_alone(bad):
    rng = np.random.default_rng(5)
    x = rng.standard_normal(600)
    dwt = StreamingDWT("db5", 3)
    first = dwt.push(x[:300])
    block = x[300:].copy()
    block[17] = bad
    with pytest.raises(ValueError, match="non-finite.*index 17"):
        dwt.push(block)
    assert dwt.n_samples == 300
    rest = dwt.push(x[300:])
    details = [np.concatenate([a, b]) for a, b in zip(first.details, rest.details, strict=True)]
    assert_matches_pywt(x, details, np.concatenate([first.approx, rest.approx]), "db5", 3)


@pytest.mark.parametrize(("wavelet", "levels"), [("db1", 1), ("db5", 4), ("db5", 9), ("db10", 6)])
def test_push_flat_gives_the_coefficients_of_push_back_to_back(wavelet, levels):
    rng = np.random.default_rng(levels)
    x = rng.standard_normal(9000)
    flat_dwt, dwt = StreamingDWT(wavelet, levels), StreamingDWT(wavelet, levels)
    blocks = random_blocks(rng, x) + [x[:0], x[:1], x[:5000]]  # the last outgrows the buffer
    x = np.concatenate(blocks)
    parts = []
    for block in blocks:
        coef, bounds = flat_dwt.push_flat(block)
        out = dwt.push(block)
        assert bounds[0] == 0 and bounds[-1] == len(coef)
        levels_out = [coef[bounds[j] : bounds[j + 1]] for j in range(levels + 1)]
        for got, want in zip(levels_out, (*out.details, out.approx), strict=True):
            np.testing.assert_array_equal(got, want)
        parts.append([c.copy() for c in levels_out])  # the next push reuses the buffer
    details = [np.concatenate([p[j] for p in parts]) for j in range(levels)]
    assert_matches_pywt(x, details, np.concatenate([p[-1] for p in parts]), wavelet, levels)


def test_push_flat_of_sizes_seen_before_and_new_ones_gives_push():
    # A size met again after the buffer grew, and more sizes than push_flat keeps results for.
    rng = np.random.default_rng(11)
    sizes = [300, 301, 300, 5000, 300, 301] + list(range(1, 40)) + [300, 9000, 1, 300]
    x = rng.standard_normal(sum(sizes))
    flat_dwt, dwt = StreamingDWT("db5", 9), StreamingDWT("db5", 9)
    for block in np.split(x, np.cumsum(sizes)[:-1]):
        coef, bounds = flat_dwt.push_flat(block)
        out = dwt.push(block)
        np.testing.assert_array_equal(coef, np.concatenate([*out.details, out.approx]))
        assert bounds.tolist() == np.cumsum([0] + [len(c) for c in (*out.details,
                                                                     out.approx)]).tolist()


def test_push_flat_reuses_one_buffer_and_keeps_its_bounds_read_only():
    dwt = StreamingDWT("db5", 6)
    x = np.random.default_rng(7).standard_normal(8192)
    first, bounds = dwt.push_flat(x[:4096])
    second, again = dwt.push_flat(x[4096:])
    assert np.shares_memory(first, second) and again is bounds
    with pytest.raises(ValueError, match="read-only"):
        bounds[0] = 1
    block = x[:100].copy()
    block[3] = np.nan
    with pytest.raises(ValueError, match="non-finite.*index 3"):
        dwt.push_flat(block)
    assert dwt.n_samples == 8192


@pytest.mark.parametrize(
    ("block", "match"),
    [(np.zeros((4, 2)), "1-D"), (np.ones(4) + 1j, "real"), (np.array(["a"]), "real")],
)
def test_bad_blocks_are_clear_value_errors(block, match):
    with pytest.raises(ValueError, match=match):
        StreamingDWT("db5", 2).push(block)


@pytest.mark.parametrize("levels", [0, -1, 2.5, True])
def test_levels_below_one_or_fractional_are_rejected(levels):
    with pytest.raises(ValueError, match="levels"):
        StreamingDWT("db5", levels)


def test_unknown_wavelet_is_a_value_error():
    with pytest.raises(ValueError, match="unknown wavelet 'db99x'"):
        StreamingDWT("db99x", 3)


def test_levels_deeper_than_the_data_just_produce_no_coefficients_yet():
    # Any depth is a valid transform: level 12 yields its first coefficient after 4096 samples.
    dwt = StreamingDWT("db1", 12)
    assert len(dwt.push(np.ones(4095)).approx) == 0
    out = dwt.push(np.ones(1))
    assert out.approx.tolist() == pytest.approx([2**6])


def band_reference(x, wavelet, levels):
    """pywt.waverec of each band alone (d1 … dL, aL), aligned with x."""
    ref = wavedec_zero(x, wavelet, levels)
    out = []
    for b in range(levels + 1):
        keep = 0 if b == levels else levels - b  # wavedec order is aL, dL, …, d1
        coeffs = [c if i == keep else np.zeros_like(c) for i, c in enumerate(ref)]
        out.append(pywt.waverec(coeffs, wavelet, mode="zero")[: len(x)])
    return out


def synthesize(wavelet, levels, blocks):
    dwt, syn = StreamingDWT(wavelet, levels), BandSynthesis(wavelet, levels)
    outs = [syn.push(dwt.push(b)) for b in blocks]
    assert all(len({len(s) for s in o}) == 1 for o in outs)  # all bands advance together
    return syn, [np.concatenate([o[b] for o in outs]) for b in range(levels + 1)]


@pytest.mark.parametrize("wavelet", ["db1", "db2", "db5", "db8", "db10", "sym4"])
def test_each_band_is_waverec_of_that_band_alone_delayed(wavelet):
    rng = np.random.default_rng(11)
    for levels in (1, 2, 5, 7):
        x = rng.standard_normal(1001 + 20 * 2**levels)  # longer than the deepest delay
        syn, bands = synthesize(wavelet, levels, random_blocks(rng, x))
        ref = band_reference(x, wavelet, levels)
        for b, (got, want) in enumerate(zip(bands, ref, strict=True)):
            assert len(got) == len(x) - 1
            # Causal: every band sample after the delay is final, up to the stream's end.
            delay = int(syn.delays[b])
            interior = len(got) - delay
            np.testing.assert_allclose(
                got[delay : delay + interior], want[:interior], rtol=0, atol=1e-12
            )


def test_delays_follow_the_filter_length_and_depth():
    # (F − 1)(2^j − 1) − 1 samples for band dj (and aL with j = L), F = 10 taps for db5
    assert BandSynthesis("db5", 6).delays.tolist() == [8, 26, 62, 134, 278, 566, 566]
    assert BandSynthesis("db1", 3).delays.tolist() == [0, 2, 6, 6]


@pytest.mark.parametrize("wavelet", ["db3", "db5"])
def test_aligned_sum_of_all_bands_is_the_input(wavelet):
    rng = np.random.default_rng(12)
    x = rng.standard_normal(5000)
    syn, bands = synthesize(wavelet, 6, random_blocks(rng, x))
    d = syn.delays
    n = len(bands[0]) - d.max()
    total = sum(band[k : k + n] for band, k in zip(bands, d, strict=True))
    np.testing.assert_allclose(total, x[:n], rtol=0, atol=1e-12 * np.max(np.abs(x)))


def test_band_synthesis_reset_and_long_blocks_match_small_blocks():
    rng = np.random.default_rng(13)
    x = rng.standard_normal(20_000)
    dwt, syn = StreamingDWT("db5", 9), BandSynthesis("db5", 9)
    syn.push(dwt.push(rng.standard_normal(333)))
    dwt.reset()
    syn.reset()
    whole = syn.push(dwt.push(x))
    _, parts = synthesize("db5", 9, np.array_split(x, 29))
    for a, b in zip(whole, parts, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


def test_push_samples_is_push_then_synthesis_in_one_call():
    rng = np.random.default_rng(14)
    x = rng.standard_normal(3001).astype(np.float32)
    dwt_a, syn_a = StreamingDWT("db5", 4), BandSynthesis("db5", 4)
    dwt_b, syn_b = StreamingDWT("db5", 4), BandSynthesis("db5", 4)
    for block in random_blocks(rng, x):
        coeffs, bands = syn_a.push_samples(dwt_a, block)
        ref = dwt_b.push(block)
        for a, b in zip(
            coeffs.details + (coeffs.approx,), ref.details + (ref.approx,), strict=True
        ):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(bands, np.array(syn_b.push(ref)).reshape(bands.shape))
    assert dwt_a.n_samples == 3001
    with pytest.raises(ValueError, match="non-finite"):
        syn_a.push_samples(dwt_a, [1.0, np.nan])
    with pytest.raises(ValueError, match="does not match"):
        syn_a.push_samples(StreamingDWT("db5", 3), x)
    dwt_a.reset()
    with pytest.raises(ValueError, match="reset both together"):
        syn_a.push_samples(dwt_a, x)


def test_coefficients_out_of_order_are_rejected():
    dwt, syn = StreamingDWT("db5", 3), BandSynthesis("db5", 3)
    first = dwt.push(np.ones(10))
    second = dwt.push(np.ones(7))
    syn.push(first)
    syn.push(second)
    with pytest.raises(ValueError, match="not the next block"):
        syn.push(dwt.push(np.ones(2))._replace(approx=np.ones(5)))
    with pytest.raises(ValueError, match="3 detail levels"):
        syn.push(StreamingDWT("db5", 2).push(np.ones(8)))
