"""Measure the monitor against the classic condition indicators; draw the figures of
docs/validation.md, section "The monitor against the classic indicators".

    python3 docs/classics.py            # under a minute on two cores

Each case is replayed through the monitor's bands as ``gearwatch replay --profile baseline
--gears none`` does (`monitor.runtime.validation.replay` with `default_config`: every band
feature armed from the baseline learned at the start, the default 0.1 false alarms per hour),
and as ``gearwatch replay --profile baseline`` does by default (column "monitor, gear
found"): the bands, and the TSA of the gear mesh `monitor.dsp.mesh_search.find_mesh` finds
in the first recording's learned span (`monitor.cli.replay.found_gears`), every channel's
alarms scored; where it finds none, the bands alone. Over the same 0.2 s
windows every 0.1 s of the raw vibration the classic indicators are computed: kurtosis
(fourth central moment over the squared variance, 3 for Gaussian noise), crest factor (peak
over RMS) and RMS. On a time-synchronous average of the input shaft
(`monitor.dsp.order.OrderTracker`: 20 revolutions, a row every 10) the classic gear
indicators FM0, FM4 and NA4* (NA4 over the mean residual variance of the TSAs inside the
learned span, Decker's NA4*), the angle from the tachometer where the case has one, else
from the mesh phase. Every indicator's thresholds are two-sided, mean ± k·std of its values
over the windows (or TSA rows) of the span the monitor learned its baseline on, with k = `K`
(4.69): the normal quantile at which one window strays past either limit with the
probability that gives the monitor's 0.1 false alarms per hour at 10 windows a second. An
indicator alarms as the monitor's band features do by default: after 2 windows (TSA rows)
beyond a limit, until 3 back inside. Every alarm, the monitor's and the indicators', is
scored by `monitor.runtime.validation.score` over the *judged* time, after the learned
span: a defect is detected by the first alarm rising at or after its onset (delay to that
window's or row's end), and every alarm rising before is false. A binned monitor judges a
window only where the operating point is steady in a bin it has learned: the share of the
judged healthy time where it did is printed beside its false alarms.

Cases:

a. the measured SpectraQuest pair (``replay_data/spectraquest.toml``), the first half of the
   healthy file learned;
b. the offline model's recordings: ``replay_data/manifest.toml`` (nominal point, the first 4
   s learned) and those of ``replay_data/operating.toml`` in one stream that starts at the
   nominal point (``speed_ramp.npz`` first; its first 4 s learned);
c. the phenomenological generator's (``tests/gearsignal.py``, one 30/47 stage at 1487 rpm,
   10 kHz): 60 s healthy through the changes `SPEED` and `LOAD` (to 0.7 × speed and back,
   load +20 %, −20 %, nominal); the same run with a tooth's impacts (severity 1 and 2) or a
   30 % mesh-stiffness loss of one tooth from 52 s; 40 s at the nominal point whose d1 band
   (2.5–5 kHz) Peak median rises by 15 % from 20 s on. The first 8 s are learned.

The monitor is also replayed with its order channel on (``order = true``, ``[rig.gears]``
from the case's gear data; with the case's first bins where it has them): the column
"order channel" holds that channel's own alarms, scored after its own learned span.

The monitor is also replayed with speed bins, as a config's ``[operating]`` table sets them:
the speed from the mesh line (30 teeth at 1487 rpm; the paper rig's and the generator's
gearbox) and, where the recording has a tachometer, from its pulses with the same teeth (the
generator's runs are written once with a tacho channel and once without). No load channel is
used: in both the monitor estimates the load from the mesh line's level (its default
``load_estimate = "auto"``), the line found from the speed and the teeth. The TSA's gear
data: the paper rig's 30/30 pair at 1487 rpm (the model), SpectraQuest's 32/80 and 48/64
stages with the input at about 1776 rpm (as the data's README infers them), the generator's
`GearboxParams`; the generator's TSA takes its angle from the tacho of the run's twin.

Figures go to ``docs/validation/``; the tables are printed in Markdown.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
from scipy import stats

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the generator lives with the tests that use it

import gearsignal as gs  # noqa: E402

from drivers.manifest import Labels  # noqa: E402
from drivers.replay import ReplaySource  # noqa: E402
from monitor.cli.replay import MESH_SEARCH_SECONDS, found_gears, found_operating  # noqa: E402
from monitor.dsp.mesh_search import find_mesh  # noqa: E402
from monitor.dsp.order import GearTrain, OrderBatch, OrderTracker  # noqa: E402
from monitor.dsp.speed import lines_hold  # noqa: E402
from monitor.errors import GearwatchError  # noqa: E402
from monitor.events import Alarm  # noqa: E402
from monitor.runtime.config import from_dict  # noqa: E402
from monitor.runtime.validation import ReplayReport, default_config, replay, score  # noqa: E402

OUT = ROOT / "docs" / "validation"
DATA = ROOT / "replay_data"
WINDOW, HOP = gs.WINDOW, gs.HOP  # the monitor's defaults, s
RATE = 0.1  # false alarms per hour, the monitor's default setting
K = float(stats.norm.isf(RATE / (3600.0 / HOP) / 2))  # two-sided, per window
ON_DELAY, OFF_DELAY = 2, 3  # windows, the monitor's defaults
CLASSICS = ("kurtosis", "crest factor", "RMS")
# the classic indicators of a time-synchronous average, and their OrderTracker columns
TSA = {"FM0 on TSA": "fm0", "FM4 on TSA": "fm4", "NA4* on TSA": "na4"}
AVERAGE, EVERY = 20, 10  # revolutions in a TSA, a row every this many
NOMINAL_RPM, TEETH = 1487.0, 30  # the paper rig's, and the generator's default gearbox
ORDER = "order channel"  # the monitor's TSA indicators (channel vs.tsa), their own alarms
FOUND = "monitor, gear found"  # the bands and the found gear's TSA: the replay's default


@dataclass(frozen=True)
class Gears:
    """What the TSA knows of a case's gearbox: its train, the input shaft's nominal speed and
    the shaft whose TSA is taken (the input, which carries the faulty gear in every case)."""

    train: GearTrain
    rpm: float  # input shaft, rpm
    shaft: int = 0
    tsa: dict = field(default_factory=dict)  # more keys of [rig.gears]: average, harmonics …


@dataclass
class Case:
    """One stream replayed: a manifest or a recording, with how much of it is learned."""

    name: str  # figure stem
    title: str
    path: Path
    baseline_seconds: float
    gears: Gears
    angle_from: Path | None = None  # the same vibration with a tacho, for the TSA's angle
    bins: dict[str, dict] = field(default_factory=dict)  # name -> [operating] of a binned
    plain: bool = True  # also the plain monitor and the classics (False: the bins only)
    figure: bool = True  # drawn (with plain)


@dataclass
class Method:
    """What one detector raised on one case: its rising alarms and the learned span."""

    name: str
    alarms: list[Alarm]
    learned: tuple[float, float]
    series: tuple[np.ndarray, np.ndarray, float, float] | None = None  # t, value, lo, hi
    rows: tuple[int, list[int]] | None = None  # TSA rows learned, and judged per recording
    # a binned monitor's operating points: their times, and whether it judged there
    judging: tuple[np.ndarray, np.ndarray] | None = None


def judging(report: ReplayReport, channel: str = "vs") -> tuple[np.ndarray, np.ndarray] | None:
    """Times of a binned replay's operating points, and whether the monitor judged its
    windows there: the point steady, in a bin whose baseline was learned by then. None for a
    replay without bins, which judges every window after its learned span."""
    if not report.operating:
        return None
    ready = {}
    for learned in report.learning[channel]:
        if learned.done:
            ready.setdefault(learned.bin, learned.t_end)
    t = np.array([o.t for o in report.operating])
    return t, np.array([o.steady and o.bin in ready and ready[o.bin] <= o.t
                        for o in report.operating])


def first_span(report: ReplayReport, channel: str = "vs") -> tuple[float, float]:
    """Stream time (start, end) of the first baseline the replay learned on ``channel``, s."""
    first = next(b for b in report.learning[channel] if b.done)
    return first.t_start, first.t_end


@dataclass
class Result:
    case: Case
    spans: list  # drivers.replay.Span of each recording
    methods: dict[str, Method] = field(default_factory=dict)


def windows(x: np.ndarray, fs: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """End time (from the start of ``x``, s) and the classic indicators of each window."""
    w, h = int(round(WINDOW * fs)), int(round(HOP * fs))
    v = np.lib.stride_tricks.sliding_window_view(x, w)[::h]
    c = v - v.mean(axis=1, keepdims=True)
    m2 = np.mean(c * c, axis=1)
    rms = np.sqrt(np.mean(v * v, axis=1))
    values = {"kurtosis": np.mean(c ** 4, axis=1) / m2 ** 2,
              "crest factor": np.abs(v).max(axis=1) / rms,
              "RMS": rms}
    return (np.arange(v.shape[0]) * h + w) / fs, values


def classic_alarms(name: str, t: np.ndarray, value: np.ndarray, lo: float, hi: float,
                   end: float) -> list[Alarm]:
    """The alarms of one indicator over one recording (windows ending at ``t``) against
    two-sided limits, with the on- and off-delays; an alarm still up clears at ``end``, so
    each recording is judged on its own."""
    out, state, run = [], "normal", 0

    def change(ti: float, new: str) -> None:
        out.append(Alarm(id=f"classic/{name}/{len(out)}", rig="classic", channel="vs",
                         seq=len(out), t=float(ti), window=WINDOW, level=new,
                         previous=state, feature=name))

    for ti, v in zip(t, value, strict=True):
        beyond = not lo <= v <= hi
        run = run + 1 if beyond == (state == "normal") else 0
        if run >= (ON_DELAY if state == "normal" else OFF_DELAY):
            new = "alert" if state == "normal" else "normal"
            change(ti, new)
            state, run = new, 0
    if state != "normal":
        change(end, "normal")
    return out


def in_alarm(alarms: list[Alarm], t0: float, t1: float) -> float:
    """Time from ``t0`` to ``t1`` (s) during which any band feature (or indicator) of
    ``alarms`` is at alert or danger."""
    level: dict[tuple, str] = {}
    total, since = 0.0, None
    for a in sorted(alarms, key=lambda a: a.t):
        if a.band is None and a.level == "sensor_fault":
            continue
        level[(a.band, a.feature)] = a.level
        up = any(v in ("alert", "danger") for v in level.values())
        if up and since is None:
            since = a.t
        elif not up and since is not None:
            total += max(0.0, min(a.t, t1) - max(since, t0))
            since = None
    if since is not None:
        total += max(0.0, t1 - max(since, t0))
    return total


@dataclass
class Signal:
    """One recording's vibration, and its tachometer if it has one, as the replay reads them
    (scale and sensitivity applied)."""

    fs: float
    vs: np.ndarray
    tacho: np.ndarray | None = None
    pulses_per_rev: int | None = None


def vibration(path: Path, tacho: bool = False) -> tuple[list, list[Signal]]:
    """The recordings of ``path`` (`drivers.replay.Span` each) and their signals; with
    ``tacho``, also the first tachometer channel where the stream has one."""
    with ReplaySource(path) as src:
        speed = [c for c in src.channels if c.kind == "tacho"][:1] if tacho else []
        names = ["vs"] + [c.name for c in speed]
    with ReplaySource(path, channels=names) as src:
        parts: dict[tuple[int, str], list[np.ndarray]] = {}
        fs = src.channels[0].fs
        for block in src:
            parts.setdefault((len(src.timeline) - 1, block.channel), []).append(block.samples)
        spans = list(src.timeline)

    def joined(i: int, name: str) -> np.ndarray:
        return np.concatenate(parts[(i, name)]).astype(np.float64)

    return spans, [Signal(fs, joined(i, "vs"), *((joined(i, speed[0].name),
                                                  speed[0].pulses_per_rev) if speed else ()))
                   for i in range(len(spans))]


def run_monitor(case: Case, state: Path, operating: dict | None = None,
                order: bool = False) -> ReplayReport:
    """``case`` replayed as ``gearwatch replay --profile baseline`` does; with ``order``, the
    vibration's order channel on too (``[rig.gears]`` from the case's gears)."""
    with ReplaySource(case.path) as src:
        cfg = default_config("baseline", src.channels, None, case.baseline_seconds,
                             str(state))
    rig, channels = cfg.rig, cfg.channels
    if order:
        g = case.gears
        rig = {**rig, "gears": {**rig["gears"], "stages": [list(s) for s in g.train.stages],
                                "shaft": g.shaft,
                                "nominal_rpm": g.rpm * g.train.ratio(g.shaft), **g.tsa}}
        channels = {**channels, "vs": {**channels["vs"], "order": True}}
    table = {"rig": rig, "thresholds": cfg.thresholds, "sources": cfg.sources,
             "channels": channels, "operating": operating or cfg.operating,
             "detector": {**cfg.detector, "false_alarms_per_hour": RATE}}
    return replay([case.path], from_dict(table))


def cases_in_folder(prefix: str, make) -> tuple[Path, list] | None:
    """A new temporary folder and the cases ``make(folder)`` writes into it; None, said on
    stderr, where the SpectraQuest files (outside the repository) are absent."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        return tmp, make(tmp)
    except GearwatchError as exc:
        print(f"left out: {exc}", file=sys.stderr)
        return None


