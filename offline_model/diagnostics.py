"""The paper's diagnostic algorithm (§5): from a rig description to a thresholds profile.

For each defect case the gear is simulated with the same seed as the healthy gear (so the
cases differ by the defect alone, not by their noise), and each acquisition channel is cut
into octave bands and windowed features by `monitor.dsp.pipeline.ChannelPipeline`, the code the
monitor runs online, in the same band-signal mode.

Aggregate
    One run gives one X1/X2/X3 value per window (``window`` s, every ``hop`` s); the level of
    a band feature in that run is the **median over its windows**, which ignores the odd
    window that catches one impact more or less.

Ratios and ranking
    ``ratio = level(case) / level(healthy)``. A band feature's sensitivity score is the mean
    natural log of its ratios over the defect cases; the ranking lists the band features the
    acquisition resolves by that score, highest first.

Resolved bands
    A band whose healthy RMS is more than ``dynamic_range_db`` below the RMS of the whole
    signal holds nothing a real digitiser shows (the paper's scope has 10 bits, about 60 dB,
    shared by every band); its ratios may be large in the model (a defect lifting a band of
    pure sensor noise) but it is neither ranked nor monitored.

Thresholds (ratios to a learned baseline; absolute = healthy level × ratio)
    ``floor = max(noise_margin, largest healthy window / healthy median)``: no threshold lies
    where the healthy gear itself goes. A band feature of a resolved band is monitored when at
    least one defect lifts it above the floor. With ``l_min``, ``l_max`` the smallest and
    largest log-ratio of the defects above the floor,

    - alert  = ``max(floor, exp(l_min / 2))``: halfway (in log) from healthy to the mildest
      defect the band sees, so that defect is caught, not merely touched;
    - danger = ``max(alert, exp((l_min + l_max) / 2))``: halfway from the mildest to the
      most severe defect (the defect itself when it is the only one).

Signatures
    Each defect case's vector of log-ratios over the monitored band features; the monitor
    names the nearest one when it alarms (`monitor.detection.profile.ChannelProfile.classify`).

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
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from monitor import __version__
from monitor.detection.profile import (
    ChannelProfile,
    OperatingGrid,
    OperatingPoint,
    Operation,
    Profile,
    Provenance,
    Sensitivity,
    Signature,
    Threshold,
)
from monitor.dsp.bands import Band, band_names, band_table
from monitor.dsp.pipeline import ChannelPipeline
from monitor.errors import ConfigError
from monitor.events import FEATURES

from .defects import CASES, case_info
from .rig import Rig, load_rig
from .simulate import check_step, simulate
from .stiffness import mesh_stiffness

#: The defect cases of the paper's study plus a crack and pitting.
DEFAULT_CASES = ("tip_1mm", "tip_2mm", "crack", "pitting")
HEALTHY = "healthy"
AGGREGATE = "median over windows"
NOISE_MARGIN = 1.2
DYNAMIC_RANGE_DB = 40.0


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
    def bands(self) -> tuple[Band, ...]:
        return band_table(self.fs, self.levels)


UNITS = {"vs": "m/s^2", "ae": "V"}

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
    spread : dict of str to ndarray
        Channel -> ``(n_bands, 3)`` largest window value / median.
    signal_rms : dict of str to float
        Channel -> RMS of the whole analysed signal, in the channel's units.
    signals : dict of str to ndarray
        Channel -> the first ``excerpt`` s of the analysed signal.
    """

    case: str
    levels: dict[str, np.ndarray]
    spread: dict[str, np.ndarray]
    signal_rms: dict[str, float]
    signals: dict[str, np.ndarray]


