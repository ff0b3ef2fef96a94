"""The records the detector emits and every output carries: `Alarm` and `ChannelState`.

Both are plain frozen dataclasses with a JSON form (`to_dict` / `from_dict`), so the
journal, Zenoh, CAN and rerun all speak of the same thing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import IntEnum
from typing import Any


class Level(IntEnum):
    """Alarm level of one band feature or of a channel; ordered by severity."""

    NORMAL = 0
    ALERT = 1
    DANGER = 2
    SENSOR_FAULT = 3

    @property
    def label(self) -> str:
        return self.name.lower()

    @classmethod
    def parse(cls, value: str | int | Level) -> Level:
        if isinstance(value, str):
            return cls[value.upper()]
        return cls(value)


FEATURES = ("peak", "p2p", "rms")
"""Band features: X1 Peak (max |s|), X2 Peak-to-Peak (max − min), X3 RMS."""

HEALTH = ("ok", "nonfinite", "flatline", "clipping", "gap", "source_error", "overload")
"""Channel health states. ``"overload"`` (the channel's processing lags behind real time by
more than ``[health] max_lag``) is reported in the channel's state only: its signal is good,
only late, so its alarms go on. Every other state but ``"ok"`` is a sensor fault."""

MODES = ("armed", "learning", "waiting", "transient")
"""What a channel's detector does with its windows now: ``armed`` judges them against the
levels of the current operating bin; ``learning`` learns that bin's baseline from them;
``waiting`` holds them (the bin is not learned and learning waits for a command); ``transient``
holds them while the operating point moves (a speed ramp, a load step)."""

DIRECTIONS = ("rise", "fall")
"""Which way a band feature left its baseline."""

TESTS = ("window", "cusum", "learning")
"""What raised a band alarm: one window beyond a limit, or the sequential test (CUSUM) that
accumulates a small persistent shift over many windows. ``"learning"`` marks the notice of a
baseline refused: a new operating bin whose features disagree with the bins learned before
(`monitor.detection.acceptance`); its level stays ``normal`` (nothing was judged), it is
journaled and sent like any alarm, and an operator who knows the gear healthy commands the
learn."""

SOURCES = ("model", "learned", "baseline")
"""Where a channel's levels come from: the model's absolute levels, a learned baseline times the
model's ratios, or the learned baseline alone with statistical limits (no model)."""


@dataclass(frozen=True)
class Alarm:
    """A change of alarm level of one (channel, band, feature), or a sensor fault.

    Attributes
    ----------
    id : str
        Unique and stable: ``"<rig>/<channel>/<seq>"``; receivers drop duplicates by it.
    rig, channel : str
    seq : int
        Per-channel alarm counter, from 0; survives a restart (journal).
    t : float
        Stream time of the end of the window that changed the level, s.
    window : float
        Window length, s (the window is ``[t - window, t]``).
    level, previous : str
        ``"normal"``, ``"alert"``, ``"danger"`` or ``"sensor_fault"``.
    band : str or None
        ``"d1"`` … ``"aL"``; None for a channel-wide sensor fault.
    f_lo, f_hi : float or None
        Band limits, Hz.
    feature : str or None
        ``"peak"``, ``"p2p"`` or ``"rms"``.
    value, threshold : float or None
        The feature value and the threshold it crossed, in the band signal's units.
    source : str or None
        One of `SOURCES`: ``"learned"`` (baseline × model ratio), ``"model"`` (absolute from
        the profile) or ``"baseline"`` (statistical limits around the learned baseline).
    defect : dict or None
        Most likely defect by nearest model signature: ``{"case", "type", "size", "distance"}``.
    reason : str
        Human-readable cause (health state for sensor faults).
    latched : bool
        True while the level is held until acknowledged.
    wall_time : float
        Unix time the alarm was raised, s.
    direction : str or None
        One of `DIRECTIONS`: the way the feature moved (for a clearing alarm, the way it had
        moved); None for sensor faults.
    test : str or None
        One of `TESTS`: what raised (or held) the level.
    ratio : float or None
        ``value`` over the baseline (reference) level of the feature.
    speed_rpm, load : float or None
        Operating point of the window (shaft speed, load in the rig's load units); None when
        unknown.
    bin : str or None
        Label of the operating bin whose baseline the window was judged against
        (``"1413 rpm"``, ``"1413 rpm, 1.3 N·m"``); None when the rig is not binned.
    """

    id: str
    rig: str
    channel: str
    seq: int
    t: float
    window: float
    level: str
    previous: str
    band: str | None = None
    f_lo: float | None = None
    f_hi: float | None = None
    feature: str | None = None
    value: float | None = None
    threshold: float | None = None
    source: str | None = None
    defect: dict[str, Any] | None = None
    reason: str = ""
    latched: bool = False
    wall_time: float = 0.0
    direction: str | None = None
    test: str | None = None
    ratio: float | None = None
    speed_rpm: float | None = None
    load: float | None = None
    bin: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Alarm:
        return cls(**d)


