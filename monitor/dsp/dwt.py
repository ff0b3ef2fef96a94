"""Streaming causal dyadic wavelet transform (lifting scheme) and single-band synthesis.

`StreamingDWT` is the zero-initialised causal stream of ``pywt.wavedec(x, wavelet,
mode="zero", level=L)``: after n samples, pushed in blocks of any sizes, level j has
produced exactly its first ⌊n/2^j⌋ coefficients (coefficient k of level j depends on
samples up to 2^j·(k+1) − 1 only, so nothing waits for the right edge). Any L ≥ 1 is
valid; how deep a decomposition is useful for a feature window is the caller's concern.

`BandSynthesis` turns the coefficients back into one signal per band at the input rate: the
band signal of ``dj`` (or ``aL``) alone, as ``pywt.waverec`` gives it with all other bands
zeroed, delayed by a known whole number of samples per band (`BandSynthesis.delays`).

Both run one compiled call per block for all levels (numba, ``cache=True``) and keep their
state in two arrays allocated once, one of int64 and one of float64 (numba's dispatcher
costs some 25 ns per array argument); a long block is processed in chunks of `CHUNK`
samples so the working set stays in cache. `StreamingDWT.push_flat` writes the coefficients into a
buffer reused from block to block, for callers that consume them at once (the pipeline's
coefficients mode). The kernels allocate nothing and run without numba's
reference counting (``_nrt=False``): on every array view it costs atomic operations, which
at 9 levels per block weighed as much as the arithmetic of the deep levels.

A level runs its lifting program as passes over the level's pairs laid out contiguously
(even and odd samples in two arrays), one vectorised loop per step; the first step rides on
the split of the input into pairs and a one-tap last step on the scaling of the details; a
level's approximation is the next level's input unscaled, straight from its work channels
(two sets, for even and odd levels), its scaling carried into the deeper levels' outputs.
Every coefficient is the same expression whatever the block sizes, so a stream gives the
same coefficients to the bit however it is cut (for programs that do not read ahead).

Non-finite samples are rejected (`ValueError`, state untouched): upstream health checks
flag them, and one NaN would otherwise poison every band for the filter's memory.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pywt
from numba import njit

from monitor.dsp import lifting

#: Input samples per internal chunk (a power of two).
CHUNK = 4096
#: Results `StreamingDWT.push_flat` keeps for reuse, one per coefficient count (a stream of
#: equal blocks takes one or two).
_VIEWS = 16
#: Leading integers of an encoded program (`_encode`, layout in `_analysis`).
_HEADER = 10


class DWTOutput(NamedTuple):
    """The coefficients a block produced.

    Attributes
    ----------
    details : tuple of ndarray
        ``details[j-1]``: the new level-j detail coefficients (float64), j = 1 … L.
    approx : ndarray
        The new level-L approximation coefficients (float64).
    """

    details: tuple[np.ndarray, ...]
    approx: np.ndarray


def _check_levels(levels) -> int:
    if isinstance(levels, bool) or int(levels) != levels or levels < 1:
        raise ValueError(f"levels must be a whole number >= 1, got {levels!r}")
    return int(levels)


#: The sample types the kernels take as they are (native byte order).
_FLOATS = (np.dtype(np.float64), np.dtype(np.float32))


def _is_block(x) -> bool:
    """x is a block the kernels take as it is. `StreamingDWT.push_flat` inlines this test:
    at 256-sample blocks each Python call weighs against the transform's own time."""
    return (type(x) is np.ndarray and x.ndim == 1 and x.dtype in _FLOATS
            and x.flags.c_contiguous)


def _as_block(x) -> np.ndarray:
    """x as a contiguous 1-D float32/float64 array, or a ValueError saying what is wrong."""
    if _is_block(x):
        return x
    x = np.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"a block must be a 1-D array of samples, got shape {x.shape}")
    if x.dtype not in (np.float32, np.float64):
        if x.dtype.kind not in "biuf":
            raise ValueError(f"samples must be real numbers, got dtype {x.dtype}")
        x = x.astype(np.float64)
    return np.ascontiguousarray(x)


