"""Statistical limits: from a false-alarm rate to window limits and CUSUM thresholds.

Band features are judged in log space, ``y = ln(value)``, where a defect's ratio is a shift
and a rise and a fall of the same ratio are the same distance. A learned baseline gives per
band feature the median ``m`` and the spread ``s`` (1.4826 × MAD) of ``y`` over its windows,
and for each tail its exponential scale: the median distance of ``y`` beyond its quartile, over
ln 2 (a median, so that a few windows of a defect that began as learning ended do not
inflate it).

One setting, the channel's false alarms per hour, is shared by every test: each of the
channel's ``n`` armed band features has two directions and two tests (a window beyond its
limit, and the CUSUM), so each test gets ``rate / (4 n)`` per hour.

Window limit
    ``m ± k s`` with ``k`` the larger of a normal quantile and an exponential tail fitted to
    the learned windows beyond their quartile: exact for exponentially-tailed features (the
    peak of noise is Gumbel-distributed, its tail exponential), conservative for normal ones.
    Both widen with the baseline's uncertainty (fewer independent windows, wider limits).
CUSUM
    The sequential test of `monitor.detection.sequential`, on ``z = (y − m) / s'`` clipped
    to ±4 (so one outlier cannot raise it), with ``s'`` the spread widened for the baseline's
    uncertainty and its tail. Its reference ``k`` is half the smallest shift of interest
    (one spread, or ``min_shift``, whichever is larger) plus the uncertainty of the learned
    median; its decision interval ``h`` makes the in-control average run length, by
    Siegmund's approximation, one false alarm per its share of the rate.

Checked by simulation (tests and docs/validation.md): normal, Gumbel and Laplace features with
baselines of 50 and more independent windows stay below the setting.

Examples
--------
>>> h = cusum_threshold(arl=1e6, k=0.5)
>>> round(h, 1), round(cusum_arl(h, k=0.5, shift=0.0))
(12.0, 1000000)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtri

#: Tests per armed band feature: two directions × (window limit, CUSUM).
TESTS_PER_FEATURE = 4
#: Windows beyond this many spreads feed the CUSUM as if they were at it.
CLIP = 4.0
#: Tail scale (median excess beyond the quartile / ln 2) of a standard normal, in spreads.
NORMAL_TAIL = 0.6865
#: Normal quartile, in spreads.
QUARTILE = 0.6745
#: Floor of a log spread: below 0.5 % a feature's scatter is its rounding.
MIN_SPREAD = 0.005


def per_test_rate(false_alarms_per_hour: float, features: int) -> float:
    """False alarms per hour allowed to each test of a channel with ``features`` armed."""
    if not (math.isfinite(false_alarms_per_hour) and false_alarms_per_hour > 0):
        raise ValueError(f"false_alarms_per_hour must be > 0, got {false_alarms_per_hour!r}")
    return false_alarms_per_hour / (TESTS_PER_FEATURE * max(1, features))


def uncertainty(n_independent: float) -> float:
    """Factor that widens a spread learned from ``n_independent`` windows (≈ 2 standard
    errors of the MAD estimate, whose relative error is 1.16 / √n for normal data)."""
    return 1.0 + 2.3 / math.sqrt(max(n_independent, 1.0))


def _widened(tail, n_independent: float) -> np.ndarray:
    """A tail scale widened for its uncertainty: it comes from the quarter of the windows
    beyond the quartile (counted as four at least: below that the widening would say more
    of the count than of the tail)."""
    n_tail = max(n_independent / 4.0, 4.0)
    return np.asarray(tail, dtype=float) * (1.0 + 2.0 / math.sqrt(n_tail))


def window_limit(p: np.ndarray | float, spread, tail, n_independent: float):
    """Distance from the median, log units, beyond which a window has probability ``p``.

    Parameters
    ----------
    p : float
        Per-window probability (test rate / windows per hour).
    spread : array_like
        Log spread of the feature.
    tail : array_like
        Tail scale of the learned windows in this direction, log units (≥ 0).
    n_independent : float
        Independent windows the baseline was learned from.
    """
    spread = np.maximum(np.asarray(spread, dtype=float), MIN_SPREAD)
    tail = _widened(tail, n_independent)
    normal = float(ndtri(1.0 - p)) * spread * uncertainty(n_independent)
    exponential = QUARTILE * spread + math.log(0.25 / p) * tail
    return np.maximum(normal, exponential)


def cusum_scale(spread, tail, n_independent: float) -> np.ndarray:
    """The spread a CUSUM divides by: learned, widened for its uncertainty and for a tail
    heavier than a normal one.

    The tail is compared with a normal one's and that ratio widened by one standard error of
    the tail's estimate, not the two a single window's far limit takes (`window_limit`): the
    CUSUM's samples are clipped at `CLIP` spreads, so its run length depends on the bulk of
    the distribution more than on its far tail. Checked by simulation (tests/test_limits.py):
    normal, Gumbel and Laplace features from baselines of 20 and 50 independent windows stay
    within half the setting."""
    spread = np.maximum(np.asarray(spread, dtype=float), MIN_SPREAD)
    ratio = np.asarray(tail, dtype=float) / (NORMAL_TAIL * spread)
    n_tail = max(n_independent / 4.0, 4.0)
    heavy = np.maximum(1.0, ratio * (1.0 + 1.0 / math.sqrt(n_tail)))
    return spread * uncertainty(n_independent) * heavy


def cusum_reference(scale, min_shift, n_independent: float, spread=None) -> np.ndarray:
    """CUSUM reference ``k`` in units of ``scale``: half the smallest shift of interest (one
    scale or ``min_shift`` as a ratio, the larger; a float, or one per feature) plus two
    standard errors of the learned median (1.2533 spreads / √n, in units of ``scale``;
    ``spread`` None: as large as the scale)."""
    scale = np.asarray(scale, dtype=float)
    shift = np.log1p(min_shift) / scale
    ratio = 1.0 if spread is None else np.maximum(np.asarray(spread, dtype=float),
                                                  MIN_SPREAD) / scale
    return (0.5 * np.maximum(1.0, shift)
            + 2.0 * 1.2533 / math.sqrt(max(n_independent, 1.0)) * ratio)


def cusum_arl(h, k, shift=0.0):
    """Average run length of a one-sided CUSUM (Siegmund's approximation), samples.

    ``h`` decision interval and ``k`` reference in spreads; ``shift`` of the mean, spreads.
    """
    d = shift - k
    b = h + 1.166
    if abs(d) < 1e-9:
        return b * b
    if -2.0 * d * b > 700.0:  # beyond any run a rig lives to see
        return math.inf
    return (math.exp(-2.0 * d * b) + 2.0 * d * b - 1.0) / (2.0 * d * d)


def cusum_threshold(arl: float, k: float) -> float:
    """Decision interval ``h`` (spreads) giving an in-control run length of ``arl`` samples."""
    if not arl > 1:
        raise ValueError(f"arl must be > 1 sample, got {arl!r}")
    if cusum_arl(0.0, k) >= arl:
        return 0.0
    hi = 1.0
    while cusum_arl(hi, k) < arl:
        hi *= 2.0
    return float(brentq(lambda h: cusum_arl(h, k) - arl, 0.0, hi, xtol=1e-6))
