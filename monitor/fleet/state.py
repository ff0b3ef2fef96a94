"""What the fleet view knows of every rig: liveliness, operating point, channel states and
active alarms, each alarm counted once.

`Fleet` takes what arrives from Zenoh, in any order and as often as it comes (an alarm live,
then again from a rig's history after a reconnect, or sent twice by a rig that restarted):
alarms are told apart by rig, channel and seq, so none is shown twice, and a band feature's
level is the one of its latest alarm by seq, so an old alarm fetched late does not hide a
newer one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from monitor.events import Level


def operating_text(op: dict | None) -> str:
    """``"1480 rpm, bin 1487 rpm"``: the speed, the bin, and ``moving`` while not steady."""
    if not op:
        return ""
    speed = "" if op.get("speed_rpm") is None else f"{op['speed_rpm']:.0f} rpm"
    where = f"bin {op['bin']}" if op.get("bin") else ""
    moving = "moving" if op.get("steady") is False else ""
    return ", ".join(p for p in (speed, where, moving) if p)


def alarm_text(a: dict) -> str:
    """``"d2 peak danger ×2.10"``, ``"channel sensor_fault"``."""
    what = a["band"] or "channel"
    if a.get("feature"):
        what += f" {a['feature']}"
    ratio = "" if a.get("ratio") is None else f" ×{a['ratio']:.2f}"
    return f"{what} {a['level']}{ratio}"


def _worst_first(item: tuple[tuple, dict]) -> tuple:
    (_, band, feature), alarm = item
    return -Level.parse(alarm["level"]), band or "", feature or ""


@dataclass
class Seen:
    """The seqs of one channel's alarms handled: all up to `upto`, and those in `ahead`."""

    upto: int = -1
    ahead: set[int] = field(default_factory=set)

    def add(self, seq: int) -> bool:
        """Note ``seq``; False if it was handled before."""
        if seq <= self.upto or seq in self.ahead:
            return False
        self.ahead.add(seq)
        while self.upto + 1 in self.ahead:
            self.upto += 1
            self.ahead.remove(self.upto)
        return True


@dataclass
class Rig:
    """One rig as the fleet sees it."""

    name: str
    alive: bool = False
    since: float = 0.0  # Unix s: when it last appeared (alive) or vanished
    operating: dict | None = None
    channels: dict[str, dict] = field(default_factory=dict)  # channel -> its status entry
    # channel -> band -> feature -> [alert, danger] limits, and the baseline they stand on
    thresholds: dict[str, dict] = field(default_factory=dict)
    baselines: dict[str, dict] = field(default_factory=dict)
    active: dict[tuple[str, str | None, str | None], dict] = field(default_factory=dict)
    seen: dict[str, Seen] = field(default_factory=dict)
    latest: dict[tuple[str, str | None, str | None], int] = field(default_factory=dict)
    alarms: int = 0  # alarms shown

    def to_dict(self, now: float) -> dict[str, Any]:
        channels = sorted({*self.channels, *self.seen})
        return {
            "rig": self.name, "alive": self.alive, "since": self.since,
            "last_seen": 0.0 if self.alive else now - self.since,
            "operating": self.operating, "operating_text": operating_text(self.operating),
            "alarms": self.alarms,
            "channels": [
                {"channel": ch, **{k: self.channels.get(ch, {}).get(k) for k in
                                   ("level", "health", "mode", "bin", "progress", "lag",
                                    "storage", "note")},
                 "active": [{**{k: a.get(k) for k in ("id", "level", "band", "feature",
                                                      "value", "ratio", "reason", "t")},
                             "text": alarm_text(a)}
                            for key, a in sorted(self.active.items(), key=_worst_first)
                            if key[0] == ch]}
                for ch in channels],
        }


class Fleet:
    """The rigs seen, updated from any thread.

    Parameters
    ----------
    clock : callable
        Unix time, s.
    on_alarm : callable, optional
        ``on_alarm(alarm, received)``, called once per alarm (not for repeats) with its Unix
        arrival time.
    """

    def __init__(self, clock: Callable[[], float] = time.time,
                 on_alarm: Callable[[dict, float], None] | None = None):
        self.clock, self.on_alarm = clock, on_alarm
        self.rigs: dict[str, Rig] = {}
        self.lock = threading.Lock()
        self.changed = threading.Condition(self.lock)
        self.version = 0  # counts changes: a page waits on `changed` for the next one
        self.repeats = 0  # alarms received again and dropped

    def _rig(self, name: str) -> Rig:
        rig = self.rigs.get(name)
        if rig is None:
            rig = self.rigs[name] = Rig(name)
        return rig

    def _bump(self) -> None:
        self.version += 1
        self.changed.notify_all()

    def alive(self, rig: str, alive: bool) -> None:
        """The rig's liveliness token appeared (True) or vanished."""
        with self.lock:
            r = self._rig(rig)
            r.alive, r.since = alive, self.clock()
            self._bump()

    def alarm(self, alarm: dict) -> bool:
        """Take an alarm (`monitor.events.Alarm.to_dict`); False for a repeat."""
        received = self.clock()
        with self.lock:
            r = self._rig(alarm["rig"])
            ch, seq = alarm["channel"], int(alarm["seq"])
            if not r.seen.setdefault(ch, Seen()).add(seq):
                self.repeats += 1
                return False
            r.alarms += 1
            key = (ch, alarm.get("band"), alarm.get("feature"))
            if r.latest.get(key, -1) < seq:
                r.latest[key] = seq
                if Level.parse(alarm["level"]) > Level.NORMAL:
                    r.active[key] = alarm
                else:
                    r.active.pop(key, None)
            self._bump()
        if self.on_alarm is not None:
            self.on_alarm(alarm, received)
        return True

    def alive_rigs(self) -> list[str]:
        with self.lock:
            return [n for n, r in self.rigs.items() if r.alive]

    def upto(self, rig: str) -> dict[str, int]:
        """Per channel, the seq up to which every alarm of ``rig`` is handled (-1: none)."""
        with self.lock:
            r = self.rigs.get(rig)
            return {ch: s.upto for ch, s in r.seen.items()} if r else {}

    def status(self, status: dict) -> None:
        """Take a rig's status reply (its ``gearwatch/<rig>/status`` queryable)."""
        with self.lock:
            r = self._rig(status["rig"])
            r.channels = {ch: dict(st) for ch, st in (status.get("channels") or {}).items()}
            r.thresholds = status.get("thresholds") or {}
            r.baselines = status.get("baselines") or {}
            if status.get("operating") is not None:
                r.operating = status["operating"]
            self._bump()

    def operating(self, rig: str, point: dict) -> None:
        with self.lock:
            self._rig(rig).operating = point
            self._bump()

    def detail(self, rig: str) -> dict[str, Any] | None:
        """One rig as in `snapshot`, with its limits and baselines; None when never seen."""
        with self.lock:
            r = self.rigs.get(rig)
            if r is None:
                return None
            return {**r.to_dict(self.clock()), "version": self.version,
                    "thresholds": r.thresholds, "baselines": r.baselines}

    def snapshot(self) -> dict[str, Any]:
        """Every rig, sorted by name, as plain JSON data."""
        with self.lock:
            now = self.clock()
            return {"version": self.version, "time": now,
                    "rigs": [self.rigs[n].to_dict(now) for n in sorted(self.rigs)]}
