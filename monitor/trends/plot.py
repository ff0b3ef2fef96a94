"""A trend as a PNG: the series, its alert and danger levels over time, and its alarms.

Aggregates are drawn as their mean with the min–max band around it, each at the middle of its
bucket; windows (``raw``) as a line. The levels in force are step lines; an alarm of this band
feature is a marker at its value in the colour of its level (green: back to normal), a sensor
fault a grey line across the plot.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .store import Trend  # noqa: E402

COLOURS = {"normal": "tab:green", "alert": "tab:orange", "danger": "tab:red",
           "sensor_fault": "0.5"}


def _dates(t: np.ndarray) -> np.ndarray:
    return (np.asarray(t) * 1e6).astype("datetime64[us]")


def plot_trend(trend: Trend, limits: tuple[np.ndarray, np.ndarray, np.ndarray],
               alarms: list[tuple[float, dict]], path: str | Path) -> None:
    """Write ``trend`` to the PNG ``path``.

    Parameters
    ----------
    trend : Trend
    limits : (t, alert, danger)
        The levels in force from each ``t`` on (`monitor.trends.store.TrendStore.limits`).
    alarms : list of (t, alarm dict)
        The channel's alarms over the span; those of other band features are left out.
    path : path
    """
    fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
    step = trend.level.step
    x = _dates(trend.t + step / 2)
    if trend.level.raw:
        ax.plot(x, trend.mean, lw=0.8, color="tab:blue", label="each window")
    else:
        ax.fill_between(x, trend.min, trend.max, color="tab:blue", alpha=0.25, lw=0,
                        label="min – max")
        ax.plot(x, trend.mean, lw=0.9, color="tab:blue", label="mean")
    t, alert, danger = limits
    if len(t) and len(trend):  # over the data: the first levels from its start on
        edges = _dates(np.r_[max(t[0], trend.t[0]), t[1:], trend.t[-1] + step])
        for values, level, style in ((danger, "danger", "-"), (alert, "alert", "--")):
            if np.isfinite(values).any():
                ax.step(edges, np.r_[values, values[-1]], where="post", lw=1.2, ls=style,
                        color=COLOURS[level], label=f"{level} level")
    band, _, feature = trend.column.partition(".")
    shown = set()
    for ta, a in alarms:
        level = a["level"]
        if a.get("band") is None:
            ax.axvline(_dates(np.array([ta]))[0], color=COLOURS["sensor_fault"], lw=0.8,
                       label=None if "fault" in shown else "sensor fault")
            shown.add("fault")
        elif a.get("band") == band and a.get("feature") == feature and \
                a.get("value") is not None:
            ax.plot(_dates(np.array([ta])), [a["value"]], marker="v" if level == "normal"
                    else "^", ms=8, ls="none", color=COLOURS.get(level, "k"),
                    label=None if level in shown else f"alarm: {level}")
            shown.add(level)
    what = "each window" if trend.level.raw else f"{trend.level.name} aggregates"
    ax.set_title(f"{trend.rig} · {trend.group} · {trend.column}  ({what}, {len(trend)} points)")
    ax.set_xlabel("time (UTC)")
    ax.set_ylabel(trend.column)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    name = getattr(path, "name", path)  # a file opened to write has its format in its name
    fig.savefig(path, dpi=110, format=Path(str(name)).suffix.lstrip(".") or None)
    plt.close(fig)
