"""`TrendOutput`: the daemon's trend history (``[outputs.trends]``).

The channel workers only hand their windows over (a list append); a writer thread stamps them
on the Unix clock (`monitor.trends.clock`) and writes what came in once every ``interval``
seconds, in one transaction, with the operating point, each channel's latest state, the limits
and the alarms. A store that cannot be written (a PostgreSQL server restarting, a lock) gets
its batches later, from a spool beside the journal (`monitor.trends.spool`), retried with
backoff; nothing waits for it and nothing is lost, a kill included. `close` writes what is
left. On a full disk, where the spool cannot take them either, windows are dropped and
counted (one line when it begins, the count when the store is back); only a write that went
through says it is back. A SQLite store that is damaged (cut short, garbled) is moved aside
and a fresh one started: history is degraded (`TrendOutput.trouble`), protection never waits
for it.

Keys: ``path`` (the SQLite file, relative to ``state_dir``; default ``trends.sqlite``) or
``url`` (``postgresql://user@host/db``), ``retention`` (per level, e.g. ``{raw = "2d"}``),
``interval``, ``timeout``, ``retry_initial``, ``retry_max``, ``spool_limit``.
"""

from __future__ import annotations

import errno
import logging
import math
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from monitor.errors import ConfigError
from monitor.events import Alarm, ChannelState, OperatingPoint
from monitor.schema import Field
from monitor.trends import is_url, open_store
from monitor.trends.clock import StreamClock
from monitor.trends.levels import with_retention
from monitor.trends.query import TrendRequest, reply
from monitor.trends.records import (
    OPERATING,
    OPERATING_COLUMNS,
    STATE,
    Batch,
    Limits,
    Rows,
    band_columns,
    limit_columns,
    state_codes,
)
from monitor.trends.spool import Spool
from monitor.trends.store import StoreUnavailable, TrendStore

from .base import Output, OutputContext, OutputError

log = logging.getLogger(__name__)

_UNKNOWN = (-1,) * len(STATE)
#: Most spooled bytes written back in one transaction.
_DRAIN_BYTES = 1 << 20


def _may_mend(exc: StoreUnavailable) -> bool:
    """Whether a SQLite store that ``exc`` keeps from opening may open later: a full disk,
    an I/O error, a lock; not a file that can never be one (SQLITE_CANTOPEN: a folder, no
    permission)."""
    cause = exc.__cause__
    if isinstance(cause, OSError):
        return cause.errno == errno.ENOSPC
    return getattr(cause, "sqlite_errorname", "SQLITE_CANTOPEN") != "SQLITE_CANTOPEN"


def store_location(options: dict, state_dir: Path) -> str | Path:
    """Where a ``[outputs.trends]`` table keeps its trends: its URL, or its file."""
    if options["url"] is not None:
        return options["url"]
    return state_dir / (options["path"] or "trends.sqlite")


