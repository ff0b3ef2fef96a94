"""The alarm detector: normal / alert / danger per channel, band and feature, and sensor faults.

For every band feature of a channel the detector keeps a level with the behaviour of the
reference monitoring systems:

- **hysteresis**: a level is held until the value falls below its threshold × (1 − h);
- **on-delay / off-delay**: a level rises only after ``on_delay`` consecutive windows above
  its threshold, and falls only after ``off_delay`` consecutive windows below its clear level;
- **latching** (optional): a raised level is held, even once the value is back to normal,
  until `Detector.acknowledge` releases it.

Channel health (`monitor.detection.health`) gates it all: when a channel's health is not
``"ok"`` the detector raises one ``sensor_fault`` alarm whose reason is the health state,
freezes the band levels (pending delays restart) and evaluates no window until health is
``"ok"`` again, when a closing alarm returns the channel to its band level.

Every band of a window is judged as soon as that band has finished it (a batch's lead rows,
`monitor.dsp.features.FeatureBatch.lead`), so an alarm in a high band never waits for the deepest
band's long filter; each band's window is judged once.

Every level change is one `monitor.events.Alarm`, id ``"<rig>/<channel>/<seq>"`` with ``seq``
counting on from the start the daemon restores from its journal. The alarm timeline depends
only on the input (no clock but ``Alarm.wall_time``). Rising alarms name the most likely defect:
the nearest model signature to the ratios to the reference level
(`monitor.detection.thresholds.Thresholds.diagnose`) of the alarm's window in the bands
already finished with it, and of the latest window surely finished in the others
(`monitor.dsp.pipeline.ChannelPipeline.trailing`), so the guess does not depend on block sizes.

Usage (the daemon's loop)::

    det = Detector("paper-rig", DetectorSettings(on_delay=2))
    det.add_channel("vs", pipeline.bands, window=0.2, thresholds=th, seq=journal_next_seq,
                    trailing=pipeline.trailing)
    det.load_state(saved)                          # latched alarms across a restart
    for block in source:
        health = monitor_health.update(block.samples, block.t0, block.new_segment)
        batch = pipeline.push(clean(block.samples), block.t0, block.new_segment)
        for alarm in det.update("vs", batch, health, t=block.t0):
            publish(alarm)
    det.acknowledge("vs")                          # returns the releasing alarms

In learned mode the channel is added with ``thresholds=None`` (health is still watched) and
`Detector.set_thresholds` arms it once the baseline is learned.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from monitor.dsp.bands import Band
from monitor.errors import ConfigError
from monitor.events import FEATURES, HEALTH, Alarm, ChannelState, Level
from monitor.schema import Field, check

from .thresholds import Thresholds

STATE_SCHEMA = "gearwatch.detector/1"


@dataclass(frozen=True)
class DetectorSettings:
    """How levels rise and fall; the daemon config's ``[detector]`` table maps onto it.

    Attributes
    ----------
    features : tuple of str
        Features that raise alarms (the paper found RMS the least telling on VS).
    hysteresis : float
        A level clears below threshold × (1 − hysteresis), 0 ≤ h < 1.
    on_delay, off_delay : int
        Consecutive windows (hops) needed to raise, and to lower, a level; ≥ 1.
    latch : bool
        Hold raised levels until acknowledged.
    """

    features: tuple[str, ...] = ("peak", "p2p")
    hysteresis: float = 0.05
    on_delay: int = 2
    off_delay: int = 3
    latch: bool = False

    def __post_init__(self):
        object.__setattr__(self, "features", tuple(self.features))
        if not self.features or any(f not in FEATURES for f in self.features):
            raise ConfigError(f"expected a non-empty list of {', '.join(FEATURES)}, got "
                              f"{list(self.features)!r}", key="detector.features")
        if not 0.0 <= self.hysteresis < 1.0:
            raise ConfigError(f"expected a number in [0, 1), got {self.hysteresis!r}",
                              key="detector.hysteresis")
        for k in ("on_delay", "off_delay"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"expected a whole number of windows >= 1, got {v!r}",
                                  key=f"detector.{k}")


class _Channel:
    """Level state of one channel; arrays ``(n_bands, 3)`` as in `monitor.detection.thresholds`."""

    def __init__(self, name: str, bands: tuple[Band, ...], window: float,
                 settings: DetectorSettings, seq: int, trailing: np.ndarray | None):
        self.name, self.bands, self.window, self.settings = name, tuple(bands), window, settings
        n = len(self.bands)
        self.trailing = np.zeros((n, n), np.int64) if trailing is None else np.asarray(
            trailing, np.int64)
        if self.trailing.shape != (n, n) or self.trailing.min(initial=0) < 0:
            raise ValueError(f"trailing must be ({n}, {n}) whole numbers >= 0, got "
                             f"{self.trailing.tolist()}")
        self.recent: list[tuple[float, np.ndarray]] = []  # last windows' values, oldest first
        self.thresholds: Thresholds | None = None
        self.seq = int(seq)
        self.t: float | None = None
        self.fault: str | None = None
        self.enabled = np.zeros((len(self.bands), len(FEATURES)), dtype=bool)
        self.enabled[:, [FEATURES.index(f) for f in settings.features]] = True
        self.reset_levels()

    def reset_levels(self) -> None:
        shape = (len(self.bands), len(FEATURES))
        self.level = np.zeros(shape, dtype=np.int64)
        self.latched = np.zeros(shape, dtype=np.int64)
        self.on = np.zeros(shape, dtype=np.int64)
        self.off = np.zeros(shape, dtype=np.int64)

    @property
    def reported(self) -> np.ndarray:
        return np.maximum(self.level, self.latched)

    def remember(self, t: float, v: np.ndarray, fresh: np.ndarray) -> None:
        """Keep the newly finished band values of the window ending at ``t``."""
        for rt, rv in reversed(self.recent):
            if rt == t:  # a window's end time is computed the same way each time it comes
                rv[fresh] = v[fresh]
                return
        self.recent.append((t, np.where(fresh[:, None], v, np.nan)))
        del self.recent[: -(self.trailing.max(initial=0) + 3)]

    def signature(self, t: float, b: int) -> np.ndarray:
        """Values (n_bands, 3) a defect guess for band ``b``'s window ending at ``t`` takes:
        each band's window ``trailing[b]`` windows back (NaN where not held)."""
        at = next(i for i in range(len(self.recent) - 1, -1, -1) if self.recent[i][0] == t)
        out = np.full((len(self.bands), len(FEATURES)), np.nan)
        for c, back in enumerate(self.trailing[b]):
            if at - back >= 0:
                out[c] = self.recent[at - back][1][c]
        return out

    @property
    def band_level(self) -> Level:
        return Level(int(self.reported.max(initial=0)))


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

    def add_channel(self, name: str, bands: Iterable[Band], window: float,
                    thresholds: Thresholds | None = None, seq: int = 0,
                    settings: DetectorSettings | None = None,
                    trailing: np.ndarray | None = None) -> None:
        """Watch channel ``name``.

        Parameters
        ----------
        bands : iterable of Band
            The pipeline's bands, in order.
        window : float
            Feature window length, s (carried by every alarm).
        thresholds : Thresholds, optional
            None until a baseline is learned: only health is watched.
        seq : int
            Sequence number of the channel's next alarm.
        settings : DetectorSettings, optional
            Overrides the detector's default for this channel.
        trailing : ndarray of int, shape (n_bands, n_bands), optional
            The pipeline's `monitor.dsp.pipeline.ChannelPipeline.trailing`: which earlier window
            of each band a defect guess takes; default the alarm's own window in every band.
        """
        if name in self._channels:
            raise ConfigError(f"channel {name!r} is already watched", key="channels")
        ch = _Channel(name, tuple(bands), float(window), settings or self.settings, seq,
                      trailing)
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
        """Arm (or re-arm) a channel with new levels; its band levels restart at normal."""
        ch = self._channel(channel)
        if tuple(b.name for b in thresholds.bands) != tuple(b.name for b in ch.bands):
            raise ConfigError(f"thresholds for bands {[b.name for b in thresholds.bands]} do "
                              f"not fit channel {channel!r} with bands "
                              f"{[b.name for b in ch.bands]}", key=f"channels.{channel}")
        ch.thresholds = thresholds
        ch.reset_levels()

    def thresholds(self, channel: str) -> Thresholds | None:
        """The levels a channel is armed with (None while learning)."""
        return self._channel(channel).thresholds

    # -- evaluation ---------------------------------------------------------------------------

    def update(self, channel: str, batch, health: str = "ok",
               t: float | None = None) -> list[Alarm]:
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
        if windows:
            ch.t = windows[-1][0]
        if ch.thresholds is None or not windows:
            return alarms
        if tuple(b.name for b in batch.bands) != tuple(b.name for b in ch.bands):
            raise ConfigError(f"feature bands {[b.name for b in batch.bands]} do not fit "
                              f"channel {channel!r}", key=f"channels.{channel}")
        for tw, v, fresh in windows:
            ch.remember(tw, v, fresh)
            alarms.extend(self._step(ch, tw, v, fresh))
        return alarms

    def _step(self, ch: _Channel, t: float, v: np.ndarray, fresh: np.ndarray) -> list[Alarm]:
        th, s = ch.thresholds, ch.settings
        cur = ch.level
        keep = 1.0 - s.hysteresis
        to_danger = (v >= th.danger) | ((cur == 2) & (v >= th.danger * keep))
        to_alert = (v >= th.alert) | ((cur >= 1) & (v >= th.alert * keep))
        target = np.where(to_danger, 2, np.where(to_alert, 1, 0)) * ch.enabled
        target = np.where(np.isfinite(v), target, cur)  # a missing value changes nothing
        judged = fresh[:, None]  # bands judged on this window before are left as they are
        up, down = judged & (target > cur), judged & (target < cur)
        ch.on = np.where(judged, np.where(up, ch.on + 1, 0), ch.on)
        ch.off = np.where(judged, np.where(down, ch.off + 1, 0), ch.off)
        move = (up & (ch.on >= s.on_delay)) | (down & (ch.off >= s.off_delay))
        before = ch.reported
        ch.level = np.where(move, target, cur)
        ch.on[move] = 0
        ch.off[move] = 0
        if s.latch:
            ch.latched = np.maximum(ch.latched, ch.level)
        after = ch.reported
        alarms = []
        for b, f in zip(*np.nonzero(after != before), strict=True):
            alarms.append(self._band_alarm(ch, t, int(b), int(f), v, Level(int(after[b, f])),
                                           Level(int(before[b, f]))))
        return alarms

    def _band_alarm(self, ch: _Channel, t: float, b: int, f: int, v: np.ndarray | None,
                    level: Level, previous: Level) -> Alarm:
        """The alarm of one band feature's change; ``v`` None means an acknowledgement."""
        th, band, feature = ch.thresholds, ch.bands[b], FEATURES[f]
        common = {"band": band, "feature": feature, "source": th.source}
        if v is None:
            return self._alarm(ch, t, level, previous, reason="acknowledged", **common)
        value = float(v[b, f])
        if level > previous:
            threshold = float((th.alert if level == Level.ALERT else th.danger)[b, f])
            return self._alarm(ch, t, level, previous, value=value, threshold=threshold,
                               defect=th.diagnose(ch.signature(t, b)),
                               latched=ch.settings.latch,
                               reason=f"{feature} of {band.name} {value:.4g} reached the "
                                      f"{level.label} level {threshold:.4g} ({th.source})",
                               **common)
        # What the value fell below is the clear level of the level above the new one.
        upper = th.danger if level == Level.ALERT else th.alert
        threshold = float(upper[b, f] * (1.0 - ch.settings.hysteresis))
        return self._alarm(ch, t, level, previous, value=value, threshold=threshold,
                           reason=f"{feature} of {band.name} {value:.4g} fell below "
                                  f"{threshold:.4g}", **common)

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
            mask = np.zeros(ch.level.shape, dtype=bool)
            mask[np.ix_(rows, [FEATURES.index(feature)] if feature else range(len(FEATURES)))] = 1
            before = ch.reported
            ch.latched[mask] = 0
            after = ch.reported
            if ch.thresholds is None:
                continue
            for b, f in zip(*np.nonzero(after != before), strict=True):
                alarms.append(self._band_alarm(ch, ch.t or 0.0, int(b), int(f), None,
                                               Level(int(after[b, f])), Level(int(before[b, f]))))
        return alarms

    def channel_state(self, channel: str, dropped_samples: int = 0) -> ChannelState:
        """The channel's worst level, health and every band feature that is not normal."""
        ch = self._channel(channel)
        rep = ch.reported
        active = {f"{ch.bands[b].name}.{FEATURES[f]}": Level(int(rep[b, f])).label
                  for b, f in zip(*np.nonzero(rep), strict=True)}
        level = Level.SENSOR_FAULT if ch.fault else ch.band_level
        return ChannelState(channel, ch.t if ch.t is not None else 0.0, level.label,
                            ch.fault or "ok", int(dropped_samples), active)

    def state_dict(self) -> dict:
        """Everything needed to resume after a restart: levels, latches, delays, seq, faults."""
        return {"schema": STATE_SCHEMA, "rig": self.rig, "channels": {
            name: {"bands": [b.name for b in ch.bands], "seq": ch.seq, "t": ch.t,
                   "fault": ch.fault, "level": ch.level.tolist(), "latched": ch.latched.tolist(),
                   "on": ch.on.tolist(), "off": ch.off.tolist()}
            for name, ch in self._channels.items()}}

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
            for k in ("level", "latched", "on", "off"):
                a = _int_grid(c[k], ch.level.shape)
                if a is None:
                    raise ConfigError(f"expected {ch.level.shape[0]} rows of "
                                      f"{ch.level.shape[1]} whole numbers", file, f"{key}.{k}")
                lo, hi = (0, 2) if k in ("level", "latched") else (0, np.iinfo(np.int64).max)
                if a.min() < lo or a.max() > hi:
                    raise ConfigError(f"expected values in [{lo}, {hi}]", file, f"{key}.{k}")
                arrays[k] = a
            ch.level, ch.latched, ch.on, ch.off = (arrays[k] for k in ("level", "latched", "on",
                                                                          "off"))
            ch.t, ch.fault = c["t"], c["fault"]


