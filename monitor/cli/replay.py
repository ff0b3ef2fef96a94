"""``gearwatch replay FILE ...``: the monitor's pipeline over recordings, scored by their labels."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import tempfile
from pathlib import Path

from monitor import atomic
from monitor.errors import ConfigError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "replay", help="run the monitor over recordings as fast as possible and score it",
        description="Replay recordings (WAV, CSV or other text, gzipped or not, NPY/NPZ, TDMS, "
                    "UFF, AEwin DTA, or a manifest) "
                    "through the same pipeline as 'gearwatch run'. With labels in a sidecar or "
                    "manifest it reports detection rate, false alarms per hour and detection "
                    "delay.")
    p.add_argument("files", nargs="+", metavar="FILE", help="recordings or manifests, in order")
    p.add_argument("--channel", action="append", metavar="NAME[:KIND[:UNITS]]",
                   help="what the file's next channel is, for a file without a sidecar: its "
                        "name (vs, ae for the built-in profile), kind (vs, ae, tacho, load) and "
                        "units; repeat for each channel, in order")
    p.add_argument("--fs", type=float, metavar="HZ",
                   help="sampling rate of a file that records none (text, NPY)")
    p.add_argument("--config", metavar="FILE",
                   help="rig configuration: channels, thresholds, detector, outputs")
    p.add_argument("--profile", metavar="FILE",
                   help="thresholds profile JSON, 'builtin' (the paper rig's model), or "
                        "'baseline' for no model: every band of every channel from the learned "
                        "baseline (default: the config's, else the built-in)")
    p.add_argument("--baseline-seconds", type=float, metavar="S",
                   help="learn each operating bin's healthy baseline over its first S s of "
                        "steady stream, within one recording (default without --config: the "
                        "profile's absolute levels)")
    p.add_argument("--gears", metavar="Z:Z[,Z:Z]|auto|none",
                   help="the gear train, driving:driven teeth of each stage from the input on "
                        "(e.g. 32:80,48:64): every vibration channel's TSA indicators are also "
                        "watched, as channel '<name>.tsa'; 'auto': the gear mesh that stands "
                        "out in the learned span of the first recording, if one does (the "
                        "default without --config, with the built-in profile or --profile "
                        "baseline); 'none': no TSA")
    p.add_argument("--rpm", type=float, metavar="RPM",
                   help="nominal speed of the input shaft, for --gears (default: the "
                        "profile's or the config's)")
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
    from drivers.formats import MAX_FS, MIN_FS

    if args.fs is not None and not MIN_FS <= args.fs <= MAX_FS:  # NaN too
        raise ConfigError(f"expected a sampling rate in [{MIN_FS:g}, {MAX_FS:g}] Hz, got "
                          f"{args.fs:g}", key="--fs")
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


def _check_channel_count(args) -> None:
    """Refuse more --channel options than the first file has channels, naming them."""
    from drivers import manifest
    from drivers.formats import open_reader

    rec = manifest.load(args.files[0])[0]
    with open_reader(rec.path, fs=rec.fs if rec.fs is not None else args.fs) as reader:
        names = [c.name for c in reader.columns]
    if len(args.channel) > len(names):
        raise ConfigError(f"{len(args.channel)} given, but {rec.path} has {len(names)} "
                          f"channel{'s' * (len(names) != 1)} ({', '.join(names)}): give one "
                          "--channel for each of the file's channels, in order",
                          key="--channel")


def _config(args, state_dir: str):
    """The configuration to replay with; an error about the learning time names
    ``--baseline-seconds`` where the command line gave it."""
    seconds = args.baseline_seconds
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"expected a number of seconds > 0, got {seconds:g}",
                          key="--baseline-seconds")
    source_options(args)  # --fs and --channel as typed, before any file is read
    if args.channel:
        _check_channel_count(args)
    try:
        return _make_config(args, state_dir)
    except ConfigError as exc:
        if seconds is None or exc.key != "thresholds.baseline_seconds":
            raise
        raise ConfigError(exc.message, key="--baseline-seconds") from None


def _gears(args) -> dict | str | None:
    """``[rig.gears]`` as --gears and --rpm give it; ``"auto"`` to find the mesh in the
    recording; None for no TSA."""
    if args.rpm is not None and not (math.isfinite(args.rpm) and args.rpm > 0):
        raise ConfigError(f"expected a speed in rpm > 0, got {args.rpm:g}", key="--rpm")
    gears = args.gears
    if gears is None:  # a replay without a rig file looks for its gear
        gears = ("auto" if args.profile in (None, "builtin", "baseline") and not args.config
                 else "none")
    if gears in ("auto", "none"):
        if args.rpm is not None:
            raise ConfigError("a nominal speed is for the gear train: give it with --gears "
                              "Z:Z[,Z:Z]" if gears == "none" else
                              "--gears auto (the default without --config) takes the speed "
                              "from the recording: give the gear train with --gears "
                              "Z:Z[,Z:Z] for --rpm", key="--rpm")
        return "auto" if gears == "auto" else None
    stages = []
    for stage in args.gears.split(","):
        driving, colon, driven = stage.strip().partition(":")
        if not (colon and driving.isdigit() and driven.isdigit()
                and int(driving) > 0 and int(driven) > 0):
            raise ConfigError(f"expected the teeth of each stage as DRIVING:DRIVEN, stages "
                              f"separated by commas (e.g. 32:80,48:64), or auto or none, got "
                              f"{args.gears!r}", key="--gears")
        stages.append([int(driving), int(driven)])
    return {"stages": stages, "nominal_rpm": args.rpm or 0.0}


def _with_gears(cfg, args, specs):
    """``cfg`` with --gears: the gear train, and every vibration channel's order channel."""
    from monitor.runtime.config import from_dict

    gears = _gears(args)
    kinds = {s.name: s.kind for s in specs}
    vibration = [n for n in cfg.channels if kinds.get(n) == "vs"]
    table = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name != "file"}
    if gears == "auto" and args.gears is None and not _fits_profile(cfg, specs, vibration):
        gears = None  # the replay refuses the recording: nothing to search it for
    if gears == "auto":
        kept = _kept_gear(cfg.state_dir)
        found = kept or _found_gears(args, cfg, vibration)
        gears, rpm = found["gears"], found["rpm"]
        channel = found["channel"]
        # where no gear stands out, a profile that knows the rig's keeps following its mesh
        # line (the built-in one: the paper rig's 30 teeth), its level binned as the load
        known = rpm is None and _profile_rpm(cfg.thresholds["profile"])
        speed = {} if channel is None or known else found_operating(rpm, channel, cfg.operating)
        if speed:
            table["operating"] = {**cfg.operating, **speed}
            print(f"{channel}: the speed is followed by the lines of its spectrum and binned, "
                  + ("against the reference kept with those baselines" if kept else
                     f"{rpm:.0f} rpm at the start" if rpm else
                     "as a ratio to its first seconds' (no gear found to tell it in rpm)"),
                  file=sys.stderr)
    if gears is None:
        return from_dict(table, cfg.file) if table["operating"] is not cfg.operating else cfg
    channels = {n: {**ch, "order": ch["order"] or n in vibration}
                for n, ch in cfg.channels.items()}
    if not any(ch["order"] for ch in channels.values()):
        raise ConfigError("--gears is for the vibration channels' TSA: the replay monitors "
                          "none", key="--gears")
    gears["nominal_rpm"] = (gears["nominal_rpm"] or cfg.operating["nominal_rpm"]
                            or _profile_rpm(cfg.thresholds["profile"]))
    if not gears["nominal_rpm"]:
        raise ConfigError("the TSA needs the input shaft's nominal speed, which neither the "
                          "profile nor the configuration gives: give --rpm", key="--rpm")
    return from_dict({**table, "rig": {**cfg.rig, "gears": {**cfg.rig["gears"], **gears}},
                      "channels": channels}, cfg.file)


