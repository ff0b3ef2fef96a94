"""Replay validation: the monitor's own pipeline over recordings, scored against their labels.

`replay` runs every recording through a `monitor.runtime.rig.RigMonitor` as fast as possible, one
block after the other (deterministic: the same files give the same alarm timeline), and
scores the alarms against the labels of the recordings' sidecars or manifest
(`drivers.manifest`): a defect recording is *detected* when an alert or danger alarm rises at
or after its onset; its *detection delay* is the time from the onset to the end of the window
that raised the first such alarm; every alarm rising while the gear is healthy is a *false
alarm*, counted per hour of healthy stream time *judged* (windows the limits of a learned or
model baseline judged; not the time spent learning, in transients or waiting for a learn
command). Sensor faults are reported, not scored.

Recordings follow each other in one stream (stream time runs on from one to the next), as if
the rig had run through them in turn, so a baseline learned at the start of the first
(healthy) recording serves for the rest. A baseline is learned within one recording: where a
recording ends before a bin's learning time is up, what it took is dropped and reported
(`Learned`). A baseline learned over a stretch labelled as a defect is warned about: the
defect is then the healthy reference.

With a `monitor.runtime.featurelog.FeatureLog`, the replay also keeps every window's features and
the limits in force, for the plots of ``gearwatch replay --report``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from drivers import ChannelSpec
from drivers.manifest import README, Labels
from drivers.replay import ReplaySource, Span
from monitor.detection.baseline import Baseline
from monitor.detection.operating import MESH_LEVEL
from monitor.detection.profile import Profile
from monitor.errors import ConfigError
from monitor.events import Alarm, Level, OperatingPoint
from monitor.outputs import Outputs

from .channel import ChannelMonitor
from .config import ORDER_SUFFIX, Config, from_dict
from .rig import RigMonitor

if TYPE_CHECKING:
    from .featurelog import FeatureLog

log = logging.getLogger(__name__)


@dataclass
class RecordingScore:
    """How the monitor did on one recording.

    Attributes
    ----------
    file : str
    t_start, t_end : float
        Where the recording lies in the replay's stream time, s.
    labels : Labels or None
    alarms : int
        Alert and danger alarms rising inside the recording.
    detected : bool or None
        None where the recording shows no defect or has no labels.
    delay : float or None
        From the onset to the first rising alarm, s.
    false_alarms : int
        Rising alarms before the onset (all of them in a healthy recording).
    healthy_seconds : float
        Stream time of the recording with a healthy gear, s.
    judged_seconds : float
        Of ``healthy_seconds``, the stream time some channel's limits judged, s (a hop for
        each window).
    operating : str
        The speed and load it ran at steadily (``"1115 rpm, 4.8–5.2 N·m"``; 5th to 95th
        percentile), ``""`` where unknown.
    sensors : dict
        Per acquisition channel, with its order channel's alarms: ``alarms``, ``detected``,
        ``delay`` and ``false_alarms`` as above (which sensor position found the defect).
    """

    file: str
    t_start: float
    t_end: float
    labels: Labels | None
    alarms: int = 0
    detected: bool | None = None
    delay: float | None = None
    false_alarms: int = 0
    healthy_seconds: float = 0.0
    judged_seconds: float = 0.0
    operating: str = ""
    sensors: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["labels"] = None if self.labels is None else dataclasses.asdict(self.labels)
        return d


@dataclass(frozen=True)
class Learned:
    """Where a replay learned a channel's baseline of one bin, or began one the recording
    ended too soon for.

    Attributes
    ----------
    bin : str
        The operating bin's label (``"any"``: a rig not binned).
    file : str
        The recording it was learned in.
    t_start, t_end : float
        Stream time of the first window's start and the last window's end, s.
    seconds : float
        Stream time its windows cover, s (``t_end - t_start`` where they follow on).
    offset : float
        Stream time of the recording's start, s.
    done : bool
        False: the recording ended first, and the windows taken were dropped.
    """

    bin: str
    file: str
    t_start: float
    t_end: float
    seconds: float
    offset: float
    done: bool = True

    @property
    def where(self) -> str:
        """``"0.1–4.1 s of healthy.npz"``, in the recording's own time; ``"4.0 s within
        0.1–9.3 s of …"`` where the windows do not follow on."""
        a, b = max(self.t_start - self.offset, 0.0), self.t_end - self.offset
        part = f"{self.seconds:.1f} s within " if self.seconds < b - a - 0.05 else ""
        return f"{part}{a:.1f}–{b:.1f} s of {Path(self.file).name}"

    def text(self, channel: str) -> str:
        """``"vs: baseline of 1487 rpm learned over 0.9–4.9 s of healthy.npz"``, or what an
        unfinished one took before its recording ended."""
        of = "" if self.bin == "any" else f" of {self.bin}"  # "any": a rig not binned
        if self.done:
            return f"{channel}: baseline{of} learned over {self.where}"
        return (f"{channel}: no baseline{of} learned: {Path(self.file).name} ended after "
                f"{self.seconds:.1f} s of steady, healthy windows (over {self.where})")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class ReplayReport:
    """All alarms of a replay and the scores per recording.

    Attributes
    ----------
    alarms : list of Alarm
    recordings : list of RecordingScore
    operating : list of OperatingPoint
    learning : dict
        Channel -> the baselines it learned and began to learn (`Learned`), in stream order;
        every monitored channel has an entry.
    judged : dict
        Channel -> the stream time its limits judged, s (a hop for each window).
    loaded : dict
        Channel -> ``(bin label, file)`` of each baseline it had before the replay began
        (a state folder of an earlier run).
    warnings : list of str
        What makes the scores doubtful (a baseline learned over a defect).
    """

    alarms: list[Alarm] = field(default_factory=list)
    recordings: list[RecordingScore] = field(default_factory=list)
    operating: list[OperatingPoint] = field(default_factory=list)
    learning: dict[str, list[Learned]] = field(default_factory=dict)
    judged: dict[str, float] = field(default_factory=dict)
    loaded: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def summary(self) -> dict[str, Any]:
        defects = [r for r in self.recordings if r.detected is not None]
        delays = [r.delay for r in defects if r.delay is not None]
        healthy_h = sum(r.healthy_seconds for r in self.recordings) / 3600.0
        judged_h = sum(r.judged_seconds for r in self.recordings) / 3600.0
        false = sum(r.false_alarms for r in self.recordings)
        return {
            "recordings": len(self.recordings),
            "defect_recordings": len(defects),
            "detection_rate": (sum(r.detected for r in defects) / len(defects)
                               if defects else None),
            "false_alarms": false,
            "healthy_hours": healthy_h,
            "judged_hours": judged_h,
            "false_alarms_per_hour": false / judged_h if judged_h > 0 else None,
            "median_delay": statistics.median(delays) if delays else None,
            "sensor_faults": sum(a.level == "sensor_fault" for a in self.alarms),
        }

    def to_dict(self) -> dict[str, Any]:
        return {"alarms": [a.to_dict() for a in self.alarms],
                "recordings": [r.to_dict() for r in self.recordings],
                "operating": [p.to_dict() for p in self.operating],
                "learning": {ch: [x.to_dict() for x in spans]
                             for ch, spans in self.learning.items()},
                "judged": self.judged,
                "loaded": {ch: [{"bin": label, "file": f} for label, f in bins]
                           for ch, bins in self.loaded.items()},
                "warnings": self.warnings,
                "summary": self.summary}


