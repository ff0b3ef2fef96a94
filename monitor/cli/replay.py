"""``gearwatch replay FILE ...``: the monitor's pipeline over recordings, scored by their labels."""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from monitor.errors import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay", help="run the monitor over recordings as fast as possible and score it",
        description="Replay recordings (WAV, CSV, NPY/NPZ, TDMS, UFF, AEwin DTA, or a manifest) "
                    "through the same pipeline as 'gearwatch run'. With labels in a sidecar or "
                    "manifest it reports detection rate, false alarms per hour and detection "
                    "delay.")
    p.add_argument("files", nargs="+", metavar="FILE", help="recordings or manifests, in order")
    p.add_argument("--config", metavar="FILE",
                   help="rig configuration: channels, thresholds, detector, outputs")
    p.add_argument("--profile", metavar="FILE",
                   help="thresholds profile JSON, or 'baseline' for no model: every band of "
                        "every channel from the learned baseline (default: the config's, else "
                        "the built-in)")
    p.add_argument("--baseline-seconds", type=float, metavar="S",
                   help="learn the healthy baseline over the first S s (default without "
                        "--config: the profile's absolute levels)")
    p.add_argument("--json", metavar="OUT", help="write alarms and scores as JSON ('-': stdout)")
    p.add_argument("--rrd", metavar="OUT", help="write a rerun recording")
    p.add_argument("--zenoh-connect", metavar="ENDPOINT",
                   help="publish alarms on Zenoh, connecting to ENDPOINT (e.g. tcp/127.0.0.1:7447)")
    p.add_argument("--can-log", metavar="OUT.asc",
                   help="send alarms on a virtual CAN bus and log the frames to this file")
    p.add_argument("--trends", metavar="FILE|URL",
                   help="keep the trend history in this SQLite file or postgresql:// server")
    p.add_argument("--state-dir", metavar="DIR",
                   help="keep journal and baseline here (default: a temporary folder)")
    p.set_defaults(func=run)


def _outputs(args, base: dict) -> dict:
    outputs = dict(base)
    if args.rrd:
        outputs["rerun"] = {"path": args.rrd, "rotate": 0.0}  # one file, as asked
    if args.zenoh_connect:
        outputs["zenoh"] = {"connect": [args.zenoh_connect], "listen": [],
                            "multicast_scouting": False}
    if args.can_log:
        outputs["can"] = {"interface": "virtual", "channel": "gearwatch-replay",
                          "log": args.can_log}
    if args.trends:
        from monitor.trends import is_url

        outputs["trends"] = ({"url": args.trends} if is_url(args.trends) else
                             {"path": str(Path(args.trends).resolve())})
    return outputs


def _config(args, state_dir: str):
    from drivers.replay import ReplaySource
    from monitor.detection.profile import builtin_profile, load_profile
    from monitor.runtime.config import from_dict, load_config
    from monitor.runtime.validation import default_config

    if args.config:
        cfg = load_config(args.config)
        thresholds = dict(cfg.thresholds)
        if args.profile:
            thresholds["profile"] = (args.profile if args.profile == "baseline"
                                     else str(Path(args.profile).resolve()))
        if args.baseline_seconds:
            thresholds.update(mode="learned", baseline_seconds=args.baseline_seconds,
                              baseline_file="")
        # validated again: the command line's state dir and baseline are user input too
        return from_dict({"rig": {**cfg.rig, "state_dir": str(Path(state_dir).resolve())},
                          "thresholds": thresholds, "detector": cfg.detector,
                          "sources": cfg.sources, "channels": cfg.channels, "health": cfg.health,
                          "operating": cfg.operating, "outputs": _outputs(args, cfg.outputs)},
                         cfg.file)
    if args.profile == "baseline":
        name, profile = "baseline", None
    elif args.profile:
        name, profile = str(Path(args.profile).resolve()), load_profile(args.profile)
    else:
        name, profile = "builtin", builtin_profile()
    with ReplaySource(args.files[0]) as src:
        specs = src.channels
    try:
        cfg = default_config(name, specs, profile, args.baseline_seconds, state_dir)
    except ConfigError as exc:
        raise ConfigError(exc.message, args.files[0], exc.key) from None
    return dataclasses.replace(cfg, outputs=_outputs(args, {}))


def _span(values: list[float], units: str) -> str:
    """``"1115 rpm"`` or ``"1100–1487 rpm"`` (5th to 95th percentile); ``""`` without values."""
    if not values:
        return ""
    lo, hi = (float(v) for v in np.percentile(values, [5, 95]))
    same = f"{lo:.3g}" == f"{hi:.3g}"
    return f"{lo:.4g} {units}" if same else f"{lo:.4g}–{hi:.4g} {units}"


def _operating(report, r) -> str:
    """The speed and load a recording ran at steadily, from the replay's operating points."""
    points = [p for p in report.operating if r.t_start <= p.t < r.t_end and p.steady]
    speed = _span([p.speed_rpm for p in points if p.speed_rpm is not None], "rpm")
    load = _span([p.load for p in points if p.load is not None],
                 next((p.load_units for p in points if p.load is not None), ""))
    return ", ".join(x for x in (speed, load) if x)


def _print(report) -> None:
    s = report.summary
    for r in report.recordings:
        lab = r.labels
        what = "unlabelled" if lab is None else (
            lab.condition if lab.condition == "healthy" else
            f"{lab.defect or 'defect'}{f' {lab.size * 1e3:g} mm' if lab.size else ''}"
            f"{f' from {lab.onset:g} s' if lab.onset else ''}")
        result = ("" if r.detected is None else
                  (f"detected after {r.delay:.2f} s" if r.detected else "MISSED"))
        where = _operating(report, r)
        print(f"{Path(r.file).name:<28} {what:<20} {where:<28} alarms {r.alarms:<4} "
              f"false {r.false_alarms:<3} {result}".rstrip())

    def fmt(v, f="{:.3g}"):
        return "n/a" if v is None else f.format(v)

    print(f"detection rate {fmt(s['detection_rate'], '{:.0%}')}, false alarms per hour "
          f"{fmt(s['false_alarms_per_hour'])}, median delay {fmt(s['median_delay'])} s, "
          f"sensor faults {s['sensor_faults']}")


def run(args) -> int:
    from rich.progress import Progress, TextColumn, TimeElapsedColumn

    from monitor.runtime.validation import replay

    with tempfile.TemporaryDirectory(prefix="gearwatch-replay-") as tmp:
        cfg = _config(args, args.state_dir or tmp)
        with Progress(TextColumn("{task.description}"), TimeElapsedColumn(),
                      transient=True, disable=not sys.stderr.isatty()) as bar:
            task = bar.add_task("replaying")

            def progress(file: str, t: float) -> None:
                bar.update(task, description=f"replaying {Path(file).name}: {t:8.2f} s")

            report = replay(args.files, cfg, progress=progress)
    if args.json:
        text = json.dumps(report.to_dict(), indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n", encoding="utf-8")
    if args.json != "-":
        _print(report)
    return 0