def _nonfinite_error(x: np.ndarray) -> ValueError:
    bad = np.flatnonzero(~np.isfinite(x))
    return ValueError(
        f"block has {bad.size} non-finite sample(s), first at index {bad[0]} "
        f"({x[bad[0]]!r}); the transform state is unchanged"
    )


def _encode(prog: lifting.Program) -> tuple[np.ndarray, np.ndarray]:
    """The program as (int64, float64) arrays for the kernel; layout in `_analysis`."""
    before, after = prog.support()
    steps, margins = prog.steps, prog.margins()
    s0, sn = steps[0], steps[-1]
    # A first step x[2n+t] += c·x[2n+1−t] runs as the input is split into pairs, and a last
    # one-tap step into the detail channel as the details are scaled: two passes over memory
    # fewer (both for db2–db5 and db7, the first only for db1, db6 and db8–db10).
    first = int(len(steps) > 1 and {s0.target, s0.source} == {0, 1}
                and s0.offsets == (0,) and margins[0] == (0, 0))
    last = int(len(steps) > 1 + first and sn.target == prog.detail.channel
               and sn.target != prog.approx.channel and len(sn.offsets) == 1)
    ints = [prog.n_channels, len(steps), before, after]
    ints += [prog.approx.channel, prog.approx.offset, prog.detail.channel, prog.detail.offset]
    ints += [first * (1 + s0.target), last]
    offsets, coefs, start = [], [prog.approx.scale, prog.detail.scale], 0
    for s, (lo, hi) in zip(steps, margins, strict=True):
        ints += [s.target, s.source, len(s.offsets), start, lo, hi]
        offsets += s.offsets
        coefs += s.coefs
        start += len(s.offsets)
    return np.array(ints + offsets, dtype=np.int64), np.array(coefs, dtype=np.float64)


@njit(cache=True, nogil=True, fastmath={"reassoc"}, _nrt=False)
def _all_finite(x):
    # x − x is 0 for finite x and NaN otherwise; reassociation lets the sum vectorise.
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] - x[i]
    return s == 0.0


@njit(cache=True, nogil=True, fastmath={"contract"}, _nrt=False)
def _steps(work, size, pi, pf):
    """The lifting steps in place on ``work[:, :size]``, each over its valid range, but a
    first and a last step that `_level` fuses with its other passes."""
    nsteps = pi[1]
    taps0 = _HEADER + 6 * nsteps
    for s in range(int(pi[8] > 0), nsteps - pi[9]):
        b = _HEADER + 6 * s
        tgt = work[pi[b]]
        srcc = work[pi[b + 1]]
        lo = pi[b + 4]
        hi = size - pi[b + 5]
        # Zero-based views keep every index provably non-negative (no wraparound checks),
        # which lets the loops vectorise.
        tv = tgt[lo:hi]
        first = pi[b + 3]
        ntaps = pi[b + 2]
        t = 0
        while t + 1 < ntaps:  # two taps per pass: half the memory traffic
            c0 = pf[2 + first + t]
            c1 = pf[3 + first + t]
            s0 = srcc[lo + pi[taps0 + first + t] : hi + pi[taps0 + first + t]]
            s1 = srcc[lo + pi[taps0 + first + t + 1] : hi + pi[taps0 + first + t + 1]]
            for i in range(hi - lo):
                tv[i] += c0 * s0[i] + c1 * s1[i]
            t += 2
        if t < ntaps:
            c0 = pf[2 + first + t]
            s0 = srcc[lo + pi[taps0 + first + t] : hi + pi[taps0 + first + t]]
            for i in range(hi - lo):
                tv[i] += c0 * s0[i]


@njit(cache=True, nogil=True, fastmath={"contract"}, _nrt=False)
def _split_pairs(src, en, on, n, fused, c):
    """en[p], on[p] = src[2p], src[2p + 1] for p < n, with the program's first step
    en += c·on (fused = 1) or on += c·en (fused = 2) applied on the way."""
    if fused == 1:
        for p in range(n):
            en[p] = src[2 * p] + c * src[2 * p + 1]
            on[p] = src[2 * p + 1]
    elif fused == 2:
        for p in range(n):
            en[p] = src[2 * p]
            on[p] = src[2 * p + 1] + c * src[2 * p]
    else:
        for p in range(n):  # one loop: the two loads of a pair vectorise as one
            en[p] = src[2 * p]
            on[p] = src[2 * p + 1]


