"""``gearwatch trend``: one band feature (or the speed, the load) over a span, from the trend
history; a summary, a CSV and a plot with its alert and danger levels and alarms."""

from __future__ import annotations

import csv
import dataclasses
import sys
import time
from datetime import UTC, datetime

from monitor.errors import ConfigError, GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "trend", help="a band feature over days or months, from the trend history",
        description="Read one series of the trend history the daemon keeps ([outputs.trends]): "
                    "a band feature of a channel, or the operating point's speed_rpm and load "
                    "(--channel operating). The aggregate level is chosen for the span (at "
                    "least --points points) unless --level says. Times: Unix s, an ISO date "
                    "or time (local unless it says), a duration back from now (7d, 12h) or "
                    "'now'.")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--config", metavar="FILE",
                       help="the daemon's configuration: its [outputs.trends] store and rig")
    where.add_argument("--store", metavar="FILE|URL",
                       help="a trend store: a SQLite file or a postgresql:// URL")
    p.add_argument("--rig", help="the rig (default: the configuration's, or the store's only)")
    p.add_argument("--channel", help="channel name, or 'operating'")
    p.add_argument("--band", help="band, e.g. d2")
    p.add_argument("--feature", help="peak (default), p2p, rms; speed_rpm or load")
    p.add_argument("--since", default="1d", metavar="WHEN", help="start of the span (1d)")
    p.add_argument("--until", default="now", metavar="WHEN",
                   help="end of the span (now, or the latest window if a replay put it later)")
    p.add_argument("--level", choices=("raw", "1s", "1m", "1h"),
                   help="read this level instead of choosing one for the span")
    p.add_argument("--points", type=int, default=1000, metavar="N",
                   help="the chosen level gives at least N points over the span (1000)")
    p.add_argument("--plot", metavar="OUT.png", help="draw it, with its levels and alarms")
    p.add_argument("--csv", metavar="OUT.csv", help="write its points ('-': stdout)")
    p.set_defaults(func=run)


def _store(args):
    """The store, its levels and the rig named by the options."""
    from monitor.outputs.trends import TrendOutput, store_location
    from monitor.schema import check
    from monitor.trends import LEVELS, open_store
    from monitor.trends.levels import with_retention

    rig = args.rig
    if args.config:
        from monitor.runtime.config import load_config

        cfg = load_config(args.config)
        tables = [(name, t) for name, t in cfg.outputs.items()
                  if t.get("kind", name) == "trends"]
        if not tables:
            raise ConfigError("no [outputs.trends] table: the daemon keeps no trends",
                              args.config, "outputs")
        name, table = tables[0]
        key = f"outputs.{name}"
        options = check({k: v for k, v in table.items() if k != "kind"}, TrendOutput.SPEC,
                        args.config, key)
        location = store_location(options, cfg.state_dir)
        levels = with_retention(options["retention"], args.config, f"{key}.retention")
        rig = rig or cfg.rig["name"]
    elif args.store:
        location, levels = args.store, LEVELS
    else:
        raise GearwatchError("give --config (the daemon's configuration) or --store")
    store = open_store(location, levels, create=False)
    if rig is None:
        rigs = store.rigs()
        if len(rigs) != 1:
            store.close()
            raise GearwatchError(f"{location}: holds the rigs {', '.join(rigs) or '(none)'}: "
                                 "give --rig")
        rig = rigs[0]
    return store, rig


#: The options that give each parameter of a trend request (`monitor.trends.query`).
OPTIONS = {"from": "--since", "to": "--until", "feature": "--feature", "level": "--level",
           "points": "--points"}


def _written(option: str, path: str, binary: bool = False):
    """``path`` opened to write for ``option``; a one-line error naming both where it fails."""
    try:
        return open(path, "wb") if binary else open(path, "w", newline="", encoding="utf-8")
    except OSError as exc:
        raise GearwatchError(f"{option} {path}: {exc.strerror}") from None


def _pictured(store, rig: str, request, now: float) -> tuple:
    """``(trend, limits, alarms)`` to draw: without ``--level``, over the part of the span
    that holds data, at the level `monitor.trends.levels.choose_level` picks for that part
    (a replay's 30 s are its windows, not one point of a day's minutes)."""
    start, end = request.start, request.end
    if request.level is None:
        extent = store.extent(rig, request.channel, request.column, start, end)
        if extent is not None:
            start, end = extent[0], extent[1] + 1e-3  # the last window ends the span
    trend = store.trend(rig, request.channel, request.column, start, end, request.level, now,
                        request.points)
    if not request.band:
        return trend, ((), (), ()), []
    return (trend, store.limits(rig, request.channel, request.column, start, end),
            store.alarms(rig, request.channel, start, end))


def _when(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def run(args) -> int:
    from monitor.trends.query import TrendRequest

    now = time.time()
    request = TrendRequest.make(args.channel, args.band, args.feature, args.since, args.until,
                                args.level, args.points, now, names=OPTIONS)
    store, rig = _store(args)
    with store:
        latest = store.last_times(rig).get(request.channel)
        if args.until == "now" and latest is not None and latest >= request.end:
            # a recording replayed faster than real time is stamped ahead of the clock
            request = dataclasses.replace(request, end=latest + 1e-3)
        trend = store.trend(rig, request.channel, request.column, request.start, request.end,
                            request.level, now, request.points)
        limits = (store.limits(rig, request.channel, request.column, request.start,
                               request.end) if request.band else None)
        alarms = (store.alarms(rig, request.channel, request.start, request.end)
                  if request.band else [])
        pictured = _pictured(store, rig, request, now) if args.plot else None
    if args.csv:
        out = sys.stdout if args.csv == "-" else _written("--csv", args.csv)
        try:
            w = csv.writer(out)
            w.writerow(["time", "unix_s", "n", "min", "mean", "max"])
            for row in zip(trend.t.tolist(), trend.n.tolist(), trend.min.tolist(),
                           trend.mean.tolist(), trend.max.tolist(), strict=True):
                w.writerow([_when(row[0]), f"{row[0]:.6f}", row[1],
                            *(f"{v:.7g}" for v in row[2:])])
        finally:
            if out is not sys.stdout:
                out.close()
    if args.plot:
        from monitor.trends.plot import plot_trend

        with _written("--plot", args.plot, binary=True) as out:
            plot_trend(*pictured, out)
    if args.csv != "-":
        print(_summary(trend, request, limits, alarms))
    return 0


def _summary(trend, request, limits, alarms) -> str:
    import numpy as np

    what = "windows" if trend.level.raw else (f"{trend.level.name} aggregates of "
                                              f"{int(trend.n.sum())} windows")
    head = (f"{trend.rig} {trend.group} {trend.column} from {_when(request.start)} to "
            f"{_when(request.end)}: {len(trend)} {what}")
    ok = np.isfinite(trend.mean)
    if not ok.any():
        return head
    mean = np.average(trend.mean[ok], weights=trend.n[ok])
    text = (f"{head}; min {np.nanmin(trend.min):.4g}, mean {mean:.4g}, "
            f"max {np.nanmax(trend.max):.4g}")
    if limits is not None and len(limits[0]):
        text += f"; alert {limits[1][-1]:.4g}, danger {limits[2][-1]:.4g} (latest)"
    if request.band:
        mine = [a for _, a in alarms if a.get("band") == request.band
                and a.get("feature") == request.feature]
        text += f"; {len(mine)} alarms"
    return text