def _windows(batch) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """``(t, values (n_bands, 3), fresh (n_bands,))`` of every window of a
    `monitor.dsp.features.FeatureBatch`, oldest first: its whole rows, then its lead rows."""
    out = []
    for part in (batch, batch.lead):
        if part is None or len(part.t) == 0:
            continue
        values = np.stack([np.asarray(getattr(part, f), dtype=np.float64) for f in FEATURES],
                          axis=-1)
        fresh = (np.ones(values.shape[:2], bool) if part.fresh is None
                 else np.asarray(part.fresh, bool))
        out.extend(zip(np.asarray(part.t, dtype=np.float64).tolist(), values, fresh,
                       strict=True))
    return out


def _int_grid(x, shape: tuple[int, int]) -> np.ndarray | None:
    """``x`` as an int64 array if it is a list of ``shape[0]`` lists of ``shape[1]`` ints."""
    ok = (isinstance(x, list) and len(x) == shape[0]
          and all(isinstance(r, list) and len(r) == shape[1] for r in x)
          and all(isinstance(v, int) and not isinstance(v, bool) for r in x for v in r))
    return np.array(x, dtype=np.int64) if ok else None


_STATE = {"schema": Field(str), "rig": Field(str), "channels": Field(dict)}
_CHANNEL_STATE = {
    "bands": Field(list), "seq": Field(int, minimum=0),
    "t": Field((float, type(None))), "fault": Field((str, type(None))),
    "level": Field(list), "latched": Field(list), "on": Field(list), "off": Field(list),
}
