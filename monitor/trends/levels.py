"""The levels of a trend store: every window at hop rate, and aggregates at coarser steps.

A level keeps its rows for its retention. ``raw`` holds each window as it came (one value per
series); ``1s``, ``1m`` and ``1h`` hold, per bucket of their step (aligned on the Unix epoch,
a bucket is named by its start), the count of windows and the min, mean and max of every
series. Each aggregate level is rolled up from the level below it, so the rollup is exact:
min of mins, max of maxes, and the mean weighted by counts. (A window with a non-finite
sample, NaN, is left out of its bucket's min, mean and max; above that level its bucket's
mean weighs as if it had all of its windows.)

Examples
--------
>>> levels = with_retention({"raw": "12h"})
>>> [(lv.name, lv.retention) for lv in levels]
[('raw', 43200.0), ('1s', 604800.0), ('1m', 31536000.0), ('1h', 315360000.0)]
>>> choose_level(levels, start=0.0, end=7 * 86400.0, now=7 * 86400.0).name
'1m'
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

import numpy as np

from monitor.errors import ConfigError

_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0, "w": 7 * 86400.0, "y": 365 * 86400.0}
_DURATION = re.compile(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([smhdwy])\s*")


@dataclass(frozen=True)
class Level:
    """One resolution of the store.

    Attributes
    ----------
    name : str
        ``"raw"``, ``"1s"``, ``"1m"`` or ``"1h"``; part of its table names.
    step : float
        Bucket length, s; 0 for ``raw`` (one row per window).
    retention : float
        How long its rows are kept, s.
    """

    name: str
    step: float
    retention: float

    @property
    def raw(self) -> bool:
        return self.step == 0


#: The issue's defaults: hop rate for a day, 1 s for a week, 1 min for a year, 1 h for ten years.
LEVELS = (
    Level("raw", 0.0, 86400.0),
    Level("1s", 1.0, 7 * 86400.0),
    Level("1m", 60.0, 365 * 86400.0),
    Level("1h", 3600.0, 3650 * 86400.0),
)
NAMES = tuple(lv.name for lv in LEVELS)


def parse_duration(value: str | float, file: str | None = None, key: str | None = None) -> float:
    """Seconds in ``"90s"``, ``"30m"``, ``"12h"``, ``"7d"``, ``"2w"``, ``"1y"`` (365 days),
    or a number of seconds; `ConfigError` naming ``file`` and ``key`` otherwise."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        seconds = float(value)
    else:
        m = _DURATION.fullmatch(value) if isinstance(value, str) else None
        if m is None:
            raise ConfigError(f"expected a duration such as '90s', '30m', '12h', '7d', '2w' or "
                              f"'1y', got {value!r}", file, key)
        seconds = float(m.group(1)) * _UNITS[m.group(2)]
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"expected a positive duration, got {value!r}", file, key)
    return seconds


def with_retention(retention: dict, file: str | None = None, key: str = "retention"
                   ) -> tuple[Level, ...]:
    """`LEVELS` with the retentions of ``retention`` (``{level name: duration}``).

    Each level must keep at least one bucket of the next one (the rollup reads it back) and
    no longer than the next: a coarser level holds the longer history.
    """
    unknown = sorted(set(retention) - set(NAMES))
    if unknown:
        raise ConfigError(f"unknown level; the levels are {', '.join(NAMES)}", file,
                          f"{key}.{unknown[0]}")
    levels = tuple(replace(lv, retention=parse_duration(retention[lv.name], file,
                                                        f"{key}.{lv.name}"))
                   if lv.name in retention else lv for lv in LEVELS)
    for finer, coarser in zip(levels, levels[1:], strict=False):
        if not coarser.step <= finer.retention <= coarser.retention:
            raise ConfigError(f"{finer.name} must be kept at least one {coarser.name} bucket "
                              f"({coarser.step:g} s) and at most as long as {coarser.name} "
                              f"({coarser.retention:g} s), got {finer.retention:g} s", file,
                              f"{key}.{finer.name}")
    return levels


def rollup(t: np.ndarray, n: np.ndarray, lo: np.ndarray, mean: np.ndarray, hi: np.ndarray,
           state: np.ndarray, step: float) -> tuple[np.ndarray, ...]:
    """Aggregate rows sorted by time into buckets of ``step`` s.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Row times (a window's end, or a finer bucket's start), Unix s, ascending.
    n : ndarray of int, shape (m,)
        Windows per row (1 for a window).
    lo, mean, hi : ndarray, shape (m, k)
        Min, mean and max of each series per row (a window's value three times). NaN values
        are left out of every aggregate; a bucket with none is NaN.
    state : ndarray of int, shape (m, s)
        State codes per row, -1 for unknown; a bucket keeps the highest.
    step : float
        Bucket length, s.

    Returns
    -------
    tuple
        ``(t, n, lo, mean, hi, state)`` per bucket, ``t`` its start.
    """
    bucket = np.floor(t / step) * step
    first = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
    weights = np.where(np.isnan(mean), 0, n[:, None])
    total = np.add.reduceat(weights, first, axis=0)
    weighted = np.add.reduceat(np.nan_to_num(mean) * weights, first, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(total > 0, weighted / total, np.nan)
    return (bucket[first], np.add.reduceat(n, first), np.fmin.reduceat(lo, first, axis=0),
            means, np.fmax.reduceat(hi, first, axis=0),
            np.maximum.reduceat(state, first, axis=0))


def choose_level(levels: tuple[Level, ...], start: float, end: float, now: float,
                 min_points: int = 1000) -> Level:
    """The level to read ``[start, end)`` from: the coarsest that still gives ``min_points``
    buckets over the span, among those that still hold its start (the finest of them when
    none gives that many; the coarsest level when none holds the start)."""
    holding = [lv for lv in levels if now - lv.retention <= start] or [levels[-1]]
    enough = [lv for lv in holding if lv.raw or (end - start) / lv.step >= min_points]
    return enough[-1] if enough else holding[0]
