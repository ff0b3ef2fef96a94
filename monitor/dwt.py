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
        e = work[0]
        o = work[1]
        size = h + npairs + r
        for i in range(h):
            e[i] = hist[j, i]
            o[i] = hist[j, h + i]
        if pend == 1:
            e[h] = hist[j, 2 * h]
            o[h] = src[0]
            for p in range(1, npairs):
                e[h + p] = src[2 * p - 1]
                o[h + p] = src[2 * p]
        else:
            for p in range(npairs):
                e[h + p] = src[2 * p]
                o[h + p] = src[2 * p + 1]
        # Read-ahead of the steps meets zeros: those inputs carry no net weight.
        for i in range(h + npairs, size):
            e[i] = 0.0
            o[i] = 0.0
        for c in range(2, nch):
            work[c, :size] = 0.0
        for i in range(h):
            hist[j, i] = e[npairs + i]
            hist[j, h + i] = o[npairs + i]
        taps0 = 8 + 6 * nsteps
        for s in range(nsteps):
            b = 8 + 6 * s
            tgt = work[pi[b]]
            srcc = work[pi[b + 1]]
            lo = pi[b + 4]
            hi = size - pi[b + 5]
            for t in range(pi[b + 2]):
                off = pi[taps0 + pi[b + 3] + t]
                c = pf[2 + pi[b + 3] + t]
                for i in range(lo, hi):
                    tgt[i] += c * srcc[i + off]
        ach = work[pi[4]]
        dch = work[pi[6]]
        a0 = h + pi[5]
        dd = h + pi[7]
        sa = pf[0]
        sd = pf[1]
        for p in range(npairs):
            dst_a[p] = sa * ach[a0 + p]
            dst_d[d0 + p] = sd * dch[dd + p]
    hist[j, 2 * h] = last
    hist[j, 2 * h + 1] = total % 2
    return npairs


@njit(cache=True)
def _analysis(x, out, starts, hist, work, abuf, pi, pf):
    """Push block x through all levels; coefficients go to ``out`` from ``starts``.

    ``starts`` (int64, L + 1) holds where each level's details (and last, the approximation)
    begin in ``out``; it is advanced in place. Returns False, touching nothing, if x has a
    non-finite sample.

    Program layout (`_encode`): pi = [n_channels, n_steps, before, after, approx channel,
    approx offset, detail channel, detail offset, then per step (target, source, n_taps,
    first tap, lo, hi), then the tap offsets]; pf = [approx scale, detail scale, taps...].
    """
    if not _all_finite(x):
        return False
    levels = hist.shape[0]
    cpairs = abuf.shape[1]
    n = x.shape[0]
    for c0 in range(0, n, 2 * cpairs):
        m = min(2 * cpairs, n - c0)
        src = x[c0 : c0 + m]
        k = _level(src, m, 0, hist, work, pi, pf, abuf[0], out, starts[0])
        starts[0] += k
        for j in range(1, levels):
            k = _level(abuf[(j - 1) % 2], k, j, hist, work, pi, pf, abuf[j % 2], out, starts[j])
            starts[j] += k
        src_a = abuf[(levels - 1) % 2]
        for p in range(k):
            out[starts[levels] + p] = src_a[p]
        starts[levels] += k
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
        self._n = 0

    @property
    def n_samples(self) -> int:
        """Samples pushed since construction or the last `reset`."""
        return self._n

    def reset(self) -> None:
        """Start a new segment: the stream restarts from zeros, as if just constructed."""
        self._hist[:] = 0.0
        self._n = 0

    def counts(self, n: int) -> np.ndarray:
        """Coefficients per level (d1 … dL, then aL) the next ``n`` samples will produce."""
        n0, n1 = self._n, self._n + n
        c = [(n1 >> j) - (n0 >> j) for j in range(1, self.levels + 1)]
        return np.array(c + c[-1:], dtype=np.int64)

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
        counts = self.counts(len(x))
        ends = np.cumsum(counts)
        starts = ends - counts
        out = np.empty(int(ends[-1]))
        if not _analysis(
            x, out, starts.copy(), self._hist, self._work, self._abuf, self._pi, self._pf
        ):
            raise _nonfinite_error(x)
        self._n += len(x)
        parts = [out[a:b] for a, b in zip(starts.tolist(), ends.tolist(), strict=True)]
        return DWTOutput(tuple(parts[:-1]), parts[-1])