def measure(case: Case, tmp: Path) -> Result:
    """The monitor (plain and binned), the classics and the TSA's on ``case``."""
    started = time.monotonic()
    spans, signals = vibration(case.path)
    result = Result(case, spans)
    for label, op in case.bins.items():
        binned = run_monitor(case, tmp / "state" / f"{case.name}-{label}", op)
        result.methods[label] = Method(label, binned.alarms, first_span(binned),
                                       judging=judging(binned))
    if case.plain:
        classics(case, tmp, result, signals)
    print(f"{case.name}: {time.monotonic() - started:.0f} s", file=sys.stderr)
    return result


def classics(case: Case, tmp: Path, result: Result, signals: list[Signal]) -> None:
    """The plain monitor, and the classics and the TSA's on the span it learned."""
    report = run_monitor(case, tmp / "state" / case.name)
    learned = first_span(report)
    result.methods = {"monitor": Method("monitor", report.alarms, learned), **result.methods}
    # the order channel's own alarms, with the first bins the case has (as a rig would run)
    op = next(iter(case.bins.values()), None)
    both = run_monitor(case, tmp / "state" / f"{case.name}-tsa", op, order=True)
    if any(b.done for b in both.learning["vs.tsa"]):
        result.methods[ORDER] = Method(
            ORDER, [a for a in both.alarms if a.channel == "vs.tsa"],
            first_span(both, "vs.tsa"), judging=judging(both, "vs.tsa"))
    else:
        print(f"{case.name}: the order channel learned no baseline", file=sys.stderr)
    result.methods[FOUND] = found_gear(case, tmp, signals[0])
    parts = [(span.t_start + t, v, span.t_end)
             for span, sig in zip(result.spans, signals, strict=True)
             for t, v in [windows(sig.vs, sig.fs)]]
    t_all = np.concatenate([t for t, _, _ in parts])
    a, b = learned
    for name in CLASSICS:
        learned_windows = (t_all - WINDOW >= a - 1e-9) & (t_all <= b + 1e-9)
        result.methods[name] = thresholded(name, [(t, v[name], end) for t, v, end in parts],
                                           learned_windows, learned)
    if case.angle_from is not None:  # the same vibration, with the tacho its twin has
        _, signals = vibration(case.angle_from, tacho=True)
    for name, method in tsa_indicators(case.gears, result.spans, signals, learned).items():
        result.methods[name] = method


