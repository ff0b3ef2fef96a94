"""The rig's operating state: shaft speed and load over stream time, and their bins.

A gear's band features depend on where it runs: at 0.74 × speed the mesh harmonics lie in
other bands, and a heavier load lifts every mesh line. So every window is judged against the
baseline of its **operating bin**, a cell of a speed × load grid, and only while the operating
point is **steady** (it moved less than half a bin over the last ``settle`` seconds): during a
ramp or a load step nothing is judged, and nothing is learned.

Where the speed comes from (``[operating] speed``):

- ``"tacho"``: the pulses of a tachometer channel (`monitor.dsp.speed.TachoSpeed`);
- ``"mesh"``: the mesh line of a vibration channel, tracked near teeth × the nominal speed
  (`monitor.dsp.speed.MeshSpeed`); teeth and nominal speed come from the config, or from the
  profile (the built-in one knows the paper rig's 30 teeth and 1487 rpm);
- ``"spectrum"``: the lines of a vibration channel's spectrum, compared with those of its
  first seconds, taken for the nominal speed (`monitor.dsp.speed.SpectrumSpeed`): every
  line moves with the speed, so no tooth count is needed, and the loss of one line (a broken
  tooth spreads the mesh into sidebands) does not lose the speed; the reference is kept in
  the state folder with the baselines learned against it. Without a nominal speed the
  speeds are ratios to the first seconds' (bins ``"×0.70 speed"``, no rpm reported);
- ``"none"``: no speed, one speed bin;
- ``"auto"`` (default): ``"tacho"`` if the speed channel is a tachometer, else ``"mesh"`` if
  teeth and nominal speed are known, else ``"spectrum"`` if the nominal speed is, else
  ``"none"``.

The load is the mean of a load channel (torque, motor current) over each block, or a constant
from the config. Where neither is given and the mesh line can be found (the speed tracked
from it, or a tachometer's speed and the teeth), the load is **estimated from the signal**
(``[operating] load_estimate``; with a tachometer the first vibration channel's mesh line
is read through `OperatingState.level_tracker`): a gear's mesh force
grows with the torque it carries, and so does the amplitude of its mesh line
(`monitor.dsp.speed.SpeedEstimate.level`), while a local tooth fault changes little of it
(one tooth of many). The mesh level is then binned on a log scale (bins ``load_estimate_bin``
wide as a ratio, 15 %), so a load step moves the rig to another bin, learned on its own,
instead of raising alarms against the baseline of the load it left. A real mesh line's level
scatters by some 10 % from one half second to the next (the shaft's modulation, the other
stage), so the level binned is the median of the last `LEVEL_SPAN` seconds of estimates. A
load step moves the mesh line by some 10–20 % per 20 % of load (the line grows as a power of
the load from about 0.5 to 1): a large step leaves the bin, a smaller one stays and is judged
within it over the factor common to the bands (`monitor.detection.detector`). A load change
moves every mesh harmonic; a window leaves a learned bin for one not yet learned only when
the bands the harmonics fill follow as far as they fill them (`mesh_lines` gives their
amplitudes), for a change of the band of the strongest line alone is a defect in it
(`ChannelMonitor._placed` in `monitor.runtime.channel`). Its scatter
does not make the point unsteady (only its bin changing does): a speed that holds is steady.
Where no mesh line can be read, or with ``load_estimate = "common"``, the load is not binned
(one load bin) and each vibration window is judged over its bands' common factor just the
same (`common_bound`); with a load channel or a constant load, as it is.

Bins are ``speed_bin`` of the nominal speed wide (default 5 %) and ``load_bin`` of the nominal
load; a point stays in its bin until it is three quarters of a bin width from its centre, so a
speed that hovers on a bin edge does not flip between two bins. Below ``min_speed`` × nominal
the rig counts as stopped, which is never steady.

Examples
--------
>>> bins = Bins(nominal_rpm=1487.0, speed_bin=0.05)
>>> bins.bin(bins.key(1100.0, None)).label
'1115 rpm'
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from monitor.dsp.speed import MeshSpeed, SpectrumSpeed, SpeedEstimate, TachoSpeed
from monitor.errors import ConfigError
from monitor.events import OperatingPoint
from monitor.schema import Field

SPEED_SOURCES = ("auto", "tacho", "mesh", "spectrum", "none")
#: Stream time whose mesh levels' median is an estimated load, s.
LEVEL_SPAN = 2.0
#: Stream time the spectrum's line heights are taken over around a window, s
#: (`OperatingState.line_factor`): each estimate scatters by several per cent.
RATIO_SPAN = 3.0
#: The share of `LEVEL_SPAN` the mesh levels must span before a floating grid is anchored
#: for good (`OperatingState._add_levels`).
ANCHOR_SPAN = 0.75
LOAD_ESTIMATES = ("auto", "mesh", "common", "none")
LEARN = ("auto", "command")
LOAD_SCALES = ("linear", "log")
#: Units of a load estimated from the mesh line's level.
MESH_LEVEL = "mesh level"

#: The ``[operating]`` table of the daemon configuration.
SPEC = {
    "speed": Field(str, default="auto", choices=SPEED_SOURCES,
                   doc="where the shaft speed comes from"),
    "speed_channel": Field(str, default="",
                           doc="tachometer or vibration channel of the speed ('' = the first "
                               "tachometer, else the first vs channel)"),
    "pulses_per_rev": Field(int, default=0, minimum=0, maximum=10_000,
                            doc="tachometer pulses per revolution (0 = the channel's, else 1)"),
    "teeth": Field(int, default=0, minimum=0, maximum=10_000,
                   doc="teeth of the gear on the measured shaft (0 = the profile's)"),
    "nominal_rpm": Field(float, default=0.0, minimum=0, maximum=1e6,
                         doc="nominal shaft speed, rpm (0 = the profile's; without a model, the "
                             "input shaft's of [rig.gears])"),
    "search": Field(list, default=[0.6, 1.15],
                    doc="mesh or spectrum tracking: speeds searched, fractions of nominal "
                        "(lo, hi)"),
    "min_speed": Field(float, default=0.3, minimum=0, maximum=1,
                       doc="below this fraction of nominal the rig is stopped"),
    "load_channel": Field(str, default="", doc="channel of the load (torque, current)"),
    "load": Field((float, type(None)), default=None, minimum=-1e12, maximum=1e12,
                  doc="constant load when no channel measures it, in load_units"),
    "nominal_load": Field(float, default=0.0, minimum=0, maximum=1e12,
                          doc="nominal load, load_units (0 = the profile's load torque)"),
    "load_units": Field(str, default="N·m", doc="units of the load"),
    "load_estimate": Field(str, default="auto", choices=LOAD_ESTIMATES,
                           doc="without a load channel or constant load: 'mesh' bins the load "
                               "by the mesh line's level in the vibration; 'common' bins "
                               "none and judges each vibration window over the factor common "
                               "to its bands; 'auto' = 'mesh' where the speed is measured and "
                               "the teeth known, else 'common'"),
    "speed_bin": Field(float, default=0.05, minimum=0, maximum=1,
                       doc="speed bin width, fraction of nominal (0 = no speed bins)"),
    "load_bin": Field(float, default=0.1, minimum=0, maximum=10,
                      doc="load bin width, fraction of nominal load (0 = no load bins)"),
    "load_estimate_bin": Field(float, default=0.15, minimum=0, maximum=10,
                               doc="bin width of an estimated load, as a ratio of mesh levels "
                                   "− 1 (0 = no load bins); with 'common', the largest "
                                   "common factor of the bands taken for a load change"),
    "settle": Field(float, default=1.0, minimum=0.1, maximum=600,
                    doc="the operating point must hold within half a bin this long, s"),
    "learn": Field(str, default="auto", choices=LEARN,
                   doc="learn a bin not yet learned on its own, or on command only"),
}

#: A bin: (speed index, load index); None where that axis is not binned.
Key = tuple[int | None, int | None]


@dataclass(frozen=True)
class Bin:
    """One cell of the operating grid.

    Attributes
    ----------
    key : (int or None, int or None)
        Speed and load index from the nominal point (0, 0).
    speed_rpm, load : float or None
        Its centre; None where that axis is not binned.
    label : str
        ``"1413 rpm, 1.3 N·m"``; ``"any"`` for the single bin of an unbinned rig.
    load_units : str
        Units of `load`.
    """

    key: Key
    speed_rpm: float | None
    load: float | None
    label: str
    load_units: str = ""

    @property
    def torque(self) -> float | None:
        """The bin's load as a torque in N·m (None when its load is not a torque): where a
        thresholds profile's grid, which is over load torque, is taken."""
        return self.load if self.load_units in ("N·m", "N.m", "Nm") else None