@njit(cache=True, nogil=True, fastmath={"contract"}, _nrt=False)
def _level(src, m, j, hist, work, pi, pf, dst_d, d0, sd):
    """One level on ``m`` new input samples; returns the number of new coefficient pairs.

    Their details, scaled by ``sd``, go to dst_d[d0:]; their approximation stays unscaled
    in ``work[pi[4], H + pi[5]:][:npairs]``, the next level's input as it is. The lifting is
    linear, so the scalings of the levels above are carried in ``sd`` (`_analysis`) rather
    than applied to the samples: no pass of their own, and no product that could fuse with
    a step's sum in one place and not in another.

    hist[j] holds the last H input pairs (even, odd; after a fused first step) and the
    pending odd-count sample; the pending flag lives in hist[j, 2H + 1].
    """
    nch, nsteps, h, r = pi[0], pi[1], pi[2], pi[3]
    pend = int(hist[j, 2 * h + 1])
    total = pend + m
    npairs = total // 2
    if total % 2 == 1 and m > 0:
        last = src[m - 1]
    else:
        last = hist[j, 2 * h]
    if npairs > 0:
        # Zero-based views keep every index provably non-negative (no wraparound checks),
        # which lets the loops vectorise.
        e = work[0]
        o = work[1]
        size = h + npairs + r
        hv = hist[j]
        for i in range(h):
            e[i] = hv[i]
            o[i] = hv[h + i]
        en = e[h : h + npairs]
        on = o[h : h + npairs]
        fused = pi[8]
        c = pf[2]  # the first step's tap
        if pend == 1:
            a = hv[2 * h]
            b = src[0]
            en[0] = a + c * b if fused == 1 else a
            on[0] = b + c * a if fused == 2 else b
            _split_pairs(src[1:], en[1:], on[1:], npairs - 1, fused, c)
        else:
            _split_pairs(src, en, on, npairs, fused, c)
        # Read-ahead of the steps meets zeros: those inputs carry no net weight. (Loops, not
        # slice assignments: numba's cost about 50 ns each, as much as a deep level's work.)
        for i in range(h + npairs, size):
            e[i] = 0.0
            o[i] = 0.0
        for ch in range(2, nch):
            wc = work[ch]
            for i in range(size):
                wc[i] = 0.0
        for i in range(h):
            hv[i] = e[npairs + i]
            hv[h + i] = o[npairs + i]
        _steps(work, size, pi, pf)
        rd = h + pi[7]  # where the details read their channel
        ov = dst_d[d0 : d0 + npairs]
        dv = work[pi[6], rd : rd + npairs]
        if pi[9] == 0:
            for p in range(npairs):
                ov[p] = sd * dv[p]
        else:
            # The last step (one tap, into the detail channel) with the scaling: the same
            # expression as `_steps` would evaluate, so the same result to the bit.
            b = _HEADER + 6 * (nsteps - 1)
            first = pi[b + 3]
            c0 = pf[2 + first]
            at = rd + pi[_HEADER + 6 * nsteps + first]
            s0 = work[pi[b + 1], at : at + npairs]
            for p in range(npairs):
                ov[p] = sd * (dv[p] + c0 * s0[p])
    hist[j, 2 * h] = last
    hist[j, 2 * h + 1] = total % 2
    return npairs


#: Leading integers of an analysis state (`_analysis_state`): levels, history row length,
#: work channels, work row length, pairs per chunk, program floats.
_STATE = 6


def _analysis_state(levels: int, pi: np.ndarray, pf: np.ndarray, before: int, after: int,
                    n_channels: int) -> tuple[np.ndarray, np.ndarray]:
    """An analysis's whole state as one int64 and one float64 array (`_analysis` carves
    them): every array a kernel takes costs numba's dispatcher a fixed time per call, which
    at 256-sample blocks weighed as much as a deep level."""
    cpairs = CHUNK // 2
    h2, width = 2 * before + 2, before + cpairs + after
    head = [levels, h2, n_channels, width, cpairs, pf.shape[0]]
    ints = np.concatenate([np.array(head, np.int64), np.zeros(2 * levels + 4, np.int64), pi])
    floats = np.zeros(levels * h2 + 2 * n_channels * width + pf.shape[0])
    floats[floats.shape[0] - pf.shape[0] :] = pf
    return ints, floats


