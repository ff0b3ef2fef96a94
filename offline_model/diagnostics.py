"""The paper's diagnostic algorithm (§5): from a rig description to a thresholds profile.

For each defect case the gear is simulated with the same seed as the healthy gear (so the
cases differ by the defect alone, not by their noise), and each acquisition channel is cut
into octave bands and windowed features by `monitor.dsp.pipeline.ChannelPipeline`, the code the
monitor runs online, in the same band-signal mode.

Aggregate
    One run gives one X1/X2/X3 value per window (``window`` s, every ``hop`` s); the level of
    a band feature in that run is the **median over its windows**, which ignores the odd
    window that catches one impact more or less. The undecomposed ("raw") signal is taken
    the same way, for the paper's comparison of bands with the raw signal.

Ratios and ranking
    ``ratio = level(case) / level(healthy)``. A band feature's sensitivity score is the mean
    natural log of its ratios over the defect cases; the ranking lists the band features the
    acquisition resolves by that score, highest first.

Resolved bands
    A band whose healthy RMS is more than ``dynamic_range_db`` below the RMS of the whole
    signal holds nothing a real digitiser shows (the paper's scope has 10 bits, 6.02 dB each:
    ``dynamic_range_db`` = 60, shared by every band); its ratios may be large in the model (a
    defect lifting a band of pure sensor noise) but it is neither ranked nor monitored.

Uncertainty
    With ``uncertainty`` samples, rigs are drawn from the rig file's ``[uncertainty]``
    ranges (a Latin hypercube, log-uniform) and every case runs on each at the nominal
    point; the `Envelope` holds each ratio's smallest and largest value over them and the
    nominal rig. The alert levels below rest on the **lower envelope** (`lower_ratios`), and
    `detectable` says which defects reach them whatever the unknowns; the grid's points,
    sampled at their nominal values only, are lowered by as much as the nominal point's
    envelope lies below its ratio.

Thresholds (ratios to a learned baseline; absolute = healthy level × ratio)
    ``floor = max(noise_margin, healthy extreme)``: no threshold lies where the healthy gear
    itself goes. The healthy extreme is the level a healthy window reaches about once an hour
    (`healthy_extreme`): the healthy run's windows reduced as a learned baseline reduces them
    (`monitor.detection.baseline`: log median, spread, upper tail) and extrapolated to one
    window of an hour's by the monitor's own window limit
    (`monitor.detection.limits.window_limit`, widened for the run's few windows). It
    estimates the tail of a long run, not the largest of a short run's windows, so a band
    whose Peak scatters widely with a heavy tail (the paper rig's VS d5) gets a floor no
    defect reaches and is not monitored.
    A band feature of a resolved band is monitored when at least one defect lifts it above
    the floor (at the rig file's values). With ``l_min``,
    ``l_max`` the smallest and largest log-ratio of the defects above the floor, and
    ``l_low`` the smallest of their `lower_ratios` in log,

    - alert  = ``max(floor, exp(l_low / 2))``: halfway (in log) from healthy to the mildest
      defect the band sees on the least favourable plausible rig, so that defect is caught,
      not merely touched (the floor where a plausible rig would not show it at all);
    - danger = ``max(alert, exp((l_min + l_max) / 2))``: halfway from the mildest to the
      most severe defect (the defect itself when it is the only one), as the model predicts
      them: a grade of severity.

    `detectable` lists, per case, the monitored band features whose alert its lower ratio
    reaches. A channel whose kind the model does not predict (`PREDICTED`: AE) is armed on
    every feature of every resolved band at the noise margin, danger at `LEARNED_DANGER`
    (`learned_thresholds`): with a learned baseline, its scatter decides.

Signatures
    Each defect case's vector of log-ratios (at the nominal values) over the monitored band
    features; the monitor names the nearest one when it alarms, with a confidence, or
    ``unknown`` (`monitor.detection.channel_profile.ChannelProfile.classify`, the model's error per
    log ratio `SIGNATURE_ERROR`). A channel the model does not predict has none.

Operating grid
    When the rig file names one (``[operation] grid_speed_rpm``, ``grid_load_torque_Nm``),
    the healthy gear and every case are also simulated at each (speed, load) of the grid, on
    the rig's speed-controlled drive (a rig that changes speed runs one), with the same
    settings and seed; each point gets its own ratios and thresholds by the rules above,
    from its own healthy run. The nominal tables stay those of the rig as its file runs it.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from scipy.stats import qmc

from monitor import __version__
from monitor.detection.baseline import BaselineLearner
from monitor.detection.channel_profile import (
    SIGNATURE_ERROR,
    ChannelProfile,
    OperatingGrid,
    OperatingPoint,
    RatioEnvelope,
    Sensitivity,
    Signature,
    Threshold,
)
from monitor.detection.limits import window_limit
from monitor.detection.profile import Operation, Profile, Provenance
from monitor.dsp.bands import Band, band_names, band_table
from monitor.dsp.features import BandFeatures, FeatureBatch
from monitor.dsp.pipeline import ChannelPipeline
from monitor.errors import ConfigError
from monitor.events import FEATURES

from .defects import CASES, case_info
from .rig import ParameterRange, Rig, load_rig
from .simulate import check_step, simulate
from .stiffness import mesh_stiffness

#: The defect cases of the paper's study plus a crack and pitting.
DEFAULT_CASES = ("tip_1mm", "tip_2mm", "crack", "pitting")
HEALTHY = "healthy"
AGGREGATE = "median over windows"
NOISE_MARGIN = 1.2
#: danger, as a multiple of the baseline, of a channel the model does not predict: the
#: monitor's own default without a model (``[thresholds] danger_ratio``)
LEARNED_DANGER = 2.0
#: a 10-bit digitiser (the paper's scope) spans 6.02 dB per bit: about 60 dB
DYNAMIC_RANGE_DB = 60.0
#: the undecomposed signal, as one "band" of the feature code
RAW = Band("raw", 0, False, 0.0, math.inf)


@dataclass(frozen=True)
class ChannelSetup:
    """One acquisition channel of the study.

    Attributes
    ----------
    kind : str
        ``"vs"`` (vertical bearing-housing acceleration) or ``"ae"`` (AE sensor output).
    fs : float
        Sampling rate, Hz.
    levels : int
        DWT levels.
    """

    kind: str
    fs: float
    levels: int

    @property
    def units(self) -> str:
        return UNITS[self.kind]

    @property
    def predicted(self) -> bool:
        """Whether the model's ratios of this kind of channel are worth thresholds
        (`PREDICTED`)."""
        return self.kind in PREDICTED

    @property
    def bands(self) -> tuple[Band, ...]:
        return band_table(self.fs, self.levels)


UNITS = {"vs": "m/s^2", "ae": "V"}
#: Channel kinds whose ratios the model predicts. Against the paper's AE experiment the
#: model's AE ratios lie a mean |ln| of 0.32 away, where predicting no change at all scores
#: 0.37 (docs/validation.md): AE thresholds come from learned baselines only.
PREDICTED = ("vs",)

#: The paper's acquisition: VS at 10 kHz with 6 DWT levels, AE at 100 kHz with 9.
DEFAULT_CHANNELS: dict[str, ChannelSetup] = {
    "vs": ChannelSetup("vs", 10_000.0, 6),
    "ae": ChannelSetup("ae", 100_000.0, 9),
}


@dataclass(frozen=True)
class Settings:
    """How every case is simulated and analysed.

    Attributes
    ----------
    duration : float
        Analysed simulated time per case, s.
    grid_duration : float
        Analysed simulated time per case at each point of the operating grid, s: shorter
        than ``duration``, so that the grid's many runs keep the thresholds run within its
        budget (`monitor.bench.model`).
    transient : float
        Start-up time simulated and discarded first, s.
    seed : int
    dt : float
        Integrator step, s.
    window, hop : float
        Feature window and step, s.
    mode : str
        Band-signal mode of the pipeline: ``"reconstructed"`` or ``"coefficients"``.
    excerpt : float
        Length of the signal kept per channel and case for plots, s.
    """

    duration: float = 2.0
    grid_duration: float = 1.0
    transient: float = 0.5
    seed: int = 0
    dt: float = 1e-6
    window: float = 0.2
    hop: float = 0.1
    mode: str = "reconstructed"
    excerpt: float = 0.1


@dataclass
class CaseRun:
    """What one simulated case gave on every channel.

    Attributes
    ----------
    case : str
    levels : dict of str to ndarray
        Channel -> ``(n_bands, 3)`` aggregated X1, X2, X3 in the channel's units.
    extreme : dict of str to ndarray
        Channel -> ``(n_bands, 3)`` level a window reaches about once an hour / median
        (`healthy_extreme`; of the healthy run, the floor of its thresholds).
    signal_rms : dict of str to float
        Channel -> RMS of the whole analysed signal, in the channel's units.
    signals : dict of str to ndarray
        Channel -> the first ``excerpt`` s of the analysed signal.
    raw : dict of str to ndarray
        Channel -> ``(3,)`` X1, X2, X3 of the undecomposed signal, aggregated like a band's.
    """

    case: str
    levels: dict[str, np.ndarray]
    extreme: dict[str, np.ndarray]
    signal_rms: dict[str, float]
    signals: dict[str, np.ndarray]
    raw: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class Study:
    """The healthy run and every defect run of one rig, ready to become a profile.

    Attributes
    ----------
    operation : Operation
        The operating point of `runs`: teeth, speed of gear 1 (rpm) and load torque (N·m).
    grid : StudyGrid or None
        The same study at the rig's other operating points.
    envelope : Envelope or None
        The range of every ratio over the rig's uncertain parameters.
    """

    rig: str
    rig_sha256: str
    channels: dict[str, ChannelSetup]
    cases: tuple[str, ...]
    settings: Settings
    runs: dict[str, CaseRun]
    operation: Operation | None = None
    grid: StudyGrid | None = None
    envelope: Envelope | None = None

    def levels(self, channel: str, case: str = HEALTHY) -> np.ndarray:
        """``(n_bands, 3)`` X1, X2, X3 of ``case`` on ``channel``."""
        return self.runs[case].levels[channel]

    def ratios(self, channel: str, case: str) -> np.ndarray:
        """``(n_bands, 3)`` ratio of ``case`` to healthy on ``channel``."""
        return self.levels(channel, case) / self.levels(channel)

    def raw_ratios(self, channel: str, case: str) -> np.ndarray:
        """``(3,)`` ratio of ``case`` to healthy of the undecomposed signal on ``channel``."""
        return self.runs[case].raw[channel] / self.runs[HEALTHY].raw[channel]

    def sensitivity(self, channel: str) -> dict:
        """The ratio table of one channel as plain data (the ``model sensitivity`` JSON)."""
        setup = self.channels[channel]
        healthy = self.levels(channel)
        seen = resolved(self, channel)
        bands = []
        row = lambda a: dict(zip(FEATURES, map(float, a), strict=True))  # noqa: E731
        e = self.envelope
        for i, b in enumerate(setup.bands):
            bands.append({
                "band": b.name, "f_lo": b.f_lo, "f_hi": b.f_hi, "resolved": bool(seen[i]),
                "healthy": row(healthy[i]),
                "ratios": {c: row(self.ratios(channel, c)[i]) for c in self.cases},
            })
            if e is not None:
                bands[-1]["low"] = {c: row(e.low[channel][c][i]) for c in self.cases}
                bands[-1]["high"] = {c: row(e.high[channel][c][i]) for c in self.cases}
        raw = {"healthy": row(self.runs[HEALTHY].raw[channel]),
               "ratios": {c: row(self.raw_ratios(channel, c)) for c in self.cases}}
        if e is not None:
            raw["low"] = {c: row(e.raw_low[channel][c]) for c in self.cases}
            raw["high"] = {c: row(e.raw_high[channel][c]) for c in self.cases}
        return {"rig": self.rig, "channel": channel, "kind": setup.kind, "fs": setup.fs,
                "levels": setup.levels, "units": setup.units, "seed": self.settings.seed,
                "duration": self.settings.duration, "band_signal": self.settings.mode,
                "aggregate": AGGREGATE, "cases": list(self.cases), "bands": bands,
                "raw": raw, "ranking": [vars(s) for s in ranking(self, channel)],
                "samples": 0 if e is None else e.samples}


@dataclass
class StudyGrid:
    """A study at every operating point of a rig's grid.

    Attributes
    ----------
    speed_rpm, load_torque : tuple of float
        The grid's speeds of gear 1 (rpm) and load torques (N·m); () for an axis the rig
        file does not vary (it stays at the nominal value).
    points : tuple of Study
        One per (speed, load), speed-major, each with its `Study.operation`.
    """

    speed_rpm: tuple[float, ...]
    load_torque: tuple[float, ...]
    points: tuple[Study, ...]


@dataclass
class Envelope:
    """The range of a study's ratios over the rig's uncertain parameters, at its nominal
    point: the nominal rig and ``samples`` rigs drawn from the file's ranges.

    Attributes
    ----------
    samples : int
    ranges : tuple of ParameterRange
    duration : float
        Analysed time per case of each drawn rig, s.
    values : list of dict
        The values of each drawn rig, ``{"section.key": value}``.
    low, high : dict
        Channel -> case -> ``(n_bands, 3)`` smallest and largest ratio.
    raw_low, raw_high : dict
        Channel -> case -> ``(3,)`` the same of the undecomposed signal.
    draws : list of Study
        The study of each drawn rig.
    """

    samples: int
    ranges: tuple[ParameterRange, ...]
    duration: float
    values: list[dict[str, float]]
    low: dict[str, dict[str, np.ndarray]]
    high: dict[str, dict[str, np.ndarray]]
    raw_low: dict[str, dict[str, np.ndarray]]
    raw_high: dict[str, dict[str, np.ndarray]]
    draws: list[Study] = field(default_factory=list, repr=False)

    @classmethod
    def of(cls, nominal: Study, draws: list[Study], ranges, duration: float,
           values: list[dict[str, float]]) -> Envelope:
        """The envelope of ``nominal`` and the studies ``draws`` of the rigs ``values``."""
        every = [nominal, *draws]
        band = {ch: {c: np.array([s.ratios(ch, c) for s in every]) for c in nominal.cases}
                for ch in nominal.channels}
        raw = {ch: {c: np.array([s.raw_ratios(ch, c) for s in every]) for c in nominal.cases}
               for ch in nominal.channels}
        pick = lambda t, f: {ch: {c: f(a, axis=0) for c, a in v.items()}  # noqa: E731
                             for ch, v in t.items()}
        return cls(len(draws), tuple(ranges), duration, [dict(v) for v in values],
                   pick(band, np.min), pick(band, np.max), pick(raw, np.min),
                   pick(raw, np.max), draws)


def grid_points(rig: Rig) -> tuple[tuple[float, float], ...]:
    """The (speed rpm, load N·m) of the rig's operating grid, speed-major; () without one."""
    if not (rig.grid_speed_rpm or rig.grid_load_torque):
        return ()
    return tuple((s, t) for s in rig.grid_speed_rpm or (rig.speed_rpm,)
                 for t in rig.grid_load_torque or (rig.load_torque,))