def describe(r: RecordingScore, result: bool = True) -> str:
    """``"tip 1 mm from 4 s, 1487 rpm: detected after 0.35 s"``: labels, operating point and,
    with ``result``, what the monitor made of it."""
    lab = r.labels
    what = "unlabelled" if lab is None else (
        lab.condition if lab.condition == "healthy" else
        f"{lab.defect or 'defect'}{f' {lab.size * 1e3:g} mm' if lab.size else ''}"
        f"{f' from {lab.onset:g} s' if lab.onset else ''}")
    text = ", ".join(x for x in (what, r.operating) if x)
    if result and r.detected is not None:
        text += f": detected after {r.delay:.2f} s" if r.detected else ": MISSED"
    return text


def _span(values: list[float], units: str) -> str:
    """``"1115 rpm"``, ``"1100–1487 rpm"`` (5th to 95th percentile) or ``"mesh level 0.166"``;
    ``""`` without values."""
    if not values:
        return ""
    lo, hi = (float(v) for v in np.percentile(values, [5, 95]))
    span = f"{lo:.4g}" if f"{lo:.3g}" == f"{hi:.3g}" else f"{lo:.4g}–{hi:.4g}"
    return f"{MESH_LEVEL} {span}" if units == MESH_LEVEL else f"{span} {units}"