@njit(cache=True, nogil=True, _nrt=False)
def _carve(ints, floats):
    """The views (pos, hist, work, pi, pf) of an `_analysis_state`; work holds two sets of
    channels, for levels of even and odd j (a level reads its input from the other's)."""
    levels, h2, nch, width, npf = ints[0], ints[1], ints[2], ints[3], ints[5]
    pos = ints[_STATE : _STATE + 2 * levels + 4]
    pi = ints[_STATE + 2 * levels + 4 :]
    a = levels * h2
    b = a + 2 * nch * width
    hist = floats[:a].reshape((levels, h2))
    work = floats[a:b].reshape((2, nch, width))
    return pos, hist, work, pi, floats[b : b + npf]


@njit(cache=True, nogil=True, _nrt=False)
def _analysis(x, out, ints, floats):
    """Push block x through all levels, writing the new coefficients into ``out``.

    ``ints``, ``floats``: the state (`_analysis_state`). Its ``pos`` (int64, 2L + 4):
    pos[0] counts the samples so far; the kernel writes the bounds of the block's
    coefficients in ``out`` to pos[1 : L + 3] (level-j details between pos[j] and
    pos[j + 1], the approximation between pos[L + 1] and pos[L + 2]); the rest is scratch.
    Returns the number of coefficients written; touching nothing, −1 if x has a non-finite
    sample and −2 if ``out`` is shorter than len(x) + L + 1.

    Program layout (`_encode`): pi = [n_channels, n_steps, before, after, approx channel,
    approx offset, detail channel, detail offset, first step fused (0: no, 1 + its target
    channel), last step fused (0, 1), then per step (target, source, n_taps, first tap, lo,
    hi), then the tap offsets]; pf = [approx scale, detail scale, taps...].
    """
    pos, hist, work, pi, pf = _carve(ints, floats)
    levels = hist.shape[0]
    n = x.shape[0]
    if out.shape[0] < n + levels + 1:
        return -2
    if not _all_finite(x):
        return -1
    n0 = pos[0]
    n1 = n0 + n
    bounds = pos[1 : levels + 3]
    at = pos[levels + 3 :]
    bounds[0] = 0
    for j in range(levels):
        at[j] = bounds[j]
        bounds[j + 1] = bounds[j] + (n1 >> (j + 1)) - (n0 >> (j + 1))
    at[levels] = bounds[levels]
    bounds[levels + 1] = bounds[levels] + (n1 >> levels) - (n0 >> levels)
    cpairs = ints[4]
    sa = pf[0]
    ach, ra = pi[4], pi[2] + pi[5]  # where a level leaves its approximation
    for c0 in range(0, n, 2 * cpairs):
        m = min(2 * cpairs, n - c0)
        above = 1.0  # the scalings of the approximations above the level
        k = _level(x[c0 : c0 + m], m, 0, hist, work[0], pi, pf, out, at[0], pf[1])
        at[0] += k
        for j in range(1, levels):
            above *= sa
            src = work[(j - 1) % 2, ach, ra : ra + k]
            k = _level(src, k, j, hist, work[j % 2], pi, pf, out, at[j], pf[1] * above)
            at[j] += k
        above *= sa
        dst = out[at[levels] : at[levels] + k]
        last = work[(levels - 1) % 2, ach, ra : ra + k]
        for i in range(k):
            dst[i] = above * last[i]
        at[levels] += k
    pos[0] = n1
    return bounds[levels + 1]


