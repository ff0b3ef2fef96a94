"""Signals reduced to their min/max envelopes for the rerun recording, so peaks stay visible
at a bounded number of points per second (numba kernels; the monitor's side of the rerun
output runs them before anything crosses to the recorder)."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def minmax_decimate(samples: np.ndarray, factor: int) -> tuple[np.ndarray, np.ndarray]:
    """The minimum and maximum of each group of ``factor`` samples.

    Returns
    -------
    index : ndarray of float
        Position of each output point in input samples (group start for the minimum,
        group middle for the maximum).
    values : ndarray
        ``min, max`` of every group (the last group may be shorter), interleaved.
    """
    n = samples.shape[0]
    groups = -(-n // factor)
    index = np.empty(2 * groups)
    values = np.empty(2 * groups, samples.dtype)
    for g in range(groups):
        lo = g * factor
        mn = mx = samples[lo]
        for i in range(lo + 1, min(n, lo + factor)):
            v = samples[i]
            mn = min(mn, v)
            mx = max(mx, v)
        index[2 * g], index[2 * g + 1] = lo, lo + factor / 2
        values[2 * g], values[2 * g + 1] = mn, mx
    return index, values


@nb.njit(cache=True, nogil=True)
def envelopes(samples: np.ndarray, bounds: np.ndarray, scales: np.ndarray, t0: np.ndarray,
              fs: np.ndarray, factors: np.ndarray):
    """Signals as logged, back to back: signal ``k`` is ``samples[bounds[k]:bounds[k+1]] *
    scales[k]`` from stream time ``t0[k]`` s at ``fs[k]`` Hz, reduced to its min/max envelope
    over groups of ``factors[k]`` samples when that is over 2.

    Returns stream times (s), values, and where each signal's points end.
    """
    n = scales.shape[0]
    ends = np.empty(n, np.int64)
    total = 0
    for k in range(n):
        m = bounds[k + 1] - bounds[k]
        total += 2 * -(-m // factors[k]) if factors[k] > 2 else m
        ends[k] = total
    times, values = np.empty(total), np.empty(total)
    start = 0
    for k in range(n):
        x = samples[bounds[k] : bounds[k + 1]]
        if factors[k] > 2:
            index, v = minmax_decimate(x, factors[k])
        else:
            index, v = np.arange(x.shape[0]) * 1.0, x
        # scales are > 0: the envelope of the scaled signal is the scaled envelope
        times[start : ends[k]] = t0[k] + index / fs[k]
        values[start : ends[k]] = v * scales[k]
        start = ends[k]
    return times, values, ends


# The same, holding the GIL: on short signals, letting go of the interpreter's lock and
# waiting for it again costs more than the work, and slows the other channels' workers too.
envelopes_held = nb.njit(cache=True)(envelopes.py_func)
#: Samples from which signals' envelopes are taken with the GIL released.
NOGIL_SAMPLES = 20_000