class Bins:
    """The grid of operating bins.

    Parameters
    ----------
    nominal_rpm : float or None
        Nominal speed, rpm; None: no speed bins.
    speed_bin : float
        Width of a speed bin, fraction of nominal; 0: no speed bins.
    nominal_load : float or None
        Nominal load; None: no load bins.
    load_bin : float
        Width of a load bin, fraction of the nominal load; 0: no load bins.
    load_units : str
    load_scale : {"linear", "log"}
        ``"log"``: load bins are ratios ``1 + load_bin`` apart around ``nominal_load`` (a load
        estimated from the mesh level, whose scale is the signal's, not the rig's); with no
        ``nominal_load`` yet the grid is anchored by the first load it meets (`anchor`).
    relative_speed : bool
        The speeds are ratios to a reference speed nobody gave in rpm (`SpectrumSpeed`
        against the stream's first seconds): ``nominal_rpm`` is 1 and a bin reads
        ``"×0.70 speed"``.
    """

    def __init__(self, nominal_rpm: float | None = None, speed_bin: float = 0.05,
                 nominal_load: float | None = None, load_bin: float = 0.1,
                 load_units: str = "N·m", load_scale: str = "linear",
                 relative_speed: bool = False):
        if load_scale not in LOAD_SCALES:
            raise ValueError(f"load_scale must be one of {LOAD_SCALES}, got {load_scale!r}")
        self.nominal_rpm = nominal_rpm if nominal_rpm and speed_bin > 0 else None
        self.speed_bin = speed_bin if self.nominal_rpm else 0.0
        self.load_scale = load_scale
        #: a log grid waiting for its anchor (`anchor`)
        self.floating = load_scale == "log" and not nominal_load and load_bin > 0
        self.nominal_load = nominal_load if nominal_load and load_bin > 0 else None
        self.load_bin = load_bin if self.nominal_load or self.floating else 0.0
        self.load_units = load_units
        self.relative_speed = relative_speed and self.nominal_rpm is not None
        #: anchored for now: the next `anchor` moves the grid once more
        self.provisional = False

    def anchor(self, load: float, provisional: bool = False) -> None:
        """Centre a floating log grid's bin 0 on ``load`` (the first load estimated, or the
        anchor stored with the baselines learned on it); a ``provisional`` anchor is moved
        by the next one."""
        if (self.floating or self.provisional) and math.isfinite(load) and load > 0:
            self.nominal_load, self.floating = float(load), False
            self.provisional = provisional

    @property
    def binned(self) -> bool:
        return self.nominal_rpm is not None or self.nominal_load is not None

    def to_dict(self) -> dict:
        """What a learned bin depends on (stored with the baselines)."""
        grid = {"nominal_rpm": self.nominal_rpm, "speed_bin": self.speed_bin,
                "nominal_load": self.nominal_load, "load_bin": self.load_bin,
                "load_units": self.load_units, "load_scale": self.load_scale}
        return {**grid, "speed": "relative"} if self.relative_speed else grid

    def coordinates(self, speed_rpm: float | None, load: float | None
                    ) -> tuple[float | None, float | None]:
        """Where a point lies on the grid, in bin widths from the nominal point (None where
        the axis is not binned or the value unknown)."""
        def along(value, nominal, width, log):
            if nominal is None or value is None or not math.isfinite(value) or (
                    log and value <= 0):
                return None
            return (math.log(value / nominal) / math.log1p(width) if log
                    else (value / nominal - 1.0) / width)
        return (along(speed_rpm, self.nominal_rpm, self.speed_bin, False),
                along(load, self.nominal_load, self.load_bin, self.load_scale == "log"))

    def key(self, speed_rpm: float | None, load: float | None,
            current: Key | None = None) -> Key:
        """The bin of an operating point; ``current`` (the point's last bin) is kept while
        the point stays within three quarters of a width of its centre."""
        cs, cl = current if current is not None else (None, None)
        return tuple(None if u is None else c if c is not None and abs(u - c) <= 0.75
                     else round(u)
                     for u, c in zip(self.coordinates(speed_rpm, load), (cs, cl), strict=True))

    def bin(self, key: Key) -> Bin:
        """The bin of ``key``, with its centre and label."""
        i, j = key
        speed = None if i is None else self.nominal_rpm * (1.0 + i * self.speed_bin)
        load = None if j is None else self.nominal_load * (
            (1.0 + self.load_bin) ** j if self.load_scale == "log" else 1.0 + j * self.load_bin)
        parts = [] if speed is None else [f"×{speed:.2f} speed" if self.relative_speed
                                          else f"{speed:.0f} rpm"]
        if load is not None:
            parts.append(f"{MESH_LEVEL} {load:.3g}" if self.load_units == MESH_LEVEL
                         else f"{load:.3g} {self.load_units}".rstrip())
        return Bin(key, speed, load, ", ".join(parts) or "any", self.load_units)

    def spans(self, speeds: list[float], loads: list[float]) -> tuple[float, float]:
        """How far apart the extreme speeds and the extreme loads lie, in bin widths (0 for
        an axis not binned or with no values)."""
        def span(coords):
            known = [u for u in coords if u is not None]
            return max(known) - min(known) if known else 0.0
        return (span([self.coordinates(v, None)[0] for v in speeds]),
                span([self.coordinates(None, v)[1] for v in loads]))