@njit(cache=True, nogil=True, fastmath={"contract"}, _nrt=False)
def _upsample(src, cnt, hist, ext, dst, filt):
    """dst[:2·cnt] = the 2× upsampling FIR ``filt`` on src[:cnt], full convolution.

    dst[2k + p] = Σ_t filt[2t + p]·c[k − t]; ``hist`` carries the last len(filt)/2 − 1
    inputs across calls. Taps go four per pass over the data, to spare loads and stores.
    """
    h = hist.shape[0]
    for i in range(h):
        ext[i] = hist[i]
    for i in range(cnt):
        ext[h + i] = src[i]
    for i in range(h):
        hist[i] = ext[cnt + i]
    ntaps = h + 1
    t = 0
    while t < ntaps:
        if t + 4 <= ntaps:
            s0 = ext[h - t : h - t + cnt]
            s1 = ext[h - t - 1 : h - t - 1 + cnt]
            s2 = ext[h - t - 2 : h - t - 2 + cnt]
            s3 = ext[h - t - 3 : h - t - 3 + cnt]
            e0, e1, e2, e3 = filt[2 * t], filt[2 * t + 2], filt[2 * t + 4], filt[2 * t + 6]
            o0, o1, o2, o3 = filt[2 * t + 1], filt[2 * t + 3], filt[2 * t + 5], filt[2 * t + 7]
            if t == 0:
                for k in range(cnt):
                    dst[2 * k] = e0 * s0[k] + e1 * s1[k] + e2 * s2[k] + e3 * s3[k]
                    dst[2 * k + 1] = o0 * s0[k] + o1 * s1[k] + o2 * s2[k] + o3 * s3[k]
            else:
                for k in range(cnt):
                    dst[2 * k] += e0 * s0[k] + e1 * s1[k] + e2 * s2[k] + e3 * s3[k]
                    dst[2 * k + 1] += o0 * s0[k] + o1 * s1[k] + o2 * s2[k] + o3 * s3[k]
            t += 4
        else:
            s0 = ext[h - t : h - t + cnt]
            e0 = filt[2 * t]
            o0 = filt[2 * t + 1]
            if t == 0:
                for k in range(cnt):
                    dst[2 * k] = e0 * s0[k]
                    dst[2 * k + 1] = o0 * s0[k]
            else:
                for k in range(cnt):
                    dst[2 * k] += e0 * s0[k]
                    dst[2 * k + 1] += o0 * s0[k]
            t += 1


@njit(cache=True, nogil=True, _nrt=False)
def _emit(u, cnt, dst, need, slot):
    """Copy u[:2·cnt] into dst[:need] behind a one-sample delay.

    The delay makes every band's signal at this level as long as the level's own coefficient
    stream (⌊n/2^i⌋ after n input samples). slot = [held sample, 1.0 if held].
    """
    f = int(slot[1])
    n = 2 * cnt
    if f == 1 and need > 0:
        dst[0] = slot[0]
    m = need - f
    for i in range(m):
        dst[f + i] = u[i]
    if n + f - need == 1:
        if n > max(m, 0):
            slot[0] = u[n - 1]
        slot[1] = 1.0
    else:
        slot[1] = 0.0


