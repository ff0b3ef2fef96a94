"""`TrendStore`: the schema, writes, rollups, retention and queries every store shares.

Schema (the same tables and columns in SQLite and PostgreSQL, types mapped per dialect):

- ``trend_channels (id, rig, channel, columns)``: one row per series group of a rig (a
  channel, or ``operating``) and its column layout; a channel whose bands change gets a new
  id, so its older history keeps its own layout;
- ``trend_raw_<id> (t, level, health, mode, value)``: every window; ``value`` holds one float32
  per column;
- ``trend_1s_<id>``, ``trend_1m_<id>``, ``trend_1h_<id> (t, n, level, health, mode, agg)``: per
  bucket (``t`` its start) the count of windows ``n``, the highest state codes, and ``agg``,
  ``(columns, 3)`` float32: min, mean and max of each column;
- ``trend_limits (channel_id, t, alert, danger)``: the levels in force from ``t`` on, per
  column (NaN: none);
- ``trend_alarms (id, rig, channel, t, level, band, feature, value, threshold, alarm)``: every
  alarm, ``alarm`` its whole JSON.

State codes: ``level`` 0 normal, 1 alert, 2 danger, 3 sensor fault; ``health`` and ``mode`` the
position in `monitor.events.HEALTH` and `monitor.events.MODES`; NULL where unknown.

A write is one transaction: the windows, the buckets they touch at every aggregate level
(recomputed from the level below, so a crash never leaves a level ahead of the one it comes
from), limits and alarms, and once a minute the rows past each level's retention.
"""

from __future__ import annotations

import abc
import json
import math
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from monitor.errors import GearwatchError

from .levels import LEVELS, Level, choose_level, rollup
from .records import STATE, Batch, Limits, Rows

#: Seconds between two passes that delete what is past its retention.
RETAIN_EVERY = 60.0

_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS trend_channels (id {serial} PRIMARY KEY, rig {text} NOT NULL, "
    "channel {text} NOT NULL, columns {texts} NOT NULL, UNIQUE (rig, channel, columns))",
    "CREATE TABLE IF NOT EXISTS trend_limits (channel_id {int} NOT NULL, t {time} NOT NULL, "
    "alert {array} NOT NULL, danger {array} NOT NULL, PRIMARY KEY (channel_id, t))",
    "CREATE TABLE IF NOT EXISTS trend_alarms (id {text} PRIMARY KEY, rig {text} NOT NULL, "
    "channel {text} NOT NULL, t {time} NOT NULL, level {text} NOT NULL, band {text}, "
    "feature {text}, value {real}, threshold {real}, alarm {json} NOT NULL)",
    "CREATE INDEX IF NOT EXISTS trend_alarms_time ON trend_alarms (rig, channel, t)",
)
_RAW = ("CREATE TABLE IF NOT EXISTS {table} (t {time} PRIMARY KEY, level {code}, health {code}, "
        "mode {code}, value {array} NOT NULL){partitioned}")
_AGG = ("CREATE TABLE IF NOT EXISTS {table} (t {time} PRIMARY KEY, n {int} NOT NULL, "
        "level {code}, health {code}, mode {code}, agg {array} NOT NULL){partitioned}")
_CODES = ", ".join(STATE)


class TrendError(GearwatchError, ValueError):
    """A trend asked for that the store does not have (rig, channel, column, level)."""


class StoreUnavailable(GearwatchError):
    """The store cannot be reached or written now (a server down, a lock, a full disk)."""