@dataclass(frozen=True)
class OperatingPoint:
    """The rig's operating state at stream time `t`: shaft speed and load.

    Attributes
    ----------
    t : float
        Stream time the estimate stands for, s.
    speed_rpm : float or None
        Speed of the driving shaft, rpm; None when unknown.
    load : float or None
        Load in `load_units` (torque, motor current or a fraction); None when unknown.
    load_units : str
        Units of `load` (``"N·m"``, ``"A"``, ``""``).
    speed_source : str
        How the speed was obtained: ``"tacho"`` (pulses of a tachometer channel), ``"mesh"``
        (the mesh line tracked in the vibration), ``"spectrum"`` (the lines of the
        vibration's spectrum against those of its first seconds), ``"config"`` (fixed) or
        ``"none"``.
    steady : bool
        False while the operating point moves faster than its bins allow (a ramp, a step).
    bin : str
        Label of the operating bin it falls in (``""`` when the rig is not binned).
    """

    t: float
    speed_rpm: float | None = None
    load: float | None = None
    load_units: str = ""
    speed_source: str = "none"
    steady: bool = True
    bin: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ChannelState:
    """The state of one channel at stream time `t`.

    Attributes
    ----------
    channel : str
    t : float
        Stream time of the last window evaluated, s.
    level : str
        Worst level over its bands and features (``"sensor_fault"`` when unhealthy).
    health : str
        One of `HEALTH`.
    dropped_samples : int
        Samples lost between the source and the pipeline since start; must stay 0.
    active : dict
        ``{"<band>.<feature>": level}`` for every band feature not normal.
    mode : str
        One of `MODES`: armed, learning, waiting or transient.
    bin : str
        Label of the operating bin the channel is in (``""`` when not binned).
    progress : float
        Fraction of the current bin's baseline learned, 0 … 1 (1 once armed).
    lag : float
        How far the channel's processing lags behind the acquisition clock, s.
    note : str
        Why the channel is not armed, for a person (``"unlearned: load about ×1.3 of the
        learned bins"``); ``""`` when there is nothing to say.
    storage : str
        What keeps the monitor from storing now, ``""`` when nothing: ``"disk full"`` (alarms
        wait in memory for the journal), ``"history degraded"`` (the trend history lost its
        store or windows), both joined by ``", "``. Detection and alarms go on.
    """

    channel: str
    t: float
    level: str
    health: str = "ok"
    dropped_samples: int = 0
    active: dict[str, str] = field(default_factory=dict)
    mode: str = "armed"
    bin: str = ""
    progress: float = 1.0
    lag: float = 0.0
    note: str = ""
    storage: str = ""

    @property
    def summary(self) -> str:
        """One line for a person: ``"learning at 1100 rpm (40 %)"``, ``"armed at 1487 rpm"``,
        ``"waiting at 1487 rpm, mesh level 0.2 — unlearned: load about ×1.2 of the learned
        bins"``."""
        where = f" at {self.bin}" if self.bin else ""
        note = f" — {self.note}" if self.note else ""
        if self.mode == "learning":
            return f"learning{where} ({self.progress:.0%}){note}"
        return f"{self.mode}{where}{note}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