def found_gear(case: Case, tmp: Path, first: Signal) -> Method:
    """The monitor as ``gearwatch replay --profile baseline`` runs by default: the speed
    followed by the spectrum's lines and binned (around the shaft of the gear mesh found in
    the first recording's learned span, or as a ratio to the first seconds' where none is
    found), the bands, and the found gear's TSA where its shaft turns often enough."""
    seconds = min(case.baseline_seconds, MESH_SEARCH_SECONDS)
    mesh = find_mesh(first.vs[: int(seconds * first.fs)], first.fs)
    table = None if mesh is None else found_gears(mesh, case.baseline_seconds)
    print(f"{case.name}: found {mesh}" + ("" if table else ", not watched"), file=sys.stderr)
    with ReplaySource(case.path) as src:
        cfg = default_config("baseline", src.channels, None, case.baseline_seconds, "")
        rpm = None if mesh is None else 60.0 * mesh.shaft_hz
        start = first.vs[: int(seconds * first.fs)]
        followed = mesh is not None or lines_hold(start, first.fs)
        operating = {**cfg.operating,
                     **(found_operating(rpm, "vs", cfg.operating) if followed else {})}
    if table is None:
        report = run_monitor(case, tmp / "state" / f"{case.name}-found", operating)
        return Method(FOUND, report.alarms, first_span(report))
    gears = Gears(GearTrain(tuple(map(tuple, table.pop("stages")))), table.pop("nominal_rpm"),
                  tsa=table)
    report = run_monitor(dataclasses.replace(case, gears=gears),
                         tmp / "state" / f"{case.name}-found", operating, order=True)
    return Method(FOUND, report.alarms, first_span(report))


