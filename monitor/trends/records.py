"""What one write of a trend store carries: windows, limits and alarms, with their JSON form.

Every time is Unix time, s. A *series group* is a channel (its band features) or the rig's
operating point (`OPERATING`); its *columns* name its series in storage order, e.g.
``("d1.peak", "d2.peak", …, "a6.rms")`` or ``("speed_rpm", "load")``.

`Batch.to_json` / `Batch.from_json` are what the spool keeps while a store is unreachable:
arrays as base64 of their little-endian bytes, so a spooled second is a few kB.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from monitor.dsp.bands import band_names
from monitor.events import FEATURES, HEALTH, MODES, Level

#: The series group of the rig's operating point (a name no channel may take).
OPERATING = "operating"
OPERATING_COLUMNS = ("speed_rpm", "load")
#: State columns of every row: codes into `Level`, `monitor.events.HEALTH` and
#: `monitor.events.MODES`; -1 (NULL in the store) where unknown, as on operating rows.
STATE = ("level", "health", "mode")


def band_columns(bands: Sequence[str]) -> tuple[str, ...]:
    """Columns of a channel with ``bands``: every band's Peak, then P2P, then RMS."""
    return tuple(f"{b}.{f}" for f in FEATURES for b in bands)


def limit_columns(n_bands: int) -> tuple[str, ...]:
    """Columns of a channel whose limits come as ``(n_bands, 3)`` arrays."""
    return band_columns(band_names(n_bands - 1))


def state_codes(level: str, health: str, mode: str) -> tuple[int, int, int]:
    """The `STATE` codes of a channel state."""
    return int(Level.parse(level)), HEALTH.index(health), MODES.index(mode)


def _pack(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    return {"dtype": a.dtype.str, "shape": list(a.shape),
            "data": base64.b64encode(a.tobytes()).decode()}


def _unpack(d: dict) -> np.ndarray:
    return np.frombuffer(base64.b64decode(d["data"]), np.dtype(d["dtype"])).reshape(d["shape"])


@dataclass
class Rows:
    """Windows of one series group.

    Attributes
    ----------
    group : str
    columns : tuple of str
    t : ndarray, shape (n,)
        Each window's end, Unix s, ascending.
    values : ndarray of float32, shape (n, len(columns))
    state : ndarray of int8, shape (n, len(STATE))
    """

    group: str
    columns: tuple[str, ...]
    t: np.ndarray
    values: np.ndarray
    state: np.ndarray

    def to_dict(self) -> dict:
        return {"group": self.group, "columns": list(self.columns), "t": _pack(self.t),
                "values": _pack(self.values), "state": _pack(self.state)}

    @classmethod
    def from_dict(cls, d: dict) -> Rows:
        return cls(d["group"], tuple(d["columns"]), _unpack(d["t"]), _unpack(d["values"]),
                   _unpack(d["state"]))


@dataclass
class Limits:
    """Alert and danger levels of a channel's columns from time ``t`` on (NaN: none)."""

    group: str
    columns: tuple[str, ...]
    t: float
    alert: np.ndarray
    danger: np.ndarray

    def to_dict(self) -> dict:
        return {"group": self.group, "columns": list(self.columns), "t": self.t,
                "alert": _pack(self.alert), "danger": _pack(self.danger)}

    @classmethod
    def from_dict(cls, d: dict) -> Limits:
        return cls(d["group"], tuple(d["columns"]), d["t"], _unpack(d["alert"]),
                   _unpack(d["danger"]))


@dataclass
class Batch:
    """Everything one transaction writes.

    Attributes
    ----------
    rig : str
    rows : list of Rows
        At most one per (group, columns), see `merged`.
    limits : list of Limits
    alarms : list of (float, dict)
        Each alarm's time on the trend clock (Unix s) and its `monitor.events.Alarm.to_dict`.
    """

    rig: str
    rows: list[Rows] = field(default_factory=list)
    limits: list[Limits] = field(default_factory=list)
    alarms: list[tuple[float, dict]] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.rows or self.limits or self.alarms)

    @classmethod
    def merged(cls, batches: Sequence[Batch]) -> Batch:
        """One batch of all of ``batches`` (of one rig), rows of a group joined in order."""
        out = cls(batches[0].rig)
        parts: dict[tuple, list[Rows]] = {}
        for b in batches:
            for r in b.rows:
                parts.setdefault((r.group, r.columns), []).append(r)
            out.limits += b.limits
            out.alarms += b.alarms
        for (group, columns), rs in parts.items():
            out.rows.append(Rows(group, columns, np.concatenate([r.t for r in rs]),
                                 np.concatenate([r.values for r in rs]),
                                 np.concatenate([r.state for r in rs])))
        return out

    def to_json(self) -> str:
        return json.dumps({"rig": self.rig, "rows": [r.to_dict() for r in self.rows],
                           "limits": [lim.to_dict() for lim in self.limits],
                           "alarms": self.alarms}, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> Batch:
        d = json.loads(text)
        return cls(d["rig"], [Rows.from_dict(r) for r in d["rows"]],
                   [Limits.from_dict(lim) for lim in d["limits"]],
                   [(t, a) for t, a in d["alarms"]])