def _synthesis_state(levels: int, filt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A synthesis's whole state as one int64 and one float64 array (`_synthesis_views`
    carves them), for the reason `_analysis_state` gives."""
    nb, taps, cpairs = levels + 1, filt.shape[1], CHUNK // 2
    half = taps // 2 - 1
    ints = np.zeros(4 + 2 * levels + 3, np.int64)
    ints[:4] = levels, half, taps, cpairs
    sizes = [nb * levels * half, nb * levels * 2, 2 * nb * (cpairs + 1), taps // 2 + cpairs,
             2 * cpairs + 2, 2 * taps]
    floats = np.zeros(sum(sizes))
    floats[floats.shape[0] - 2 * taps :] = filt.reshape(-1)
    return ints, floats


@njit(cache=True, nogil=True, _nrt=False)
def _synthesis_views(ints, floats):
    """The views (spos, fir, fifo, sig, ext, u, filt) of a `_synthesis_state`."""
    levels, half, taps, cpairs = ints[0], ints[1], ints[2], ints[3]
    nb = levels + 1
    a = nb * levels * half
    b = a + nb * levels * 2
    c = b + 2 * nb * (cpairs + 1)
    d = c + taps // 2 + cpairs
    e = d + 2 * cpairs + 2
    return (ints[4:], floats[:a].reshape((nb, levels, half)),
            floats[a:b].reshape((nb, levels, 2)), floats[b:c].reshape((2, nb, cpairs + 1)),
            floats[c:d], floats[d:e], floats[e : e + 2 * taps].reshape((2, taps)))


@njit(cache=True, nogil=True, _nrt=False)
def _synthesis(coef, n1, bands, ints, floats):
    """Single-band signals of a block's coefficients, written to bands[:, :2·n1].

    coef holds the block's d1 … dL then aL back to back (as `_analysis` writes them) with n1
    level-1 coefficients. ``ints``, ``floats``: the state (`_synthesis_state`), whose views
    are: spos (int64, 2L + 3): spos[0] counts level-1 coefficients so far, the rest is
    scratch. fir (L + 1, L, F/2 − 1) is each band's FIR history per stage, fifo (L + 1, L, 2)
    its one-sample delay per stage, sig (2, L + 1, C + 1), ext and u (2·C + 2) are work space
    for chunks of C = u.shape[0]/2 − 1 level-1 coefficients, filt = [rec_lo, rec_hi].
    """
    spos, fir, fifo, sig, ext, u, filt = _synthesis_views(ints, floats)
    levels = fir.shape[1]
    c1 = u.shape[0] // 2 - 1
    k1 = spos[0]
    rd = spos[1 : levels + 2]
    dk = spos[levels + 2 :]
    start = 0
    for i in range(1, levels + 1):
        rd[i - 1] = start
        start += ((k1 + n1) >> (i - 1)) - (k1 >> (i - 1))
    rd[levels] = start
    done = 0
    while done < n1:
        c = min(c1, n1 - done)
        k1n = k1 + c
        for i in range(1, levels + 1):
            dk[i] = (k1n >> (i - 1)) - (k1 >> (i - 1))
        for i in range(levels, 0, -1):
            cnt = dk[i]
            for b in range(i - 1, levels + 1):
                if b == i - 1:
                    src = coef[rd[b] : rd[b] + cnt]
                    frow = filt[1]
                elif i == levels:
                    src = coef[rd[levels] : rd[levels] + cnt]
                    frow = filt[0]
                else:
                    src = sig[i % 2, b]
                    frow = filt[0]
                if i > 1:
                    _upsample(src, cnt, fir[b, i - 1], ext, u, frow)
                    _emit(u, cnt, sig[(i - 1) % 2, b], dk[i - 1], fifo[b, i - 1])
                else:
                    _upsample(src, cnt, fir[b, 0], ext, bands[b, 2 * done :], frow)
            rd[i - 1] += cnt
        rd[levels] += dk[levels]
        k1 = k1n
        done += c
    spos[0] = k1


@njit(cache=True, nogil=True, _nrt=False)
def _split(x, out, ints, floats, bands, sints, sfloats):
    """`_analysis` then `_synthesis` of its coefficients: one call per block for both."""
    k = _analysis(x, out, ints, floats)
    if k >= 0:
        pos = _carve(ints, floats)[0]
        _synthesis(out, pos[2] - pos[1], bands, sints, sfloats)
    return k


class StreamingDWT:
    """Causal streaming ``pywt.wavedec(·, wavelet, mode="zero", level=levels)``.

    Parameters
    ----------
    wavelet : str
        An orthogonal pywt wavelet; its lifting program comes from `monitor.dsp.lifting`.
    levels : int
        Decomposition depth L ≥ 1.

    Examples
    --------
    >>> import numpy as np, pywt
    >>> x = np.random.default_rng(0).standard_normal(1000)
    >>> dwt = StreamingDWT("db5", levels=3)
    >>> parts = [dwt.push(b) for b in np.array_split(x, 7)]
    >>> d1 = np.concatenate([p.details[0] for p in parts])
    >>> bool(np.allclose(d1, pywt.wavedec(x, "db5", mode="zero", level=3)[-1][: 1000 // 2]))
    True
    """

    def __init__(self, wavelet: str = "db5", levels: int = 6):
        self.levels = _check_levels(levels)
        self.program = lifting.program(wavelet)
        self.wavelet = wavelet
        pi, pf = _encode(self.program)
        before, after = self.program.support()
        self._ints, self._floats = _analysis_state(self.levels, pi, pf, before, after,
                                                   self.program.n_channels)
        # numpy views of the state, for `reset` and `n_samples`
        self._pos = self._ints[_STATE : _STATE + 2 * self.levels + 4]
        self._hist = self._floats[: self.levels * (2 * before + 2)]
        self._flat = np.empty(CHUNK + self.levels + 1)  # `push_flat`'s buffer, grown on demand
        self._views: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # `push_flat`'s results
        bounds = self._pos[1 : self.levels + 3].view()
        bounds.flags.writeable = False
        self._bounds = bounds

    @property
    def n_samples(self) -> int:
        """Samples pushed since construction or the last `reset`."""
        return int(self._pos[0])

    def reset(self) -> None:
        """Start a new segment: the stream restarts from zeros, as if just constructed."""
        self._hist[:] = 0.0
        self._pos[0] = 0

    def push(self, x) -> DWTOutput:
        """Transform the next block of samples.

        Parameters
        ----------
        x : array_like, 1-D
            Samples (float32 or float64; integers are converted), any length.

        Returns
        -------
        DWTOutput
            Exactly the coefficients that became computable with this block.

        Raises
        ------
        ValueError
            x is not 1-D, not real, or holds a non-finite sample (the state is then unchanged).
        """
        x = _as_block(x)
        out = np.empty(x.shape[0] + self.levels + 1)
        if _analysis(x, out, self._ints, self._floats) == -1:
            raise _nonfinite_error(x)
        return self._output(out)

    def push_flat(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Transform the next block into one coefficient buffer reused from push to push.

        The same coefficients as `push`, without a per-block allocation (the buffer only
        grows, to the longest block seen plus L + 1).

        Parameters
        ----------
        x : array_like, 1-D
            As `push`.

        Returns
        -------
        coef : ndarray
            The new d1 … dL then aL coefficients back to back (float64): level j is
            ``coef[bounds[j-1]:bounds[j]]``, the approximation ``coef[bounds[L]:bounds[L+1]]``.
            A view of the buffer: the next `push_flat` overwrites it.
        bounds : ndarray of int64, shape (L + 2,)
            Read-only view of the bounds, likewise updated by the next push.

        Raises
        ------
        ValueError
            As `push`.
        """
        # The common case costs one test, one compiled call and one dictionary look-up: at
        # 256-sample blocks each Python step weighs against the transform's own time. The
        # kernel checks the buffer's length and the samples, and changes nothing when it
        # refuses.
        if not (type(x) is np.ndarray and x.dtype in _FLOATS and x.ndim == 1
                and x.flags.c_contiguous):  # `_is_block`, inline
            x = _as_block(x)
        k = _analysis(x, self._flat, self._ints, self._floats)
        if k < 0:
            if k == -1:
                raise _nonfinite_error(x)
            self._flat = np.empty(x.shape[0] + self.levels + 1)
            self._views.clear()
            k = _analysis(x, self._flat, self._ints, self._floats)
        got = self._views.get(k)
        if got is None:
            if len(self._views) >= _VIEWS:  # blocks of ever new sizes
                self._views.clear()
            got = self._views[k] = (self._flat[:k], self._bounds)
        return got

    def _output(self, out: np.ndarray) -> DWTOutput:
        b = self._bounds.tolist()
        return DWTOutput(tuple([out[b[j] : b[j + 1]] for j in range(self.levels)]),
                         out[b[-2] : b[-1]])


class BandSynthesis:
    """Streaming single-band reconstruction of a `StreamingDWT`'s coefficients.

    Band b's signal is what ``pywt.waverec`` gives with every other band zeroed (``d1`` …
    ``dL``, then ``aL``), causal and delayed: band sample i is the band signal at input
    sample ``i − delays[b]``. All bands advance together: after n input samples each has
    2·⌊n/2⌋ samples, so a push returns arrays of equal length (an odd sample comes out with
    the next push). The aligned sum of all bands is the input (perfect reconstruction).

    Parameters
    ----------
    wavelet : str
    levels : int
        As the `StreamingDWT` whose output is pushed.

    Attributes
    ----------
    delays : ndarray of int
        Per band, input samples: ``(F − 1)(2^j − 1) − 1`` for ``dj`` and ``aL`` (j = L) with
        F filter taps; db5 at L = 6 gives 8, 26, 62, 134, 278, 566, 566. Each synthesis
        stage delays by F − 2 samples at its rate, and every stage but the last by one more
        so that all bands advance together.

    Notes
    -----
    For the pipeline, `push_samples` runs analysis and synthesis in one compiled call and
    returns the bands as one (L + 1, n) array: the cheapest way to band signals.
    """

    def __init__(self, wavelet: str = "db5", levels: int = 6):
        self.levels = _check_levels(levels)
        self.wavelet = wavelet
        lifting.program(wavelet)  # the same names, and errors, as the analysis
        w = pywt.Wavelet(wavelet)
        taps = len(w.rec_lo)
        depth = np.array(list(range(1, self.levels + 1)) + [self.levels])
        self.delays = (taps - 1) * (2**depth - 1) - 1
        self.delays.flags.writeable = False
        self._ints, self._floats = _synthesis_state(
            self.levels, np.array([w.rec_lo, w.rec_hi], dtype=np.float64))
        # numpy views of the state, for `reset` and the checks of `push_samples`
        nb, half = self.levels + 1, taps // 2 - 1
        self._spos = self._ints[4:]
        self._fir = self._floats[: nb * self.levels * half]
        self._fifo = self._floats[self._fir.shape[0] : self._fir.shape[0]
                                  + nb * self.levels * 2].reshape(nb, self.levels, 2)
        self.reset()

    def reset(self) -> None:
        """Start a new segment, matching `StreamingDWT.reset`."""
        self._fir[:] = 0.0
        self._fifo[:] = 0.0
        self._fifo[:, :, 1] = 1.0  # every one-sample delay starts holding a zero
        self._spos[0] = 0

    def push(self, coeffs: DWTOutput) -> tuple[np.ndarray, ...]:
        """Band signals (d1 … dL, aL) of the next coefficients of the stream.

        Raises
        ------
        ValueError
            The coefficient counts are not those of the next block of one stream with this
            number of levels.
        """
        details, approx = coeffs
        if len(details) != self.levels:
            raise ValueError(f"expected {self.levels} detail levels, got {len(details)}")
        k1, n1 = int(self._spos[0]), len(details[0])
        want = [((k1 + n1) >> i) - (k1 >> i) for i in range(self.levels)]
        got = [len(d) for d in details]
        if got != want or len(approx) != want[-1]:
            raise ValueError(
                f"coefficient counts {got + [len(approx)]} are not the next block of one "
                f"stream (expected {want + want[-1:]}); push every DWTOutput in order"
            )
        coef = np.concatenate([*details, approx]).astype(np.float64, copy=False)
        bands = np.empty((self.levels + 1, 2 * n1))
        _synthesis(coef, n1, bands, self._ints, self._floats)
        return tuple(bands)

    def push_samples(self, dwt: StreamingDWT, x) -> tuple[DWTOutput, np.ndarray]:
        """Push samples through ``dwt`` and this synthesis in one compiled call.

        Parameters
        ----------
        dwt : StreamingDWT
            The analysis feeding this synthesis (same wavelet and levels, same history).
        x : array_like, 1-D
            As `StreamingDWT.push`.

        Returns
        -------
        coeffs : DWTOutput
            What ``dwt.push(x)`` returns.
        bands : ndarray, shape (L + 1, m)
            Row b is what ``push(coeffs)[b]`` returns (m = 2·⌊n/2⌋ − 2·⌊n0/2⌋ for n0
            samples before and n after).
        """
        if (dwt.wavelet, dwt.levels) != (self.wavelet, self.levels):
            raise ValueError(
                f"StreamingDWT({dwt.wavelet!r}, {dwt.levels}) does not match "
                f"BandSynthesis({self.wavelet!r}, {self.levels})"
            )
        n0 = dwt.n_samples
        if n0 >> 1 != self._spos[0]:
            raise ValueError(
                f"the synthesis has {int(self._spos[0])} level-1 coefficients but the "
                f"StreamingDWT {n0 >> 1}: reset both together"
            )
        x = _as_block(x)
        out = np.empty(x.shape[0] + self.levels + 1)
        bands = np.empty((self.levels + 1, 2 * (((n0 + x.shape[0]) >> 1) - (n0 >> 1))))
        if _split(x, out, dwt._ints, dwt._floats, bands, self._ints, self._floats) == -1:
            raise _nonfinite_error(x)
        return dwt._output(out), bands