def _fits_profile(cfg, specs, vibration: list[str]) -> bool:
    """The profile knows the vibration channels and their rate (always, without a model)."""
    profile = _named_profile(cfg.thresholds["profile"])
    return profile is None or _unfit(profile, [s for s in specs if s.name in vibration]) is None


#: The longest stretch of the learned span a gear mesh is looked for in, s.
MESH_SEARCH_SECONDS = 8.0
#: TSAs that share no revolution a learned span must hold for the found gear's TSA to be
#: watched: as many as a baseline needs to hold its false-alarm setting
#: (`monitor.runtime.channel`'s warning).
LEARNED_TSAS = 20
#: Revolutions in a TSA of the found gear: the fewest, and the most (the default TSA's);
#: an even number, half of it between two TSAs.
FOUND_AVERAGE = (4, 20)


#: What a replay found of the gear, in its state folder: the next replay into that folder
#: takes it again, as the baselines there were learned on it.
FOUND_GEAR = "found-gear.json"


def _kept_gear(folder: Path) -> dict | None:
    """What a replay into the state folder ``folder`` found before (`_found_gears`), said on
    stderr; None where nothing was kept."""
    path = Path(folder) / FOUND_GEAR
    if not path.exists():
        return None
    try:
        kept = json.loads(path.read_text(encoding="utf-8"))
        kept = {k: kept[k] for k in ("channel", "rpm", "gears")}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"not what a replay found of the gear ({exc}); remove it, and the "
                          "baselines learned with it, to search again", str(path)) from None
    print(f"{kept['channel']}: the gear found by the replay that learned the baselines in "
          f"{folder} ({path.name}), {kept['rpm']:.0f} rpm" if kept["rpm"] else
          f"no gear mesh stood out for the replay that learned the baselines in {folder} "
          f"({path.name}): the bands alone are watched", file=sys.stderr)
    return kept