def thresholded(name: str, parts: list[tuple[np.ndarray, np.ndarray, float]],
                learned_rows: np.ndarray, learned: tuple[float, float]) -> Method:
    """The alarms of one indicator (``parts``: row end times, values and the recording's end,
    per recording) against mean ± K std of its ``learned_rows`` (a mask over every row),
    judged after the ``learned`` span."""
    t_all = np.concatenate([t for t, _, _ in parts])
    value = np.concatenate([v for _, v, _ in parts])
    base = value[learned_rows]
    lo, hi = base.mean() - K * base.std(ddof=1), base.mean() + K * base.std(ddof=1)
    alarms, judged_rows = [], []
    for t, v, end in parts:
        # a row ending with its recording would be scored in the next one
        judged = (t > learned[1]) & (t < end - 1e-6)
        alarms += classic_alarms(name, t[judged], v[judged], lo, hi, end)
        judged_rows.append(int(judged.sum()))
    return Method(name, alarms, learned, (t_all, value, lo, hi),
                  (int(learned_rows.sum()), judged_rows))


def tsa_indicators(gears: Gears, spans: list, signals: list[Signal],
                   learned: tuple[float, float]) -> dict[str, Method]:
    """FM0, FM4 and NA4* of the TSA of ``gears``' shaft (`monitor.dsp.order.OrderTracker`:
    20 revolutions, a row every 10), the angle from the tacho where the signals have one,
    else from the mesh phase of the shaft's stage. NA4* is normalised by the mean residual
    variance of the TSAs wholly inside the ``learned`` span (Decker's NA4*), which a first
    tracker over that span alone gives."""
    a, b = learned

    def tracker(baseline=None) -> OrderTracker:
        sig = signals[0]
        with_tacho = {} if sig.tacho is None else {"tacho_shaft": 0,
                                                    "pulses_per_rev": sig.pulses_per_rev}
        rpm = gears.rpm * gears.train.ratio(gears.shaft)
        return OrderTracker(sig.fs, gears.train, gears.shaft, rpm, average=AVERAGE,
                            revolutions=EVERY, baseline=baseline, **with_tacho)

    def rows(tr: OrderTracker, t0: float = -np.inf, t1: float = np.inf) -> list[OrderBatch]:
        """The rows of each recording, from the samples of stream times t0 to t1 only."""
        out = []
        for span, sig in zip(spans, signals, strict=True):
            t = span.t_start + np.arange(sig.vs.size) / sig.fs
            keep = (t >= t0) & (t <= t1)
            if not keep.any():
                out.append(tr.empty())
                continue
            first = int(np.argmax(keep))
            x = sig.vs[keep]
            tacho = None if sig.tacho is None else sig.tacho[keep]
            got = [tr.push(x, t0=float(t[first]), new_segment=True, tacho=tacho), tr.flush()]
            out.append(OrderBatch(np.concatenate([g.t for g in got]),
                                  np.concatenate([g.values for g in got]), tr.names))
        return out

    inside = [r for r in rows(tracker(), a, b) if len(r.t)]
    if not inside:  # the mesh phase never locked in the learned span: no TSA to judge by
        print("the TSA classics: no TSA in the learned span", file=sys.stderr)
        return {}
    names = inside[0].names
    var = np.concatenate([r.values for r in inside])[
        :, [names.index("residual_var"), names.index("envelope_var")]]
    batches = rows(tracker(tuple(var.mean(axis=0))))
    t_all = np.concatenate([r.t for r in batches])
    # the rows of the TSAs wholly inside the learned span
    learned_rows = (t_all >= inside[0].t[0] - 1e-9) & (t_all <= b + 1e-9)
    out = {}
    for name, column in TSA.items():
        i = names.index(column)
        out[name] = thresholded(name, [(r.t, r.values[:, i], span.t_end)
                                       for r, span in zip(batches, spans, strict=True)],
                                learned_rows, learned)
    return out


