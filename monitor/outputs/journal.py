"""The durable alarm journal: every alarm is on disk before any output sends it.

A JSON-lines file, one record a line, each written with a single ``write``; alarms and
acknowledgements are ``fsync``'d before the call returns:

- ``{"schema": "gearwatch.journal/1"}`` — the first line;
- ``{"alarm": {...}}`` — an `Alarm` (`Alarm.to_dict`), in the order they were raised;
- ``{"delivered": {"output": name, "n": n}}`` — the output has the first ``n`` alarms;
- ``{"ack": {"id", "channel", "band", "feature", "by", "wall_time"}}`` — an acknowledgement
  (None fields match anything).

Each output has a delivery cursor: alarms reach an output in journal order, and the ones past
its cursor are sent when the link is back. A crash (SIGKILL mid-write) leaves at most a torn
last line; reopening drops it and truncates the file there, so the next append starts on a
fresh line. A crash between a send and its ``delivered`` record means that alarm is sent
again after the restart: receivers drop duplicates by `Alarm.id`.

Examples
--------
>>> j = Journal("alarms.jsonl")                                 # doctest: +SKIP
>>> j.register("zenoh"); j.append(alarm)                        # doctest: +SKIP
>>> [a.id for a in j.undelivered("zenoh")]                      # doctest: +SKIP
['paper/vs/0']
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from monitor.errors import GearwatchError
from monitor.events import Alarm

SCHEMA = "gearwatch.journal/1"

log = logging.getLogger(__name__)


class JournalError(GearwatchError):
    """The journal file is not a gearwatch journal, or is corrupt before its last line."""

    def __init__(self, message: str, path: str | Path, offset: int | None = None):
        self.message, self.path, self.offset = message, str(path), offset
        where = self.path if offset is None else f"{self.path} at byte {offset}"
        super().__init__(f"{where}: {message}")


def _matches(ack: dict, alarm: Alarm) -> bool:
    if ack["id"] is not None:
        return ack["id"] == alarm.id
    return all(
        ack[k] is None or ack[k] == getattr(alarm, k) for k in ("channel", "band", "feature")
    )


class Journal:
    """Append-only alarm journal with per-output delivery cursors.

    Parameters
    ----------
    path : str or Path
        The journal file; created (with its folder) when absent, reloaded when present.
        One `Journal` at a time may hold it (an exclusive lock until `close`).

    All methods are thread-safe: Zenoh queries read the history from another thread.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock = threading.Lock()
        self._alarms: list[Alarm] = []
        self._index: dict[str, int] = {}
        self._cursor: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}
        # (channel, band, feature) -> (position of its latest alarm, acknowledged since)
        self._latest: dict[tuple, list] = {}
        self._fd = -1
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
        except OSError as exc:
            raise JournalError(f"cannot open: {exc.strerror}", self.path) from None
        try:
            try:
                # two monitors appending to one journal would interleave their alarms
                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise JournalError("in use by another running monitor", self.path) from None
            self._load()
        except BaseException:
            self.close()
            raise

    # -- loading --------------------------------------------------------------------------

    def _load(self) -> None:
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        final = len(lines) - 1 if lines[-1] else len(lines) - 2  # index of the last record
        offset = 0
        for i, line in enumerate(lines[: final + 1]):
            try:
                record = json.loads(line)
                if i == 0 and record != {"schema": SCHEMA}:
                    raise JournalError(
                        f'not a gearwatch journal (the first line is not {{"schema": "{SCHEMA}"}})',
                        self.path,
                        0,
                    )
                self._apply(record)
            except JournalError:
                raise
            except (ValueError, TypeError, KeyError, AttributeError) as exc:
                if i < final:
                    raise JournalError(f"corrupt record ({exc})", self.path, offset) from None
                log.warning("%s: dropping the torn last record at byte %d", self.path, offset)
                os.truncate(self.path, offset)
                break
            offset += len(line) + 1
        else:
            if lines[-1]:
                # the last record is whole but lost its newline: end the line before appending
                os.write(self._fd, b"\n")
        if offset == 0:
            self._write({"schema": SCHEMA})

    def _apply(self, record: dict) -> None:
        ((kind, body),) = record.items()
        if kind == "alarm":
            self._add(Alarm.from_dict(body))
        elif kind == "delivered":
            self._cursor[body["output"]] = int(body["n"])
        elif kind == "ack":
            self._ack(body)
        elif kind != "schema":
            raise ValueError(f"unknown record {kind!r}")

    # -- state ----------------------------------------------------------------------------

    def _add(self, alarm: Alarm) -> None:
        pos = len(self._alarms)
        self._alarms.append(alarm)
        self._index[alarm.id] = pos
        self._last_seq[alarm.channel] = max(self._last_seq.get(alarm.channel, -1), alarm.seq)
        self._latest[(alarm.channel, alarm.band, alarm.feature)] = [pos, False]

    def _ack(self, ack: dict) -> None:
        for entry in self._latest.values():
            if _matches(ack, self._alarms[entry[0]]):
                entry[1] = True

    def _write(self, record: dict, sync: bool = True) -> None:
        line = json.dumps(record, separators=(",", ":"), allow_nan=True) + "\n"
        # one write per record: a crash tears at most this line
        os.write(self._fd, line.encode())
        if sync:
            os.fsync(self._fd)

    # -- public API -----------------------------------------------------------------------

    def append(self, alarm: Alarm) -> bool:
        """Store ``alarm`` durably; False (and nothing written) when its id is already in."""
        with self._lock:
            if alarm.id in self._index:
                return False
            self._write({"alarm": alarm.to_dict()})
            self._add(alarm)
            return True

    def register(self, output: str) -> None:
        """Give ``output`` a cursor if it has none: a new output starts at the journal's end."""
        with self._lock:
            if output not in self._cursor:
                self._cursor[output] = len(self._alarms)
                self._write({"delivered": {"output": output, "n": len(self._alarms)}})

    def undelivered(self, output: str) -> list[Alarm]:
        """Alarms ``output`` has not had yet, in journal order."""
        with self._lock:
            return self._alarms[self._cursor.get(output, 0) :]

    def pending(self, output: str) -> int:
        """How many alarms ``output`` has not had yet."""
        with self._lock:
            return len(self._alarms) - self._cursor.get(output, 0)

    def mark_delivered(self, output: str, alarm: Alarm) -> None:
        """Move the cursor of ``output`` past ``alarm`` (and every alarm before it)."""
        with self._lock:
            n = self._index[alarm.id] + 1
            if n > self._cursor.get(output, 0):
                self._cursor[output] = n
                # not synced: losing it to a power cut only means the alarm is sent again
                self._write({"delivered": {"output": output, "n": n}}, sync=False)

    def acknowledge(
        self,
        *,
        id: str | None = None,
        channel: str | None = None,
        band: str | None = None,
        feature: str | None = None,
        by: str = "",
    ) -> int:
        """Record an acknowledgement; return how many latched alarms it releases."""
        ack = {
            "id": id,
            "channel": channel,
            "band": band,
            "feature": feature,
            "by": by,
            "wall_time": time.time(),
        }
        with self._lock:
            released = sum(
                1
                for pos, acked in self._latest.values()
                if not acked and self._alarms[pos].latched and _matches(ack, self._alarms[pos])
            )
            self._write({"ack": ack})
            self._ack(ack)
            return released

    def last_seq(self, channel: str) -> int:
        """Highest alarm seq journaled for ``channel``; -1 when none (the next is this + 1)."""
        with self._lock:
            return self._last_seq.get(channel, -1)

    def latched(self) -> list[Alarm]:
        """The latest alarm of every band feature that is latched and not acknowledged."""
        with self._lock:
            return [
                self._alarms[pos]
                for pos, acked in sorted(self._latest.values())
                if self._alarms[pos].latched and not acked
            ]

    def replay(self) -> Iterator[Alarm]:
        """Every journaled alarm, oldest first (a snapshot: appends do not disturb it)."""
        with self._lock:
            alarms = list(self._alarms)
        return iter(alarms)

    def history(self, channel: str | None = None, limit: int | None = None) -> list[Alarm]:
        """The last ``limit`` alarms (all when None) of ``channel`` (all when None)."""
        with self._lock:
            alarms = [a for a in self._alarms if channel is None or a.channel == channel]
        return alarms[-limit:] if limit else alarms

    def __len__(self) -> int:
        return len(self._alarms)

    def close(self) -> None:
        """Close the file (every record is already on disk)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    # an owner that failed before closing it must not keep the file locked
    __del__ = close

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