def operating_text(points: Sequence[OperatingPoint], t_start: float, t_end: float) -> str:
    """The speed and load the rig ran at steadily from ``t_start`` to ``t_end`` (stream s)."""
    points = [p for p in points if t_start <= p.t < t_end and p.steady]
    speed = _span([p.speed_rpm for p in points if p.speed_rpm is not None], "rpm")
    load = _span([p.load for p in points if p.load is not None],
                 next((p.load_units for p in points if p.load is not None), ""))
    return ", ".join(x for x in (speed, load) if x)


def _rising(alarm: Alarm) -> bool:
    level, previous = Level.parse(alarm.level), Level.parse(alarm.previous)
    return level in (Level.ALERT, Level.DANGER) and previous < level


def _union(spans: np.ndarray, lo: float, hi: float) -> float:
    """Length of the union of the ``(start, end)`` rows of ``spans`` inside ``[lo, hi)``."""
    if not len(spans) or hi <= lo:
        return 0.0
    a, b = np.clip(spans[:, 0], lo, hi), np.clip(spans[:, 1], lo, hi)
    order = np.argsort(a, kind="stable")
    a, b = a[order], b[order]
    reached = np.concatenate([[lo], np.maximum.accumulate(b)[:-1]])
    return float(np.maximum(0.0, b - np.maximum(a, reached)).sum())


def score(file: str, t_start: float, t_end: float, labels: Labels | None,
          alarms: Sequence[Alarm], judged: np.ndarray | None = None) -> RecordingScore:
    """Score the alarms that fall in ``[t_start, t_end)`` against a recording's labels;
    ``judged``: the ``(start, end)`` stretches of stream time judged by limits, s, shape
    (n, 2) (none when not given)."""
    inside = [a for a in alarms if t_start <= a.t < t_end and _rising(a)]
    s = RecordingScore(file, t_start, t_end, labels, alarms=len(inside))
    if labels is None:
        return s
    healthy_end = t_end if labels.condition == "healthy" else min(
        t_start + (labels.onset or 0.0), t_end)
    s.healthy_seconds = max(0.0, healthy_end - t_start)
    s.judged_seconds = _union(np.empty((0, 2)) if judged is None else np.asarray(judged),
                              t_start, healthy_end)
    if labels.condition == "healthy":
        s.false_alarms = len(inside)
        return s
    onset = t_start + (labels.onset or 0.0)
    s.false_alarms = sum(a.t < onset for a in inside)
    after = [a.t for a in inside if a.t >= onset]
    s.detected = bool(after)
    s.delay = min(after) - onset if after else None
    return s


def default_levels(fs: float) -> int:
    """Levels whose deepest detail band starts near 80 Hz, as the paper's VS (10 kHz, 6) and
    AE (100 kHz, 9) channels do."""
    return max(1, int(math.log2(fs / 156.25)))


