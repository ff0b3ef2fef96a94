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

HEALTH = ("ok", "nonfinite", "flatline", "clipping", "gap", "source_error")
"""Channel health states; anything but ``"ok"`` is a sensor fault."""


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
        ``"learned"`` (baseline × model ratio) or ``"model"`` (absolute from the profile).
    defect : dict or None
        Most likely defect by nearest model signature: ``{"case", "type", "size", "distance"}``.
    reason : str
        Human-readable cause (health state for sensor faults).
    latched : bool
        True while the level is held until acknowledged.
    wall_time : float
        Unix time the alarm was raised, s.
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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Alarm:
        return cls(**d)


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
    """

    channel: str
    t: float
    level: str
    health: str = "ok"
    dropped_samples: int = 0
    active: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
