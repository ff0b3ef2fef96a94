"""The tests of one window of a channel's band features, as numba kernels: the rise and fall
tests with their on- and off-delays and clear levels, the CUSUM's step, the latches, and the
spread the features show now (`monitor.detection.detector` holds their state per channel)."""

from __future__ import annotations

import numba as nb
import numpy as np

from . import sequential
from .sequential import Cusum

#: Independent windows the spread a feature shows now is measured over.
RECENT = 32

# the tests of a band feature, in the order of the state arrays' first axis
RISE, FALL, CUSUM_RISE, CUSUM_FALL = range(4)


def reported(level: np.ndarray, latched: np.ndarray) -> np.ndarray:
    """Each band feature's reported level, of these arrays (`_Channel`): its live level, or
    the latched one above it."""
    return np.maximum(level.max(axis=0), latched)


def cause(level: np.ndarray, latched: np.ndarray, latched_test: np.ndarray) -> np.ndarray:
    """Which test holds each band feature's reported level, of these arrays (`_Channel`)."""
    live = level.max(axis=0)
    test = np.argmax(level == live[None], axis=0)  # window tests before the CUSUM
    return np.where(latched > live, latched_test, test)


@nb.njit(cache=True)  # a few µs: releasing the GIL would cost more
def _window_levels(v, judged, measured, c, alert, danger, alert_low, danger_low, level, on,
                   off, on_delay, off_delay):
    """One window's rise and fall tests of every band feature, in place: its target level
    against the limits (a raised level holds down to its limit × ``c``), then the on- and
    off-delays that let ``level`` move to it; ``judged``/``measured``: the band features the
    rise/fall test sees."""
    for b in range(v.shape[0]):
        for f in range(v.shape[1]):
            x, cb = v[b, f], c[b, f]
            cur = level[RISE, b, f]
            up = (2 if x >= danger[b, f] or (cur == 2 and x >= danger[b, f] * cb) else
                  1 if x >= alert[b, f] or (cur >= 1 and x >= alert[b, f] * cb) else 0)
            cur = level[FALL, b, f]
            down = (2 if x <= danger_low[b, f] or (cur == 2 and x <= danger_low[b, f] / cb)
                    else 1 if x <= alert_low[b, f] or (cur >= 1 and x <= alert_low[b, f] / cb)
                    else 0)
            for test, target, seen in ((RISE, up, judged[b, f]), (FALL, down, measured[b, f])):
                if not seen:
                    continue
                cur = level[test, b, f]
                on[test, b, f] = on[test, b, f] + 1 if target > cur else 0
                off[test, b, f] = off[test, b, f] + 1 if target < cur else 0
                if ((target > cur and on[test, b, f] >= on_delay)
                        or (target < cur and off[test, b, f] >= off_delay)):
                    level[test, b, f] = target
                    on[test, b, f] = off[test, b, f] = 0