@dataclass
class Score:
    detected: bool | None
    delay: float | None
    false_alarms: int
    judged_healthy: float  # s
    alarmed: float  # s of the judged healthy time in alarm
    watched: float  # s of the judged healthy time a binned monitor judged in a learned bin


def score_one(method: Method, span) -> Score:
    """``method``'s alarms on one recording, over its time after the learned span."""
    lab, start = span.labels, max(span.t_start, method.learned[1])
    end = span.t_end
    if start >= end:
        return Score(None, None, 0, 0.0, 0.0, 0.0)
    if lab is not None and lab.condition == "defect":
        onset = span.t_start + lab.onset
        lab = Labels("defect", lab.defect, lab.size, max(0.0, onset - start))
    s = score(str(span.recording.path), start, end, lab, method.alarms)
    healthy_end = start + s.healthy_seconds
    if method.judging is None:
        watched = s.healthy_seconds
    else:  # each operating point holds for the hop after it
        t, judged = method.judging
        inside = (t >= start) & (t < healthy_end)
        watched = min(s.healthy_seconds, HOP * int(judged[inside].sum()))
    return Score(s.detected, s.delay, s.false_alarms, s.healthy_seconds,
                 in_alarm(method.alarms, start, healthy_end), watched)


def cell(s: Score, judged: float) -> str:
    """``"0.6 s"``, ``"missed"``, ``"2 FA · 140/h · 35 %"``: delay, false alarms (count and
    per hour) and the share of the judged healthy time in alarm; ``"(in 3.8 s)"`` where this
    detector judged less healthy time than the row's ``judged`` (s; it learned for longer),
    ``"[judged 40 %]"`` where a binned monitor judged only that share of it in a learned bin."""
    fa = "" if s.judged_healthy == 0 else (
        ("0 FA" if not s.false_alarms else
         f"{s.false_alarms} FA · {s.false_alarms / (s.judged_healthy / 3600):.0f}/h · "
         f"{100 * s.alarmed / s.judged_healthy:.0f} %")
        + (f" (in {s.judged_healthy:.1f} s)" if s.judged_healthy < judged - 0.05 else "")
        + (f" [judged {100 * s.watched / s.judged_healthy:.0f} %]"
           if s.watched < s.judged_healthy - 0.05 else ""))
    if s.detected is None:
        return fa or "(learned)"
    found = f"{s.delay:.1f} s" if s.detected else "missed"
    return found if not fa or fa == "0 FA" else f"{found}; {fa}"


