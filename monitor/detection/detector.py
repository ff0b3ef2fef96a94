"""The alarm detector: normal / alert / danger per channel, band and feature, and sensor faults.

Every band feature of a channel is watched by up to four tests, each with its own state, and
its level is the highest of them:

- **rise** and **fall**: one window beyond a limit (`monitor.detection.thresholds`), with

  - *on-delay / off-delay*: a level rises only after ``on_delay`` consecutive windows beyond
    its limit, and falls only after ``off_delay`` consecutive windows back past its clear level;
  - *hysteresis*: the clear level lies back from the limit by the feature's own spread
    (`Thresholds.clear`), or by the spread it shows now where that is wider (the standard
    deviation of its log over the last `RECENT` windows that share no sample: not a robust
    measure on purpose, since a new state's scatter must widen the clearance before it is
    the majority of the windows), so a feature hovering at a limit does not chatter,
    however much a defect makes it scatter or wander;
- **CUSUM** rise and fall (`monitor.detection.sequential`): the evidence of a small shift
  that lasts, over windows that share no sample; it raises ``alert``.

**Latching** (optional) holds a raised level, even once the value is back to normal, until
`Detector.acknowledge` releases it.

Every window is judged in its **context** (`Context`): the limits of the operating bin it
falls in, or none while the channel learns that bin, waits for a command to learn it, or the
operating point moves (`monitor.events.MODES`). A window not judged changes no level; a new
set of limits (another bin, a new baseline) restarts the pending delays and the CUSUM's
evidence, and levels are judged on against the new limits.

Channel health (`monitor.detection.health`) gates it all: when a channel's health is not
``"ok"`` the detector raises one ``sensor_fault`` alarm whose reason is the health state,
freezes the band levels (pending delays restart) and evaluates no window until health is
``"ok"`` again, when a closing alarm returns the channel to its band level.

Every band of a window is judged as soon as that band has finished it (a batch's lead rows,
`monitor.dsp.features.FeatureBatch.lead`), so an alarm in a high band never waits for the
deepest band's long filter; each band's window is judged once.

Every level change is one `monitor.events.Alarm`, id ``"<rig>/<channel>/<seq>"`` with ``seq``
counting on from the start the daemon restores from its journal. The alarm timeline depends
only on the input (no clock but ``Alarm.wall_time``). Rising alarms say which way the feature
moved and by what ratio of its baseline, and with a profile name the most likely defect: the
nearest model signature to the ratios to the reference level
(`monitor.detection.thresholds.Thresholds.diagnose`) of the alarm's window in the bands
already finished with it, and of the latest window surely finished in the others
(`monitor.dsp.pipeline.ChannelPipeline.trailing`), so the guess does not depend on block sizes.

Usage (the daemon's loop)::

    det = Detector("paper-rig", DetectorSettings(on_delay=2))
    det.add_channel("vs", pipeline.bands, window=0.2, hop=0.1, seq=journal_next_seq,
                    trailing=pipeline.trailing)
    det.set_thresholds("vs", th)                   # or a context per window, see update
    det.load_state(saved)                          # latched alarms across a restart
    for block in source:
        health = monitor_health.update(block.samples, block.t0, block.new_segment)
        batch = pipeline.push(clean(block.samples), block.t0, block.new_segment)
        for alarm in det.update("vs", batch, health, t=block.t0):
            publish(alarm)
    det.acknowledge("vs")                          # returns the releasing alarms
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from monitor.dsp.bands import Band
from monitor.errors import ConfigError
from monitor.events import FEATURES, HEALTH, MODES, Alarm, ChannelState, Level, OperatingPoint
from monitor.schema import Field, check

from .common_factor import LoadResponse, allowed, common_factor
from .sequential import Cusum
from .thresholds import Thresholds
from .window_tests import CUSUM_FALL, CUSUM_RISE, NO_CUSUM, RECENT, RISE, cause, judge, reported

STATE_SCHEMA = "gearwatch.detector/2"

#: Windows whose median a defect guess takes: one window alone strays too far in a deep band
#: (a few cycles of it per window).
GUESS_WINDOWS = 2

_DIRECTION = ("rise", "fall", "rise", "fall")
_TEST = ("window", "window", "cusum", "cusum")


@dataclass(frozen=True)
class DetectorSettings:
    """How levels rise and fall; the daemon config's ``[detector]`` table maps onto it.

    Attributes
    ----------
    on_delay, off_delay : int
        Consecutive windows (hops) needed to raise, and to lower, a level; ≥ 1.
    latch : bool
        Hold raised levels until acknowledged.
    """

    on_delay: int = 2
    off_delay: int = 3
    latch: bool = False

    def __post_init__(self):
        for k in ("on_delay", "off_delay"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"expected a whole number of windows >= 1, got {v!r}",
                                  key=f"detector.{k}")


#: How far the spectrum's lines must move above its floor (log units; `Context.lines`) to
#: be taken for a load change: beyond the few per cent their estimate scatters by.
LINES_MOVED = 0.06
#: How far a whole window's bands must move from those of the whole window before (the
#: median of their features' log ratios) to be taken for a load on the move, which may move
#: as far again by the next window: beyond the per cent or two they move by at a steady
#: load, and the 5 % they seldom reach.
FACTOR_STEP = 0.08


class Context(NamedTuple):
    """How one window of a channel is to be treated.

    Attributes
    ----------
    thresholds : Thresholds or None
        The limits to judge it by; None: it is not judged.
    mode : str
        One of `monitor.events.MODES`.
    point : OperatingPoint or None
        The operating point of the window.
    progress : float
        Fraction of the bin's baseline learned (1 when armed).
    note : str
        Why a bin is not armed, for a person (``"unlearned: load about ×1.3 of the learned
        bins"``); ``""`` when there is nothing to say.
    lines : float, optional
        Log of how far the spectrum's lines moved above its floor against the bin's
        baseline, where known: a load change lifts or lowers the lines a gear's mesh makes,
        not the floor between them. A window judged over its bands' common factor is
        judged over this one where it moved the same way as they and further, once it
        moved `LINES_MOVED` or more and until it is back within half of that.
    """

    thresholds: Thresholds | None
    mode: str = "armed"
    point: OperatingPoint | None = None
    progress: float = 1.0
    note: str = ""
    lines: float | None = None


class _Channel:
    """Level state of one channel; arrays are ``(4, n_bands, 3)``: tests × band features."""

    def __init__(self, name: str, bands: tuple[Band, ...], window: float, hop: float,
                 settings: DetectorSettings, seq: int, trailing: np.ndarray | None,
                 floor: float, normalise: float = 0.0, response: LoadResponse | None = None):
        self.name, self.bands, self.window, self.settings = name, tuple(bands), window, settings
        self.hop, self.floor, self.normalise, self.response = hop, floor, normalise, response
        self.common = 0.0  # log of the last whole window's common factor (`common_factor`)
        self.before: np.ndarray | None = None  # the features of the last whole window
        self.step = 0.0  # how far they moved from the whole window before, where a load did
        self.lines_moved = False  # the spectrum's lines moved as a load moves them (`Context`)
        self.hops_per_window = max(1, round(window / hop))
        n = len(self.bands)
        self.trailing = np.zeros((n, n), np.int64) if trailing is None else np.asarray(
            trailing, np.int64)
        if self.trailing.shape != (n, n) or self.trailing.min(initial=0) < 0:
            raise ValueError(f"trailing must be ({n}, {n}) whole numbers >= 0, got "
                             f"{self.trailing.tolist()}")
        self.recent: list[tuple[float, np.ndarray]] = []  # last windows' values, oldest first
        self.history = np.full((RECENT, n, len(FEATURES)), np.nan)  # log values, a ring
        self.spread = np.zeros((n, len(FEATURES)))  # the spread the features show now
        self.next = np.zeros(1, np.int64)  # [0]: independent windows taken into `history`
        self.thresholds: Thresholds | None = None  # the limits in force
        self.fixed: Thresholds | None = None  # set_thresholds: the context without a callable
        self.cusum: Cusum | None = None
        self.saved_cusum: dict | None = None  # restored evidence, for its bin's limits
        self.context = Context(None, "learning", None, 0.0)
        self.seq = int(seq)
        self.t: float | None = None
        self.fault: str | None = None
        self.reset_levels()

    def reset_levels(self) -> None:
        shape = (4, len(self.bands), len(FEATURES))
        self.level = np.zeros(shape, dtype=np.int64)
        self.on = np.zeros(shape, dtype=np.int64)
        self.off = np.zeros(shape, dtype=np.int64)
        self.latched = np.zeros(shape[1:], dtype=np.int64)
        self.latched_test = np.zeros(shape[1:], dtype=np.int64)  # which test a latch held

    @property
    def reported(self) -> np.ndarray:
        return reported(self.level, self.latched)

    def cause(self) -> np.ndarray:
        """Which test holds each band feature's reported level (a latch: the one it held)."""
        return cause(self.level, self.latched, self.latched_test)

    def remember(self, t: float, v: np.ndarray, fresh: np.ndarray) -> None:
        """Keep the newly finished band values of the window ending at ``t``."""
        for rt, rv in reversed(self.recent):
            if rt == t:  # a window's end time is computed the same way each time it comes
                rv[fresh] = v[fresh]
                return
        self.recent.append((t, np.where(fresh[:, None], v, np.nan)))
        del self.recent[: -(self.trailing.max(initial=0) + GUESS_WINDOWS + 2)]

    def signature(self, t: float, b: int) -> np.ndarray:
        """Values (n_bands, 3) a defect guess for band ``b``'s window ending at ``t`` takes:
        each band's median over `GUESS_WINDOWS` windows up to the one ``trailing[b]`` windows
        back (NaN where none is held)."""
        at = next(i for i in range(len(self.recent) - 1, -1, -1) if self.recent[i][0] == t)
        rows = at - self.trailing[b][:, None] - np.arange(GUESS_WINDOWS)  # (n_bands, windows)
        held = np.stack([v for _, v in self.recent])[np.maximum(rows, 0),
                                                     np.arange(len(self.bands))[:, None]]
        held[rows < 0] = np.nan  # before the first window held
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a band not in yet
            return np.nanmedian(held, axis=1)

    @property
    def band_level(self) -> Level:
        return Level(int(self.reported.max(initial=0)))

    def arm(self, th: Thresholds | None) -> None:
        """Judge from now on by ``th``: pending delays and the CUSUM's evidence restart.

        A CUSUM side that was signalling starts its new evidence at its decision interval, so
        its level holds until the new limits' windows say otherwise (no clear-and-raise again
        each time the operating bin changes under a shift that persists).
        """
        if th is self.thresholds:
            return
        self.thresholds = th
        self.on[:] = 0
        self.off[:] = 0
        self.cusum = None
        if th is not None and (np.isfinite(th.h_up).any() or np.isfinite(th.h_down).any()):
            self.cusum = Cusum((th.k_up, th.k_down),
                               (np.where(np.isfinite(th.scale_up), th.h_up, np.nan),
                                np.where(np.isfinite(th.scale_down), th.h_down, np.nan)))
            saved = self.saved_cusum
            self.saved_cusum = None
            if saved is not None and saved.get("bin") == _bin_label(th):
                self.cusum.load_state(saved)
            else:
                self.cusum.hold(self.level[CUSUM_RISE] > 0, self.level[CUSUM_FALL] > 0)
        # the CUSUM's levels belong to its evidence: without it they are gone
        if self.cusum is None:
            self.level[CUSUM_RISE:] = 0
        else:
            self.level[CUSUM_RISE] = self.cusum.signal[0]
            self.level[CUSUM_FALL] = self.cusum.signal[1]


def _bin_label(th: Thresholds) -> str:
    return th.bin.label if th.bin is not None else ""


class Detector:
    """Alarm levels of every channel of a rig.

    Parameters
    ----------
    rig : str
        Rig name, the first part of every alarm id.
    settings : DetectorSettings
        Default for channels added without their own.
    clock : callable
        Source of `Alarm.wall_time` (Unix s); the only wall-clock input.
    """

    def __init__(self, rig: str, settings: DetectorSettings = DetectorSettings(),
                 clock: Callable[[], float] = time.time):
        self.rig, self.settings, self._clock = rig, settings, clock
        self._channels: dict[str, _Channel] = {}

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(self._channels)

    def add_channel(self, name: str, bands: Iterable[Band], window: float, hop: float,
                    thresholds: Thresholds | None = None, seq: int = 0,
                    settings: DetectorSettings | None = None,
                    trailing: np.ndarray | None = None, floor: float = 0.0,
                    normalise: float = 0.0, response: LoadResponse | None = None) -> None:
        """Watch channel ``name``.

        Parameters
        ----------
        bands : iterable of Band
            The pipeline's bands, in order.
        window, hop : float
            Feature window length and hop, s (the window is carried by every alarm).
        thresholds : Thresholds, optional
            The limits of every window (`set_thresholds`); else each `update` gives them.
        seq : int
            Sequence number of the channel's next alarm.
        settings : DetectorSettings, optional
            Overrides the detector's default for this channel.
        trailing : ndarray of int, shape (n_bands, n_bands), optional
            The pipeline's `monitor.dsp.pipeline.ChannelPipeline.trailing`: which earlier
            window of each band a defect guess takes; default the alarm's own window.
        floor : float
            Feature values at or below it (half an ADC step: nothing measured) are no
            evidence of a fall: a sensor that goes dead is the health check's to report.
        normalise : float
            Judge each window's features over their common factor
            (`monitor.detection.common_factor`; of bands, that of the whole window before,
            and where they moved by `FACTOR_STEP` or more from the one before, every factor
            on to as far again; of a TSA's indicators, their own), up to this far from 1
            (log units; 0: not at all), less the allowance a load change of that factor
            makes each band: what a load the rig does not measure does to every band is
            taken out, what a defect does to some bands and not others is left. A common
            factor beyond it is no load change within an operating bin (the bin would
            change), so no more than it is taken out.
        response : LoadResponse, optional
            How the features follow the load (an order channel's indicators); default: as
            bands do, each with power 1 and all of them carriers of the common factor.
        """
        if name in self._channels:
            raise ConfigError(f"channel {name!r} is already watched", key="channels")
        ch = _Channel(name, tuple(bands), float(window), float(hop), settings or self.settings,
                      seq, trailing, float(floor), float(normalise), response)
        self._channels[name] = ch
        if thresholds is not None:
            self.set_thresholds(name, thresholds)

    def _channel(self, name: str) -> _Channel:
        try:
            return self._channels[name]
        except KeyError:
            raise ConfigError(f"no channel {name!r}; watched channels are "
                              f"{', '.join(self._channels) or 'none'}", key="channels") from None

    def set_thresholds(self, channel: str, thresholds: Thresholds) -> None:
        """Judge every window of a channel by ``thresholds`` (an `update` without context)."""
        ch = self._channel(channel)
        if tuple(b.name for b in thresholds.bands) != tuple(b.name for b in ch.bands):
            raise ConfigError(f"thresholds for bands {[b.name for b in thresholds.bands]} do "
                              f"not fit channel {channel!r} with bands "
                              f"{[b.name for b in ch.bands]}", key=f"channels.{channel}")
        ch.fixed = thresholds
        ch.arm(thresholds)
        ch.context = Context(thresholds)

    def thresholds(self, channel: str) -> Thresholds | None:
        """The limits the channel's latest window was judged by (None: none yet)."""
        return self._channel(channel).thresholds

    # -- evaluation ---------------------------------------------------------------------------

    def update(self, channel: str, batch, health: str = "ok", t: float | None = None,
               context: Callable[[float], Context] | None = None) -> list[Alarm]:
        """Evaluate one `monitor.dsp.features.FeatureBatch` of ``channel`` under ``health``.

        Parameters
        ----------
        batch : FeatureBatch
            Windows of one push: ``t`` (n,) window ends in s, ``peak``/``p2p``/``rms``
            (n, n_bands), ``bands``; may hold no window. Its lead rows are judged too, and
            of every row only the ``fresh`` values.
        health : str
            One of `monitor.events.HEALTH` for the block the batch came from.
        t : float, optional
            Stream time of the block, s; stamps sensor-fault alarms (default: the batch's
            first window end, else the last time seen).
        context : callable, optional
            ``context(t_end) -> Context`` for each window; default the limits of
            `set_thresholds` (no window is judged before they are set).

        Returns
        -------
        list of Alarm
            In time order; within a window in band, then feature order.
        """
        ch = self._channel(channel)
        if health not in HEALTH:
            raise ValueError(f"health must be one of {HEALTH}, got {health!r}")
        windows = _windows(batch)
        if t is None:
            t = windows[0][0] if windows else (ch.t if ch.t is not None else 0.0)
        alarms = []
        if health != "ok":
            if ch.fault is None:
                alarms.append(self._alarm(ch, t, Level.SENSOR_FAULT, ch.band_level,
                                          reason=health))
            ch.fault = health
            # Windows around a fault are not evidence either way: pending delays restart.
            ch.on[:] = 0
            ch.off[:] = 0
            ch.t = windows[-1][0] if windows else t
            return alarms
        if ch.fault is not None:
            alarms.append(self._alarm(ch, t, ch.band_level, Level.SENSOR_FAULT,
                                      reason=f"sensor ok again after {ch.fault}"))
            ch.fault = None
        if not windows:
            return alarms
        ch.t = windows[-1][0]
        if tuple(b.name for b in batch.bands) != tuple(b.name for b in ch.bands):
            raise ConfigError(f"feature bands {[b.name for b in batch.bands]} do not fit "
                              f"channel {channel!r}", key=f"channels.{channel}")
        for tw, v, fresh, whole in windows:
            ctx = context(tw) if context is not None else Context(
                ch.fixed, "armed" if ch.fixed is not None else "learning", None,
                1.0 if ch.fixed is not None else 0.0)
            if ctx.mode not in MODES:
                raise ValueError(f"mode must be one of {MODES}, got {ctx.mode!r}")
            ch.context = ctx
            th = ctx.thresholds
            common = None
            if ch.normalise and th is not None and th.source != "model":
                # bands over the common factor of the whole window before: a lead row's
                # bands, judged before the slower bands are in, see the factor the whole row
                # of a longer run of blocks sees; and they alone would take a defect for load
                if whole:
                    common = min(max(common_factor(v, th.reference, ch.response),
                                     -ch.normalise), ch.normalise)
                    if ch.response is None:
                        # the bands reach a load step through filters of different delays
                        # (the median of their moves, not the move of their median: where a
                        # defect moved half of them, the median jumps between the halves)
                        step = 0.0 if ch.before is None else common_factor(v, ch.before)
                        ch.before = v.copy()
                    else:
                        # a TSA's indicators come from one average, all at once: its row is
                        # judged over its own factor, which moves with a load step in it
                        step, ch.common = 0.0, common
                c = ch.common
                # where a gear's lines fill a few bands of many, the median of every band
                # does not follow a load change, which their height above the floor does
                lines = ctx.lines if ch.response is None and ctx.lines is not None else 0.0
                ch.lines_moved = abs(lines) >= LINES_MOVED * (0.5 if ch.lines_moved else 1.0)
                if ch.lines_moved and lines * c >= 0 and abs(lines) > abs(c):
                    c = min(max(lines, -ch.normalise), ch.normalise)
                # a load step moves the bands at slightly different moments: a window
                # judged over the factor of the one before, as the load moves, is allowed
                # every factor on to where that pace would take it
                moving = min(max(c + ch.step, -ch.normalise), ch.normalise) - c
                v = allowed(v, th.reference, c, ch.response, moving)
            ch.remember(tw, v, fresh)
            if th is None:
                continue
            held = ch.level.copy(), ch.latched.copy(), ch.latched_test.copy()
            ch.arm(ctx.thresholds)
            alarms.extend(self._step(ch, tw, v, fresh, ctx.point, held))
            if common is not None:
                ch.step, ch.common = (step if abs(step) >= FACTOR_STEP else 0.0), common
        return alarms

    def _step(self, ch: _Channel, t: float, v: np.ndarray, fresh: np.ndarray,
              point: OperatingPoint | None,
              held: tuple[np.ndarray, np.ndarray, np.ndarray]) -> list[Alarm]:
        """Judge one window; ``held``: the channel's level, latched and latched_test arrays
        before it (and before its limits were armed)."""
        th, s = ch.thresholds, ch.settings
        level, latched, latched_test = held
        independent = round(t / ch.hop) % ch.hops_per_window == 0
        cusum = ch.cusum or NO_CUSUM
        if not judge(v, fresh, ch.floor, independent, ch.history, ch.next, ch.spread, th.clear,
                      float(th.spreads), th.alert, th.danger, th.alert_low, th.danger_low,
                      ch.level, ch.on, ch.off, s.on_delay, s.off_delay, ch.cusum is not None,
                      th.reference, th.scale_up, th.scale_down, *cusum.arrays, t, s.latch,
                      ch.latched, ch.latched_test, level, latched):
            return []  # the usual window: no level moved
        before = reported(level, latched)
        cause_before = cause(level, latched, latched_test)
        after = ch.reported
        cause_after = ch.cause()
        alarms = []
        for b, f in zip(*np.nonzero(after != before), strict=True):
            b, f = int(b), int(f)
            rising = after[b, f] > before[b, f]
            test = int(cause_after[b, f] if rising else cause_before[b, f])
            alarms.append(self._band_alarm(ch, t, b, f, v, Level(int(after[b, f])),
                                           Level(int(before[b, f])), test, point))
        return alarms

    def _band_alarm(self, ch: _Channel, t: float, b: int, f: int, v: np.ndarray | None,
                    level: Level, previous: Level, test: int,
                    point: OperatingPoint | None) -> Alarm:
        """The alarm of one band feature's change; ``v`` None means an acknowledgement."""
        th, band, feature = ch.thresholds, ch.bands[b], FEATURES[f]
        direction = _DIRECTION[test]
        common = {"band": band, "feature": feature, "source": th.source, "direction": direction,
                  "test": _TEST[test], "bin": point.bin or None if point else None,
                  "speed_rpm": point.speed_rpm if point else None,
                  "load": point.load if point else None}
        what = "baseline" if th.source != "model" else "the model's healthy level"
        if ch.normalise and th.source != "model":
            of = "every band" if ch.response is None else "its mesh harmonics"
            what += f" beyond what the factor common to {of} (×{math.exp(ch.common):.3g}) allows"
        if v is None:
            return self._alarm(ch, t, level, previous, reason="acknowledged", **common)
        value = float(v[b, f])
        ref = float(th.reference[b, f])
        ratio = value / ref if ref > 0 else None
        times = f"×{ratio:.3g} of {what}" if ratio is not None else "a level"
        # an order channel's indicator is one value per TSA (`monitor.dsp.indicators`)
        name = band.name if band.level == 0 else f"{feature} of {band.name}"
        if level > previous:
            defect = th.diagnose(ch.signature(t, b))
            if test in (CUSUM_RISE, CUSUM_FALL):
                side = test - CUSUM_RISE
                scale = (th.scale_up if side == 0 else th.scale_down)[b, f]
                mean = float(np.exp(ch.cusum.run_mean(side)[b, f] * scale))
                since = float(ch.cusum.since[side][b, f])
                k = (th.k_up if side == 0 else th.k_down)[b, f]
                threshold = ref * math.exp((k if side == 0 else -k) * scale)
                span = f" over {t - since + ch.window:.1f} s" if math.isfinite(since) else ""
                reason = (f"{name} has held ×{mean:.3g} of {what}{span}: a sustained "
                          f"{direction} (CUSUM)")
            else:
                limits = ((th.alert, th.danger) if direction == "rise"
                          else (th.alert_low, th.danger_low))
                threshold = float(limits[level == Level.DANGER][b, f])
                verb = "rose to" if direction == "rise" else "fell to"
                reason = (f"{name} {value:.4g} {verb} {times}, past the {level.label} level "
                          f"{threshold:.4g} ({th.source})")
            return self._alarm(ch, t, level, previous, value=value, threshold=float(threshold),
                               ratio=ratio, defect=defect, latched=ch.settings.latch,
                               reason=reason, **common)
        if test in (CUSUM_RISE, CUSUM_FALL):
            threshold = ref
            reason = f"{name} {value:.4g} ({times}): the sustained {direction} is over"
        else:
            # what the value came back past is the clear level of the level above the new one
            clear = float(th.clear[b, f])
            if direction == "rise":
                upper = th.danger if level == Level.ALERT else th.alert
                threshold = float(upper[b, f] * clear)
                reason = f"{name} {value:.4g} ({times}) fell below {threshold:.4g}"
            else:
                lower = th.danger_low if level == Level.ALERT else th.alert_low
                threshold = float(lower[b, f] / clear)
                reason = f"{name} {value:.4g} ({times}) rose above {threshold:.4g}"
        return self._alarm(ch, t, level, previous, value=value, threshold=threshold,
                           ratio=ratio, reason=reason, **common)

    def notice(self, channel: str, t: float, reason: str,
               point: OperatingPoint | None = None) -> Alarm:
        """The alarm that a new operating bin's baseline was refused (test ``"learning"``):
        no level changes, the notice only tells an operator what to look at."""
        return self._alarm(self._channel(channel), t, Level.NORMAL, Level.NORMAL,
                           reason=reason, test="learning",
                           bin=point.bin or None if point else None,
                           speed_rpm=point.speed_rpm if point else None,
                           load=point.load if point else None)

    def _alarm(self, ch: _Channel, t: float, level: Level, previous: Level, *, reason: str,
               band: Band | None = None, **fields) -> Alarm:
        seq = ch.seq
        ch.seq += 1
        return Alarm(id=f"{self.rig}/{ch.name}/{seq}", rig=self.rig, channel=ch.name, seq=seq,
                     t=float(t), window=ch.window, level=level.label, previous=previous.label,
                     band=band.name if band else None, f_lo=band.f_lo if band else None,
                     f_hi=band.f_hi if band else None, reason=reason,
                     wall_time=self._clock(), **fields)

    # -- operator actions and state -------------------------------------------------------------

    def acknowledge(self, channel: str | None = None, band: str | None = None,
                    feature: str | None = None) -> list[Alarm]:
        """Release latched levels matching the arguments (None matches all).

        Returns the alarms of every reported level that falls by it (to the live level), with
        reason ``"acknowledged"``, stamped with the channel's last stream time.
        """
        if feature is not None and feature not in FEATURES:
            raise ConfigError(f"feature must be one of {', '.join(FEATURES)}, got {feature!r}")
        names = [channel] if channel is not None else list(self._channels)
        alarms = []
        for name in names:
            ch = self._channel(name)
            rows = [i for i, b in enumerate(ch.bands) if band is None or b.name == band]
            if band is not None and not rows:
                raise ConfigError(f"channel {name!r} has no band {band!r}; its bands are "
                                  f"{', '.join(b.name for b in ch.bands)}")
            mask = np.zeros(ch.latched.shape, dtype=bool)
            mask[np.ix_(rows, [FEATURES.index(feature)] if feature else range(len(FEATURES)))] = 1
            before, cause = ch.reported, ch.cause()
            ch.latched[mask] = 0
            after = ch.reported
            if ch.thresholds is None:
                continue
            for b, f in zip(*np.nonzero(after != before), strict=True):
                alarms.append(self._band_alarm(ch, ch.t or 0.0, int(b), int(f), None,
                                               Level(int(after[b, f])), Level(int(before[b, f])),
                                               int(cause[b, f]), ch.context.point))
        return alarms

    def channel_state(self, channel: str, dropped_samples: int = 0,
                      lag: float = 0.0) -> ChannelState:
        """The channel's worst level, health, mode, bin and every band feature not normal."""
        ch = self._channel(channel)
        rep = ch.reported
        active = {f"{ch.bands[b].name}.{FEATURES[f]}": Level(int(rep[b, f])).label
                  for b, f in zip(*np.nonzero(rep), strict=True)}
        level = Level.SENSOR_FAULT if ch.fault else ch.band_level
        ctx = ch.context
        return ChannelState(channel, ch.t if ch.t is not None else 0.0, level.label,
                            ch.fault or "ok", int(dropped_samples), active, ctx.mode,
                            ctx.point.bin if ctx.point is not None else "", float(ctx.progress),
                            float(lag), ctx.note)

    def state_dict(self, channels: Iterable[str] | None = None) -> dict:
        """Everything needed to resume after a restart: levels, latches, delays, seq, faults,
        and the CUSUM's evidence with the bin it belongs to; of ``channels`` only (default:
        every channel)."""
        names = self._channels if channels is None else channels
        channels = {}
        for name in names:
            ch = self._channels[name]
            d = {"bands": [b.name for b in ch.bands], "seq": ch.seq, "t": ch.t,
                 "fault": ch.fault, "level": ch.level.tolist(), "latched": ch.latched.tolist(),
                 "latched_test": ch.latched_test.tolist(), "on": ch.on.tolist(),
                 "off": ch.off.tolist(), "cusum": None}
            if ch.cusum is not None:
                d["cusum"] = {**ch.cusum.state_dict(), "bin": _bin_label(ch.thresholds)}
            channels[name] = d
        return {"schema": STATE_SCHEMA, "rig": self.rig, "channels": channels}

    def load_state(self, d: dict, file: str | None = None) -> None:
        """Resume from `state_dict` output.

        Channels of the state that are no longer watched are ignored. A channel whose bands
        changed keeps only its sequence number (its levels refer to other bands). The sequence
        number never goes back: the larger of the stored and the configured one is kept.

        Raises
        ------
        ConfigError
            The state is malformed or of another rig.
        """
        top = check(d, _STATE, file)
        if top["schema"] != STATE_SCHEMA:
            raise ConfigError(f"expected schema {STATE_SCHEMA!r}, got {top['schema']!r}", file,
                              "schema")
        if top["rig"] != self.rig:
            raise ConfigError(f"state is of rig {top['rig']!r}, not {self.rig!r}", file, "rig")
        for name, raw in top["channels"].items():
            if name not in self._channels:
                continue
            key = f"channels.{name}"
            c = check(raw, _CHANNEL_STATE, file, key)
            if c["fault"] not in (None, *HEALTH[1:]):
                raise ConfigError(f"expected null or one of {', '.join(HEALTH[1:])}, got "
                                  f"{c['fault']!r}", file, f"{key}.fault")
            ch = self._channels[name]
            ch.seq = max(ch.seq, c["seq"])
            if c["bands"] != [b.name for b in ch.bands]:
                continue
            arrays = {}
            for k, shape, hi in (("level", ch.level.shape, 2), ("latched", ch.latched.shape, 2),
                                 ("latched_test", ch.latched.shape, 3),
                                 ("on", ch.on.shape, np.iinfo(np.int64).max),
                                 ("off", ch.off.shape, np.iinfo(np.int64).max)):
                a = _int_grid(c[k], shape)
                if a is None:
                    raise ConfigError(f"expected {' × '.join(map(str, shape))} whole numbers",
                                      file, f"{key}.{k}")
                if a.min() < 0 or a.max() > hi:
                    raise ConfigError(f"expected values in [0, {hi}]", file, f"{key}.{k}")
                arrays[k] = a
            ch.level, ch.latched, ch.latched_test, ch.on, ch.off = (
                arrays[k] for k in ("level", "latched", "latched_test", "on", "off"))
            ch.level[CUSUM_RISE:] = np.minimum(ch.level[CUSUM_RISE:], 1)
            ch.t, ch.fault = c["t"], c["fault"]
            ch.saved_cusum = c["cusum"] if isinstance(c["cusum"], dict) else None
            armed, ch.thresholds = ch.thresholds, None
            if armed is not None:
                ch.arm(armed)  # takes up the restored evidence if it is of this bin


    def restore_latches(self, channel: str, latched: Iterable[Alarm]) -> None:
        """Hold exactly the latched levels of ``latched`` (the journal's latest latched and
        unacknowledged alarm of every band feature): the journal is written before any
        other state, so it, not a saved state, says what is latched after a crash."""
        ch = self._channel(channel)
        names = [b.name for b in ch.bands]
        ch.latched[:] = 0
        for a in latched:
            if a.channel != channel or a.band not in names or a.feature not in FEATURES:
                continue
            b, f = names.index(a.band), FEATURES.index(a.feature)
            ch.latched[b, f] = max(ch.latched[b, f], min(int(Level.parse(a.level)), 2))
            test = (CUSUM_RISE if a.test == "cusum" else RISE) + (a.direction == "fall")
            ch.latched_test[b, f] = test


def _windows(batch) -> list[tuple[float, np.ndarray, np.ndarray, bool]]:
    """``(t, values (n_bands, 3), fresh (n_bands,), whole)`` of every window of a
    `monitor.dsp.features.FeatureBatch`, oldest first: its whole rows, then its lead rows."""
    out = []
    for part, whole in ((batch, True), (batch.lead, False)):
        if part is None or len(part.t) == 0:
            continue
        values = np.stack([np.asarray(getattr(part, f), dtype=np.float64) for f in FEATURES],
                          axis=-1)
        fresh = (np.ones(values.shape[:2], bool) if part.fresh is None
                 else np.asarray(part.fresh, bool))
        out.extend((t, v, f, whole) for t, v, f in zip(
            np.asarray(part.t, dtype=np.float64).tolist(), values, fresh, strict=True))
    return out


def _int_grid(x, shape: tuple[int, ...]) -> np.ndarray | None:
    """``x`` as an int64 array if it is nested lists of whole numbers of ``shape``."""
    try:
        a = np.array(x, dtype=object)
    except (ValueError, TypeError):
        return None
    if a.shape != tuple(shape):
        return None
    flat = a.reshape(-1).tolist()
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in flat):
        return None
    return np.array(flat, dtype=np.int64).reshape(shape)


_STATE = {"schema": Field(str), "rig": Field(str), "channels": Field(dict)}
_CHANNEL_STATE = {
    "bands": Field(list), "seq": Field(int, minimum=0),
    "t": Field((float, type(None))), "fault": Field((str, type(None))),
    "level": Field(list), "latched": Field(list), "latched_test": Field(list),
    "on": Field(list), "off": Field(list), "cusum": Field((dict, type(None)), default=None),
}