def case_defects(case: str, key: str = "case") -> tuple:
    """The defects of a case name of `offline_model.defects.CASES`; a `ConfigError` naming
    ``key`` (where the name was given) for another."""
    if case not in CASES:
        raise ConfigError(f"unknown defect case {case!r}; expected one of {', '.join(CASES)}",
                          key=key)
    return CASES[case]


def _run_case(rig_path, case: str, channels: dict[str, ChannelSetup], s: Settings,
              point: tuple[float, float] | None = None,
              values: Mapping[str, float] | None = None) -> CaseRun:
    rig = load_rig(rig_path)
    if point is not None:
        rig = rig.driven_at(*point)
    if values:
        rig = rig.varied(values)
    duration = s.duration if point is None else s.grid_duration
    sim = simulate(rig, case_defects(case), duration=duration,
                   rates={name: ch.fs for name, ch in channels.items()}, seed=s.seed,
                   dt=s.dt, transient=s.transient)
    levels, extreme, rms, signals, raw = {}, {}, {}, {}, {}
    for name, ch in channels.items():
        x = np.asarray(sim.signals[name], dtype=float)
        pipe = ChannelPipeline(ch.fs, levels=ch.levels, wavelet="db5", mode=s.mode,
                               window=s.window, hop=s.hop)
        batch = pipe.push(x, t0=sim.t0)
        if batch.t.size == 0:
            raise ConfigError(f"{duration:g} s of signal gives no whole {s.window:g} s "
                              f"feature window on channel {name}", key="duration")
        values = np.stack([batch.peak, batch.p2p, batch.rms], axis=-1)  # (n, bands, 3)
        med = np.median(values, axis=0)
        levels[name] = med
        extreme[name] = healthy_extreme(batch, name, ch, s, duration)
        rms[name] = float(np.sqrt(np.mean(x**2)))
        signals[name] = x[: int(round(s.excerpt * ch.fs))].copy()
        whole = BandFeatures(ch.fs, [RAW], s.window, s.hop).push([x])
        raw[name] = np.median(np.stack([whole.peak[:, 0], whole.p2p[:, 0], whole.rms[:, 0]],
                                       axis=-1), axis=0)
    return CaseRun(case, levels, extreme, rms, signals, raw)


