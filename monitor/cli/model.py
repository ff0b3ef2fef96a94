"""``gearwatch model``: the offline gear model and the diagnostic algorithm.

``simulate`` writes a case to a recording the replay driver reads; ``sensitivity`` prints the
ratio of each band feature to the healthy gear (with ``--uncertainty``, its range over the rig
file's plausible parameters); ``thresholds`` writes a thresholds profile; ``report`` writes
the plots; ``compare`` sets the model beside the paper's model and measurements and checks
the paper's conclusions; ``regimes`` shows where backlash and bearing clearance act.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from monitor.errors import ConfigError

CHANNEL_HELP = ("acquisition channel NAME[:FS[:LEVELS]] (vs or ae; Hz; DWT levels), "
                "repeatable; default vs:10000:6 and ae:100000:9")


def add_parser(sub) -> None:
    p = sub.add_parser("model", help="simulate the gear model and derive thresholds from it",
                       description="The offline gear model and the diagnostic algorithm: "
                                   "'simulate' writes a case to a recording the replay reads, "
                                   "'sensitivity' prints the ratio of each band feature to the "
                                   "healthy gear, 'thresholds' writes a thresholds profile, "
                                   "'report' writes the plots.")
    msub = p.add_subparsers(dest="model_command", required=True, metavar="ACTION")

    def common(q, channels_default=None):
        q.add_argument("--rig", type=Path, default=None,
                       help="rig description (TOML); default: the paper's rig")
        q.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
        q.add_argument("--duration", type=float, default=2.0,
                       help="simulated seconds per case after the start-up (default 2)")
        q.add_argument("--transient", type=float, default=0.5,
                       help="start-up seconds simulated and discarded first (default 0.5)")
        q.add_argument("--dt", type=float, default=1e-6, help="integrator step, s (1e-6)")
        q.add_argument("--channel", action="append", default=None, metavar="SPEC",
                       help=CHANNEL_HELP if channels_default is None else
                       f"acquisition channel NAME[:FS[:LEVELS]] (default {channels_default})")

    def study(q, channels_default=None):
        common(q, channels_default)
        q.add_argument("--case", action="append", default=None, metavar="CASE",
                       help="defect case, repeatable (default tip_1mm tip_2mm crack pitting)")
        q.add_argument("--mode", choices=("reconstructed", "coefficients"),
                       default="reconstructed", help="band signals (default reconstructed)")
        q.add_argument("--window", type=float, default=0.2, help="feature window, s (0.2)")
        q.add_argument("--hop", type=float, default=0.1, help="feature hop, s (0.1)")
        q.add_argument("--grid-duration", type=float, default=1.0,
                       help="simulated seconds per case at each point of the rig's "
                            "operating grid (default 1)")
        q.add_argument("--workers", type=int, default=2, help="worker processes (2)")
        q.add_argument("--quiet", action="store_true", help="no progress display")

    def uncertain(q):
        q.add_argument("--uncertainty", action="store_true",
                       help="also run rigs drawn from the rig file's [uncertainty] ranges "
                            "(each case --grid-duration s) and give each ratio's range")
        q.add_argument("--samples", type=int, default=16,
                       help="rigs drawn with --uncertainty (default 16)")

    q = msub.add_parser("simulate", help="simulate one case to an NPZ recording for replay")
    common(q, "vs; one channel per file, since a recording has one rate")
    q.add_argument("--case", default="healthy", help="defect case (default healthy)")
    q.add_argument("--onset", type=float, default=0.0,
                   help="seconds of healthy gear before the defect appears (default 0)")
    q.add_argument("--out", type=Path, required=True,
                   help="output .npz; its sidecar <file>.toml is written beside it")
    q.set_defaults(func=run_simulate)

    q = msub.add_parser("sensitivity", help="ratio of each band feature to the healthy gear")
    study(q, "vs; one channel only")
    uncertain(q)
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")
    q.set_defaults(func=run_sensitivity)

    q = msub.add_parser("thresholds", help="write the thresholds profile (JSON)")
    study(q)
    uncertain(q)
    q.add_argument("--noise-margin", type=float, default=1.2,
                   help="smallest threshold as a multiple of the healthy level (1.2)")
    q.add_argument("--dynamic-range", type=float, default=60.0, metavar="DB",
                   help="leave out bands whose healthy RMS is more than DB below the "
                        "signal's (60: a 10-bit digitiser)")
    q.add_argument("--out", type=Path, required=True, help="profile file to write")
    q.set_defaults(func=run_thresholds)

    q = msub.add_parser("report", help="write the plots (PNG) of a study")
    study(q)
    uncertain(q)
    q.add_argument("--out", type=Path, required=True, help="output folder")
    q.set_defaults(func=run_report)

    q = msub.add_parser("compare", help="the model beside the paper's model and rig, and the "
                                        "paper's conclusions checked")
    common(q, "vs:10000:6, ae@200k:200000:10 and ae:100000:9")
    uncertain(q)
    q.add_argument("--grid-duration", type=float, default=1.0,
                   help="simulated seconds per case of each rig drawn (default 1)")
    q.add_argument("--workers", type=int, default=2, help="worker processes (2)")
    q.add_argument("--quiet", action="store_true", help="no progress display")
    q.add_argument("--json", action="store_true", help="print JSON instead of tables")
    q.set_defaults(func=run_compare)

    q = msub.add_parser("regimes", help="share of time the flanks separate, the back flanks "
                                        "touch and the journals float, over loads and speeds")
    q.add_argument("--rig", type=Path, default=None,
                   help="rig description (TOML); default: the paper's rig")
    q.add_argument("--case", action="append", default=None, metavar="CASE",
                   help="case, repeatable (default healthy tip_1mm tip_2mm crack pitting "
                        "imbalance)")
    q.add_argument("--load", action="append", type=float, default=None, metavar="NM",
                   help="load torque, N·m, repeatable (default 0.1 0.3 0.6 1.26 2.5 5 7.4)")
    q.add_argument("--speed", action="append", type=float, default=None, metavar="RPM",
                   help="speed of the driving gear, rpm, repeatable (default the rig's)")
    q.add_argument("--backlash", action="append", type=float, default=None, metavar="UM",
                   help="backlash, µm, repeatable (default the rig's)")
    q.add_argument("--duration", type=float, default=0.3,
                   help="simulated seconds per run after 0.2 s of start-up (default 0.3)")
    q.add_argument("--deceleration", type=float, default=0.0, metavar="RPM_PER_S",
                   help="the drive slows down at this rate while recording (default 0: "
                        "steady)")
    q.add_argument("--plot", type=Path, default=None, help="also draw them to this PNG")
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")
    q.add_argument("--quiet", action="store_true", help="no progress display")
    q.set_defaults(func=run_regimes)


def parse_channels(specs: list[str] | None, default=None):
    """``["vs", "ae:50000:8"]`` -> ``{name: ChannelSetup}``; None gives ``default`` (the
    paper's two). A name may carry a label, ``ae@200k``: a second output of that sensor."""
    from offline_model.diagnostics import DEFAULT_CHANNELS, ChannelSetup

    if not specs:
        return dict(DEFAULT_CHANNELS if default is None else default)
    out = {}
    for spec in specs:
        name, *rest = spec.split(":")
        sensor = name.split("@", 1)[0]
        if sensor not in DEFAULT_CHANNELS or len(rest) > 2:
            raise ConfigError(f"expected NAME[:FS[:LEVELS]] with NAME one of "
                              f"{', '.join(DEFAULT_CHANNELS)} (or NAME@LABEL), got {spec!r}",
                              key="--channel")
        base = DEFAULT_CHANNELS[sensor]
        try:
            fs = float(rest[0]) if rest else base.fs
            levels = int(rest[1]) if len(rest) > 1 else base.levels
        except ValueError:
            raise ConfigError(f"FS must be a number and LEVELS a whole number, got {spec!r}",
                              key="--channel") from None
        if not fs > 0 or levels < 1:
            raise ConfigError(f"FS must be > 0 Hz and LEVELS >= 1, got {spec!r}",
                              key="--channel")
        out[name] = ChannelSetup(base.kind, fs, levels)
    return out


def _check_common(args) -> None:
    for key in ("duration", "dt"):
        if not getattr(args, key) > 0:
            raise ConfigError(f"must be > 0, got {getattr(args, key)!r}", key=f"--{key}")
    if not args.transient >= 0:
        raise ConfigError(f"must be >= 0, got {args.transient!r}", key="--transient")
    if args.seed < 0:
        raise ConfigError(f"must be >= 0, got {args.seed!r}", key="--seed")


def _study(args, grid: bool = True, cases=None, channels=None):
    """Run the study the options ask for; ``grid``: also over the rig's operating grid."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from offline_model.diagnostics import DEFAULT_CASES, Settings, case_defects, run_study

    _check_common(args)
    if not args.grid_duration > 0:
        raise ConfigError(f"must be > 0, got {args.grid_duration!r}", key="--grid-duration")
    extra = {k: getattr(args, k) for k in ("grid_duration", "window", "hop", "mode")
             if hasattr(args, k)}
    samples = args.samples if getattr(args, "uncertainty", False) else 0
    if getattr(args, "uncertainty", False) and not args.samples >= 1:
        raise ConfigError(f"must be >= 1, got {args.samples!r}", key="--samples")
    channels = parse_channels(args.channel, channels)
    settings = Settings(duration=args.duration, transient=args.transient, seed=args.seed,
                        dt=args.dt, **extra)
    cases = cases or (tuple(args.case) if args.case else DEFAULT_CASES)
    for case in getattr(args, "case", None) or ():  # named as typed, before any case runs
        case_defects(case, "--case")
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), transient=True,
                  console=Console(stderr=True), disable=args.quiet) as bar:
        task = bar.add_task("simulating cases", total=None)
        return run_study(args.rig, cases, channels, settings, workers=args.workers,
                         progress=lambda what, done, total: bar.update(
                             task, completed=done, total=total, description=f"done: {what}"),
                         grid=grid, uncertainty=samples)


def run_sensitivity(args) -> int:
    args.channel = args.channel or ["vs"]
    if len(args.channel) > 1:
        raise ConfigError("sensitivity takes one channel (vs or ae)", key="--channel")
    study = _study(args, grid=False)
    (channel,) = study.channels
    table = study.sensitivity(channel)
    if args.json:
        json.dump(table, sys.stdout, indent=1)
        print()
        return 0
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title=f"{channel.upper()} at {table['fs']:g} Hz: healthy level in "
        f"{table['units']} and ratio to it ({table['aggregate']}, "
        f"{table['band_signal']} bands)"
    )
    t.add_column("band")
    t.add_column("Hz", justify="right", no_wrap=True)
    t.add_column("X")
    t.add_column("healthy", justify="right", no_wrap=True)
    for case in table["cases"]:
        t.add_column(case, justify="right", no_wrap=True)
    t.caption = ("* more than 60 dB below the signal: neither ranked nor monitored"
                 + ("; [low–high] over the rig's uncertainty" if "low" in table["bands"][0]
                    else ""))

    def cell(row, c, f):
        text = f"{row['ratios'][c][f]:.2f}"
        if "low" in row:
            text += f" [{row['low'][c][f]:.2f}–{row['high'][c][f]:.2f}]"
        return text

    raw = dict(table["raw"], band="raw", resolved=True, f_lo=0.0, f_hi=table["fs"] / 2)
    for b in (*table["bands"], raw):
        for k, f in enumerate(("peak", "p2p", "rms")):
            t.add_row(
                (b["band"] + ("" if b["resolved"] else " *")) if k == 0 else "",
                f"{b['f_lo']:.5g}–{b['f_hi']:.5g}" if k == 0 else "",
                f,
                f"{b['healthy'][f]:.3g}",
                *(cell(b, c, f) for c in table["cases"]),
                end_section=k == 2,
            )
    Console().print(t)
    return 0


def run_thresholds(args) -> int:
    from offline_model.diagnostics import build_profile

    profile = build_profile(_study(args), noise_margin=args.noise_margin,
                            dynamic_range_db=args.dynamic_range)
    profile.save(args.out)
    for name, ch in profile.channels.items():
        top = ", ".join(f"{s.band}.{s.feature}" for s in ch.ranking[:3])
        how = "" if ch.predicted else " from learned baselines only (not predicted)"
        print(f"{name}: {len(ch.thresholds)} band features monitored{how}; most sensitive: "
              f"{top}")
        if ch.predicted:
            seen = "; ".join(f"{c} {', '.join(k) or 'none'}" for c, k in ch.detectable.items())
            print(f"{name}: detectable ({'lower envelope' if ch.envelope else 'nominal'}): "
                  f"{seen}")
        if ch.grid is not None:
            axes = [f"{min(a):g}–{max(a):g} {unit}" for a, unit in
                    ((ch.grid.speed_rpm, "rpm"), (ch.grid.load_torque, "N·m")) if a]
            print(f"{name}: {len(ch.grid.points)} operating points ({', '.join(axes)})")
    print(f"wrote {args.out}")
    return 0


def run_report(args) -> int:
    from offline_model.report import write_report

    paths = write_report(_study(args), args.out, args.rig)
    print(f"wrote {len(paths)} plots to {args.out}")
    return 0


def run_compare(args) -> int:
    from rich.console import Console
    from rich.table import Table

    from offline_model.paper import COMPARE_CASES, COMPARE_CHANNELS, claims, comparisons

    args.channel = None
    study = _study(args, grid=False, cases=COMPARE_CASES, channels=COMPARE_CHANNELS)
    rows, scores = comparisons(study)
    found = claims(study)
    if args.json:
        json.dump({"rows": rows, "distances": scores,
                   "claims": [vars(c) for c in found]}, sys.stdout, indent=1)
        print()
        return 0
    console = Console()
    t = Table(title="ratio to the healthy gear, 1 mm / 2 mm of tip removed")
    for col in ("channel", "band", "X", "model", "paper's model", "paper's rig"):
        t.add_column(col, no_wrap=col in ("channel", "X"), min_width=len(col))
    for r in rows:
        t.add_row(r["kind"], r["band"], r["feature"], r["model"], r["paper_model"],
                  r["paper_experiment"])
    console.print(t)
    t = Table(title="mean |ln(model / paper)| (null: predicting no change)")
    for col in ("channel", "against", "entries", "model", "null"):
        t.add_column(col)
    for s in scores:
        t.add_row(s["channel"], s["against"], str(s["count"]), f"{s['distance']:.3f}",
                  f"{s['null']:.3f}")
    console.print(t)
    t = Table(title="the paper's conclusions")
    for col in ("claim", "where", "status", "evidence"):
        t.add_column(col)
    for c in found:
        t.add_row(c.text, c.where, c.status, c.evidence)
    console.print(t)
    return 0


def run_regimes(args) -> int:
    from offline_model.diagnostics import case_defects
    from offline_model.regimes import sweep
    from offline_model.rig import load_rig

    cases = tuple(args.case or ("healthy", "tip_1mm", "tip_2mm", "crack", "pitting",
                                "imbalance"))
    for c in cases:
        case_defects(c, "--case")
    if not args.duration > 0:
        raise ConfigError(f"must be > 0, got {args.duration!r}", key="--duration")
    for key, values in (("--load", args.load), ("--speed", args.speed),
                        ("--backlash", args.backlash)):
        for v in values or ():
            if not v > 0:
                raise ConfigError(f"must be > 0, got {v!r}", key=key)
    rig = load_rig(args.rig)
    loads = args.load or (0.1, 0.3, 0.6, 1.26, 2.5, 5.0, 7.4)
    if not max(loads) < rig.breakdown_torque:
        raise ConfigError(f"a load must stay below the motor's breakdown torque "
                          f"{rig.breakdown_torque:g} N·m", key="--load")
    if not args.deceleration >= 0:
        raise ConfigError(f"must be >= 0, got {args.deceleration!r}", key="--deceleration")
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), transient=True,
                  console=Console(stderr=True), disable=args.quiet) as bar:
        task = bar.add_task("running the model", total=None)
        rows = sweep(rig, cases, loads, args.speed or (rig.speed_rpm,), args.backlash,
                     duration=args.duration, deceleration=args.deceleration,
                     progress=lambda done, total: bar.update(task, completed=done,
                                                             total=total))
    if args.plot is not None:
        from offline_model.report import regimes_plot

        regimes_plot(rows, args.plot)
    if args.json:
        json.dump([r.to_dict() for r in rows], sys.stdout, indent=1)
        print()
        return 0
    from rich.table import Table

    t = Table(title="share of time in each contact regime (speed-controlled drive)")
    for col in ("case", "rpm", "N·m", "backlash µm", "driving", "separated", "back flank",
                "journal free", "mesh force N"):
        t.add_column(col, justify="right")
    for r in rows:
        t.add_row(r.case, f"{r.speed_rpm:g}", f"{r.load_torque:g}", f"{r.backlash_um:g}",
                  f"{r.driving:.3f}", f"{r.separated:.3f}", f"{r.back:.3f}",
                  f"{r.journal_free:.3f}", f"{r.force_min:.3g}–{r.force_max:.3g}")
    Console().print(t)
    if args.plot is not None:
        print(f"wrote {args.plot}")
    return 0


#: manifest label of each defect kind (drivers.manifest.DEFECTS)
_LABELS = {"tip_removal": "tip", "crack": "crack", "pitting": "pitting"}


def run_simulate(args) -> int:
    import numpy as np

    from drivers.manifest import sidecar_path
    from offline_model.defects import case_info
    from offline_model.diagnostics import case_defects
    from offline_model.rig import load_rig
    from offline_model.simulate import Simulator

    _check_common(args)
    (name, setup), *more = parse_channels(args.channel or ["vs"]).items()
    if more:
        raise ConfigError("simulate writes one channel per file", key="--channel")
    defects = case_defects(args.case, "--case")
    if not 0 <= args.onset < args.duration:
        raise ConfigError(f"must be in [0, --duration) s, got {args.onset!r}", key="--onset")
    if args.out.suffix != ".npz":
        raise ConfigError(f"expected a .npz file name, got {str(args.out)!r}", key="--out")
    info = case_info(args.case)
    rig = load_rig(args.rig)
    sim = Simulator(rig, () if args.onset else defects, {name: setup.fs},
                    seed=args.seed, dt=args.dt, transient=args.transient)
    parts = [sim.advance(args.onset)[name]] if args.onset else []
    sim.set_defects(defects)
    parts.append(sim.advance(args.duration - args.onset)[name])
    x = np.concatenate(parts)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **{name: x, "fs": np.float64(setup.fs)})

    lines = [f"# gearwatch model simulate --case {args.case} --seed {args.seed}",
             f"# {info.text}; rig {rig.name}", ""]
    if info.kind == "healthy":
        lines += ["[labels]", 'condition = "healthy"']
    elif info.kind in _LABELS:
        lines += ["[labels]", 'condition = "defect"', f'defect = "{_LABELS[info.kind]}"',
                  f"onset = {args.onset!r}"]
        if info.unit == "mm":
            lines.append(f"size = {info.size * 1e-3!r}  # m")
    else:  # a fault a manifest has no label for (an unbalance): recorded unlabelled
        lines.append(f"# no [labels]: a manifest labels tooth defects only, not {info.kind}")
    lines += ["", "[[channels]]", f'column = "{name}"', f'name = "{name}"',
              f'kind = "{setup.kind}"', f'units = "{setup.units}"', ""]
    side = sidecar_path(args.out)
    side.write_text("\n".join(lines), encoding="utf-8")  # TOML is UTF-8 ("g·mm", "°")
    print(f"wrote {args.out} ({x.size} samples at {setup.fs:g} Hz) and {side}")
    return 0