def _found_gears(args, cfg, vibration: list[str]) -> dict:
    """The gear mesh that stands out most in the learned span of the first recording's
    vibration channels (`monitor.dsp.mesh_search`), said on stderr and kept in the state
    folder (`FOUND_GEAR`): ``channel`` it was heard on, its shaft's ``rpm`` and the ``gears``
    (``[rig.gears]``) of its TSA; None for each where none stands out, and no ``gears`` where
    the learned span holds too few of its revolutions."""
    found = _search_gears(args, cfg, vibration)
    try:
        Path(cfg.state_dir).mkdir(parents=True, exist_ok=True)
        atomic.write_text(Path(cfg.state_dir) / FOUND_GEAR, json.dumps(found))
    except OSError as exc:
        print(f"{Path(cfg.state_dir) / FOUND_GEAR}: not written ({exc.strerror or exc}): a "
              "later replay into that folder searches again", file=sys.stderr)
    return found


def _search_gears(args, cfg, vibration: list[str]) -> dict:
    import numpy as np

    from drivers.replay import ReplaySource
    from monitor.dsp.mesh_search import find_mesh
    from monitor.dsp.speed import lines_hold

    nothing = {"channel": None, "rpm": None, "gears": None}
    if not vibration:
        return nothing
    learned = cfg.thresholds["baseline_seconds"]
    seconds = min(learned, MESH_SEARCH_SECONDS)
    parts: dict[str, list[np.ndarray]] = {n: [] for n in vibration}
    with ReplaySource(args.files[0], channels=vibration, **source_options(args)) as src:
        fs = {c.name: c.fs for c in src.channels}
        first = None
        for block in src:
            if len(src.timeline) > 1 or block.t0 >= seconds:
                break
            first = first or Path(src.timeline[0].recording.path).name
            parts[block.channel].append(block.samples[: max(0, round((seconds - block.t0)
                                                                     * fs[block.channel]))])
    found = [(find_mesh(np.concatenate(p), fs[n]), n) for n, p in parts.items() if p]
    found = [(m, n) for m, n in found if m is not None]
    if not found:
        # the speed can still be followed where the spectrum has lines (shaft harmonics, a
        # mesh without sidebands), as a ratio to the first seconds'
        lines = next((n for n, p in parts.items()
                      if p and lines_hold(np.concatenate(p), fs[n])), None)
        print(f"no gear mesh stands out in the first {seconds:g} s of {first or args.files[0]}:"
              " the bands alone are watched (--gears Z:Z[,Z:Z] --rpm RPM: the TSA too)"
              + ("" if lines else "; no lines in its spectrum to follow the speed by"),
              file=sys.stderr)
        return {**nothing, "channel": lines}
    mesh, name = max(found, key=lambda f: f[0].sidebands * f[0].contrast)
    where = (f"{name}: a gear mesh at {mesh.mesh_hz:.1f} Hz in the first {seconds:g} s of "
             f"{first}, {mesh.teeth} teeth on a shaft at {mesh.shaft_hz:.2f} Hz")
    gears = found_gears(mesh, learned)
    if gears is None:
        print(f"{where}, but the {learned:g} s learned hold {learned * mesh.shaft_hz:.0f} "
              f"revolutions, too few TSAs of "
              f"{FOUND_AVERAGE[0]} for a baseline ({LEARNED_TSAS}): the bands alone are "
              f"watched (a --baseline-seconds of "
              f"{math.ceil(LEARNED_TSAS * FOUND_AVERAGE[0] / mesh.shaft_hz):g} or more: the TSA "
              "too)", file=sys.stderr)
        return {"channel": name, "rpm": 60.0 * mesh.shaft_hz, "gears": None}
    print(f"{where} ({60 * mesh.shaft_hz:.0f} rpm): every vibration channel's TSA of that "
          f"shaft is watched too, as '<name>.tsa', {gears['average']} revolutions each "
          "(--gears none: not; --gears Z:Z[,Z:Z] --rpm RPM: the gear train as it is)",
          file=sys.stderr)
    return {"channel": name, "rpm": 60.0 * mesh.shaft_hz, "gears": gears}