def healthy_extreme(batch: FeatureBatch, name: str, ch: ChannelSetup, s: Settings,
                    duration: float) -> np.ndarray:
    """The level a window of a run reaches about once an hour, as a multiple of the run's
    median: ``(n_bands, 3)`` for X1, X2, X3.

    The run's windows are reduced as a baseline learned over them is (log median, spread,
    exponential upper tail), and the monitor's window limit is taken at one window in an
    hour's (one every ``hop``): the extreme of a long run estimated from a short one, widened
    for its few independent windows.

    Parameters
    ----------
    batch : FeatureBatch
        The run's feature windows on channel ``name``.
    ch : ChannelSetup
    s : Settings
    duration : float
        Analysed time of the run, s.
    """
    learner = BaselineLearner(name, ch.fs, ch.levels, s.mode, s.window, s.hop, duration)
    learner.push(batch)
    b = learner.result()
    return np.exp(window_limit(s.hop / 3600.0, b.spread, b.tail_up, b.n_independent))


def _draw(rig: Rig, samples: int, seed: int) -> list[dict[str, float]]:
    """``samples`` sets of the rig's uncertain values: a Latin hypercube over its ranges
    (log-uniform where both ends are positive), seeded."""
    if not rig.uncertainty:
        return []
    cube = qmc.LatinHypercube(d=len(rig.uncertainty), seed=seed).random(samples)
    return [{r.key: r.at(float(u)) for r, u in zip(rig.uncertainty, row, strict=True)}
            for row in cube]


