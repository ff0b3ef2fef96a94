"""The trend store on a PostgreSQL server shared by many rigs (psycopg 3).

The schema of `monitor.trends.store` with PostgreSQL's types: ``timestamptz`` times,
``real[]`` arrays (``agg`` is ``real[columns][3]``), ``text[]`` layouts and ``jsonb``
alarms. Every level table is partitioned by time (`PARTITION_DAYS` per partition); retention
drops the partitions wholly past it and deletes the rest of the rows past it.

Each rig registers its own series groups, so rigs never write the same level table; what they
share (the channel, limits and alarm tables, the schema itself) is made under an advisory lock.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import psycopg

from .levels import LEVELS, Level
from .store import TrendStore

#: Days of rows per partition of each level's tables.
PARTITION_DAYS = {"raw": 1, "1s": 1, "1m": 30, "1h": 365}
_LOCK = 0x6765617277617463  # the advisory lock id of schema changes ("gearwatc")
_PART = re.compile(r"_p(\d+)$")


class PostgresStore(TrendStore):
    """Trends on the PostgreSQL server of ``url`` (``postgresql://user@host:port/db``).

    Parameters
    ----------
    url : str
    levels : tuple of Level
    timeout : float
        Longest wait to connect and for one statement, s: a server that does not answer
        counts as down.
    create : bool
        Make the schema where it is missing.
    """

    TYPES = {"serial": "serial", "int": "integer", "code": "smallint", "text": "text",
             "texts": "text[]", "real": "double precision", "json": "jsonb",
             "time": "timestamptz", "array": "real[]"}
    TIME_IN = "to_timestamp(?)"
    JSON_IN = "CAST(? AS jsonb)"
    TABLES = "SELECT count(*) FROM pg_tables WHERE schemaname = current_schema() AND tablename = ?"

    def __init__(self, url: str, levels: tuple[Level, ...] = LEVELS, timeout: float = 10.0,
                 create: bool = True):
        super().__init__(levels, create)
        self.url, self.timeout = url, timeout
        self._db: psycopg.Connection | None = None
        self._parts: set[str] = set()

    def __str__(self) -> str:
        info = psycopg.conninfo.conninfo_to_dict(self.url)
        return f"PostgreSQL {info.get('host', 'localhost')}:{info.get('port', 5432)}"

    def _connection(self) -> psycopg.Connection:
        if self._db is None:
            db = psycopg.connect(self.url, autocommit=True,
                                 connect_timeout=max(1, math.ceil(self.timeout)),
                                 options=f"-c statement_timeout={round(self.timeout * 1e3)}")
            # one rig at a time makes the shared schema
            self._adopt(db, lambda: self._execute("SELECT pg_advisory_xact_lock(?)", (_LOCK,)))
        return self._db

    @contextmanager
    def _transaction(self):
        with self._connection().transaction():
            yield

    @staticmethod
    def _sql(sql: str) -> str:
        return sql.replace("?", "%s")

    def _fetch(self, sql: str, params: Sequence = ()) -> list[tuple]:
        with self._connection().cursor() as cur:
            cur.execute(self._sql(sql), params)
            return cur.fetchall()

    def _execute(self, sql: str, params: Sequence = (), many: bool = False) -> None:
        with self._connection().cursor() as cur:
            if many:
                cur.executemany(self._sql(sql), params)
            else:
                cur.execute(self._sql(sql), params)

    def _link_error(self, exc: Exception) -> bool:
        # a server down or restarting, a cut connection, a statement over the timeout
        return isinstance(exc, (psycopg.OperationalError, psycopg.InterfaceError))

    def _time(self, t: float) -> float:
        return float(t)

    def _times(self, values: Sequence) -> np.ndarray:
        return np.array([v.timestamp() if hasattr(v, "timestamp") else v for v in values],
                        np.float64)

    def _array(self, a: np.ndarray) -> list:
        return np.asarray(a, np.float32).tolist()

    def _arrays(self, values: Sequence, shape: tuple[int, ...]) -> np.ndarray:
        return np.array(values, np.float32).reshape(len(values), *shape)

    def _columns(self, columns: Sequence[str]) -> list[str]:
        return list(columns)

    def _column_names(self, value: Any) -> tuple[str, ...]:
        return tuple(value)

    def _series(self, table: str, level: Level, index: int, start: float, end: float
                ) -> tuple[np.ndarray, ...]:
        # one row of arrays for the whole span: no Python object per row
        i = index + 1
        cells = [f"value[{i}]"] if level.raw else ["n", *(f"agg[{i}][{j}]" for j in (1, 2, 3))]
        got = self._fetch("SELECT " + ", ".join(f"array_agg({c} ORDER BY t)" for c in (
            "date_part('epoch', t)", *cells)) + f" FROM {table} WHERE t >= to_timestamp(?) "
            "AND t < to_timestamp(?)", (start, end))[0]
        if got[0] is None:
            return (np.empty(0),) * 5
        t = np.array(got[0], np.float64)
        # real values come as their shortest decimal: float32 reads them back exactly
        values = [np.array(v, np.float32).astype(np.float64)
                  for v in (got[1:] if level.raw else got[2:])]
        if level.raw:
            return t, np.ones(len(t), np.int64), values[0], values[0], values[0]
        return t, np.array(got[1], np.int64), *values

    def _partitioned(self) -> str:
        return " PARTITION BY RANGE (t)"

    def _prepare(self, table: str, level: Level, start: float, end: float) -> None:
        span = PARTITION_DAYS[level.name] * 86400
        for p in range(math.floor(start / span), math.floor(end / span) + 1):
            name = f"{table}_p{p}"
            if name not in self._parts:
                self._execute(f"CREATE TABLE IF NOT EXISTS {name} PARTITION OF {table} FOR "
                              f"VALUES FROM (to_timestamp({p * span})) TO "
                              f"(to_timestamp({(p + 1) * span}))")
                self._parts.add(name)

    def _expire(self, table: str, level: Level, cutoff: float) -> None:
        span = PARTITION_DAYS[level.name] * 86400
        for (name,) in self._fetch("SELECT c.relname FROM pg_inherits i JOIN pg_class c ON "
                                   "c.oid = i.inhrelid WHERE i.inhparent = CAST(? AS regclass)",
                                   (table,)):
            m = _PART.search(name)
            if m and (int(m.group(1)) + 1) * span <= cutoff:
                self._execute(f"DROP TABLE {name}")
                self._parts.discard(name)
        super()._expire(table, level, cutoff)

    def _forget(self) -> None:
        super()._forget()
        self._parts.clear()

    def close(self) -> None:
        if self._db is not None:
            db, self._db = self._db, None
            db.close()