def describe(span) -> str:
    lab = span.labels
    what = "healthy" if lab.condition == "healthy" else (
        f"{lab.defect}" + (f" {lab.size * 1e3:g} mm" if lab.size else "")
        + (f" from {lab.onset:g} s" if lab.onset else ""))
    return f"{Path(span.recording.path).name} | {what}"


def table(results: list[Result]) -> list[str]:
    """One row per recording of ``results``, one column per detector ("·": not run), and the
    TSA rows each recording's judged time holds."""
    names = ordered({n for r in results for n in r.methods})
    lines = ["| recording | shows | judged healthy | TSA rows judged | " + " | ".join(names)
             + " |", "|---" * (4 + len(names)) + "|"]
    for r in results:
        rows = r.methods[next(iter(TSA))].rows[1]
        for span, n_rows in zip(r.spans, rows, strict=True):
            scores = {n: score_one(m, span) for n, m in r.methods.items()}
            judged = max(s.judged_healthy for s in scores.values())
            lines.append(f"| {describe(span)} | {judged:.1f} s | {n_rows} | "
                         + " | ".join(cell(scores[n], judged) if n in scores else "·"
                                      for n in names)
                         + " |")
    return lines


def ordered(names) -> list[str]:
    """The monitor's columns first, then the classics, then the TSA's."""
    indicators = [*CLASSICS, *TSA]
    return sorted(names, key=lambda n: (n in indicators, indicators.index(n)
                                        if n in indicators else n))


def totals(results: list[Result]) -> dict[str, list[Score]]:
    out: dict[str, list[Score]] = {}
    for r in results:
        for name, m in r.methods.items():
            out.setdefault(name, []).extend(score_one(m, span) for span in r.spans)
    return {n: out[n] for n in ordered(out)}


def summary(results: list[Result], title: str) -> list[str]:
    lines = [f"| {title} | recordings | defects detected | median delay | false alarms | "
             "judged healthy | false alarms per hour | healthy time in alarm | "
             "healthy time judged in a learned bin |", "|---" * 9 + "|"]
    for name, scores in totals(results).items():
        defects = [s for s in scores if s.detected is not None]
        delays = [s.delay for s in defects if s.detected]
        false = sum(s.false_alarms for s in scores)
        seconds = sum(s.judged_healthy for s in scores)
        lines.append(f"| {name} | {len(scores)} | {sum(s.detected for s in defects)} of "
                     f"{len(defects)} | "
                     f"{f'{np.median(delays):.1f} s' if delays else '–'} | {false} | "
                     f"{seconds / 60:.1f} min | {false / (seconds / 3600):.0f} | "
                     f"{100 * sum(s.alarmed for s in scores) / seconds:.0f} % | "
                     f"{100 * sum(s.watched for s in scores) / seconds:.0f} % |")
    return lines