def default_config(profile_name: str, specs: Sequence[ChannelSpec], profile: Profile | None,
                   baseline_seconds: float | None, state_dir: str) -> Config:
    """A configuration for replaying a recording of channels ``specs``.

    The channels monitored are those the profile knows, with its settings; with the model-free
    ``"baseline"`` profile (``profile`` None) every vibration and AE channel, with
    `default_levels` and band signals reconstructed (scaled coefficients above 200 kHz). With
    a profile that knows the rig's operation, a tachometer gives the speed and a load channel
    the load when the recording has them (binned around its nominal speed and load; without
    such a profile, a configuration file gives them in ``[operating]``).
    Thresholds are learned over ``baseline_seconds`` when given, else the profile's absolute
    (model) levels.

    Raises
    ------
    ConfigError
        No channel of the recording can be monitored.
    """
    thresholds = {"profile": profile_name,
                  "mode": "learned" if baseline_seconds or profile is None else "model"}
    if baseline_seconds:
        thresholds["baseline_seconds"] = baseline_seconds
    if profile is None:
        channels = {s.name: {"source": "replay", "levels": default_levels(s.fs),
                             "band_signal": "reconstructed" if s.fs <= 200e3 else "coefficients"}
                    for s in specs if s.kind in ("vs", "ae")}
    else:
        channels = {s.name: {"source": "replay", "levels": profile.channel(s.name).levels,
                             "wavelet": profile.wavelet, "band_signal": profile.band_signal,
                             "window": profile.window, "hop": profile.hop}
                    for s in specs if s.name in profile.channels}
    if not channels:
        own = ", ".join(f"{s.name} ({s.kind})" for s in specs)
        if profile is not None:
            known = f"the profile monitors {', '.join(profile.channels)}"
            fix = f"--channel {next(iter(profile.channels))}"
        else:
            known, fix = "the 'baseline' profile monitors vs and ae kinds", "--channel NAME:vs"
        raise ConfigError(f"none of the recording's channels, {own}, can be monitored: {known};"
                          f" say what they are with {fix} (NAME[:KIND[:UNITS]], one per "
                          f"channel in order) or in a sidecar: see {README}")
    operating = {}
    tacho = next((s for s in specs if s.kind == "tacho"), None)
    load = next((s for s in specs if s.kind == "load"), None)
    if profile is not None and profile.operation is not None:
        if tacho is not None:
            operating["speed_channel"] = tacho.name
        if load is not None:
            operating["load_channel"] = load.name
            operating["load_units"] = load.units
    table = {
        "rig": {"name": "replay", "state_dir": state_dir},
        "thresholds": thresholds,
        "sources": {"replay": {"driver": "replay"}},
        "channels": channels,
        "operating": operating,
    }
    return from_dict(table)


def replay(paths: Sequence[str | Path], config: Config, outputs: Outputs | None = None,
           block_size: int = 16384,
           progress: Callable[[str, float], None] | None = None,
           features: FeatureLog | None = None,
           source: dict[str, Any] | None = None) -> ReplayReport:
    """Replay recordings through the monitor configured by ``config`` and score them.

    Parameters
    ----------
    paths : sequence of path
        Recordings (with sidecars) or manifests, replayed one after the other.
    config : Config
        Channels, thresholds, detector and outputs; its sources are not used.
    outputs : Outputs, optional
        Replaces ``config``'s outputs.
    block_size : int
        Samples per block.
    progress : callable, optional
        ``progress(file, stream_time)`` after every block.
    features : FeatureLog, optional
        Filled with every window's features and the limits in force (nothing is kept
        without it).
    source : dict, optional
        More options of each `drivers.replay.ReplaySource` (``fs``, ``channel_map``).
    """
    rig = RigMonitor(config, outputs)
    scorer = _Scorer(rig, ReplayReport())
    report = scorer.report
    offset = 0.0
    rig.outputs.open()
    try:
        rig.prepare()  # compiled before the first block, and announced when the cache is cold
        for path in paths:
            with ReplaySource(path, block_size=block_size, **(source or {})) as src:
                offset = scorer.run(src, offset, None if progress is None else
                                    (lambda t, name=str(path): progress(name, t)), features)
        report.warnings = _learned_over_defects(report)
        if features is not None:
            features.finish(rig, report.operating)
        for w in report.warnings:
            log.warning("%s", w)
    finally:
        rig.close()
    return report


def _learned_over_defects(report: ReplayReport) -> list[str]:
    """A line for each baseline learned over a stretch labelled as a defect."""
    out = []
    for channel, spans in report.learning.items():
        for x in spans:
            r = next(r for r in report.recordings if r.t_start == x.offset and r.file == x.file)
            lab = r.labels
            if not x.done or lab is None or lab.condition != "defect":
                continue
            if x.t_end > r.t_start + lab.onset:
                of = "" if x.bin == "any" else f" of {x.bin}"  # "any": not binned
                short = any(not y.done and y.bin == x.bin and y.t_end <= x.t_start
                            for y in spans)
                fix = ("the healthy recording before it ended before the learning time was up:"
                       " give a shorter learning time, or a longer healthy recording first"
                       if short else "put a healthy recording first")
                out.append(f"{channel}: the baseline{of} was learned over {x.where}, "
                           f"labelled a defect from {lab.onset:g} s: that defect is its healthy "
                           f"reference, so it raises no alarm; {fix}")
    return out


