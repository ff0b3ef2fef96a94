"""Sliding-window band features: X1 Peak, X2 Peak-to-Peak and X3 RMS of every band signal.

Each band stream is cut into hops of ``H`` input samples; a hop keeps only its aggregate
(max, min, Σx², count) in a small ring per band, and a window of ``W = m·H`` samples is the
combination of its last ``m`` hop aggregates. The cost is O(1) per sample, the memory a ring of
about ``m`` hops per band, and the RMS of every window is summed afresh from its hops, so it
does not drift however long the stream runs (no running subtraction).

Hops are laid out in *input* time. Band ``b`` sample ``i`` (counted from the segment start)
stands for input sample ``p = i·step_b − delay_b``: ``step_b`` is 1 for band signals at the
input rate and ``2^j`` for level-``j`` coefficients, ``delay_b`` the band's delay in input
samples. So all bands of one window describe the same stretch of signal, and a window is
emitted as soon as every band has covered it.

Bands do not all cover a window at once: a deep band's longer filter places its samples
further back, so it needs more input past the window's end (17.5 ms for the sixth level of a
db5 decomposition at 25.6 kHz, against 0.3 ms for the second). What a push lets a band
finish ahead of the window's slowest band is handed out at once as a *lead* row, so that a
detector can judge that band without waiting for the others (`FeatureBatch.lead`); the whole
row follows when its last band is in, with `FeatureBatch.fresh` marking which of its values
were not in a lead row before.

Segments: `BandFeatures.reset` starts a new segment; the hop grid is anchored at its first
input sample. The first ``settle`` input samples of a segment (the filters' warm-up on the
zero-padded start) are left out, so the first window of a segment is the first whole window
after them; a window still open when the segment ends is dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numba as nb
import numpy as np

from monitor.dsp.bands import Band

# The kernels allocate nothing, so they run without numba's reference counting (``_nrt=False``),
# which would otherwise cost atomic operations on every array view per call and band. No
# fast-math: a hop's Σx² must not depend on where the pushes cut it (`_hop_reduce`).

# Per-band integers (columns of ``BandFeatures._band``): samples per band sample, delay in
# input samples, index of the next band sample in the segment, hop being aggregated, samples
# of the current push taken so far, hop ending the band's next window not yet handed out.
_STEP, _DELAY, _NEXT, _HOP, _USED, _LEAD = 0, 1, 2, 3, 4, 5
# The hop grid (``BandFeatures._grid``): hop length in input samples, hops per window, first
# hop kept in a segment, hop ending the next window to emit.
_H, _M, _FIRST, _EMIT = 0, 1, 2, 3


class FeatureBatch(NamedTuple):
    """Features of the windows completed by one push (``len(batch.t)`` of them).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Stream time of each window's end, s (band delays compensated); the window is
        ``[t - window, t]``.
    peak, p2p, rms : ndarray, shape (n, n_bands)
        X1 max |s|, X2 max s − min s and X3 RMS of each band signal over the window, in the
        band signal's units, bands in `bands` order. A window holding a non-finite sample of
        a band gives NaN for all three features of that band.
    bands : tuple of Band
        ``d1 … dL, aL``.
    fresh : ndarray of bool, shape (n, n_bands), optional
        Which values no earlier batch's `lead` held; None: all of them.
    lead : FeatureBatch, optional
        Windows some bands have finished but not all, after the last of ``t``: the
        finished bands' values, NaN for the others; its ``fresh`` marks the values this push
        finished. None when there are none.
    """

    t: np.ndarray
    peak: np.ndarray
    p2p: np.ndarray
    rms: np.ndarray
    bands: tuple[Band, ...]
    fresh: np.ndarray | None = None
    lead: FeatureBatch | None = None


def hop_samples(fs: float, window: float, hop: float) -> tuple[int, int]:
    """Hop length in input samples and hops per window for ``window`` and ``hop`` seconds.

    The hop is rounded to a whole number of samples; the window must be a whole multiple
    of the hop.

    Raises
    ------
    ValueError
        If fs, window or hop is not positive, the hop is shorter than one sample, or the
        window is not a whole multiple of the hop.
    """
    for name, value in (("fs", fs), ("window", window), ("hop", hop)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    ratio = window / hop
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ValueError(
            f"window {window:g} s must be a whole multiple of hop {hop:g} s "
            f"(window/hop = {ratio:.6g})"
        )
    n_hop = round(hop * fs)
    if n_hop < 1:
        raise ValueError(f"hop {hop:g} s is shorter than one sample at fs = {fs:g} Hz")
    return int(n_hop), int(round(ratio))


class BandFeatures:
    """Windowed Peak, Peak-to-Peak and RMS of a set of band streams of one channel.

    Parameters
    ----------
    fs : float
        Input sampling rate, Hz (hops and windows are laid out in input time).
    bands : sequence of Band
        The bands, in the order their signals are pushed.
    window, hop : float
        Window length and reporting interval, s. The hop is rounded to whole input samples
        (see `hop`, `window` for the values used); the window must be a whole multiple of it.
    steps : sequence of int, optional
        Input samples per band sample (1 at the input rate, 2^j for level-j coefficients);
        default all 1.
    delays : sequence of int, optional
        Delay of each band stream, input samples: band sample i stands for input sample
        ``i·step − delay``. Default all 0.
    scales : sequence of float, optional
        Positive factor applied to each band's features (e.g. to scale coefficients to
        band-signal amplitude); default all 1.
    settle : int, optional
        Input samples left out at the start of each segment, default 0.
    """

    def __init__(
        self,
        fs: float,
        bands: Sequence[Band],
        window: float,
        hop: float,
        steps: Sequence[int] | None = None,
        delays: Sequence[int] | None = None,
        scales: Sequence[float] | None = None,
        settle: int = 0,
    ):
        self.fs = float(fs)
        self.bands = tuple(bands)
        n = len(self.bands)
        if n < 1:
            raise ValueError("at least one band is needed")
        n_hop, m = hop_samples(self.fs, window, hop)
        steps = self._per_band("steps", steps, 1, np.int64)
        delays = self._per_band("delays", delays, 0, np.int64)
        self._scales = self._per_band("scales", scales, 1.0, np.float64)
        if np.any(steps < 1):
            raise ValueError(f"steps must be >= 1, got {steps.tolist()}")
        if not np.all(self._scales > 0):
            raise ValueError(f"scales must be > 0, got {self._scales.tolist()}")
        if int(settle) != settle or settle < 0:
            raise ValueError(f"settle must be a whole number of samples >= 0, got {settle!r}")
        first = -(-int(settle) // n_hop)  # first hop of a segment that is kept
        # Bands run ahead of the slowest one by their delay difference plus one band sample
        # (a push ends on a band-sample boundary); the ring holds that lead besides the window.
        lead = int(delays.max() - delays.min() + steps.max())
        ring = m + 2 + -(-lead // n_hop)
        self._agg = np.empty((6, n, ring))  # max, min, Σx² in four lanes of each hop
        self._cnt = np.empty((n, ring), np.int64)
        self._band = np.zeros((n, 6), np.int64)
        self._band[:, _STEP], self._band[:, _DELAY] = steps, delays
        self._grid = np.array([n_hop, m, first, 0], np.int64)
        self._clock = np.array([0.0, self.fs])  # segment start time (s), fs (Hz)
        self._state = (self._band, self._grid, self._clock, self._scales, self._agg, self._cnt)
        # Windows completed by a push are written here first, to spare the kernel returning
        # fresh arrays (most pushes complete none); grown when a push completes more. A band
        # leads the row being completed by at most ``lead`` samples, so by ``ring - m`` rows.
        self._rows = self._row_buffers(m)
        self._leads = self._row_buffers(ring - m)
        self._none = self.empty()
        self.reset()

    def _row_buffers(self, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Window ends, features (3, rows, n_bands) and fresh flags (rows, n_bands)."""
        n = len(self.bands)
        return np.empty(rows), np.empty((3, rows, n)), np.empty((rows, n), np.bool_)

    def _per_band(self, name, values, default, dtype) -> np.ndarray:
        n = len(self.bands)
        arr = np.full(n, default, dtype) if values is None else np.asarray(values, dtype)
        if arr.shape != (n,):
            raise ValueError(f"{name} needs one value per band ({n}), got shape {arr.shape}")
        return arr

    @property
    def hop(self) -> float:
        """Hop used, s (a whole number of input samples)."""
        return int(self._grid[_H]) / self.fs

    @property
    def window(self) -> float:
        """Window used, s."""
        return int(self._grid[_H] * self._grid[_M]) / self.fs

    @property
    def t0(self) -> float:
        """Stream time of the current segment's first input sample, s."""
        return float(self._clock[0])

    @property
    def next_row_at(self) -> float:
        """Stream time, s, from which a push hands out a row (or a lead row) not handed out
        yet: a push whose samples end before it hands out none."""
        if self._next_row is None:  # asked for every block a source hands over
            band, hop = self._band, self._grid[_H]
            # a band finishes its next window once it covers the window's end (`_advance`)
            need = (band[:, _LEAD] + 1) * hop + band[:, _DELAY]
            need = -(-need // band[:, _STEP]) * band[:, _STEP]
            self._next_row = float(self._clock[0] + need.min() / self._clock[1])
        return self._next_row

    @property
    def counts(self) -> np.ndarray:
        """Band samples pushed in the current segment, per band."""
        return self._band[:, _NEXT].copy()

    @property
    def scales(self) -> np.ndarray:
        """Factor applied to each band's features."""
        return self._scales.copy()

    @property
    def state_bytes(self) -> int:
        """Bytes of state held; fixed at construction."""
        return sum(a.nbytes for a in self._state)

    def reset(self, t0: float = 0.0) -> None:
        """Start a new segment whose first input sample is at stream time ``t0`` s.

        The windows of the previous segment that were not complete are dropped.
        """
        self._clock[0] = t0
        self._next_row = None
        first = self._grid[_FIRST]
        self._band[:, _NEXT] = 0
        self._band[:, _HOP] = first - 1
        self._grid[_EMIT] = first + self._grid[_M] - 1
        self._band[:, _LEAD] = self._grid[_EMIT]

    def push(self, signals: Sequence[np.ndarray]) -> FeatureBatch:
        """Add the next samples of every band stream; return the windows they complete.

        Parameters
        ----------
        signals : sequence of 1-D array
            The new samples of each band, in band order (lengths may differ between bands,
            as the band streams' rates do).
        """
        if len(signals) != len(self.bands):
            raise ValueError(f"expected {len(self.bands)} band signals, got {len(signals)}")
        sig = [np.asarray(s, dtype=np.float64) for s in signals]
        for b, s in enumerate(sig):
            if s.ndim != 1:
                raise ValueError(
                    f"band {self.bands[b].name} signal must be 1-D, got shape {s.shape}"
                )
        bounds = np.cumsum([0] + [len(s) for s in sig], dtype=np.int64)
        return self.push_flat(np.concatenate(sig), bounds)

    def push_flat(self, samples: np.ndarray, bounds: np.ndarray) -> FeatureBatch:
        """`push` for band streams held back to back in one array, unchecked.

        Parameters
        ----------
        samples : ndarray
            C-contiguous 1-D float64: band b's new samples are
            ``samples[bounds[b]:bounds[b+1]]`` (as `monitor.dsp.dwt.StreamingDWT.push_flat`
            gives coefficients, or a C-contiguous 2-D array of equal-length rows raveled).
        bounds : ndarray of int64, shape (n_bands + 1,)
            Non-decreasing, within ``samples``.

        Notes
        -----
        A push that completes no window, whole or in part, returns one shared empty batch.
        """
        k, r = _advance(samples, bounds, *self._state, *self._rows, *self._leads)
        if k < 0:  # more windows than ever before in one push
            self._rows = self._row_buffers(-k)
            k, r = _advance(samples, bounds, *self._state, *self._rows, *self._leads)
        if k == 0 and r == 0:
            return self._none
        self._next_row = None  # a band handed out a row: its next is further on
        lead = self._batch(self._leads, r, None) if r else None
        return self._batch(self._rows, k, lead)

    def _batch(self, rows, k: int, lead: FeatureBatch | None) -> FeatureBatch:
        t, out, fresh = rows
        f = out[:, :k].copy()
        return FeatureBatch(t[:k].copy(), f[0], f[1], f[2], self.bands, fresh[:k].copy(), lead)

    def empty(self) -> FeatureBatch:
        """A batch of no windows."""
        n = len(self.bands)
        e = np.empty((0, n))
        return FeatureBatch(np.empty(0), e, e.copy(), e.copy(), self.bands,
                            np.empty((0, n), np.bool_))


@nb.njit(cache=True, nogil=True, _nrt=False)
def _hop_reduce(x, lo, hi, first, agg, b, s):
    """max and min of ``x[lo:hi]``, and its squares added to hop slot ``s``'s four lane sums:
    a sample's lane is its index in the band's stream (``first``, that of ``x[lo]``) mod 4,
    so a hop that the pushes cut anywhere sums to the last bit alike; four independent lanes
    let the loop vectorise without reordering a sum."""
    mx, mn = -np.inf, np.inf
    i = lo
    while i < hi and (first + i - lo) & 3:  # up to a lane-0 sample
        v = x[i]
        mx, mn = max(mx, v), min(mn, v)
        agg[2 + ((first + i - lo) & 3), b, s] += v * v
        i += 1
    a0 = a1 = a2 = a3 = mx
    b0 = b1 = b2 = b3 = mn
    s0, s1, s2, s3 = agg[2, b, s], agg[3, b, s], agg[4, b, s], agg[5, b, s]
    while i + 4 <= hi:
        v0, v1, v2, v3 = x[i], x[i + 1], x[i + 2], x[i + 3]
        a0, a1, a2, a3 = max(a0, v0), max(a1, v1), max(a2, v2), max(a3, v3)
        b0, b1, b2, b3 = min(b0, v0), min(b1, v1), min(b2, v2), min(b3, v3)
        s0, s1, s2, s3 = s0 + v0 * v0, s1 + v1 * v1, s2 + v2 * v2, s3 + v3 * v3
        i += 4
    mx, mn = max(max(a0, a1), max(a2, a3)), min(min(b0, b1), min(b2, b3))
    k = 0
    while i < hi:  # lanes 0, 1, 2 of a last, partial group
        v = x[i]
        mx, mn = max(mx, v), min(mn, v)
        if k == 0:
            s0 += v * v
        elif k == 1:
            s1 += v * v
        else:
            s2 += v * v
        k += 1
        i += 1
    agg[2, b, s], agg[3, b, s], agg[4, b, s], agg[5, b, s] = s0, s1, s2, s3
    return mx, mn


@nb.njit(cache=True, nogil=True, _nrt=False)
def _open_hops(b, h, agg, cnt, band):
    """Start empty aggregates for band ``b`` up to hop ``h``."""
    ring = cnt.shape[1]
    for hh in range(band[b, _HOP] + 1, h + 1):
        s = hh % ring
        agg[0, b, s] = -np.inf
        agg[1, b, s] = np.inf
        agg[2, b, s] = agg[3, b, s] = agg[4, b, s] = agg[5, b, s] = 0.0
        cnt[b, s] = 0
    band[b, _HOP] = max(band[b, _HOP], h)


@nb.njit(cache=True, nogil=True, _nrt=False)
def _consume(x, b, used, bound, band, grid, agg, cnt):
    """Aggregate band ``b`` samples from local index ``used`` up to input position ``bound``;
    return the new local index."""
    n = x.shape[0]
    ring = cnt.shape[1]
    step, delay, base = band[b, _STEP], band[b, _DELAY], band[b, _NEXT]
    hop = grid[_H]
    start = grid[_FIRST] * hop
    while used < n:
        p = (base + used) * step - delay
        if p >= bound:
            break
        if p < start:
            used = min(n, -(-(start + delay) // step) - base)
            continue
        h = p // hop
        if h != band[b, _HOP]:
            if h - ring >= grid[_EMIT] - grid[_M] + 1:
                raise ValueError(
                    "band streams out of step: push every band's samples of the same stretch"
                )
            _open_hops(b, h, agg, cnt, band)
        end = min((h + 1) * hop, bound)
        stop = min(n, -(-(end + delay) // step) - base)
        s = h % ring
        mx, mn = _hop_reduce(x, used, stop, base + used, agg, b, s)
        agg[0, b, s] = max(agg[0, b, s], mx)
        agg[1, b, s] = min(agg[1, b, s], mn)
        cnt[b, s] += stop - used
        used = stop
    return used


@nb.njit(cache=True, nogil=True, _nrt=False)
def _window(b, last, m, agg, cnt, band, scales, out, k):
    """Features of band ``b`` over the ``m`` hops ending with hop ``last``, into
    ``out[:, k, b]``."""
    ring = cnt.shape[1]
    _open_hops(b, last, agg, cnt, band)  # hops no sample of a sparse band fell in
    mx, mn, sq, c = -np.inf, np.inf, 0.0, 0
    for hh in range(last - m + 1, last + 1):
        s = hh % ring
        mx = max(mx, agg[0, b, s])
        mn = min(mn, agg[1, b, s])
        sq += (agg[2, b, s] + agg[3, b, s]) + (agg[4, b, s] + agg[5, b, s])
        c += cnt[b, s]
    g = scales[b]
    if c == 0 or not np.isfinite(sq):
        out[0, k, b] = out[1, k, b] = out[2, k, b] = np.nan
    else:
        out[0, k, b] = max(mx, -mn) * g
        out[1, k, b] = (mx - mn) * g
        out[2, k, b] = np.sqrt(sq / c) * g


@nb.njit(cache=True, nogil=True, _nrt=False)
def _advance(samples, bounds, band, grid, clock, scales, agg, cnt, t, out, fresh,
             lead_t, lead_out, lead_fresh):
    """Take one push of every band (band b: ``samples[bounds[b]:bounds[b+1]]``).

    Write the end times, features (peak, p2p, rms) and fresh flags of the k windows it
    completes to ``t[:k]``, ``out[:, :k]``, ``fresh[:k]``, and those of the r windows after
    them that some bands have finished to ``lead_*[:r]`` (NaN for the unfinished bands);
    return (k, r). The bands are interleaved hop by hop so none outruns the ring. If more than
    ``len(t)`` windows would complete, return (−k, 0), touching nothing."""
    nbands = band.shape[0]
    # The windows this push can complete end no later than the slowest band's new end.
    reach = np.int64(2**62)
    for b in range(nbands):
        end = (band[b, _NEXT] + bounds[b + 1] - bounds[b]) * band[b, _STEP] - band[b, _DELAY]
        reach = min(reach, end)
    cap = max(np.int64(0), reach // grid[_H] - grid[_EMIT])
    if cap > t.shape[0]:
        return -cap, 0
    hop, m = grid[_H], grid[_M]
    for b in range(nbands):
        band[b, _USED] = 0
    for k in range(cap):
        bound = (grid[_EMIT] + 1) * hop
        for b in range(nbands):  # every band covers the window: bound <= reach
            sig = samples[bounds[b] : bounds[b + 1]]
            band[b, _USED] = _consume(sig, b, band[b, _USED], bound, band, grid, agg, cnt)
        last = grid[_EMIT]
        for b in range(nbands):
            _window(b, last, m, agg, cnt, band, scales, out, k)
            fresh[k, b] = last >= band[b, _LEAD]
            band[b, _LEAD] = max(band[b, _LEAD], last + 1)
        t[k] = clock[0] + bound / clock[1]
        grid[_EMIT] += 1
    r = 0
    for b in range(nbands):  # the rest runs ahead into the ring, for the next pushes
        sig = samples[bounds[b] : bounds[b + 1]]
        _consume(sig, b, band[b, _USED], np.int64(2**62), band, grid, agg, cnt)
        band[b, _NEXT] += sig.shape[0]
        covered = band[b, _NEXT] * band[b, _STEP] - band[b, _DELAY]
        if covered // hop > band[b, _LEAD]:  # the band finished a window not handed out yet
            r = max(r, min(covered // hop - grid[_EMIT], lead_t.shape[0]))
    for i in range(r):  # the windows after the last complete one, as far as each band goes
        last = grid[_EMIT] + i
        lead_t[i] = clock[0] + (last + 1) * hop / clock[1]
        for b in range(nbands):
            if (last + 1) * hop <= band[b, _NEXT] * band[b, _STEP] - band[b, _DELAY]:
                _window(b, last, m, agg, cnt, band, scales, lead_out, i)
                lead_fresh[i, b] = last >= band[b, _LEAD]
                band[b, _LEAD] = max(band[b, _LEAD], last + 1)
            else:
                lead_out[0, i, b] = lead_out[1, i, b] = lead_out[2, i, b] = np.nan
                lead_fresh[i, b] = False
    return cap, r