@dataclass(frozen=True)
class Regime:
    """How a window is to be treated: the bin it falls in, or why it falls in none.

    Attributes
    ----------
    point : OperatingPoint
    bin : Bin or None
        None while the operating point is not steady (or unknown where bins need it).
    """

    point: OperatingPoint
    bin: Bin | None


class OperatingState:
    """The rig's operating point over stream time, from its speed and load estimates.

    Parameters
    ----------
    bins : Bins
    speed_source : {"tacho", "mesh", "spectrum", "none"}
    settle : float
        The point is steady when it moved less than half a bin over this long, s.
    min_speed : float
        Below this fraction of nominal the rig is stopped (never steady).
    load : float, optional
        A constant load (no load channel).
    measured_load : bool
        A load channel feeds `add_load`.
    estimated_load : bool
        The speed estimates' mesh level (`SpeedEstimate.level`) is the load.
    history : float
        Stream time of estimates kept, s.
    hop : float
        Interval of the load estimates, s (the channels' hop).

    Use `add_speed` / `add_load` with estimates (or `feed` with samples once `tracker`
    is set), and `regime` to place a window.
    """

    def __init__(self, bins: Bins, speed_source: str = "none", settle: float = 1.0,
                 min_speed: float = 0.3, load: float | None = None,
                 measured_load: bool = False, estimated_load: bool = False,
                 history: float = 30.0, hop: float = 0.1):
        self.bins, self.speed_source, self.settle, self.hop = bins, speed_source, settle, hop
        self.min_speed, self.constant_load = min_speed, load
        self.estimated_load = estimated_load
        #: a vibration window is judged over the factor common to its bands up to this far
        #: from 1, log units (`monitor.detection.detector`; 0: as it is): where the load is
        #: estimated, not measured (`operating_state` sets it)
        self.common_bound = 0.0
        #: nothing measures the operating point: every window falls in one bin
        self.fixed = speed_source == "none" and not measured_load
        self.measured_load = measured_load
        self.tracker: TachoSpeed | MeshSpeed | SpectrumSpeed | None = None
        #: the mesh line's level where the speed comes from a tachometer (`feed_level`)
        self.level_tracker: MeshSpeed | None = None
        self.teeth: int | None = None  # of the gear whose mesh line a tracker follows
        self.search = (0.6, 1.15)  # speeds a mesh tracker searches, fractions of nominal
        #: (bin, learned bin): the point is in a bin not yet learned, but the channel the
        #: mesh level is read from judged its move no load change, and judges its windows
        #: in the learned bin (`monitor.runtime.channel.ChannelMonitor._placed`): so do the
        #: rig's other channels, which cannot tell
        self.held: tuple[Key, Key] | None = None
        self._history = history
        self._speed: deque[tuple[float, float]] = deque()  # (t, rpm)
        self._pending: deque[tuple[float, float]] = deque()  # speeds waiting for their load
        self._load: deque[tuple[float, float]] = deque()  # (t, load)
        self._levels: deque[tuple[float, float]] = deque()  # (t, mesh level) of LEVEL_SPAN
        self._lines: deque[np.ndarray] = deque()  # the harmonics' amplitudes of each level
        #: (t, log `SpeedEstimate.line_ratio`) of a spectrum tracker
        self._ratios: deque[tuple[float, float]] = deque()
        self._load_grid: list | None = None  # the hop being averaged, see feed_load
        self._points: deque[OperatingPoint] = deque()
        self._keys: deque[Key] = deque()
        self._key: Key | None = None

    # -- estimates in -------------------------------------------------------------------------

    def feed(self, samples: np.ndarray, t0: float,
             new_segment: bool = False) -> list[OperatingPoint]:
        """Samples of the speed channel through `tracker`; returns the new points.

        A gap in the samples (``new_segment``) is the tracker's to handle; the operating
        point carries on: after a jump (the next recording of a replay at another speed) the
        points around it are not steady, so nothing is judged across it.
        """
        if self.tracker is None:
            return []
        return self.add_speed(self.tracker.push(samples, t0, new_segment))

    def add_speed(self, est: SpeedEstimate) -> list[OperatingPoint]:
        """Speed estimates in time order; returns the operating points they complete.

        With a load channel a point waits until the load of its time is known too: a
        tachometer's block and the load channel's block of the same stretch of time may
        arrive in either order.
        """
        for t, rpm in zip(est.t.tolist(), est.rpm.tolist(), strict=True):
            self._speed.append((t, rpm))
            self._pending.append((t, rpm))
        if est.line_ratio is not None:
            self._ratios.extend((t, math.log(r)) for t, r in zip(
                est.t.tolist(), est.line_ratio.tolist(), strict=True) if r > 0)
        if self.estimated_load and est.level is not None:
            self._add_levels(est)
        return self._release()

    def feed_level(self, samples: np.ndarray, t0: float, new_segment: bool = False) -> None:
        """Samples of the vibration whose mesh line's level is the load, where the speed
        comes from elsewhere (a tachometer): through `level_tracker`."""
        if self.level_tracker is not None:
            self._add_levels(self.level_tracker.push(samples, t0, new_segment))

    def _add_levels(self, est: SpeedEstimate) -> None:
        """Mesh levels in: each estimated load is the median of the last `LEVEL_SPAN` s.

        A floating grid is anchored on the first one for now, and once more on the first
        median over most of that span: the line's level wanders by several per cent over a
        second, and bins centred on one early estimate could put a steady load on their
        edge, where it flips between two bins, each learned piecemeal. A point keeps its bin
        as the grid moves while the median lies within three quarters of a bin of the first
        level (`Bins.key`), so nothing usually waits for the second anchor."""
        lines = est.lines if est.lines is not None else np.full((est.t.size, 1), np.nan)
        for t, v, amps in zip(est.t.tolist(), est.level.tolist(), lines, strict=True):
            if not math.isfinite(v):
                continue
            self._levels.append((t, v))
            self._lines.append(amps)
            while self._levels[0][0] <= t - LEVEL_SPAN:
                self._levels.popleft()
                self._lines.popleft()
            load = float(np.median([lv for _, lv in self._levels]))
            self._load.append((t, load))
            if self.bins.floating:
                self.bins.anchor(load, provisional=True)
            elif self.bins.provisional and t - self._levels[0][0] >= ANCHOR_SPAN * LEVEL_SPAN:
                self.bins.anchor(load)

    def _release(self) -> list[OperatingPoint]:
        out = []
        while self._pending:
            t, rpm = self._pending[0]
            # a load channel that stopped delivering holds no point back for long
            waiting = self.measured_load and not (self._load and self._load[-1][0] >= t) \
                and self._pending[-1][0] - t < self.settle + 1.0
            if waiting:
                break
            self._pending.popleft()
            out.append(self._add_point(t, rpm))
        self._trim()
        return out

    def feed_load(self, samples: np.ndarray, t0: float, fs: float) -> list[OperatingPoint]:
        """Samples of the load channel: its mean over each hop becomes a load estimate at the
        hop's end (non-finite samples left out); returns the new points."""
        if self._load_grid is None or self._load_grid[1] != fs:
            self._load_grid = [float(t0), float(fs), 0, 0.0, 0]  # t0, fs, n, Σx, count
        grid = self._load_grid
        n_hop = max(1, round(self.hop * fs))
        x = np.asarray(samples, dtype=np.float64)
        out, start = [], 0
        while start < x.size:
            take = min(x.size - start, n_hop - grid[2] % n_hop)
            part = x[start:start + take]
            ok = np.isfinite(part)
            grid[2] += take
            grid[3] += float(part[ok].sum())
            grid[4] += int(ok.sum())
            start += take
            if grid[2] % n_hop == 0:
                if grid[4]:
                    out += self.add_load(grid[0] + grid[2] / fs, grid[3] / grid[4])
                grid[3], grid[4] = 0.0, 0
        return out

    def add_load(self, t: float, load: float) -> list[OperatingPoint]:
        """One load estimate (the mean of the load channel over a hop) at stream time ``t``.

        With no speed source the load paces the operating points; otherwise the next speed
        estimate takes it up.
        """
        self._load.append((float(t), float(load)))
        if self.speed_source != "none":
            return self._release()
        point = self._add_point(float(t), math.nan)
        self._trim()
        return [point]

    def _trim(self) -> None:
        if not self._points:
            return
        old = self._points[-1].t - self._history
        for q in (self._speed, self._load, self._ratios):
            while len(q) > 2 and q[0][0] < old:
                q.popleft()
        while len(self._points) > 2 and self._points[0].t < old:
            self._points.popleft()
            self._keys.popleft()

    def _current_load(self, t: float) -> float | None:
        if self.constant_load is not None:
            return self.constant_load
        if not self._load:
            return None
        i = bisect.bisect_right([p[0] for p in self._load], t)
        return self._load[max(i - 1, 0)][1]

    def _add_point(self, t: float, rpm: float) -> OperatingPoint:
        speed = rpm if math.isfinite(rpm) else None
        load = self._current_load(t)  # a floating grid is anchored as its levels come in
        running = not (self.speed_source != "none" and (
            speed is None or (self.bins.nominal_rpm and
                              speed < self.min_speed * self.bins.nominal_rpm)))
        key = self.bins.key(speed, load, self._key) if running else None
        if key is not None:
            self._key = key
        steady = running and self._steady(t, key)
        b = self.bins.bin(key) if key is not None else None
        # a speed relative to the stream's start is no rpm: the point's bin says it
        point = OperatingPoint(t, None if self.bins.relative_speed else speed, load,
                               self.bins.load_units if load is not None else "",
                               self.speed_source if speed is not None else "none", steady,
                               b.label if b is not None and self.bins.binned else "")
        self._points.append(point)
        self._keys.append(key)
        return point

    def _steady(self, t: float, key: Key) -> bool:
        """Speed and load moved less than half a bin, and the bin held, over ``settle`` (over
        the estimates there are, three at least, when the stream is younger than that: the
        monitor usually starts on a rig that is already running)."""
        since = t - self.settle
        speeds = [v for s, v in self._speed if since <= s <= t]
        # an estimated load's scatter is not a load moving: its bin changing is
        loads = [] if self.estimated_load else [v for s, v in self._load if since <= s <= t]
        young = self._points[0].t > since if self._points else True
        if self.speed_source != "none" and (
                len(speeds) < (3 if young else 2) or not all(math.isfinite(v) for v in speeds)):
            return False
        if max(self.bins.spans(speeds, loads)) > 0.5:
            return False
        # every point of the span in this bin, and the span covered
        covered = False
        for p, k in zip(reversed(self._points), reversed(self._keys), strict=True):
            if p.t <= since:
                covered = True
                break
            if k != key:
                return False
        return covered or young or self.speed_source == "none"

    def mesh_lines(self, rpm: float | None) -> list[tuple[float, float]]:
        """The mesh harmonics whose level is the estimated load, at shaft speed ``rpm``: each
        one's frequency, Hz, and amplitude (the median of the last `LEVEL_SPAN` s), in the
        signal's units; none where the load is not estimated from them."""
        tracker = self.level_tracker or self.tracker
        if not (self.estimated_load and isinstance(tracker, MeshSpeed) and rpm and self._lines):
            return []
        amps = np.median(np.array(self._lines), axis=0)
        return [(h * tracker.teeth * rpm / 60.0, float(a)) for h, a in enumerate(amps, start=1)
                if math.isfinite(a)]

    def line_factor(self, t: float, window: float) -> float | None:
        """Log of how far the spectrum's lines stood above its floor around the window of
        ``window`` s ending at ``t``, against the speed reference (`SpeedEstimate.line_ratio`):
        the median of the estimates standing for times within `RATIO_SPAN` / 2 of its middle
        (those known yet); None without a spectrum tracker or an estimate there."""
        mid = t - 0.5 * window
        near = [r for s, r in self._ratios if abs(s - mid) <= 0.5 * RATIO_SPAN]
        return float(np.median(near)) if near else None

    # -- windows out --------------------------------------------------------------------------

    @property
    def latest(self) -> OperatingPoint | None:
        return self._points[-1] if self._points else None

    @property
    def margin(self) -> float:
        """How far past a window the operating point must be known to judge it, s: a ramp or
        a load step changes the features from its first instant, before the speed or load
        estimates have moved (an estimated load, a median over `LEVEL_SPAN`, half that
        later)."""
        return 0.5 * self.settle + (0.5 * LEVEL_SPAN if self.estimated_load else 0.0)

    @property
    def covered(self) -> float:
        """Stream time up to which the operating point is known, s (inf when fixed)."""
        if self.fixed:
            return math.inf
        return self._points[-1].t if self._points else -math.inf

    @property
    def stale(self) -> float:
        """A point this much older than a window says nothing of it (its source stalled), s."""
        return max(self.settle, 1.0)

    def regime(self, t: float, window: float = 0.0) -> Regime:
        """Where the window ``[t − window, t]`` falls: in the bin of the points from `margin`
        before it to `margin` after it when they are all steady and in one bin, else in none;
        its point is the latest at or before ``t`` (the first one while none is that old)."""
        if self.fixed:
            key = self.bins.key(None, self.constant_load)
            b = self.bins.bin(key)
            units = self.bins.load_units if self.constant_load is not None else ""
            return Regime(OperatingPoint(t, None, self.constant_load, units, "none", True,
                                         b.label if self.bins.binned else ""), b)
        if not self._points:
            return Regime(OperatingPoint(t, steady=False), None)
        times = [p.t for p in self._points]
        i = max(bisect.bisect_right(times, t) - 1, 0)
        point, key = self._points[i], self._keys[i]
        lo = bisect.bisect_left(times, t - window - self.margin)
        hi = bisect.bisect_right(times, t + self.margin)
        around = [(self._points[j], self._keys[j]) for j in range(lo, hi)] or [(point, key)]
        steady = all(p.steady and k == key for p, k in around)
        if not steady or key is None or point.t < t - self.stale:
            return Regime(point, None)
        return Regime(point, self.bins.bin(key))