class _Scorer:
    """Runs a replay's sources through ``rig`` and fills ``report`` recording by recording."""

    def __init__(self, rig: RigMonitor, report: ReplayReport):
        self.rig, self.report = rig, report
        # the baselines already in the report, or loaded before the replay, by what they
        # were learned over: a baseline that gains its bin's lines later is the same one
        self.known: set[tuple] = set()

    def run(self, src: ReplaySource, offset: float, progress: Callable[[float], None] | None,
            features: FeatureLog | None) -> float:
        """Every block of ``src``, its stream time shifted by ``offset``, through the rig,
        each recording scored as it ends; return the stream time it ends at."""
        rig, report = self.rig, self.report
        specs = {s.name: s for s in src.channels}
        end, scored = offset, 0
        for block in src:
            while scored < len(src.timeline) - 1:  # the block begins the next recording
                self.ended(src.timeline[scored], offset, end)
                scored += 1
            feeds = block.channel in rig.operating_channels
            if block.channel not in rig.config.channels and not feeds:
                continue
            block = dataclasses.replace(block, t0=block.t0 + offset)
            end = max(end, block.t_end)
            if feeds:
                report.operating.extend(rig.handle_operating(block, specs[block.channel]))
                continue
            rig.channel(specs[block.channel])
            for mon in rig.monitors.values():  # with the order channel it brings
                self.watch(mon)
            result = rig.handle(block, specs[block.channel])
            for name, r in ((block.channel, result), (block.channel + ORDER_SUFFIX,
                                                      result.order)):
                if r is None:
                    continue
                if features is not None:
                    features.add(name, r.batch)
                report.alarms.extend(r.alarms)
            report.operating.extend(result.points)
            if progress is not None:
                progress(block.t_end)
        for span in src.timeline[scored:]:
            self.ended(span, offset, end)
        return end

    def watch(self, mon: ChannelMonitor) -> None:
        """Keep the windows ``mon`` judges, from its first block on."""
        if mon.judged is None:
            mon.judged = []
            self.known.update(_learning(b) for b in mon.baselines.baselines.values())
            file = self.rig.config.thresholds["baseline_file"] or str(mon.baseline_path)
            self.report.loaded[mon.name] = [(b.label, file)
                                            for b in mon.baselines.baselines.values()]
            self.report.learning.setdefault(mon.name, [])
            self.report.judged.setdefault(mon.name, 0.0)

    def ended(self, span: Span, offset: float, end: float) -> None:
        """Judge what the channels hold back of the recording of ``span``, drop the learning
        it left unfinished, and score it."""
        report = self.report
        report.alarms.extend(self.rig.flush())
        t0 = offset + span.t_start
        t1 = offset + span.t_end if span.t_end is not None else end
        file = str(span.recording.path)
        judged = []
        for name, mon in self.rig.monitors.items():
            learned = report.learning[name]
            for b in mon.baselines.baselines.values():
                if _learning(b) not in self.known:
                    self.known.add(_learning(b))
                    learned.append(Learned(b.label, file, b.t_start - b.window, b.t_end,
                                           b.seconds, t0))
            for ln in mon.drop_learning():
                a, b = ln.span
                learned.append(Learned(ln.label, file, a, b, ln.covered, t0, done=False))
            learned.sort(key=lambda x: x.t_start)
            ends = np.unique(np.asarray(mon.judged, dtype=np.float64))
            mon.judged.clear()
            hop = mon.settings["hop"]
            report.judged[name] += hop * len(ends)
            judged.append(np.column_stack([ends - hop, ends]))
        s = score(file, t0, t1, span.labels, report.alarms,
                  np.concatenate(judged) if judged else None)
        s.operating = operating_text(report.operating, t0, t1)
        for sensor in dict.fromkeys(n.removesuffix(ORDER_SUFFIX) for n in self.rig.monitors):
            own = [a for a in report.alarms if a.channel.removesuffix(ORDER_SUFFIX) == sensor]
            x = score(file, t0, t1, span.labels, own)
            s.sensors[sensor] = {"alarms": x.alarms, "detected": x.detected, "delay": x.delay,
                                 "false_alarms": x.false_alarms}
        report.recordings.append(s)


__all__ = ["Learned", "RecordingScore", "ReplayReport", "default_config", "describe", "replay",
           "score"]


def _learning(b: Baseline) -> tuple:
    """What tells one learning of a bin from another: its bin and windows."""
    return b.channel, b.key, b.t_start, b.t_end, b.n_windows
