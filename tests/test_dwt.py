"""The streaming DWT and band synthesis against pywt on random signals and block sizes."""

import warnings

import numpy as np
import pytest
import pywt

from monitor.dwt import StreamingDWT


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


def test_integer_samples_are_accepted():
    x = np.arange(-50, 50)
    out = StreamingDWT("db2", 2).push(x)
    assert_matches_pywt(x.astype(float), out.details, out.approx, "db2", 2)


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
