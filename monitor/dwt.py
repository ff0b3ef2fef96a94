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
state in arrays allocated once; a long block is processed in chunks of `CHUNK` samples so
the working set stays in cache.

Non-finite samples are rejected (`ValueError`, state untouched): upstream health checks
flag them, and one NaN would otherwise poison every band for the filter's memory.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from monitor import lifting

#: Input samples per internal chunk (a power of two).
CHUNK = 4096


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


def _as_block(x) -> np.ndarray:
    """x as a contiguous 1-D float32/float64 array, or a ValueError saying what is wrong."""
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype.char in "fd" and x.flags.c_contiguous:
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
    lo = [0] * prog.n_channels
    hi = [0] * prog.n_channels
    ints = [prog.n_channels, len(prog.steps), before, after]
    ints += [prog.approx.channel, prog.approx.offset, prog.detail.channel, prog.detail.offset]
    offsets, coefs, start = [], [prog.approx.scale, prog.detail.scale], 0
    for s in prog.steps:
        lo[s.target] = max(lo[s.target], lo[s.source] - min(s.offsets))
        hi[s.target] = max(hi[s.target], hi[s.source] + max(s.offsets))
        ints += [s.target, s.source, len(s.offsets), start, lo[s.target], hi[s.target]]
        offsets += s.offsets
        coefs += s.coefs
        start += len(s.offsets)
    return np.array(ints + offsets, dtype=np.int64), np.array(coefs, dtype=np.float64)


@njit(cache=True, fastmath={"reassoc"})
def _all_finite(x):
    # x − x is 0 for finite x and NaN otherwise; reassociation lets the sum vectorise.
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] - x[i]
    return s == 0.0


@njit(cache=True)
def _level(src, m, j, hist, work, pi, pf, dst_a, dst_d, d0):
    """One level on ``m`` new input samples; returns the number of new coefficient pairs.

    hist[j] holds the last H raw input pairs (even, odd) and the pending odd-count sample;
    the pending flag lives in hist[j, 2H + 1].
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
        e[:h] = hv[:h]
        o[:h] = hv[h : 2 * h]
        en = e[h : h + npairs]
        on = o[h : h + npairs]
        if pend == 1:
            en[0] = hv[2 * h]
            on[0] = src[0]
            s1 = src[1:]
            for p in range(1, npairs):
                en[p] = s1[2 * p - 2]
                on[p] = s1[2 * p - 1]
        else:
            for p in range(npairs):
                en[p] = src[2 * p]
                on[p] = src[2 * p + 1]
        # Read-ahead of the steps meets zeros: those inputs carry no net weight.
        e[h + npairs : size] = 0.0
        o[h + npairs : size] = 0.0
        for c in range(2, nch):
            work[c, :size] = 0.0
        hv[:h] = e[npairs : npairs + h]
        hv[h : 2 * h] = o[npairs : npairs + h]
        taps0 = 8 + 6 * nsteps
        for s in range(nsteps):
            b = 8 + 6 * s
            tgt = work[pi[b]]
            srcc = work[pi[b + 1]]
            lo = pi[b + 4]
            hi = size - pi[b + 5]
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
        av = work[pi[4], h + pi[5] : h + pi[5] + npairs]
        dv = work[pi[6], h + pi[7] : h + pi[7] + npairs]
        ov = dst_d[d0 : d0 + npairs]
        sa = pf[0]
        sd = pf[1]
        for p in range(npairs):
            dst_a[p] = sa * av[p]
            ov[p] = sd * dv[p]
    hist[j, 2 * h] = last
    hist[j, 2 * h + 1] = total % 2
    return npairs


@njit(cache=True)
def _analysis(x, out, pos, hist, work, abuf, pi, pf):
    """Push block x through all levels, writing the new coefficients into ``out``.

    ``pos`` (int64, 2L + 4): pos[0] counts the samples so far; the kernel writes the bounds
    of the block's coefficients in ``out`` to pos[1 : L + 3] (level-j details between
    pos[j] and pos[j + 1], the approximation between pos[L + 1] and pos[L + 2]); the rest is
    scratch. ``out`` needs len(x) + L + 1 elements. Returns False, touching nothing, if x
    has a non-finite sample.

    Program layout (`_encode`): pi = [n_channels, n_steps, before, after, approx channel,
    approx offset, detail channel, detail offset, then per step (target, source, n_taps,
    first tap, lo, hi), then the tap offsets]; pf = [approx scale, detail scale, taps...].
    """
    if not _all_finite(x):
        return False
    levels = hist.shape[0]
    n = x.shape[0]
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
    cpairs = abuf.shape[1]
    for c0 in range(0, n, 2 * cpairs):
        m = min(2 * cpairs, n - c0)
        k = _level(x[c0 : c0 + m], m, 0, hist, work, pi, pf, abuf[0], out, at[0])
        at[0] += k
        for j in range(1, levels):
            k = _level(abuf[(j - 1) % 2], k, j, hist, work, pi, pf, abuf[j % 2], out, at[j])
            at[j] += k
        out[at[levels] : at[levels] + k] = abuf[(levels - 1) % 2, :k]
        at[levels] += k
    pos[0] = n1
    return True


class StreamingDWT:
    """Causal streaming ``pywt.wavedec(·, wavelet, mode="zero", level=levels)``.

    Parameters
    ----------
    wavelet : str
        An orthogonal pywt wavelet; its lifting program comes from `monitor.lifting`.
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
        self._pi, self._pf = _encode(self.program)
        before, after = self.program.support()
        cpairs = CHUNK // 2
        self._hist = np.zeros((self.levels, 2 * before + 2))
        self._work = np.zeros((self.program.n_channels, before + cpairs + after))
        self._abuf = np.zeros((2, cpairs))
        self._pos = np.zeros(2 * self.levels + 4, dtype=np.int64)
        self._bounds = self._pos[1 : self.levels + 3]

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
        out = np.empty(len(x) + self.levels + 1)
        if not _analysis(x, out, self._pos, self._hist, self._work, self._abuf, self._pi, self._pf):
            raise _nonfinite_error(x)
        b = self._bounds.tolist()
        return DWTOutput(
            tuple([out[b[j] : b[j + 1]] for j in range(self.levels)]), out[b[-2] : b[-1]]
        )
