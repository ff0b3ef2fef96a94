"""Trend history: every band feature of every channel, kept for months and queried back.

The daemon's ``[outputs.trends]`` (`monitor.outputs.trends.TrendOutput`) writes each window's
band features, with the rig's operating point and the channel's state, once a second into a
store: hop rate for a day, then count/min/mean/max per second for a week, per minute for a
year and per hour for ten years (`monitor.trends.levels`), with the limits in force and the
alarms beside them. The store is a SQLite file in the state folder (`SqliteStore`) or a
PostgreSQL server shared by many rigs (`PostgresStore`), behind one interface
(`monitor.trends.store.TrendStore`). ``gearwatch trend`` and the Zenoh queryable
``gearwatch/<rig>/trend`` read it back (`monitor.trends.query`).

Examples
--------
>>> with open_store("gearwatch-state/trends.sqlite") as store:             # doctest: +SKIP
...     trend = store.trend("paper-rig", "vs", "d2.peak", start, end)
...     trend.level.name, trend.mean
"""

from __future__ import annotations

from pathlib import Path

from .levels import LEVELS, Level
from .store import StoreUnavailable, Trend, TrendError, TrendStore

__all__ = ["LEVELS", "Level", "StoreUnavailable", "Trend", "TrendError", "TrendStore",
           "is_url", "open_store"]


def is_url(location: str | Path) -> bool:
    """Whether a store location is a PostgreSQL URL rather than a file."""
    return str(location).startswith(("postgresql://", "postgres://"))


def open_store(location: str | Path, levels: tuple[Level, ...] = LEVELS,
               timeout: float = 10.0, create: bool = True) -> TrendStore:
    """The store at ``location``: a ``postgresql://`` URL or a SQLite file (connected on
    first use; ``create=False`` for a reader, which finds a store or says it is none)."""
    if is_url(location):
        from .postgres import PostgresStore  # psycopg: only where a server is used

        return PostgresStore(str(location), levels, timeout, create)
    from .sqlite import SqliteStore

    return SqliteStore(location, levels, create)