def run_study(rig_path: str | Path | None = None, cases: Sequence[str] = DEFAULT_CASES,
              channels: Mapping[str, ChannelSetup] | None = None,
              settings: Settings = Settings(), workers: int = 2,
              progress: Callable[[str, int, int], None] | None = None,
              grid: bool = True, uncertainty: int = 0) -> Study:
    """Simulate the healthy gear and every case, in parallel processes.

    Parameters
    ----------
    rig_path : path or None
        Rig description (TOML); None is the paper's rig shipped with the package.
    cases : sequence of str
        Defect case names (`offline_model.defects.CASES`).
    channels : mapping, optional
        Channel name (``"vs"``, ``"ae"``, or ``"ae@LABEL"`` for a second AE output) ->
        `ChannelSetup`; default `DEFAULT_CHANNELS`.
    settings : Settings
    workers : int
        Worker processes; 1 runs in this process.
    progress : callable, optional
        Called as ``progress(what, done, total)`` when a run finishes (``what`` names its
        case and operating point).
    grid : bool
        Also run the rig's operating grid, if its file names one.
    uncertainty : int
        Rigs to draw from the rig file's ``[uncertainty]`` ranges (0: none); each runs the
        healthy gear and every case at the nominal point for ``settings.grid_duration`` s,
        and the study's `Study.envelope` holds the range of every ratio.

    Notes
    -----
    Workers do not fork the caller, so a script calling this with ``workers > 1`` must do
    so under ``if __name__ == "__main__":``.
    """
    channels = dict(DEFAULT_CHANNELS if channels is None else channels)
    cases = tuple(dict.fromkeys(c for c in cases if c != HEALTHY))
    for c in cases:
        case_defects(c)
    for name, ch in channels.items():
        try:  # the pipeline checks mode, window and hop against the channel's levels
            ChannelPipeline(ch.fs, levels=ch.levels, wavelet="db5", mode=settings.mode,
                            window=settings.window, hop=settings.hop)
        except ValueError as exc:
            raise ConfigError(f"channel {name}: {exc}", key="window") from None
    if not (isinstance(uncertainty, int) and uncertainty >= 0):
        raise ConfigError(f"expected a whole number of samples >= 0, got {uncertainty!r}",
                          key="uncertainty")
    rig = load_rig(rig_path)
    if uncertainty and not rig.uncertainty:
        raise ConfigError("the rig file gives no [uncertainty] ranges to sample", rig.source,
                          "uncertainty")
    rig_path = None if rig_path is None else str(rig_path)
    todo = (HEALTHY, *cases)
    points = grid_points(rig) if grid else ()
    draws = _draw(rig, uncertainty, settings.seed)
    # every case at the highest speed it will run, before any worker starts
    top = max([rig.speed_rpm, *(s for s, _ in points)])
    for c in todo:
        check_step(rig, mesh_stiffness(rig.pair, case_defects(c)), settings.dt, top)
    # a task: (operating point or None, sample index or None, case)
    tasks = ([(None, None, c) for c in todo] + [(pt, None, c) for pt in points for c in todo]
             + [(None, k, c) for k in range(len(draws)) for c in todo])
    runs: dict[tuple, CaseRun] = {}

    def run(task) -> CaseRun:
        pt, k, c = task
        return _run_case(rig_path, c, channels, settings, pt, None if k is None else draws[k])

    def done(task) -> None:
        if progress:
            pt, k, c = task
            where = ("nominal" if pt is None else f"{pt[0]:g} rpm, {pt[1]:g} N·m") if (
                k is None) else f"sample {k + 1} of {len(draws)}"
            progress(f"{c} ({where})", len(runs), len(tasks))

    if workers <= 1:
        for task in tasks:
            runs[task] = run(task)
            done(task)
    else:
        # Workers forked from a fork server that has imported this module start at once;
        # a plain fork would copy the parent's threads (progress display) and their locks.
        if "forkserver" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload([__name__])
        else:
            ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(workers, len(tasks)), mp_context=ctx) as pool:
            futures = {pool.submit(_run_case, rig_path, c, channels, settings, pt,
                                   None if k is None else draws[k]): (pt, k, c)
                       for pt, k, c in tasks}
            for fut in as_completed(futures):
                runs[futures[fut]] = fut.result()
                done(futures[fut])

    def study(pt, speed: float, load: float, k=None) -> Study:
        return Study(rig.name, rig.digest, channels, cases, settings,
                     {c: runs[pt, k, c] for c in todo},
                     Operation(rig.pair.z1, rig.pair.z2, speed, load))

    nominal = study(None, rig.speed_rpm, rig.load_torque)
    if points:
        speeds = rig.grid_speed_rpm
        loads = rig.grid_load_torque
        nominal.grid = StudyGrid(speeds, loads, tuple(study(pt, *pt) for pt in points))
    if draws:
        nominal.envelope = Envelope.of(
            nominal, [study(None, rig.speed_rpm, rig.load_torque, k)
                      for k in range(len(draws))], rig.uncertainty, settings.grid_duration,
            draws)
    return nominal