def operating_state(table: dict, *, teeth: int | None, nominal_rpm: float | None,
                    nominal_load: float | None, speed_kind: str | None, hop: float = 0.1,
                    file: str | None = None) -> OperatingState:
    """The `OperatingState` of a validated ``[operating]`` table.

    Parameters
    ----------
    table : dict
        The table, checked against `SPEC`.
    teeth, nominal_rpm, nominal_load
        What the profile knows of the rig (None where it does not; without a model, the
        nominal speed of the gear train); the table's non-zero values take precedence.
    speed_kind : str or None
        Kind of the speed channel (``"tacho"``, ``"vs"``, …), None when there is none.
    hop : float
        The channels' hop, s: the interval of the load estimates.
    """
    teeth = table["teeth"] or teeth
    nominal_rpm = table["nominal_rpm"] or nominal_rpm
    nominal_load = table["nominal_load"] or nominal_load
    source = table["speed"]
    if source == "auto":
        vibration = speed_kind in ("vs", "ae")
        source = ("tacho" if speed_kind == "tacho" else
                  "mesh" if vibration and teeth and nominal_rpm else
                  "spectrum" if vibration and nominal_rpm else "none")
    relative = source == "spectrum" and not nominal_rpm
    if relative:
        nominal_rpm = 1.0  # the speed of the reference spectrum, whatever it is in rpm
    if source != "none" and not nominal_rpm:
        raise ConfigError("a speed needs the nominal speed its bins are relative to: give "
                          "nominal_rpm (the profile has none)", file, "operating.nominal_rpm")
    if source == "mesh" and not teeth:
        raise ConfigError("mesh tracking needs the tooth count: give teeth (the profile has "
                          "none)", file, "operating.teeth")
    if source != "none" and speed_kind is None:
        raise ConfigError(f"speed = {source!r} needs a speed channel: name it in "
                          "speed_channel", file, "operating.speed_channel")
    if source == "tacho" and speed_kind != "tacho":
        raise ConfigError(f"speed = 'tacho' needs a tachometer channel, not a {speed_kind} "
                          "channel", file, "operating.speed_channel")
    if source in ("mesh", "spectrum") and speed_kind not in ("vs", "ae"):
        raise ConfigError(f"speed = {source!r} needs a vibration channel, not a {speed_kind} "
                          "channel", file, "operating.speed_channel")
    search = table["search"]
    if (len(search) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                    for v in search)
            or not 0 < search[0] < search[1] < 2 * search[0]):
        raise ConfigError(f"expected [lo, hi] with 0 < lo < hi < 2 lo, got {search!r}", file,
                          "operating.search")
    if source == "spectrum" and not search[0] < 1 < search[1]:
        raise ConfigError(f"speed = 'spectrum' finds the speed relative to the nominal: the "
                          f"search must hold 1, got {search!r}", file, "operating.search")
    has_load = bool(table["load_channel"]) or table["load"] is not None
    estimate = table["load_estimate"]
    measured = source == "mesh" or (source == "tacho" and bool(teeth))
    if estimate == "auto":
        estimate = "none" if has_load else "mesh" if measured else "common"
    if estimate == "mesh" and not measured:
        raise ConfigError("the load is estimated from the mesh line at teeth × the shaft "
                          "speed: load_estimate = 'mesh' needs speed = 'mesh', or a "
                          "tachometer and teeth", file, "operating.load_estimate")
    if estimate in ("mesh", "common") and has_load:
        raise ConfigError(f"the load is given (load_channel or load): load_estimate = "
                          f"{estimate!r} goes without them", file, "operating.load_estimate")
    if estimate == "mesh":
        bins = Bins(nominal_rpm, table["speed_bin"], None, table["load_estimate_bin"],
                    MESH_LEVEL, "log")
    else:
        bins = Bins(nominal_rpm if source != "none" else None, table["speed_bin"],
                    nominal_load if has_load else None, table["load_bin"], table["load_units"],
                    relative_speed=relative)
    if has_load and table["load_bin"] > 0 and not nominal_load:
        raise ConfigError("load bins need the nominal load they are relative to: give "
                          "nominal_load, or load_bin = 0", file, "operating.nominal_load")
    state = OperatingState(bins, source, table["settle"], table["min_speed"], table["load"],
                           measured_load=bool(table["load_channel"]),
                           estimated_load=estimate == "mesh" and bins.floating,
                           hop=hop)
    if estimate in ("mesh", "common"):
        state.common_bound = math.log1p(table["load_estimate_bin"])
    lo, hi = float(search[0]), float(search[1])
    # a speed relative to the first seconds': they may lie anywhere from lo to hi × nominal
    state.teeth, state.search = teeth, ((lo / hi, hi / lo) if relative else (lo, hi))
    return state