@dataclass(frozen=True)
class Trend:
    """One series over a span, at one level.

    Attributes
    ----------
    rig, group, column : str
    level : Level
    t : ndarray
        Window ends (``raw``) or bucket starts, Unix s, ascending.
    n : ndarray of int
        Windows per point (1 at ``raw``).
    min, mean, max : ndarray
        The series per point (all three the window's value at ``raw``).
    """

    rig: str
    group: str
    column: str
    level: Level
    t: np.ndarray
    n: np.ndarray
    min: np.ndarray
    mean: np.ndarray
    max: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def _finite(x: Any) -> Any:
    """``x`` with non-finite floats as None (JSON columns take no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


class TrendStore(abc.ABC):
    """A trend store; subclasses give the connection and the dialect.

    Parameters
    ----------
    levels : tuple of Level
        ``raw`` first, then the aggregate levels, coarser and kept longer each.
    create : bool
        Make the schema where it is missing; else a store without it is a `TrendError`
        (a reader pointed at something else).

    Every method but `close` raises `StoreUnavailable` when the store cannot be reached now,
    and `TrendError` for a query about something it does not hold.
    """

    #: Column types of the dialect: serial, int, code, text, texts, real, json, time, array.
    TYPES: ClassVar[dict[str, str]]
    #: SQL of a time parameter and of a JSON parameter (``?`` the placeholder).
    TIME_IN: ClassVar[str] = "?"
    JSON_IN: ClassVar[str] = "?"
    #: A query counting the tables of a name (``?``).
    TABLES: ClassVar[str]

    def __init__(self, levels: tuple[Level, ...] = LEVELS, create: bool = True):
        self.levels, self.create = levels, create
        self._ids: dict[tuple[str, str, tuple[str, ...]], int] = {}
        self._retained = -math.inf

    def damaged(self, exc: StoreUnavailable) -> bool:
        """Whether ``exc`` says the store itself is damaged (a file cut short or garbled),
        not that it cannot be reached now; default: never (a server's own business)."""
        return False

    def move_aside(self) -> str:
        """Close a damaged store and move it aside, so that a fresh one starts in its place;
        returns where it went. Only for stores that `damaged` can be true of."""
        raise NotImplementedError

    # -- the dialect ----------------------------------------------------------------------

    def _adopt(self, db, prepare=None):
        """Take ``db`` as the connection, with the schema made in one transaction (after
        ``prepare()`` in it); on a failure close and forget it. Returns ``db``."""
        try:
            self._db = db
            with self._transaction():
                if prepare is not None:
                    prepare()
                self._schema()
        except BaseException:
            self._db = None
            db.close()
            raise
        return db

    @abc.abstractmethod
    def _connection(self):
        """The open connection (opened, and the schema made, on first use)."""

    @abc.abstractmethod
    def _transaction(self):
        """Context manager around one transaction."""

    @abc.abstractmethod
    def _fetch(self, sql: str, params: Sequence = ()) -> list[tuple]:
        """Rows of a query (``?`` placeholders)."""

    @abc.abstractmethod
    def _execute(self, sql: str, params: Sequence = (), many: bool = False) -> None:
        """Run a statement, or with ``many`` once per parameter tuple of ``params``."""

    @abc.abstractmethod
    def _link_error(self, exc: Exception) -> bool:
        """Whether ``exc`` is a link or resource problem that may mend (not a defect)."""

    @abc.abstractmethod
    def _time(self, t: float) -> Any:
        """The parameter for a time, Unix s."""

    @abc.abstractmethod
    def _times(self, values: Sequence) -> np.ndarray:
        """Unix s of ``t`` column values read back."""

    @abc.abstractmethod
    def _array(self, a: np.ndarray) -> Any:
        """The parameter for a float32 array."""

    @abc.abstractmethod
    def _arrays(self, values: Sequence, shape: tuple[int, ...]) -> np.ndarray:
        """float32 arrays read back, stacked: ``(len(values), *shape)``."""

    @abc.abstractmethod
    def _columns(self, columns: Sequence[str]) -> Any:
        """The parameter for a column layout (and what ``trend_channels.columns`` reads as)."""

    @abc.abstractmethod
    def _column_names(self, value: Any) -> tuple[str, ...]:
        """A column layout read back."""

    @abc.abstractmethod
    def _series(self, table: str, level: Level, index: int, start: float, end: float
                ) -> tuple[np.ndarray, ...]:
        """``(t, n, min, mean, max)`` of column ``index`` of ``table`` over ``[start, end)``."""

    def _partitioned(self) -> str:
        """What follows a level table's column list (PostgreSQL: its partitioning)."""
        return ""

    def _prepare(self, table: str, level: Level, start: float, end: float) -> None:  # noqa: B027 (no-op default)
        """Make ready a level table for rows in ``[start, end]`` (PostgreSQL: partitions)."""

    def _expire(self, table: str, level: Level, cutoff: float) -> None:
        """Delete the rows of a level table before ``cutoff``, Unix s."""
        self._execute(f"DELETE FROM {table} WHERE t < {self.TIME_IN}", (self._time(cutoff),))

    @abc.abstractmethod
    def close(self) -> None:
        """Close the connection; safe to call twice."""

    # -- schema -----------------------------------------------------------------------------

    def _schema(self) -> None:
        """Make the schema, or check that it is there."""
        if self.create:
            for sql in _SCHEMA:
                self._execute(sql.format(**self.TYPES))
        elif not self._fetch(self.TABLES, ("trend_channels",))[0][0]:
            raise TrendError(f"{self}: not a trend store (no trend_channels table)")

    @staticmethod
    def table(level: Level, group_id: int) -> str:
        """The table of a group's level: ``trend_1m_3``."""
        return f"trend_{level.name}_{group_id}"

    def _group_id(self, rig: str, group: str, columns: tuple[str, ...]) -> int:
        """Id of a series group with this layout; registered (its tables made) when new."""
        key = (rig, group, columns)
        if key not in self._ids:
            find = "SELECT id FROM trend_channels WHERE rig = ? AND channel = ? AND columns = ?"
            params = (rig, group, self._columns(columns))
            found = self._fetch(find, params)
            if not found:
                self._execute("INSERT INTO trend_channels (rig, channel, columns) VALUES "
                              "(?, ?, ?)", params)
                found = self._fetch(find, params)
                for level in self.levels:
                    self._execute((_RAW if level.raw else _AGG).format(
                        table=self.table(level, found[0][0]), partitioned=self._partitioned(),
                        **self.TYPES))
            self._ids[key] = found[0][0]
        return self._ids[key]

    # -- writing ----------------------------------------------------------------------------

    @contextmanager
    def _guarded(self) -> Iterator[None]:
        """Turn a link problem into `StoreUnavailable` (and forget what the failed
        transaction may not have kept)."""
        try:
            yield
        except Exception as exc:
            self._forget()
            if not self._link_error(exc):
                raise
            self.close()
            # one line: a driver's message may run over several
            raise StoreUnavailable(f"{self}: {' '.join(str(exc).split())}") from exc

    def _forget(self) -> None:
        """Drop what is known of the tables: a failed transaction may not have made them."""
        self._ids.clear()

    def write(self, batch: Batch, now: float | None = None) -> None:
        """Write ``batch`` in one transaction, with the rollups it makes and, once a minute,
        retention; ``now`` (Unix s, default the clock) is what retention counts back from."""
        now = time.time() if now is None else now
        retain = now - self._retained >= RETAIN_EVERY
        with self._guarded():
            with self._transaction():
                for rows in batch.rows:
                    if len(rows.t):
                        self._write_rows(batch.rig, rows)
                for lim in batch.limits:
                    self._write_limits(batch.rig, lim)
                if batch.alarms:
                    self._write_alarms(batch.rig, batch.alarms)
                if retain:
                    self._retain(batch.rig, now)
        if retain:
            self._retained = now

    def _write_rows(self, rig: str, rows: Rows) -> None:
        gid = self._group_id(rig, rows.group, rows.columns)
        raw = self.levels[0]
        table = self.table(raw, gid)
        self._prepare(table, raw, rows.t[0], rows.t[-1])
        self._execute(
            f"INSERT INTO {table} (t, {_CODES}, value) VALUES ({self.TIME_IN}, ?, ?, ?, ?) "
            "ON CONFLICT (t) DO NOTHING",
            [(self._time(t), *_codes(s), self._array(v))
             for t, s, v in zip(rows.t.tolist(), rows.state, rows.values, strict=True)],
            many=True)
        self._roll_up(gid, len(rows.columns), rows.t[0], rows.t[-1])

    def _roll_up(self, gid: int, k: int, start: float, end: float) -> None:
        """Recompute the buckets of every aggregate level that ``[start, end]`` touches."""
        for finer, level in zip(self.levels, self.levels[1:], strict=False):
            start = math.floor(start / level.step) * level.step
            end = math.floor(end / level.step) * level.step
            rows = self._rows(gid, finer, k, start, end + level.step)
            if not len(rows[0]):
                return
            self._put(gid, level, rollup(*rows, level.step))

    def _put(self, gid: int, level: Level, buckets: tuple[np.ndarray, ...]) -> None:
        """Write (or replace) buckets ``(t, n, min, mean, max, state)`` of a level."""
        table = self.table(level, gid)
        self._prepare(table, level, buckets[0][0], buckets[0][-1])
        self._execute(
            f"INSERT INTO {table} (t, n, {_CODES}, agg) VALUES ({self.TIME_IN}, ?, ?, ?, "
            "?, ?) ON CONFLICT (t) DO UPDATE SET n = excluded.n, level = excluded.level, "
            "health = excluded.health, mode = excluded.mode, agg = excluded.agg",
            [(self._time(t), int(n), *_codes(s), self._array(np.stack([lo, me, hi], 1)))
             for t, n, lo, me, hi, s in zip(buckets[0].tolist(), *buckets[1:], strict=True)],
            many=True)

    def put_buckets(self, rig: str, group: str, columns: Sequence[str], level: str,
                    buckets: tuple[np.ndarray, ...]) -> None:
        """Write aggregates of a level as they are, in one transaction: history brought in
        from elsewhere. ``buckets`` is ``(t, n, min, mean, max, state)`` as
        `monitor.trends.levels.rollup` returns them."""
        chosen = self._level(level)
        if chosen.raw:
            raise TrendError("put_buckets writes aggregate levels; windows go through write")
        with self._guarded(), self._transaction():
            self._put(self._group_id(rig, group, tuple(columns)), chosen, buckets)

    def _level(self, name: str) -> Level:
        by_name = {lv.name: lv for lv in self.levels}
        if name not in by_name:
            raise TrendError(f"unknown level {name!r}; the levels are {', '.join(by_name)}")
        return by_name[name]

    def _rows(self, gid: int, level: Level, k: int, start: float, end: float
              ) -> tuple[np.ndarray, ...]:
        """``(t, n, min, mean, max, state)`` of a level's rows in ``[start, end)``."""
        what = "value" if level.raw else "n, agg"
        rows = self._fetch(f"SELECT t, {_CODES}, {what} FROM {self.table(level, gid)} WHERE "
                           f"t >= {self.TIME_IN} AND t < {self.TIME_IN} ORDER BY t",
                           (self._time(start), self._time(end)))
        cols = list(zip(*rows, strict=True)) or [()] * 6
        t = self._times(cols[0])
        state = np.array([[-1 if c is None else c for c in r[1:4]] for r in rows], np.int64)
        if level.raw:
            value = self._arrays(cols[4], (k,))
            return t, np.ones(len(t), np.int64), value, value, value, state
        agg = self._arrays(cols[5], (k, 3))
        return t, np.array(cols[4], np.int64), agg[..., 0], agg[..., 1], agg[..., 2], state

    def _write_limits(self, rig: str, lim: Limits) -> None:
        gid = self._group_id(rig, lim.group, lim.columns)
        self._execute(f"INSERT INTO trend_limits (channel_id, t, alert, danger) VALUES (?, "
                      f"{self.TIME_IN}, ?, ?) ON CONFLICT (channel_id, t) DO UPDATE SET "
                      "alert = excluded.alert, danger = excluded.danger",
                      (gid, self._time(lim.t), self._array(lim.alert),
                       self._array(lim.danger)))

    def _write_alarms(self, rig: str, alarms: list[tuple[float, dict]]) -> None:
        self._execute(
            "INSERT INTO trend_alarms (id, rig, channel, t, level, band, feature, value, "
            f"threshold, alarm) VALUES (?, ?, ?, {self.TIME_IN}, ?, ?, ?, ?, ?, {self.JSON_IN}) "
            "ON CONFLICT (id) DO NOTHING",
            [(a["id"], rig, a["channel"], self._time(t), a["level"], a.get("band"),
              a.get("feature"), _finite(a.get("value")), _finite(a.get("threshold")),
              json.dumps(_finite(a), separators=(",", ":"))) for t, a in alarms],
            many=True)

    def _retain(self, rig: str, now: float) -> None:
        """Delete a rig's rows past each level's retention; its limits and alarms go with the
        longest-kept level."""
        ids = [gid for (gid,) in self._fetch("SELECT id FROM trend_channels WHERE rig = ?",
                                              (rig,))]
        for gid in ids:
            for level in self.levels:
                self._expire(self.table(level, gid), level, now - level.retention)
        cutoff = self._time(now - self.levels[-1].retention)
        self._execute(f"DELETE FROM trend_limits WHERE t < {self.TIME_IN} AND channel_id IN "
                      "(SELECT id FROM trend_channels WHERE rig = ?)", (cutoff, rig))
        self._execute(f"DELETE FROM trend_alarms WHERE t < {self.TIME_IN} AND rig = ?",
                      (cutoff, rig))

    # -- reading ----------------------------------------------------------------------------

    def rigs(self) -> list[str]:
        """The rigs the store holds trends of."""
        with self._guarded():
            return [r for (r,) in self._fetch(
                "SELECT DISTINCT rig FROM trend_channels ORDER BY rig")]

    def groups(self, rig: str) -> dict[str, list[tuple[int, tuple[str, ...]]]]:
        """``{group: [(id, columns), …]}`` of a rig, oldest layout first."""
        with self._guarded():
            rows = self._fetch("SELECT id, channel, columns FROM trend_channels WHERE rig = ? "
                               "ORDER BY id", (rig,))
        out: dict[str, list[tuple[int, tuple[str, ...]]]] = {}
        for gid, group, columns in rows:
            out.setdefault(group, []).append((gid, self._column_names(columns)))
        return out

    def last_times(self, rig: str) -> dict[str, float]:
        """The latest window of every group of a rig, Unix s."""
        out = {}
        raw = self.levels[0]
        for group, ids in self.groups(rig).items():
            with self._guarded():
                found = [self._fetch(f"SELECT max(t) FROM {self.table(raw, gid)}")[0][0]
                         for gid, _ in ids]
            found = [t for t in found if t is not None]
            if found:
                out[group] = float(self._times(found).max())
        return out

    def _holding(self, rig: str, group: str, column: str) -> list[tuple[int, int]]:
        """``(id, column index)`` of every layout of ``group`` that has ``column``."""
        groups = self.groups(rig)
        if group not in groups:
            known = ", ".join(groups) or "none"
            raise TrendError(f"no trends of {group!r} on rig {rig!r}; it has {known}")
        found = [(gid, cols.index(column)) for gid, cols in groups[group] if column in cols]
        if not found:
            names = sorted({c for _, cols in groups[group] for c in cols})
            raise TrendError(f"{group} has no series {column!r}; it has {', '.join(names)}")
        return found

    def trend(self, rig: str, group: str, column: str, start: float, end: float,
              level: str | None = None, now: float | None = None, min_points: int = 1000
              ) -> Trend:
        """One series over ``[start, end)`` (Unix s) at ``level``, or at the level
        `monitor.trends.levels.choose_level` picks for the span."""
        holding = self._holding(rig, group, column)
        if level is None:
            chosen = choose_level(self.levels, start, end,
                                  time.time() if now is None else now, min_points)
        else:
            chosen = self._level(level)
        if not chosen.raw:  # the bucket that holds the start overlaps the span
            start = math.floor(start / chosen.step) * chosen.step
        with self._guarded():
            parts = [self._series(self.table(chosen, gid), chosen, i, start, end)
                     for gid, i in holding]
        t, n, lo, mean, hi = (np.concatenate(p) for p in zip(*parts, strict=True))
        order = np.argsort(t, kind="stable")
        return Trend(rig, group, column, chosen, t[order], n[order], lo[order], mean[order],
                     hi[order])

    def extent(self, rig: str, group: str, column: str, start: float, end: float
               ) -> tuple[float, float] | None:
        """First and last time, Unix s, of ``column`` of ``group`` in ``[start, end)``, read
        from the finest level that holds any of it (an aggregate: its buckets' start and
        end); None if none does."""
        span = (self._time(start), self._time(end))
        holding = self._holding(rig, group, column)
        with self._guarded():
            for level in self.levels:
                first, last = math.inf, -math.inf
                for gid, _ in holding:
                    (lo, hi), = self._fetch(
                        f"SELECT min(t), max(t) FROM {self.table(level, gid)} WHERE "
                        f"t >= {self.TIME_IN} AND t < {self.TIME_IN}", span)
                    if lo is not None:
                        lo, hi = self._times([lo, hi])
                        first, last = min(first, lo), max(last, hi + level.step)
                if first <= last:
                    return float(first), float(min(last, end))
        return None

    def limits(self, rig: str, group: str, column: str, start: float, end: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, alert, danger)`` of one column: the levels in force at ``start`` and every
        change up to ``end``."""
        holding = dict(self._holding(rig, group, column))
        marks = ", ".join("?" * len(holding))
        with self._guarded():
            rows = self._fetch(f"SELECT channel_id, t, alert, danger FROM trend_limits WHERE "
                               f"channel_id IN ({marks}) AND t < {self.TIME_IN}",
                               (*holding, self._time(end)))
        if not rows:
            return np.empty(0), np.empty(0), np.empty(0)
        t = self._times([r[1] for r in rows])
        alert = np.array([self._arrays([r[2]], (-1,))[0, holding[r[0]]] for r in rows])
        danger = np.array([self._arrays([r[3]], (-1,))[0, holding[r[0]]] for r in rows])
        order = np.argsort(t)
        t, alert, danger = t[order], alert[order], danger[order]
        first = max(int(np.searchsorted(t, start, side="right")) - 1, 0)
        return t[first:], alert[first:], danger[first:]

    def alarms(self, rig: str, group: str, start: float, end: float
               ) -> list[tuple[float, dict]]:
        """Alarms of a channel in ``[start, end)``: their time on the trend clock and JSON."""
        with self._guarded():
            rows = self._fetch(f"SELECT t, alarm FROM trend_alarms WHERE rig = ? AND "
                               f"channel = ? AND t >= {self.TIME_IN} AND t < {self.TIME_IN} "
                               "ORDER BY t", (rig, group, self._time(start), self._time(end)))
        if not rows:
            return []
        t = self._times([r[0] for r in rows])
        return [(float(ti), a if isinstance(a, dict) else json.loads(a))
                for ti, (_, a) in zip(t, rows, strict=True)]

    def __enter__(self) -> TrendStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _codes(state: np.ndarray) -> tuple:
    """State codes as parameters: -1 (unknown) as NULL."""
    return tuple(None if c < 0 else int(c) for c in state)
