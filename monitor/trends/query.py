"""Asking a trend store for one series: times, the request, and the reply as JSON.

What ``gearwatch trend`` and the Zenoh queryable ``gearwatch/<rig>/trend`` share. A series is
a band feature of a channel (``band`` and ``feature``: ``d2`` and ``peak``) or the rig's
operating point (``channel = "operating"``, ``feature`` ``speed_rpm`` or ``load``).

Times are Unix seconds, an ISO 8601 date or time (``2026-03-01``, ``2026-03-01T08:00``, local
time unless it says otherwise), a duration back from now (``7d``, ``12h``, ``90s``) or ``now``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime

import numpy as np

from monitor.errors import ConfigError
from monitor.events import FEATURES

from .levels import NAMES, parse_duration
from .records import OPERATING, OPERATING_COLUMNS
from .store import TrendError, TrendStore

#: Selector parameters of the Zenoh queryable.
PARAMETERS = ("channel", "band", "feature", "from", "to", "level", "points")


#: Most alarms a reply carries (the latest of the span).
ALARMS = 1000

#: Latest time a request may name, Unix s: the end of the year 9999.
LATEST = 253402300799.0


def parse_time(text: str | float, now: float, what: str = "time") -> float:
    """Unix s of ``text`` (see the module), from 1970 to the year 9999; `TrendError` naming
    ``what`` otherwise."""
    t = _time(text, now, what)
    if not 0.0 <= t <= LATEST:  # NaN too
        shown = repr(text if isinstance(text, str) else float(text))[:40]
        raise TrendError(f"{what} must fall between 1970 and the year 9999, got {shown}")
    return t


def _time(text: str | float, now: float, what: str) -> float:
    if isinstance(text, (int, float)):
        return float(text)
    text = text.strip()
    if text == "now":
        return now
    try:
        return float(text)
    except ValueError:
        pass
    try:
        return now - parse_duration(text)
    except (ConfigError, OverflowError):
        pass
    try:
        return datetime.fromisoformat(text).timestamp()
    except (ValueError, OverflowError, OSError):
        raise TrendError(f"{what} must be Unix seconds, an ISO date or time such as "
                         f"2026-03-01T08:00, a duration back from now such as 7d, or 'now'; "
                         f"got {text[:40]!r}") from None


@dataclass(frozen=True)
class TrendRequest:
    """One series over a span.

    Attributes
    ----------
    channel : str
        A channel, or ``"operating"``.
    band : str or None
        None for the operating point.
    feature : str
        ``peak``, ``p2p``, ``rms``; ``speed_rpm`` or ``load`` of the operating point.
    start, end : float
        Unix s.
    level : str or None
        ``raw``, ``1s``, ``1m``, ``1h``; None to choose by the span.
    points : int
        The least points the chosen level should give over the span.
    """

    channel: str
    band: str | None
    feature: str
    start: float
    end: float
    level: str | None = None
    points: int = 1000

    @property
    def column(self) -> str:
        return self.feature if self.band is None else f"{self.band}.{self.feature}"

    @classmethod
    def make(cls, channel: str | None, band: str | None, feature: str | None,
             start: str | float = "1d", end: str | float = "now", level: str | None = None,
             points: int | str = 1000, now: float | None = None,
             names: Mapping[str, str] | None = None) -> TrendRequest:
        """Check a request; `TrendError` says what is wrong, naming each parameter by
        ``names`` (`PARAMETERS` to what the user typed: ``{"from": "--since"}``)."""
        now = time.time() if now is None else now

        def name(parameter: str) -> str:
            return (names or {}).get(parameter, parameter)

        feature = feature or ("speed_rpm" if channel == OPERATING else "peak")
        if feature in OPERATING_COLUMNS:
            if channel not in (None, OPERATING) or band is not None:
                raise TrendError(f"{feature} belongs to the operating point: give no band, "
                                 f"and channel {OPERATING!r} or none")
            channel = OPERATING
        elif feature in FEATURES:
            if not channel or channel == OPERATING:
                raise TrendError(f"a band feature needs a channel (the operating point has "
                                 f"{', '.join(OPERATING_COLUMNS)})")
            if not band:
                raise TrendError(f"the band feature {feature!r} needs a band, e.g. d2")
        else:
            raise TrendError(f"{name('feature')} must be one of "
                             f"{', '.join(FEATURES + OPERATING_COLUMNS)}, got {feature!r}")
        if level is not None and level not in NAMES:
            raise TrendError(f"{name('level')} must be one of {', '.join(NAMES)}, got {level!r}")
        if isinstance(points, str):
            if not points.isdigit():
                raise TrendError(f"{name('points')} must be a whole number, got {points!r}")
            points = int(points)
        t0, t1 = parse_time(start, now, name("from")), parse_time(end, now, name("to"))
        if not t0 < t1:
            raise TrendError(f"the span must end after it starts: {name('from')} {t0:.0f}, "
                             f"{name('to')} {t1:.0f} (Unix s)")
        return cls(channel, band, feature, t0, t1, level, max(1, points))

    @classmethod
    def from_parameters(cls, parameters: dict[str, str], now: float | None = None
                        ) -> TrendRequest:
        """From a Zenoh selector's parameters (``channel=vs;band=d2;feature=peak;from=7d``)."""
        unknown = sorted(set(parameters) - set(PARAMETERS))
        if unknown:
            raise TrendError(f"unknown parameter {unknown[0]!r}: the parameters are "
                             f"{', '.join(PARAMETERS)}, separated by ';'")
        p = parameters
        return cls.make(p.get("channel"), p.get("band"), p.get("feature"),
                        p.get("from", "1d"), p.get("to", "now"), p.get("level"),
                        p.get("points", "1000"), now)


def _numbers(a) -> list:
    return [v if math.isfinite(v) else None for v in a.tolist()]


def reply(store: TrendStore, rig: str, request: TrendRequest, now: float | None = None
          ) -> dict:
    """The series, its limits and the channel's alarms over the span (at most `ALARMS`, the
    latest) as JSON-ready lists (NaN as None)."""
    r = request
    trend = store.trend(rig, r.channel, r.column, r.start, r.end, r.level, now, r.points)
    t, alert, danger = (store.limits(rig, r.channel, r.column, r.start, r.end)
                        if r.band is not None else (np.empty(0),) * 3)
    alarms = store.alarms(rig, r.channel, r.start, r.end)[-ALARMS:] if r.band is not None \
        else []
    return {"rig": rig, "channel": r.channel, "band": r.band, "feature": r.feature,
            "from": r.start, "to": r.end, "level": trend.level.name, "step": trend.level.step,
            "t": trend.t.tolist(), "n": trend.n.tolist(), "min": _numbers(trend.min),
            "mean": _numbers(trend.mean), "max": _numbers(trend.max),
            "limits": {"t": t.tolist(), "alert": _numbers(alert), "danger": _numbers(danger)},
            "alarms": [{"t": ta, **{k: a.get(k) for k in ("id", "level", "band", "feature")}}
                       for ta, a in alarms]}