@nb.njit(cache=True, error_model="numpy")  # a few µs: releasing the GIL would cost more
def judge(v, fresh, floor, independent, history, taken, spread, clear, spreads, alert, danger,
           alert_low, danger_low, level, on, off, on_delay, off_delay, has_cusum, reference,
           scale_up, scale_down, k, h, total, signal, since, run, count, t, latch, latched,
           latched_test, level_before, latched_before) -> bool:
    """Judge one window ``v`` (n_bands, 3) in place on a `_Channel`'s state: its window
    tests, its CUSUM if it is an ``independent`` window (``has_cusum``; `Cusum.arrays`), its
    latches; True when a level or a latch moved from ``level_before``/``latched_before``.

    A value not ``fresh``, or not finite, changes nothing (the rise test does not see it); the
    fall test sees only values above ``floor``. An independent window's log values go into
    the ring ``history`` (``taken[0]`` windows so far), and from the fourth on into the
    ``spread`` that narrows ``clear``: ``c = min(clear, exp(-spreads * spread))``.
    """
    n_bands, n_features = v.shape
    judged = np.empty(v.shape, np.bool_)
    measured = np.empty(v.shape, np.bool_)
    y = np.empty(v.shape)  # log values, NaN where not judged or not positive
    for b in range(n_bands):
        for f in range(n_features):
            x = v[b, f]
            judged[b, f] = fresh[b] and np.isfinite(x)
            measured[b, f] = judged[b, f] and x > floor
            y[b, f] = np.log(x) if judged[b, f] and x > 0 else np.nan
    if independent:
        history[taken[0] % RECENT] = y
        taken[0] += 1
        if taken[0] >= 4:
            _spread(history, spread)
    c = np.empty(v.shape)
    for b in range(n_bands):
        for f in range(n_features):
            narrow = np.exp(-spreads * spread[b, f])
            c[b, f] = (np.nan if np.isnan(clear[b, f]) or np.isnan(narrow)  # numpy's minimum
                       else min(clear[b, f], narrow))
    _window_levels(v, judged, measured, c, alert, danger, alert_low, danger_low, level, on, off,
                   on_delay, off_delay)
    if has_cusum and independent:
        n = n_bands * n_features
        z, mask = np.empty((2, n)), np.empty(n, np.bool_)
        for b in range(n_bands):
            for f in range(n_features):
                i = b * n_features + f
                d = y[b, f] - np.log(reference[b, f])
                z[0, i] = d / scale_up[b, f]
                z[1, i] = (d if measured[b, f] else np.nan) / scale_down[b, f]
                mask[i] = judged[b, f]
        sequential._update(z, k.reshape(2, n), h.reshape(2, n), total.reshape(2, n),
                           signal.reshape(2, n), since.reshape(2, n), run.reshape(2, n),
                           count.reshape(2, n), mask, t)
        for b in range(n_bands):
            for f in range(n_features):
                level[CUSUM_RISE, b, f] = signal[0, b, f]
                level[CUSUM_FALL, b, f] = signal[1, b, f]
    moved = False
    for b in range(n_bands):
        for f in range(n_features):
            live = 0
            for test in range(level.shape[0]):
                live = max(live, level[test, b, f])
                moved |= level[test, b, f] != level_before[test, b, f]
            if latch and live > latched[b, f]:
                test = 0  # the first test that holds it: window tests before the CUSUM
                while level[test, b, f] != live:
                    test += 1
                latched_test[b, f], latched[b, f] = test, live
            moved |= latched[b, f] != latched_before[b, f]
    return moved


@nb.njit(cache=True)  # a few µs: releasing the GIL would cost more
def _spread(history, out):
    """``out[...] =`` the standard deviation of ``history`` (windows, n_bands, 3) over its
    windows, NaN ignored, 0 where it holds none: numpy's ``nanstd`` (sums in the same order),
    without its cost per call."""
    for b in range(history.shape[1]):
        for f in range(history.shape[2]):
            total, count = 0.0, 0
            for x in history[:, b, f]:
                if not np.isnan(x):
                    total += x
                    count += 1
            if count == 0:
                out[b, f] = 0.0
                continue
            mean = total / count
            squares = 0.0
            for x in history[:, b, f]:
                if not np.isnan(x):
                    squares += (x - mean) * (x - mean)
            out[b, f] = np.sqrt(squares / count)


def prepare() -> None:
    """Compile the detector's window kernel, and with it the kernels it calls (or load them
    from numba's cache)."""
    a, z, i = np.ones((1, 1)), np.zeros((4, 1, 1), np.int64), np.zeros((1, 1), np.int64)
    for has_cusum in (False, True):
        judge(a, np.ones(1, np.bool_), 0.0, True, np.ones((RECENT, 1, 1)), np.zeros(1, np.int64),
               a.copy(), a, 1.0, a, a, a, a, z.copy(), z.copy(), z.copy(), 1, 1, has_cusum, a, a,
               a, *Cusum(a, a).arrays, 0.0, True, i.copy(), i.copy(), z, i)


NO_CUSUM = Cusum(np.zeros((1, 1)), np.full((1, 1), np.nan))  # `judge`'s arrays without one