class TrendOutput(Output):
    """Band features, operating point, states, limits and alarms into a trend store.

    Parameters
    ----------
    name : str
    context : OutputContext
        ``context.state_dir`` holds the SQLite file and the spool.
    **options
        See `SPEC`.
    """

    kind = "trends"
    SPEC = {
        "path": Field((str, type(None)), default=None,
                      doc="SQLite file, relative to state_dir (default trends.sqlite)"),
        "url": Field((str, type(None)), default=None,
                     doc="postgresql://user@host/db: a PostgreSQL server instead of the file"),
        "retention": Field(dict, default={},
                           doc="how long each level is kept: raw, 1s, 1m, 1h = '1d', '7d' …"),
        "interval": Field(float, default=1.0, minimum=0.05, maximum=60.0,
                          doc="s between two writes (one transaction each)"),
        "timeout": Field(float, default=10.0, minimum=0.1, maximum=600.0,
                         doc="PostgreSQL: longest wait to connect and per statement, s"),
        "retry_initial": Field(float, default=0.5, minimum=0.01, maximum=3600.0,
                               doc="first wait before writing to a store that failed, s"),
        "retry_max": Field(float, default=30.0, minimum=0.01, maximum=3600.0,
                           doc="longest wait between two tries, s"),
        "spool_limit": Field(float, default=1024.0, minimum=1.0, maximum=1e6,
                             doc="MB of batches kept while the store cannot be written"),
    }

    def __init__(self, name: str, context: OutputContext, **options):
        super().__init__(name, context, **options)
        o = self.options
        if o["url"] is not None and o["path"] is not None:
            raise ConfigError("give either path (a SQLite file) or url (PostgreSQL), not both",
                              self.file, f"{self.key}.url")
        if o["url"] is not None:
            if not is_url(o["url"]):
                raise ConfigError(f"expected a postgresql://user@host/database URL, got "
                                  f"{o['url']!r}", self.file, f"{self.key}.url")
            try:
                import psycopg  # noqa: F401
            except ImportError:
                raise ConfigError("a PostgreSQL store needs psycopg: pip install "
                                  "'gearwatch[postgresql]'", self.file, f"{self.key}.url"
                                  ) from None
        if OPERATING in context.channels:
            raise ConfigError(f"a channel named {OPERATING!r} would share the operating "
                              f"point's trends: rename it", self.file, self.key)
        self.levels = with_retention(o["retention"], self.file, f"{self.key}.retention")
        state_dir = context.state_dir or Path.cwd()
        self.location = store_location(o, state_dir)
        self.spool = Spool(state_dir / f"trends-{name}.spool", int(o["spool_limit"] * 1e6))
        self._store: TrendStore | None = None
        self._reader: TrendStore | None = None
        self._reader_lock = threading.Lock()
        self._writing = threading.Lock()  # one write at a time: the thread, or `flush`
        self._lock = threading.Lock()  # guards _pending
        self._pending: list[tuple] = []
        self._states: dict[str, tuple[int, ...]] = {}
        self._stream: dict[str, float] = {}  # channel -> latest stream time handed over
        self._columns: dict[tuple[str, int], tuple[str, ...]] = {}
        self._clocks: dict[str, StreamClock] = {}
        self._after: dict[str, float] = {}  # group -> its latest stamp in the store or spool
        self._down = False
        self._wait = 0.0
        self._next_try = 0.0
        self._lost = 0  # windows that could be neither written nor spooled
        self._dropping = 0  # of them, since the store went down this time
        self._degraded = False  # the store was damaged and started anew
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle --------------------------------------------------------------------------

    def open(self) -> TrendOutput:
        """Connect to the store (a PostgreSQL server that does not answer yet is retried
        later; a SQLite file that cannot be opened stops the start) and start writing."""
        if self._thread is not None:
            return self
        self._store = open_store(self.location, self.levels, self.options["timeout"])
        self._reader = open_store(self.location, self.levels, self.options["timeout"])
        try:
            self._start_after(self._store.last_times(self.context.rig))
        except StoreUnavailable as exc:
            if self._store.damaged(exc):
                self._replace_damaged(exc)
            elif self.options["url"] is None and not _may_mend(exc):
                raise OutputError(f"{self.key}: cannot open the trend store: {exc}") from None
            else:
                log.warning("trend output %s: %s; trends are kept in %s until it answers",
                            self.name, exc, self.spool.path)
                self._failed()
        if len(self.spool):
            log.info("trend output %s: %d bytes of trends wait in %s", self.name,
                     len(self.spool), self.spool.path)
            self._start_after(self.spool.latest())  # stamped, not yet in the store
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"trends-{self.name}",
                                        daemon=True)
        self._thread.start()
        return self

    def _replace_damaged(self, exc: StoreUnavailable) -> None:
        """Move a damaged store aside and start a fresh one in its place: the history before
        is in the file moved aside, protection does not wait for it."""
        with self._reader_lock:  # a query may be reading it
            self._reader.close()
            aside = self._store.move_aside()
        self._degraded = True
        log.error("trend output %s: %s; moved to %s and a fresh store started (the history "
                  "before is in that file, not in queries)", self.name, exc, aside)
        try:
            self._start_after(self._store.last_times(self.context.rig))
        except StoreUnavailable as again:
            log.warning("trend output %s: %s; trends are kept in %s until it can be written",
                        self.name, again, self.spool.path)
            self._failed()

    def trouble(self) -> str | None:
        """``"history degraded"`` while the store was started anew over a damaged one (this
        run) or windows are being lost; else None."""
        return "history degraded" if self._degraded or self._dropping else None

    def close(self) -> None:
        """Write what is left (or spool it), then close the store."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=max(30.0, 3 * self.options["timeout"]))
        self._thread = None
        if len(self.spool):
            log.warning("trend output %s: %d bytes of trends wait in %s; they are written "
                        "when the store can be", self.name, len(self.spool), self.spool.path)
        if self._lost:
            log.error("trend output %s: %d windows could be neither written nor spooled",
                      self.name, self._lost)
        for store in (self._store, self._reader):
            if store is not None:
                store.close()

    def _run(self) -> None:
        while True:
            stop = self._stop.wait(self.options["interval"])
            try:
                self.flush()
            except Exception:  # a defect: say so, and go on writing what comes next
                log.exception("trend output %s: write failed", self.name)
            if stop:
                return

    # -- handing over (channel workers, main thread) ----------------------------------------

    def _hand(self, item: tuple) -> None:
        with self._lock:
            self._pending.append((time.time(), *item))

    def publish_features(self, channel: str, batch) -> None:
        if len(batch.t) == 0:
            return
        n_bands = len(batch.bands)
        columns = self._columns.get((channel, n_bands))
        if columns is None:
            columns = self._columns[(channel, n_bands)] = band_columns(
                [b.name for b in batch.bands])
        values = np.concatenate([batch.peak, batch.p2p, batch.rms], axis=1, dtype=np.float32)
        self._stream[channel] = float(batch.t[-1])
        self._hand(("rows", channel, columns, np.array(batch.t, np.float64), values,
                    self._states.get(channel, _UNKNOWN)))

    def publish_operating(self, point: OperatingPoint) -> None:
        value = [math.nan if v is None else v for v in (point.speed_rpm, point.load)]
        self._hand(("rows", OPERATING, OPERATING_COLUMNS, np.array([point.t]),
                    np.array([value], np.float32), _UNKNOWN))

    def publish_state(self, states: Sequence[ChannelState]) -> None:
        for s in states:
            self._states[s.channel] = state_codes(s.level, s.health, s.mode)

    def set_thresholds(self, channel: str, alert: np.ndarray, danger: np.ndarray,
                       reference: np.ndarray | None = None) -> None:
        # rows bands, columns features -> the channel's columns: every band's peak, p2p, rms
        flat = [np.asarray(a, np.float32).T.reshape(-1) for a in (alert, danger)]
        self._hand(("limits", channel, limit_columns(len(alert)), self._stream.get(channel),
                    *flat))

    def publish_alarm(self, alarm: Alarm) -> bool:
        self._hand(("alarm", alarm.channel, alarm.t, alarm.to_dict()))
        return True

    # -- writing (the writer thread) ---------------------------------------------------------

    def _clock(self, group: str) -> StreamClock:
        if group not in self._clocks:
            self._clocks[group] = StreamClock(self._after.get(group, -math.inf))
        return self._clocks[group]

    def _batch(self) -> Batch:
        """What was handed over since the last write, stamped on the trend clock."""
        with self._lock:
            items, self._pending = self._pending, []
        batch = Batch(self.context.rig)
        for arrival, what, group, *rest in items:
            clock = self._clock(group)
            if what == "rows":
                columns, t, values, state = rest
                batch.rows.append(Rows(group, columns, clock.stamp(t, arrival), values,
                                       np.tile(np.array(state, np.int8), (len(t), 1))))
            elif what == "limits":
                columns, t, alert, danger = rest
                batch.limits.append(Limits(group, columns, clock.at(t, arrival), alert, danger))
            else:
                t, alarm = rest
                batch.alarms.append((clock.at(t, arrival), alarm))
        return Batch.merged([batch]) if batch else batch

    def flush(self) -> None:
        """Write what was handed over (or spool it), and what waits in the spool when the
        store may take it again.

        While the store is down, only a write that went through says it is back: reaching it
        (a read) does not, on a full disk. With nothing spooled (the spool's disk is full
        too), the new batch is the one that tries."""
        with self._writing:
            batch = self._batch()
            if not (self._down or len(self.spool)):
                if batch and not self._write(batch):
                    self._keep(batch)
                return
            due = time.monotonic() >= self._next_try
            if batch and not (due and self._down and not len(self.spool)):
                self._keep(batch)  # behind what waits, in order
                batch = None
            if due:
                self._drain(batch)

    def _write(self, batch: Batch) -> bool:
        """Write ``batch``; False when the store cannot take it now (one that it can never
        take, a defect, is dropped and logged). A store found damaged while it is written is
        moved aside and the batch written to a fresh one."""
        try:
            self._store.write(batch)
        except StoreUnavailable as exc:
            if self._store.damaged(exc) and not self._degraded:
                self._replace_damaged(exc)
                return self._write(batch)
            if not self._down:
                log.warning("trend output %s: %s; keeping trends in %s", self.name, exc,
                            self.spool.path)
            self._failed()
            return False
        except Exception:
            log.exception("trend output %s: batch dropped", self.name)
            self._lost += sum(len(r.t) for r in batch.rows)
        return True

    def _keep(self, batch: Batch) -> None:
        try:
            if self.spool.append(batch):
                return
            reason = f"spool {self.spool.path} full ({self.spool.limit / 1e6:.0f} MB)"
        except OSError as exc:
            reason = f"cannot spool to {self.spool.path}: {exc.strerror or exc}"
        if not self._dropping:  # once a time: the count follows when the store is back
            log.error("trend output %s: %s: trends are dropped until the store is back",
                      self.name, reason)
        n = sum(len(r.t) for r in batch.rows)
        self._lost += n
        self._dropping += n

    def _failed(self) -> None:
        self._down = True
        self._wait = min(self.options["retry_max"],
                         max(self.options["retry_initial"], 2 * self._wait))
        self._next_try = time.monotonic() + self._wait

    def _start_after(self, latest: dict[str, float]) -> None:
        """Clocks made from now on start after these times (each group's latest, Unix s)."""
        for group, t in latest.items():
            self._after[group] = max(t, self._after.get(group, -math.inf))

    def _drain(self, batch: Batch | None = None) -> None:
        """Write the spool back, a merged chunk per transaction, for at most an interval;
        or, with nothing spooled, ``batch``."""
        deadline = time.monotonic() + self.options["interval"]
        if self._down:  # reconnect first
            try:
                self._start_after(self._store.last_times(self.context.rig))
            except StoreUnavailable as exc:
                self._failed()
                log.debug("trend output %s: store still unavailable (%s); next try in "
                          "%.1f s", self.name, exc, self._wait)
                if batch:
                    self._keep(batch)
                return
        if batch:
            if not self._write(batch):
                self._keep(batch)
                return
            self._back()
            return
        wrote = False
        while time.monotonic() < deadline:
            chunk = self.spool.take(_DRAIN_BYTES)
            if chunk:
                if not self._write(Batch.merged(chunk)):
                    self.spool.rewind()
                    return
                wrote = True
            if self.spool.drained:
                self.spool.clear()
                break
        if wrote:
            self._back()

    def _back(self) -> None:
        """A write went through: the store is back (one line, with what was lost)."""
        if self._down:
            lost = (f"; {self._dropping} windows could be neither written nor spooled "
                    f"meanwhile" if self._dropping else "")
            log.info("trend output %s: store %s writable again%s", self.name, self._store,
                     lost)
        self._down, self._wait, self._dropping = False, 0.0, 0

    # -- reading (Zenoh's queryable) ---------------------------------------------------------

    def query(self, parameters: dict[str, str]) -> dict:
        """The reply of the Zenoh trend queryable to selector ``parameters``; ValueError
        (`monitor.trends.TrendError`) for a bad request or a series the store lacks."""
        request = TrendRequest.from_parameters(parameters)
        if request.channel not in (OPERATING, *self.context.channels):
            raise ConfigError(f"unknown channel {request.channel!r}; channels are "
                              f"{', '.join((*self.context.channels, OPERATING))}")
        with self._reader_lock:
            return reply(self._reader, self.context.rig, request)
