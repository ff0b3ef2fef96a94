"""A trend as a picture: the series, the limits in force and those each alarm used, and its
alarms, in the convention of `monitor.plotstyle`.

Aggregates are drawn as their mean with the min–max band around it, each at the middle of its
bucket; windows (``raw``) as a line. Where the data pause for longer than `GAP_STEPS` points
the line breaks and a dotted line marks where they resume: a recording of a replay starts its
pipeline afresh (its filters settle for half a second before its first window), a daemon
restarts, a source delivers again after a gap. The store's levels in force (rises) are step
lines. Each alarm of this band feature is a marker at its value; one that raised the level
has the limit it crossed drawn from it to the next change of that feature (a fall's dashed),
or for the CUSUM the reference its windows added up above, since a CUSUM alarm may lie
inside a limit one window would have to cross. A sensor fault is a grey line across the plot.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from monitor import plotstyle as style  # noqa: E402

from .store import Trend  # noqa: E402

#: A pause longer than this many points' spacing breaks the line and is marked (windows
#: follow each other at the hop within a segment of stream).
GAP_STEPS = 3.0


def _dates(t: np.ndarray) -> np.ndarray:
    return (np.asarray(t) * 1e6).astype("datetime64[us]")


def resumes(trend: Trend) -> np.ndarray:
    """Indices of the points where the data resume after a pause (`GAP_STEPS`)."""
    if len(trend) < 2:
        return np.empty(0, np.int64)
    dt = np.diff(trend.t)
    spacing = trend.level.step or float(np.median(dt))
    return np.flatnonzero(dt > GAP_STEPS * spacing) + 1


def _broken(x: np.ndarray, *ys: np.ndarray, at: np.ndarray):
    """``x`` and ``ys`` with a NaN before each index of ``at``: the line breaks there."""
    x = np.insert(x, at, x[at] if len(at) else x[:0])
    return (x, *(np.insert(np.asarray(y, float), at, np.nan) for y in ys))


def _alarm_limits(ax, alarms, band: str, feature: str, t_end: float) -> set[str]:
    """Each alarm's limit, from it to the next change of the same band feature; returns the
    legend labels drawn."""
    mine = [(t, a) for t, a in alarms if a.get("band") == band and a.get("feature") == feature
            and a.get("threshold") is not None]
    labels = set()
    for k, (t, a) in enumerate(mine):
        if not style.raised(a["level"], a.get("previous")):  # its threshold: a clearance
            continue
        until = mine[k + 1][0] if k + 1 < len(mine) else t_end
        direction = a.get("direction") or "rise"
        if a.get("test") == "cusum":
            line, label = style.cusum_style(a["level"]), style.cusum_label(direction)
        else:
            line = {**style.limit_style(a["level"], direction), "lw": 2.2, "alpha": 0.6}
            label = style.limit_label(a["level"], direction)
        label += ", as the alarm used"
        ax.plot(_dates(np.array([t, max(until, t)])), [a["threshold"]] * 2, **line,
                label=None if label in labels else label)
        labels.add(label)
    return labels


def plot_trend(trend: Trend, limits: tuple[np.ndarray, np.ndarray, np.ndarray],
               alarms: list[tuple[float, dict]], path) -> None:
    """Write ``trend`` as a picture to ``path`` (a file name, or a binary file opened to
    write, whose name gives the format).

    Parameters
    ----------
    trend : Trend
    limits : (t, alert, danger)
        The levels in force from each ``t`` on (`monitor.trends.store.TrendStore.limits`).
    alarms : list of (t, alarm dict)
        The channel's alarms over the span; those of other band features are left out.
    path : path or file
    """
    fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
    step = trend.level.step
    gaps = resumes(trend)
    x = trend.t + step / 2
    if trend.level.raw:
        xb, mean = _broken(x, trend.mean, at=gaps)
        ax.plot(_dates(xb), mean, lw=0.8, color=style.VALUE, label="each window")
    else:
        xb, lo, mean, hi = _broken(x, trend.min, trend.mean, trend.max, at=gaps)
        ax.fill_between(_dates(xb), lo, hi, color=style.VALUE, alpha=0.2, lw=0,
                        label="min – max of each bucket")
        ax.plot(_dates(xb), mean, lw=0.9, color=style.VALUE, label="mean of each bucket")
    for k, i in enumerate(gaps):
        ax.axvline(_dates(np.array([trend.t[i]]))[0], **style.BOUNDARY,
                   label="a recording or segment starts" if k == 0 else None)
    t, alert, danger = limits
    end = trend.t[-1] + step if len(trend) else 0.0
    if len(t) and len(trend):  # over the data: the first levels from its start on
        edges = _dates(np.r_[max(t[0], trend.t[0]), t[1:], end])
        for values, level in ((danger, "danger"), (alert, "alert")):
            if np.isfinite(values).any():
                ax.step(edges, np.r_[values, values[-1]], where="post",
                        **style.limit_style(level), label=style.limit_label(level))
    band, _, feature = trend.column.partition(".")
    _alarm_limits(ax, alarms, band, feature, end)
    shown = set()
    for ta, a in alarms:
        level = a["level"]
        if a.get("band") is None:
            ax.axvline(_dates(np.array([ta]))[0], color=style.COLOURS["sensor_fault"], lw=0.8,
                       label=None if "fault" in shown else "sensor fault")
            shown.add("fault")
        elif a.get("band") == band and a.get("feature") == feature and \
                a.get("value") is not None:
            how = (level, a.get("previous"), a.get("direction"), a.get("test"))
            label = style.alarm_label(*how)
            ax.plot(_dates(np.array([ta])), [a["value"]], **style.alarm_style(*how),
                    label=None if label in shown else label)
            shown.add(label)
    what = "each window" if trend.level.raw else f"{trend.level.name} aggregates"
    ax.set_title(f"{trend.rig} · {trend.group} · {trend.column}  ({what}, {len(trend)} points)")
    ax.set_xlabel("time (UTC)")
    ax.set_ylabel(trend.column)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")  # off the data
    name = getattr(path, "name", path)  # a file opened to write has its format in its name
    fig.savefig(path, dpi=110, format=Path(str(name)).suffix.lstrip(".") or None)
    plt.close(fig)