def resolved(study: Study, channel: str,
             dynamic_range_db: float = DYNAMIC_RANGE_DB) -> np.ndarray:
    """Per band of ``channel``: is its healthy RMS within ``dynamic_range_db`` of the signal's?"""
    band_rms = study.levels(channel)[:, FEATURES.index("rms")]
    return band_rms >= study.runs[HEALTHY].signal_rms[channel] * 10 ** (-dynamic_range_db / 20)


def ranking(study: Study, channel: str,
            dynamic_range_db: float = DYNAMIC_RANGE_DB) -> tuple[Sensitivity, ...]:
    """Band features of the resolved bands, most sensitive first (mean log-ratio over cases)."""
    if not study.cases:
        return ()
    logs = np.mean([np.log(study.ratios(channel, c)) for c in study.cases], axis=0)
    names = band_names(study.channels[channel].levels)
    seen = resolved(study, channel, dynamic_range_db)
    items = [Sensitivity(b, f, float(logs[i, j]))
             for i, b in enumerate(names) if seen[i] for j, f in enumerate(FEATURES)]
    return tuple(sorted(items, key=lambda s: -s.score))


def lower_ratios(study: Study, channel: str, case: str,
                 margin: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """``(n_bands, 3)`` ratios the thresholds rest on: the study's lower envelope where it
    has one, else its ratios lowered by ``margin`` (``{case: log offset <= 0}``, the nominal
    point's envelope below its ratios, for the points of a grid), else its ratios."""
    if study.envelope is not None:
        return study.envelope.low[channel][case]
    r = study.ratios(channel, case)
    return r * np.exp(margin[case]) if margin else r


def envelope_margin(study: Study, channel: str) -> dict[str, np.ndarray] | None:
    """``{case: ln(lower envelope / ratio)}`` (<= 0) of the study's nominal point, or None."""
    if study.envelope is None:
        return None
    return {c: np.minimum(0.0, np.log(study.envelope.low[channel][c])
                          - np.log(study.ratios(channel, c))) for c in study.cases}


def thresholds(study: Study, channel: str, noise_margin: float = NOISE_MARGIN,
               dynamic_range_db: float = DYNAMIC_RANGE_DB,
               margin: Mapping[str, np.ndarray] | None = None) -> tuple[Threshold, ...]:
    """Alert and danger limits of the monitored band features (rule in the module doc), on
    the `lower_ratios`; a channel the model does not predict gets `learned_thresholds`."""
    if not study.channels[channel].predicted:
        return learned_thresholds(study, channel, noise_margin, dynamic_range_db)
    healthy = study.levels(channel)
    floor = np.maximum(noise_margin, study.runs[HEALTHY].extreme[channel])
    names = band_names(study.channels[channel].levels)
    shown = resolved(study, channel, dynamic_range_db)
    nominal = np.array([study.ratios(channel, c) for c in study.cases])
    low = np.array([lower_ratios(study, channel, c, margin) for c in study.cases])
    out = []
    for i, b in enumerate(names):
        if not shown[i]:
            continue
        for j, f in enumerate(FEATURES):
            above = nominal[:, i, j] > floor[i, j]
            if not above.any():
                continue
            seen = np.log(nominal[above, i, j])
            alert = max(floor[i, j], math.exp(np.log(low[above, i, j]).min() / 2))
            danger = max(alert, math.exp((seen.min() + seen.max()) / 2))
            out.append(Threshold(b, f, float(alert), float(danger),
                                 float(alert * healthy[i, j]), float(danger * healthy[i, j])))
    return tuple(out)


def learned_thresholds(study: Study, channel: str, noise_margin: float = NOISE_MARGIN,
                       dynamic_range_db: float = DYNAMIC_RANGE_DB) -> tuple[Threshold, ...]:
    """Every feature of every resolved band, alert at the noise margin and danger at
    `LEARNED_DANGER` × the baseline: no model ratio enters (with a learned baseline the
    statistical limit of its scatter decides, `monitor.detection.thresholds`)."""
    healthy = study.levels(channel)
    names = band_names(study.channels[channel].levels)
    shown = resolved(study, channel, dynamic_range_db)
    danger = max(noise_margin, LEARNED_DANGER)
    return tuple(Threshold(b, f, noise_margin, danger, float(noise_margin * healthy[i, j]),
                           float(danger * healthy[i, j]))
                 for i, b in enumerate(names) if shown[i]
                 for j, f in enumerate(FEATURES) if healthy[i, j] > 0)


def detectable(study: Study, channel: str, limits: Sequence[Threshold],
               margin: Mapping[str, np.ndarray] | None = None) -> dict[str, tuple[str, ...]]:
    """``{case: ("band.feature", …)}``: the monitored band features whose alert ratio the
    case's `lower_ratios` reach (none on a channel the model does not predict)."""
    if not study.channels[channel].predicted:
        return {c: () for c in study.cases}
    names = band_names(study.channels[channel].levels)
    at = {(b, f): (i, j) for i, b in enumerate(names) for j, f in enumerate(FEATURES)}
    out = {}
    for c in study.cases:
        low = lower_ratios(study, channel, c, margin)
        out[c] = tuple(f"{t.band}.{t.feature}" for t in limits
                       if low[at[t.band, t.feature]] >= t.alert_ratio)
    return out


def _signature(case: str, keys: Sequence[tuple[int, int]], logs: np.ndarray) -> Signature:
    info = case_info(case)
    # sizes in mm become metres; severities stay fractions
    size, unit = (info.size * 1e-3, "m") if info.unit == "mm" else (info.size, "")
    return Signature(case, info.kind, size, unit, tuple(float(logs[i, j]) for i, j in keys))


def channel_profile(study: Study, channel: str, noise_margin: float = NOISE_MARGIN,
                    dynamic_range_db: float = DYNAMIC_RANGE_DB) -> ChannelProfile:
    """The profile section of one channel, with its operating grid if the study has one."""
    setup = study.channels[channel]
    names = band_names(setup.levels)
    table = lambda a: {b: dict(zip(FEATURES, map(float, a[i]), strict=True))  # noqa: E731
                       for i, b in enumerate(names)}
    margin = envelope_margin(study, channel)
    th = thresholds(study, channel, noise_margin, dynamic_range_db)
    pos = {(b, f): (i, j) for i, b in enumerate(names) for j, f in enumerate(FEATURES)}
    keys = [(t.band, t.feature) for t in th] if setup.predicted else []
    sigs = tuple(_signature(c, [pos[k] for k in keys], np.log(study.ratios(channel, c)))
                 for c in study.cases) if keys else ()
    grid = None
    if study.grid is not None:
        points = tuple(
            OperatingPoint(pt.operation.speed_rpm, pt.operation.load_torque,
                           table(pt.levels(channel)),
                           {c: table(pt.ratios(channel, c)) for c in pt.cases},
                           thresholds(pt, channel, noise_margin, dynamic_range_db, margin))
            for pt in study.grid.points)
        grid = OperatingGrid(study.grid.speed_rpm, study.grid.load_torque, points,
                             (study.operation.speed_rpm, study.operation.load_torque))
    envelope = None
    if study.envelope is not None:
        e = study.envelope
        envelope = RatioEnvelope(e.samples, {c: table(e.low[channel][c]) for c in study.cases},
                                 {c: table(e.high[channel][c]) for c in study.cases})
    return ChannelProfile(
        name=channel, kind=setup.kind, fs=setup.fs, levels=setup.levels, units=setup.units,
        features=FEATURES, healthy=table(study.levels(channel)),
        ratios={c: table(study.ratios(channel, c)) for c in study.cases},
        thresholds=th, ranking=ranking(study, channel, dynamic_range_db),
        signature_keys=tuple(f"{b}.{f}" for b, f in keys), signatures=sigs, grid=grid,
        predicted=setup.predicted, envelope=envelope,
        detectable=detectable(study, channel, th), signature_error=SIGNATURE_ERROR)


def build_profile(study: Study, noise_margin: float = NOISE_MARGIN,
                  dynamic_range_db: float = DYNAMIC_RANGE_DB) -> Profile:
    """The thresholds profile of a study.

    Parameters
    ----------
    noise_margin : float
        Smallest threshold as a multiple of the healthy level (≥ 1). It stands for what the
        model does not see: the spread of the baseline the monitor learns on a real rig.
        The default 1.2 leaves out changes of under 20 %, which is what the paper calls
        "not significant" (its X3 RMS).
    dynamic_range_db : float
        Bands whose healthy RMS lies further below the signal's RMS are left out, dB.
    """
    if not noise_margin >= 1.0:
        raise ConfigError(f"noise margin must be >= 1, got {noise_margin!r}",
                          key="noise_margin")
    if not dynamic_range_db > 0:
        raise ConfigError(f"dynamic range must be > 0 dB, got {dynamic_range_db!r}",
                          key="dynamic_range_db")
    s = study.settings
    e = study.envelope
    prov = Provenance(rig=study.rig, rig_sha256=study.rig_sha256, package_version=__version__,
                      seed=s.seed, date=datetime.now(UTC).isoformat(timespec="seconds"),
                      duration=s.duration, transient=s.transient, dt=s.dt,
                      grid_duration=None if study.grid is None else s.grid_duration,
                      aggregate=AGGREGATE, noise_margin=noise_margin,
                      dynamic_range_db=dynamic_range_db,
                      uncertainty=None if e is None else {
                          "samples": e.samples, "duration": e.duration,
                          "parameters": {r.key: [r.low, r.high] for r in e.ranges}})
    return Profile(prov, "db5", s.mode, s.window, s.hop, study.cases,
                   {name: channel_profile(study, name, noise_margin, dynamic_range_db)
                    for name in study.channels}, study.operation)
