"""``gearwatch replay FILE ...``: the monitor's pipeline over recordings, scored by their labels."""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
from pathlib import Path

from monitor.errors import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay", help="run the monitor over recordings as fast as possible and score it",
        description="Replay recordings (WAV, CSV, NPY/NPZ, TDMS, UFF, AEwin DTA, or a manifest) "
                    "through the same pipeline as 'gearwatch run'. With labels in a sidecar or "
                    "manifest it reports detection rate, false alarms per hour and detection "
                    "delay.")
    p.add_argument("files", nargs="+", metavar="FILE", help="recordings or manifests, in order")
    p.add_argument("--channel", action="append", metavar="NAME[:KIND[:UNITS]]",
                   help="what the file's next channel is, for a file without a sidecar: its "
                        "name (vs, ae for the built-in profile), kind (vs, ae, tacho, load) and "
                        "units; repeat for each channel, in order")
    p.add_argument("--fs", type=float, metavar="HZ",
                   help="sampling rate of a file that records none (CSV, NPY)")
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
    p.add_argument("--report", metavar="DIR",
                   help="write plots of every armed band feature with its limits, onset, alarms "
                        "and learning windows, per recording, and DIR/index.html with the scores")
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
    # the command line's paths are relative to the working folder, not to a --config file
    if args.rrd:
        outputs["rerun"] = {"path": str(Path(args.rrd).resolve()), "rotate": 0.0}  # one file
    if args.zenoh_connect:
        outputs["zenoh"] = {"connect": [args.zenoh_connect], "listen": [],
                            "multicast_scouting": False}
    if args.can_log:
        outputs["can"] = {"interface": "virtual", "channel": "gearwatch-replay",
                          "log": str(Path(args.can_log).resolve())}
    if args.trends:
        from monitor.trends import is_url

        outputs["trends"] = ({"url": args.trends} if is_url(args.trends) else
                             {"path": str(Path(args.trends).resolve())})
    return outputs


def source_options(args) -> dict:
    """The replay driver's options the command line gives: ``fs`` and ``channel_map``."""
    from drivers.base import CHANNEL_KINDS

    options = {} if args.fs is None else {"fs": args.fs}
    if args.channel:
        maps = []
        for i, spec in enumerate(args.channel):
            parts = spec.split(":")
            name, kind, units = parts + [""] * (3 - len(parts)) if len(parts) <= 3 else [""] * 3
            if not name or (kind and kind not in CHANNEL_KINDS):
                raise ConfigError(f"expected NAME[:KIND[:UNITS]] with KIND one of "
                                  f"{', '.join(CHANNEL_KINDS)}, got {spec!r}", key="--channel")
            given = {"kind": kind, "units": units}
            maps.append({"column": i, "name": name, **{k: v for k, v in given.items() if v}})
        options["channel_map"] = maps
    return options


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
    with ReplaySource(args.files[0], **source_options(args)) as src:
        specs = src.channels
    try:
        cfg = default_config(name, specs, profile, args.baseline_seconds, state_dir)
    except ConfigError as exc:
        raise ConfigError(exc.message, args.files[0], exc.key) from None
    return dataclasses.replace(cfg, outputs=_outputs(args, {}))


def _print(report, learned: bool) -> None:
    from monitor.runtime.validation import describe

    s = report.summary
    for r in report.recordings:
        print(f"{Path(r.file).name:<28} {describe(r, result=False):<48} alarms {r.alarms:<4} "
              f"false {r.false_alarms:<3} "
              f"{'' if r.detected is None else describe(r).rsplit(': ', 1)[1]}".rstrip())
    for channel, spans in report.learning.items():
        for a, b, label in spans:
            of = "" if label == "any" else f" of {label}"  # "any": a rig not binned
            print(f"{channel}: baseline{of} learned over {max(a, 0.0):.1f}–{b:.1f} s")
        if learned and not spans:
            print(f"{channel}: no baseline learned, so nothing was judged: the replay holds "
                  "less steady signal than --baseline-seconds")

    def fmt(v, f="{:.3g}"):
        return "n/a" if v is None else f.format(v)

    print(f"detection rate {fmt(s['detection_rate'], '{:.0%}')}, false alarms per hour "
          f"{fmt(s['false_alarms_per_hour'])}, median delay {fmt(s['median_delay'])} s, "
          f"sensor faults {s['sensor_faults']}")


def run(args) -> int:
    from rich.progress import Progress, TextColumn, TimeElapsedColumn

    from monitor.runtime.report import FeatureLog, write_report
    from monitor.runtime.validation import replay

    features = FeatureLog() if args.report else None
    with tempfile.TemporaryDirectory(prefix="gearwatch-replay-") as tmp:
        cfg = _config(args, args.state_dir or tmp)
        with Progress(TextColumn("{task.description}"), TimeElapsedColumn(),
                      transient=True, disable=not sys.stderr.isatty()) as bar:
            task = bar.add_task("replaying")

            def progress(file: str, t: float) -> None:
                bar.update(task, description=f"replaying {Path(file).name}: {t:8.2f} s")

            report = replay(args.files, cfg, progress=progress, features=features,
                            source=source_options(args))
    if args.json:
        text = json.dumps(report.to_dict(), indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n", encoding="utf-8")
    if args.json != "-":
        _print(report, cfg.thresholds["mode"] == "learned")
    if args.report:
        paths = write_report(report, features, args.report, cfg.detector["features"])
        print(f"report: {paths[0]} ({len(paths) - 1} plots)", file=sys.stderr if
              args.json == "-" else sys.stdout)
    return 0