def plot(result: Result) -> Path:
    """The classics against stream time with their limits, and every detector's alarms."""
    indicators = [*CLASSICS, *TSA]
    fig, axes = plt.subplots(len(indicators) + 1, 1, figsize=(8.0, 12.0), sharex=True,
                             gridspec_kw={"height_ratios": [2] * len(indicators) + [1.6]})
    learned = result.methods["monitor"].learned
    detectors = ordered(result.methods)
    for ax, name in zip(axes, indicators, strict=False):
        t, value, lo, hi = result.methods[name].series
        for span in result.spans:  # each recording on its own: no line across a restart
            own = (t >= span.t_start) & (t < span.t_end)
            ax.plot(t[own], value[own], lw=0.7, color="tab:blue",
                    marker="." if name in TSA else None, ms=3)
        ax.axhline(lo, color="tab:red", ls="--", lw=0.8)
        ax.axhline(hi, color="tab:red", ls="--", lw=0.8, label=f"mean ± {K:.2f} std")
        ax.set_ylabel(name)
    axes[0].legend(loc="upper right", fontsize=8)
    for i, name in enumerate(detectors):
        rising = [a.t for a in result.methods[name].alarms
                  if a.level in ("alert", "danger") and a.previous == "normal"]
        axes[-1].plot(rising, [i] * len(rising), "|", ms=10, mew=1.5)
    axes[-1].set_yticks(range(len(detectors)), detectors, fontsize=7)
    axes[-1].set_ylim(-0.7, len(detectors) - 0.3)
    axes[-1].set_xlabel("stream time, s")
    for ax in axes:
        ax.axvspan(*learned, color="0.85", zorder=0)
        for span in result.spans:
            ax.axvline(span.t_start, color="0.5", lw=0.6, ls=":")
            if span.labels is not None and span.labels.condition == "defect":
                ax.axvline(span.t_start + span.labels.onset, color="tab:red", lw=1.0)
    axes[0].set_title(f"{result.case.title}\n(grey: learned span; red line: defect onset; "
                      "dotted: next recording)", fontsize=9)
    fig.tight_layout()
    path = OUT / f"classics_{result.case.name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------- the cases

def operating_stream(folder: Path) -> Path:
    """The recordings of operating.toml, speed_ramp.npz first (it starts at nominal)."""
    table = tomllib.loads((DATA / "operating.toml").read_text(encoding="utf-8"))
    order = ["speed_ramp.npz", "speed_075.npz", "load_120.npz", "load_080.npz",
             "changes_then_tip_1mm.npz"]
    by_file = {r["file"]: r for r in table["recordings"]}
    lines = []
    for ch in table["channels"]:
        lines.append("[[channels]]")
        lines += [f"{k} = {v!r}".replace("'", '"') for k, v in ch.items()]
    for name in order:
        labels = ", ".join(f"{k} = {v!r}".replace("'", '"')
                           for k, v in by_file[name]["labels"].items())
        lines += ["[[recordings]]", f'file = "{(DATA / name).as_posix()}"',
                  f"labels = {{ {labels} }}"]
    path = folder / "operating-from-nominal.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


SPEED = [gs.Change(12.0, 0.7, ramp=6.0), gs.Change(24.0, 1.0, ramp=6.0)]
# a brake's torque takes a moment to change: steps of 0.2 s
LOAD = [gs.Change(34.0, 1.2, ramp=0.2), gs.Change(40.0, 0.8, ramp=0.2),
        gs.Change(46.0, 1.0, ramp=0.2)]
ONSET = 52.0  # s, 6 s after the last load step, at the nominal point


