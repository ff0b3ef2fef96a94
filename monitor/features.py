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

from monitor.bands import Band

# Reassociation lets the per-hop reductions vectorise; NaN and Inf keep their IEEE meaning
# so a non-finite sample still shows in Σx².
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}

# Integer state per band (columns of ``BandFeatures._istate``).
_NEXT, _HOP = 0, 1


class FeatureBatch(NamedTuple):
    """Features of the windows completed by one push.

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
    """

    t: np.ndarray
    peak: np.ndarray
    p2p: np.ndarray
    rms: np.ndarray
    bands: tuple[Band, ...]

    def __len__(self) -> int:  # number of windows, not of fields
        return self.t.shape[0]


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
        raise ValueError(f"window {window:g} s must be a whole multiple of hop {hop:g} s "
                         f"(window/hop = {ratio:.6g})")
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

    def __init__(self, fs: float, bands: Sequence[Band], window: float, hop: float,
                 steps: Sequence[int] | None = None, delays: Sequence[int] | None = None,
                 scales: Sequence[float] | None = None, settle: int = 0):
        self.fs = float(fs)
        self.bands = tuple(bands)
        n = len(self.bands)
        if n < 1:
            raise ValueError("at least one band is needed")
        self._hop, self._m = hop_samples(self.fs, window, hop)
        self._steps = self._per_band("steps", steps, 1, np.int64)
        self._delays = self._per_band("delays", delays, 0, np.int64)
        self._scales = self._per_band("scales", scales, 1.0, np.float64)
        if np.any(self._steps < 1):
            raise ValueError(f"steps must be >= 1, got {self._steps.tolist()}")
        if not np.all(self._scales > 0):
            raise ValueError(f"scales must be > 0, got {self._scales.tolist()}")
        if int(settle) != settle or settle < 0:
            raise ValueError(f"settle must be a whole number of samples >= 0, got {settle!r}")
        self._first = -(-int(settle) // self._hop)  # first hop of a segment that is kept
        # Bands run ahead of the slowest one by their delay difference plus one band sample
        # (a push ends on a band-sample boundary); the ring holds that lead besides the window.
        lead = int(self._delays.max() - self._delays.min() + self._steps.max())
        self._ring = self._m + 2 + -(-lead // self._hop)
        self._agg = np.empty((3, n, self._ring))  # max, min, Σx² of each hop
        self._cnt = np.empty((n, self._ring), np.int64)
        self._istate = np.empty((n, 2), np.int64)  # next band sample index, current hop
        self._emit = np.empty(1, np.int64)  # hop that ends the next window to emit
        self.reset()

    def _per_band(self, name, values, default, dtype) -> np.ndarray:
        n = len(self.bands)
        arr = np.full(n, default, dtype) if values is None else np.asarray(values, dtype)
        if arr.shape != (n,):
            raise ValueError(f"{name} needs one value per band ({n}), got shape {arr.shape}")
        return arr

    @property
    def hop(self) -> float:
        """Hop used, s (a whole number of input samples)."""
        return self._hop / self.fs

    @property
    def window(self) -> float:
        """Window used, s."""
        return self._hop * self._m / self.fs

    @property
    def state_bytes(self) -> int:
        """Bytes of state held; fixed at construction."""
        return sum(a.nbytes for a in (self._agg, self._cnt, self._istate, self._emit))

    def reset(self, t0: float = 0.0) -> None:
        """Start a new segment whose first input sample is at stream time ``t0`` s.

        The windows of the previous segment that were not complete are dropped.
        """
        self.t0 = float(t0)
        self._istate[:, _NEXT] = 0
        self._istate[:, _HOP] = self._first - 1
        self._emit[0] = self._first + self._m - 1

    def push(self, signals: Sequence[np.ndarray]) -> FeatureBatch:
        """Add the next samples of every band stream; return the windows they complete.

        Parameters
        ----------
        signals : sequence of 1-D array
            The new samples of each band, in band order (lengths may differ between bands).
        """
        if len(signals) != len(self.bands):
            raise ValueError(f"expected {len(self.bands)} band signals, got {len(signals)}")
        sig = tuple(np.ascontiguousarray(s, dtype=np.float64) for s in signals)
        for b, s in enumerate(sig):
            if s.ndim != 1:
                raise ValueError(f"band {self.bands[b].name} signal must be 1-D, "
                                 f"got shape {s.shape}")
        ends, peak, p2p, rms = _advance(sig, self._steps, self._delays, self._scales,
                                        self._hop, self._m, self._first, self._agg,
                                        self._cnt, self._istate, self._emit)
        return FeatureBatch(self.t0 + ends / self.fs, peak, p2p, rms, self.bands)

    def empty(self) -> FeatureBatch:
        """A batch of no windows."""
        e = np.empty((0, len(self.bands)))
        return FeatureBatch(np.empty(0), e, e.copy(), e.copy(), self.bands)


@nb.njit(cache=True, fastmath=_FASTMATH)
def _hop_reduce(x, lo, hi):
    mx, mn, sq = -np.inf, np.inf, 0.0
    for i in range(lo, hi):
        v = x[i]
        mx = max(mx, v)
        mn = min(mn, v)
        sq += v * v
    return mx, mn, sq


@nb.njit(cache=True)
def _open_hops(b, h, agg, cnt, istate):
    """Start empty aggregates for band ``b`` up to hop ``h``."""
    ring = cnt.shape[1]
    for hh in range(istate[b, _HOP] + 1, h + 1):
        s = hh % ring
        agg[0, b, s] = -np.inf
        agg[1, b, s] = np.inf
        agg[2, b, s] = 0.0
        cnt[b, s] = 0
    istate[b, _HOP] = max(istate[b, _HOP], h)


@nb.njit(cache=True)
def _consume(x, b, used, bound, step, delay, hop, m, first, agg, cnt, istate, emit):
    """Aggregate band ``b`` samples from local index ``used`` up to input position ``bound``;
    return the new local index."""
    n = x.shape[0]
    ring = cnt.shape[1]
    base = istate[b, _NEXT]
    start = first * hop
    while used < n:
        p = (base + used) * step - delay
        if p >= bound:
            break
        if p < start:
            used = min(n, -(-(start + delay) // step) - base)
            continue
        h = p // hop
        if h != istate[b, _HOP]:
            if h - ring >= emit[0] - m + 1:
                raise RuntimeError("band ring overrun")  # the lead bound was violated
            _open_hops(b, h, agg, cnt, istate)
        end = min((h + 1) * hop, bound)
        stop = min(n, -(-(end + delay) // step) - base)
        mx, mn, sq = _hop_reduce(x, used, stop)
        s = h % ring
        agg[0, b, s] = max(agg[0, b, s], mx)
        agg[1, b, s] = min(agg[1, b, s], mn)
        agg[2, b, s] += sq
        cnt[b, s] += stop - used
        used = stop
    return used


@nb.njit(cache=True)
def _advance(signals, steps, delays, scales, hop, m, first, agg, cnt, istate, emit):
    nbands = steps.shape[0]
    ring = cnt.shape[1]
    used = np.zeros(nbands, np.int64)
    # The windows this push can complete end no later than the slowest band's new end.
    reach = np.int64(2**62)
    for b in range(nbands):
        end = (istate[b, _NEXT] + signals[b].shape[0]) * steps[b] - delays[b]
        reach = min(reach, end)
    cap = max(np.int64(0), reach // hop - emit[0])
    ends = np.empty(cap, np.int64)
    peak = np.empty((cap, nbands))
    p2p = np.empty((cap, nbands))
    rms = np.empty((cap, nbands))
    k = 0
    while k < cap:
        bound = (emit[0] + 1) * hop
        done = True
        for b in range(nbands):
            used[b] = _consume(signals[b], b, used[b], bound, steps[b], delays[b], hop, m,
                               first, agg, cnt, istate, emit)
            done &= (istate[b, _NEXT] + used[b]) * steps[b] - delays[b] >= bound
        if not done:
            break
        for b in range(nbands):
            _open_hops(b, emit[0], agg, cnt, istate)  # hops no sample of a sparse band fell in
            mx, mn, sq, c = -np.inf, np.inf, 0.0, 0
            for hh in range(emit[0] - m + 1, emit[0] + 1):
                s = hh % ring
                mx = max(mx, agg[0, b, s])
                mn = min(mn, agg[1, b, s])
                sq += agg[2, b, s]
                c += cnt[b, s]
            g = scales[b]
            if c == 0 or not np.isfinite(sq):
                peak[k, b] = p2p[k, b] = rms[k, b] = np.nan
            else:
                peak[k, b] = max(mx, -mn) * g
                p2p[k, b] = (mx - mn) * g
                rms[k, b] = np.sqrt(sq / c) * g
        ends[k] = bound
        emit[0] += 1
        k += 1
    for b in range(nbands):
        _consume(signals[b], b, used[b], np.int64(2**62), steps[b], delays[b], hop, m,
                 first, agg, cnt, istate, emit)
        istate[b, _NEXT] += signals[b].shape[0]
    return ends[:k], peak[:k], p2p[:k], rms[:k]