@dataclass
class Study:
    """The healthy run and every defect run of one rig, ready to become a profile.

    Attributes
    ----------
    operation : Operation
        The operating point of `runs`: teeth, speed of gear 1 (rpm) and load torque (N·m).
    grid : StudyGrid or None
        The same study at the rig's other operating points.
    """

    rig: str
    rig_sha256: str
    channels: dict[str, ChannelSetup]
    cases: tuple[str, ...]
    settings: Settings
    runs: dict[str, CaseRun]
    operation: Operation | None = None
    grid: StudyGrid | None = None

    def levels(self, channel: str, case: str = HEALTHY) -> np.ndarray:
        """``(n_bands, 3)`` X1, X2, X3 of ``case`` on ``channel``."""
        return self.runs[case].levels[channel]

    def ratios(self, channel: str, case: str) -> np.ndarray:
        """``(n_bands, 3)`` ratio of ``case`` to healthy on ``channel``."""
        return self.levels(channel, case) / self.levels(channel)

    def sensitivity(self, channel: str) -> dict:
        """The ratio table of one channel as plain data (the ``model sensitivity`` JSON)."""
        setup = self.channels[channel]
        healthy = self.levels(channel)
        seen = resolved(self, channel)
        bands = []
        for i, b in enumerate(setup.bands):
            bands.append({
                "band": b.name, "f_lo": b.f_lo, "f_hi": b.f_hi, "resolved": bool(seen[i]),
                "healthy": dict(zip(FEATURES, healthy[i].tolist(), strict=True)),
                "ratios": {c: dict(zip(FEATURES, self.ratios(channel, c)[i].tolist(),
                                       strict=True)) for c in self.cases},
            })
        return {"rig": self.rig, "channel": channel, "kind": setup.kind, "fs": setup.fs,
                "levels": setup.levels, "units": setup.units, "seed": self.settings.seed,
                "duration": self.settings.duration, "band_signal": self.settings.mode,
                "aggregate": AGGREGATE, "cases": list(self.cases), "bands": bands,
                "ranking": [vars(s) for s in ranking(self, channel)]}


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


def grid_points(rig: Rig) -> tuple[tuple[float, float], ...]:
    """The (speed rpm, load N·m) of the rig's operating grid, speed-major; () without one."""
    if not (rig.grid_speed_rpm or rig.grid_load_torque):
        return ()
    return tuple((s, t) for s in rig.grid_speed_rpm or (rig.speed_rpm,)
                 for t in rig.grid_load_torque or (rig.load_torque,))


def case_defects(case: str) -> tuple:
    """The defects of a case name of `offline_model.defects.CASES`."""
    if case not in CASES:
        raise ConfigError(f"unknown defect case {case!r}; expected one of {', '.join(CASES)}",
                          key="case")
    return CASES[case]


def _run_case(rig_path, case: str, channels: dict[str, ChannelSetup], s: Settings,
              point: tuple[float, float] | None = None) -> CaseRun:
    rig = load_rig(rig_path)
    if point is not None:
        rig = rig.driven_at(*point)
    duration = s.duration if point is None else s.grid_duration
    sim = simulate(rig, case_defects(case), duration=duration,
                   rates={name: ch.fs for name, ch in channels.items()}, seed=s.seed,
                   dt=s.dt, transient=s.transient)
    levels, spread, rms, signals = {}, {}, {}, {}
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
        spread[name] = np.max(values, axis=0) / np.where(med > 0, med, np.inf)
        rms[name] = float(np.sqrt(np.mean(x**2)))
        signals[name] = x[: int(round(s.excerpt * ch.fs))].copy()
    return CaseRun(case, levels, spread, rms, signals)