def found_gears(mesh, seconds: float) -> dict | None:
    """``[rig.gears]`` for the TSA of a found gear mesh (`monitor.dsp.mesh_search.Mesh`)
    learned over ``seconds``; None where that span holds too few revolutions.

    Its TSAs are as short as the span needs to hold `LEARNED_TSAS` of them that share no
    revolution, from `FOUND_AVERAGE` revolutions, and three mesh harmonics (a TSA that a phase
    tracked from the mesh line smeared is not judged: `monitor.dsp.indicators.MAX_SMEAR`).
    """
    average = min(FOUND_AVERAGE[1], int(seconds * mesh.shaft_hz / LEARNED_TSAS) // 2 * 2)
    if average < FOUND_AVERAGE[0]:
        return None
    return {"stages": [[mesh.teeth, mesh.teeth]], "nominal_rpm": 60.0 * mesh.shaft_hz,
            "average": average, "revolutions": average // 2, "harmonics": 3}


def found_operating(rpm: float | None, channel: str, operating: dict) -> dict:
    """``[operating]`` for a recording whose gear mesh was found on ``channel``, on a shaft at
    ``rpm`` (None: no mesh found, the speed binned as a ratio to the first seconds'): the
    speed from the lines of that channel's spectrum, binned around ``rpm`` (``speed =
    "spectrum"``), not from the mesh line alone, which a broken tooth spreads into its
    sidebands. Empty where ``operating`` (the configuration's table) says where the speed
    comes from (a tachometer channel gives it where a configuration names it, with the
    nominal speed)."""
    if operating["speed"] != "auto" or operating["nominal_rpm"] or operating["speed_channel"]:
        return {}
    return {"speed": "spectrum", "speed_channel": channel, "nominal_rpm": rpm or 0.0}


def _named_profile(name: str):
    """The profile a configuration's ``thresholds.profile`` names (None: ``"baseline"``)."""
    from monitor.detection.profile import builtin_profile, load_profile

    if name == "baseline":
        return None
    return builtin_profile() if name == "builtin" else load_profile(name)


def _profile_rpm(name: str) -> float:
    """The input shaft's nominal speed the profile ``name`` knows, rpm (0: none)."""
    profile = _named_profile(name)
    if profile is None or profile.operation is None:
        return 0.0
    return profile.operation.speed_rpm


def _make_config(args, state_dir: str):
    from drivers.replay import ReplaySource

    _gears(args)  # as typed, before any file is read
    with ReplaySource(args.files[0], **source_options(args)) as src:
        specs = src.channels
    return _with_gears(_plain_config(args, state_dir, specs), args, specs)


def _profile_name(args) -> str:
    """The configuration's ``thresholds.profile`` for ``--profile``: ``"baseline"``,
    ``"builtin"`` (also without it) or the file's absolute path."""
    if args.profile in (None, "baseline", "builtin"):
        return args.profile or "builtin"
    return str(Path(args.profile).resolve())


def _plain_config(args, state_dir: str, specs):
    from monitor.runtime.config import from_dict, load_config
    from monitor.runtime.validation import default_config

    if args.config:
        cfg = load_config(args.config)
        thresholds = dict(cfg.thresholds)
        if args.profile:
            thresholds["profile"] = _profile_name(args)
        if args.baseline_seconds is not None:
            thresholds.update(mode="learned", baseline_seconds=args.baseline_seconds,
                              baseline_file="")
        # validated again: the command line's state dir and baseline are user input too
        return from_dict({"rig": {**cfg.rig, "state_dir": str(Path(state_dir).resolve())},
                          "thresholds": thresholds, "detector": cfg.detector,
                          "sources": cfg.sources, "channels": cfg.channels, "health": cfg.health,
                          "operating": cfg.operating, "outputs": _outputs(args, cfg.outputs)},
                         cfg.file)
    name = _profile_name(args)
    profile = _named_profile(name)
    unfit = _unfit(profile, specs) if args.profile is None else None
    if unfit:
        # no profile asked for: the recording is watched without a model rather than refused
        print(f"the built-in profile, the paper rig's model, {unfit}: every band is armed "
              "from the baseline alone, as with --profile baseline (a model's profile for "
              "this rig: gearwatch model thresholds --channel NAME:FS:LEVELS)",
              file=sys.stderr)
        name, profile = "baseline", None
    try:
        cfg = default_config(name, specs, profile, args.baseline_seconds, state_dir)
    except ConfigError as exc:
        raise ConfigError(exc.message, args.files[0], exc.key) from None
    return dataclasses.replace(cfg, outputs=_outputs(args, {}))


def _unfit(profile, specs) -> str | None:
    """Why ``profile`` cannot watch the recording of channels ``specs`` (it knows none of
    its vibration and AE channels, or one at another rate), or None where it can."""
    own = [s for s in specs if s.kind in ("vs", "ae")]
    known = [s for s in own if s.name in profile.channels]
    if own and not known:
        return (f"knows no channel of this recording ({', '.join(s.name for s in own)}; "
                f"it has {', '.join(profile.channels)}: --channel names them)")
    for s in known:
        theirs = profile.channels[s.name].fs
        if not math.isclose(theirs, s.fs, rel_tol=1e-9):
            return f"is for {s.name} at {theirs:g} Hz, not the {s.fs:g} Hz of this recording"
    return None


def _channel_error(exc: ConfigError, args, profile: str) -> ConfigError:
    """A channel's error in the terms of the command line: the learning time's (an order
    channel's TSAs), where ``--baseline-seconds`` gave it; one about a channel's table of
    the configuration the replay made itself (no --config): the channel, and the profile
    (``profile``, the name it replayed with) to change."""
    if exc.key == "thresholds.baseline_seconds" and args.baseline_seconds is not None:
        return ConfigError(exc.message, key="--baseline-seconds")
    if args.config or not (exc.key or "").startswith("channels.") or exc.file is not None:
        return exc
    name, _, key = exc.key.removeprefix("channels.").partition(".")
    # the recording's rate came from --fs: the mismatch is that option's
    rate = f" at --fs {args.fs:g}" if key == "fs" and args.fs is not None else ""
    fix = ("" if profile == "baseline" else
           f"; the {'built-in' if profile == 'builtin' else repr(args.profile)} "
           "profile does not fit this recording: give --profile baseline (no model) or a "
           "profile made for it ('gearwatch model thresholds --channel NAME:FS:LEVELS')")
    return ConfigError(f"channel {name!r}{rate}: {exc.message}{fix}", args.files[0])


def _duration(seconds: float) -> str:
    """``"12.3 s"``, ``"42.5 min"`` or ``"3.21 h"``."""
    if seconds < 600:
        return f"{seconds:.1f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.3g} h"


def _learning_time(args, cfg) -> tuple[str, str]:
    """How the learning time was set, and what sets it: ``("--baseline-seconds 4",
    "--baseline-seconds")`` or the configuration's key."""
    seconds = cfg.thresholds["baseline_seconds"]
    if args.baseline_seconds is not None or cfg.file is None:
        return f"--baseline-seconds {seconds:g}", "--baseline-seconds"
    return (f"baseline_seconds = {seconds:g} ([thresholds] of {cfg.file})",
            f"baseline_seconds in [thresholds] of {cfg.file}")


def _not_judged(report, channel: str, cfg, args) -> str:
    """Why ``channel`` judged no window, in words that say what to change."""
    from monitor.runtime.config import ORDER_SUFFIX

    _, fix = _learning_time(args, cfg)
    spans = report.learning.get(channel, [])
    if cfg.operating["learn"] == "command" and not spans:
        return (f'with learn = "command" ([operating] of {cfg.file}) a bin learns its '
                "baseline only when an operator commands it, which a replay does not do; set "
                'learn = "auto" there to learn each bin over its first '
                f"{cfg.thresholds['baseline_seconds']:g} s")
    if any(x.done for x in spans):
        return "no window came after its baseline was complete"
    if spans:
        return f"no baseline was complete within its recording (above); {fix} sets the time"
    faults = sorted({a.reason for a in report.alarms
                     if a.channel == channel and a.level == "sensor_fault"})
    vibration = channel.removesuffix(ORDER_SUFFIX)
    if vibration != channel and vibration in cfg.channels and not faults:
        return (f"its TSA had no revolution to average: {vibration} showed no mesh line to "
                "take the shaft's angle from")
    moving = report.operating and not any(p.steady for p in report.operating)
    causes = ([f"the sensor was faulty ({', '.join(faults)})"] if faults else []) + (
        ["the operating point never held steady"] if moving else [])
    return ("no steady, healthy window came to learn a baseline from"
            + (f": {' and '.join(causes)}" if causes else ""))


def _print(report, cfg, args) -> None:
    from monitor.runtime.validation import describe

    learned = cfg.thresholds["mode"] == "learned"
    s = report.summary
    for r in report.recordings:
        print(f"{Path(r.file).name:<28} {describe(r, result=False):<48} alarms {r.alarms:<4} "
              f"false {r.false_alarms:<3} "
              f"{'' if r.detected is None else describe(r).rsplit(': ', 1)[1]}".rstrip())
        if len(r.sensors) > 1 and (r.detected is not None or r.false_alarms):
            print("  per sensor: " + " · ".join(_sensor(name, x) for name, x in r.sensors.items()))
    given, _ = _learning_time(args, cfg)
    for channel, spans in report.learning.items():
        for label, file in report.loaded.get(channel, []):
            of = "" if label == "any" else f" of {label}"  # "any": a rig not binned
            print(f"{channel}: baseline{of} from {file}, learned before this replay")
        for x in spans:
            most = math.floor(x.seconds * 10 + 1e-6) / 10  # what learns it: S to half a hop
            print(x.text(channel) if x.done else
                  f"{x.text(channel)}, less than {given}"
                  + (f"; {most:g} s or less would learn it" if most > 0 else ""))
        if learned and not report.judged.get(channel):
            print(f"{channel}: nothing was judged: {_not_judged(report, channel, cfg, args)}")

    def fmt(v, f="{:.3g}"):
        return "n/a" if v is None else f.format(v)

    judged = (f" ({s['false_alarms']} in {_duration(s['judged_hours'] * 3600)} judged of "
              f"{_duration(s['healthy_hours'] * 3600)} of healthy gear)"
              if s["healthy_hours"] > 0 else "")
    print(f"detection rate {fmt(s['detection_rate'], '{:.0%}')}, false alarms per hour "
          f"{fmt(s['false_alarms_per_hour'])}{judged}, median delay "
          f"{fmt(s['median_delay'])} s, sensor faults {s['sensor_faults']}")


def _sensor(name: str, x: dict) -> str:
    """``"a1 0.70 s"``, ``"a3 missed"``, ``"a2 0.70 s, 1 false"``, ``"a4 0 false"``: one
    sensor position's share of a recording's score."""
    parts = [] if x["detected"] is None else [f"{x['delay']:.2f} s" if x["detected"]
                                                else "missed"]
    if x["false_alarms"] or not parts:
        parts.append(f"{x['false_alarms']} false")
    return f"{name} {', '.join(parts)}"


def run(args) -> int:
    from rich.progress import Progress, TextColumn, TimeElapsedColumn

    from monitor.runtime.featurelog import FeatureLog
    from monitor.runtime.report import write_report
    from monitor.runtime.validation import replay

    features = FeatureLog() if args.report else None
    with tempfile.TemporaryDirectory(prefix="gearwatch-replay-") as tmp:
        cfg = _config(args, args.state_dir or tmp)
        with Progress(TextColumn("{task.description}"), TimeElapsedColumn(),
                      transient=True, disable=not sys.stderr.isatty()) as bar:
            task = bar.add_task("replaying")

            def progress(file: str, t: float) -> None:
                bar.update(task, description=f"replaying {Path(file).name}: {t:8.2f} s")

            try:
                report = replay(args.files, cfg, progress=progress, features=features,
                                source=source_options(args))
            except ConfigError as exc:
                raise _channel_error(exc, args, cfg.thresholds["profile"]) from None
    if args.json:
        text = json.dumps(report.to_dict(), indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n", encoding="utf-8")
    if args.json != "-":
        _print(report, cfg, args)
    if args.report:
        paths = write_report(report, features, args.report, cfg.detector["features"])
        print(f"report: {paths[0]} ({len(paths) - 1} plots)", file=sys.stderr if
              args.json == "-" else sys.stdout)
    return 0