def generator_cases(folder: Path) -> list[tuple[str, str, Path, bool]]:
    """``(name, title, recording, with a tacho)`` of the generator's cases: the runs through
    the changes with and without a tachometer channel, then the band shift."""
    p = gs.GearboxParams()
    fault = {"condition": "defect", "defect": "tip", "onset": ONSET}
    runs = {
        "changes": ("healthy through the changes", [], {"condition": "healthy"}),
        "changes_then_impacts": ("changes, then a tooth's impacts (severity 1) from 52 s",
                                 [gs.ToothFault(ONSET, 1.0)], fault),
        "changes_then_impacts_x2": ("changes, then a tooth's impacts (severity 2) from 52 s",
                                    [gs.ToothFault(ONSET, 2.0)], fault),
        "changes_then_stiffness": ("changes, then a tooth losing 30 % of its mesh from 52 s",
                                   [gs.ToothFault(ONSET, 0.3, kind="stiffness")],
                                   {**fault, "defect": "crack"}),
    }
    out = []
    for name, (what, faults, labels) in runs.items():
        for tacho in (None, 1):
            sig = gs.generate(p, 60.0, speed=SPEED, load=LOAD, faults=faults, tacho_ppr=tacho,
                              seed=21)
            file = f"{name}_tacho.npz" if tacho else f"{name}.npz"
            out.append((Path(file).stem, f"generator: {what}",
                        gs.write_recording(sig, folder / file, labels), bool(tacho)))
    healthy = gs.generate(p, 40.0, tacho_ppr=1, seed=22)
    shifted = dataclasses.replace(healthy, vs=gs.lift_band(healthy.vs, p.fs, band=1,
                                                           ratio=1.15, onset=20.0))
    for tacho in (False, True):
        file = "shift_d1_tacho.npz" if tacho else "shift_d1.npz"
        sig = shifted if tacho else dataclasses.replace(shifted, tacho=None, tacho_ppr=None)
        out.append((Path(file).stem, "generator: nominal point, d1 Peak median +15 % from 20 s",
                    gs.write_recording(sig, folder / file, {"condition": "defect",
                                                            "defect": "tip", "onset": 20.0}),
                    tacho))
    return out


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="gearwatch-classics-"))
    mesh = {"monitor, mesh bins": {"speed": "mesh", "teeth": TEETH,
                                   "nominal_rpm": NOMINAL_RPM}}
    # the teeth too, as a user who knows the gear gives them: the load from the mesh line
    tacho = {"monitor, tacho bins": {"speed": "tacho", "speed_channel": "tacho",
                                     "teeth": TEETH, "nominal_rpm": NOMINAL_RPM}}
    # the gear data each case knows: the paper rig's 30/30 pair at 1487 rpm; SpectraQuest's
    # 32/80 and 48/64 stages, the input shaft at about 1776 rpm (as the data's README infers
    # them from the spectra); the generator's own gearbox
    rig = Gears(GearTrain(((TEETH, TEETH),)), NOMINAL_RPM)
    spectraquest = Gears(GearTrain(((32, 80), (48, 64))), 1776.0)
    params = gs.GearboxParams()
    generator = Gears(GearTrain(params.stages), params.nominal_rpm)
    cases = []
    try:
        (healthy, *_), _ = vibration(DATA / "spectraquest.toml")
    except GearwatchError as exc:  # the SpectraQuest files live outside the repository
        print(f"case (a) left out: {exc}", file=sys.stderr)
    else:
        cases.append(("measured", Case("spectraquest", "SpectraQuest gearbox, 90 % load "
                                       "(measured), first half of the healthy file learned",
                                       DATA / "spectraquest.toml",
                                       (healthy.t_end - healthy.t_start) / 2, spectraquest)))
    cases.append(("offline model", Case("model_nominal", "offline model, nominal point "
                                        "(replay_data/manifest.toml)",
                                        DATA / "manifest.toml", 4.0, rig, bins=mesh)))
    cases.append(("offline model", Case("model_operating", "offline model, other operating "
                                        "points (replay_data/operating.toml, speed_ramp first)",
                                        operating_stream(tmp), 4.0, rig,
                                        bins={**mesh, **tacho})))
    runs = generator_cases(tmp)
    with_a_tacho = {name: path for name, _, path, with_tacho in runs if with_tacho}
    for name, title, path, with_tacho in runs:
        # with a tacho the plain monitor and the classics see the same vibration as without,
        # and the TSA takes its angle from that tacho; the healthy run is the faulty ones'
        # until the onset
        cases.append(("generator", Case(name, title, path, 8.0, generator,
                                        angle_from=with_a_tacho.get(f"{name}_tacho"),
                                        bins=tacho if with_tacho else mesh,
                                        plain=not with_tacho,
                                        figure=name not in ("changes",
                                                            "changes_then_impacts_x2"))))
    results = []
    for group, case in cases:
        r = measure(case, tmp)
        if not case.plain:  # the same run with a tacho: a column of its twin's rows
            twin = next(t for _, t in results if t.case.name == case.name.removesuffix("_tacho"))
            twin.methods.update(r.methods)
        else:
            results.append((group, r))
    print(f"\nk = {K:.2f}: the classics' limits are mean ± {K:.2f} std of the learned span")
    for _, r in results:
        a, b = r.methods["monitor"].learned
        print(f"{r.case.name}: learned {a:.1f}–{b:.1f} s, "
              f"{r.methods[CLASSICS[0]].rows[0]} windows, "
              f"{r.methods[next(iter(TSA))].rows[0]} TSA rows")
    for group in dict.fromkeys(g for g, _ in results):
        mine = [r for g, r in results if g == group]
        print(f"\n{group}\n")
        print("\n".join(table(mine)))
        print()
        print("\n".join(summary(mine, group)))
        for r in mine:
            if r.case.figure:
                print(f"\n![{r.case.title}]({plot(r).relative_to(ROOT / 'docs').as_posix()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