def run_study(rig_path: str | Path | None = None, cases: Sequence[str] = DEFAULT_CASES,
              channels: Mapping[str, ChannelSetup] | None = None,
              settings: Settings = Settings(), workers: int = 2,
              progress: Callable[[str, int, int], None] | None = None,
              grid: bool = True) -> Study:
    """Simulate the healthy gear and every case, in parallel processes.

    Parameters
    ----------
    rig_path : path or None
        Rig description (TOML); None is the paper's rig shipped with the package.
    cases : sequence of str
        Defect case names (`offline_model.defects.CASES`).
    channels : mapping, optional
        Channel name (``"vs"``, ``"ae"``) -> `ChannelSetup`; default `DEFAULT_CHANNELS`.
    settings : Settings
    workers : int
        Worker processes; 1 runs in this process.
    progress : callable, optional
        Called as ``progress(what, done, total)`` when a run finishes (``what`` names its
        case and operating point).
    grid : bool
        Also run the rig's operating grid, if its file names one.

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
    rig = load_rig(rig_path)
    rig_path = None if rig_path is None else str(rig_path)
    todo = (HEALTHY, *cases)
    points = grid_points(rig) if grid else ()
    # every case at the highest speed it will run, before any worker starts
    top = max([rig.speed_rpm, *(s for s, _ in points)])
    for c in todo:
        check_step(rig, mesh_stiffness(rig.pair, case_defects(c)), settings.dt, top)
    tasks = [(None, c) for c in todo] + [(pt, c) for pt in points for c in todo]
    runs: dict[tuple, CaseRun] = {}

    def done(task) -> None:
        if progress:
            pt, c = task
            where = "nominal" if pt is None else f"{pt[0]:g} rpm, {pt[1]:g} N·m"
            progress(f"{c} ({where})", len(runs), len(tasks))

    if workers <= 1:
        for task in tasks:
            runs[task] = _run_case(rig_path, task[1], channels, settings, task[0])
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
            futures = {pool.submit(_run_case, rig_path, c, channels, settings, pt): (pt, c)
                       for pt, c in tasks}
            for fut in as_completed(futures):
                runs[futures[fut]] = fut.result()
                done(futures[fut])

    def study(pt, speed: float, load: float) -> Study:
        return Study(rig.name, rig.digest, channels, cases, settings,
                     {c: runs[pt, c] for c in todo},
                     Operation(rig.pair.z1, rig.pair.z2, speed, load))

    nominal = study(None, rig.speed_rpm, rig.load_torque)
    if points:
        speeds = rig.grid_speed_rpm
        loads = rig.grid_load_torque
        nominal.grid = StudyGrid(speeds, loads, tuple(study(pt, *pt) for pt in points))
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


def thresholds(study: Study, channel: str, noise_margin: float = NOISE_MARGIN,
               dynamic_range_db: float = DYNAMIC_RANGE_DB) -> tuple[Threshold, ...]:
    """Alert and danger limits of the monitored band features (rule in the module doc)."""
    healthy = study.levels(channel)
    floor = np.maximum(noise_margin, study.runs[HEALTHY].spread[channel])
    names = band_names(study.channels[channel].levels)
    shown = resolved(study, channel, dynamic_range_db)
    out = []
    for i, b in enumerate(names):
        if not shown[i]:
            continue
        for j, f in enumerate(FEATURES):
            r = np.array([study.ratios(channel, c)[i, j] for c in study.cases])
            seen = np.log(r[r > floor[i, j]])
            if seen.size == 0:
                continue
            alert = max(floor[i, j], math.exp(seen.min() / 2))
            danger = max(alert, math.exp((seen.min() + seen.max()) / 2))
            out.append(Threshold(b, f, float(alert), float(danger),
                                 float(alert * healthy[i, j]), float(danger * healthy[i, j])))
    return tuple(out)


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
    th = thresholds(study, channel, noise_margin, dynamic_range_db)
    pos = {(b, f): (i, j) for i, b in enumerate(names) for j, f in enumerate(FEATURES)}
    keys = [(t.band, t.feature) for t in th]
    sigs = tuple(_signature(c, [pos[k] for k in keys], np.log(study.ratios(channel, c)))
                 for c in study.cases) if keys else ()
    grid = None
    if study.grid is not None:
        points = tuple(
            OperatingPoint(pt.operation.speed_rpm, pt.operation.load_torque,
                           table(pt.levels(channel)),
                           {c: table(pt.ratios(channel, c)) for c in pt.cases},
                           thresholds(pt, channel, noise_margin, dynamic_range_db))
            for pt in study.grid.points)
        grid = OperatingGrid(study.grid.speed_rpm, study.grid.load_torque, points,
                             (study.operation.speed_rpm, study.operation.load_torque))
    return ChannelProfile(
        name=channel, kind=setup.kind, fs=setup.fs, levels=setup.levels, units=setup.units,
        features=FEATURES, healthy=table(study.levels(channel)),
        ratios={c: table(study.ratios(channel, c)) for c in study.cases},
        thresholds=th, ranking=ranking(study, channel, dynamic_range_db),
        signature_keys=tuple(f"{b}.{f}" for b, f in keys), signatures=sigs, grid=grid)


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
    prov = Provenance(rig=study.rig, rig_sha256=study.rig_sha256, package_version=__version__,
                      seed=s.seed, date=datetime.now(UTC).isoformat(timespec="seconds"),
                      duration=s.duration, transient=s.transient, dt=s.dt,
                      grid_duration=None if study.grid is None else s.grid_duration,
                      aggregate=AGGREGATE, noise_margin=noise_margin,
                      dynamic_range_db=dynamic_range_db)
    return Profile(prov, "db5", s.mode, s.window, s.hop, study.cases,
                   {name: channel_profile(study, name, noise_margin, dynamic_range_db)
                    for name in study.channels}, study.operation)
