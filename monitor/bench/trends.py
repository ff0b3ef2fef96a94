"""Benchmark suite 'trends': the trend history's write cost, disk and query time.

Rated load is the daemon suite's: a VS channel at 25.6 kHz with 6 levels (7 bands) and an AE
channel at 2 MHz with 9 levels (10 bands), 10 windows a second each (hop 0.1 s), 10 ms blocks
(so 100 feature pushes a second per channel, one in ten with a window), the operating point
every hop and the channel states every second — what the daemon hands `TrendOutput` — and one
write a second, as its writer thread does.

- Write cost: process CPU time per second of stream, as a share of one core (target ≤ 2 %),
  embedded and on a PostgreSQL server of this machine (its own CPU in the note); the note
  compares it with a bare ``sqlite3`` insert of the same windows, one transaction a second.
- Disk: bytes per row of each level, measured on an hour of rated load and on a year of
  1-minute (ten years of 1-hour) aggregates; from them, bytes per channel-day and at steady
  state under the default retentions, per channel (target ≤ 500 MB for the 7-band VS
  channel), against the float32 payload of the same rows.
- Query: one band feature over a year of 1-minute aggregates (target < 1 s embedded), against
  ``np.load`` of that year of the channel's rows from ``.npy`` files.

Each figure is a ratio to its reference measured in this run; an absolute target is expressed
as a ratio to it too. The PostgreSQL figures need the server binaries (the ``postgresql``
package); without them they are reported as not measured. ``--quick``: shorter runs, and a
month instead of a year on PostgreSQL.
"""

from __future__ import annotations

import math
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

from monitor.bench import Result, best_time
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.events import ChannelState, OperatingPoint
from monitor.outputs.base import OutputContext
from monitor.outputs.trends import TrendOutput
from monitor.trends import LEVELS, TrendStore, open_store
from monitor.trends.records import OPERATING, OPERATING_COLUMNS, Batch, Rows, band_columns

SUITE = "trends"
RIG = "bench"
HISTORY = "bench-history"  # the rig of the long synthetic histories
CHANNELS = {"vs": (25_600.0, 6), "ae": (2e6, 9)}
HOP, BLOCKS = 0.1, 100  # s per window; blocks (pushes) a second per channel
WRITE_TARGET = 0.02  # share of one core
QUERY_TARGET = 1.0  # s, one band feature over a year of 1-min aggregates, embedded
DISK_TARGET = 500e6  # bytes, the VS channel at the default retentions
YEAR = 365 * 86400.0
T0 = 1_749_996_000.0  # Unix s where the synthetic histories start, a whole hour


def _bands(channel: str):
    fs, levels = CHANNELS[channel]
    return band_table(fs, levels)


def _windows(seconds: int, seed: int) -> dict[str, np.ndarray]:
    """Positive features around a level per column, (windows, 3, bands) per channel."""
    rng = np.random.default_rng(seed)
    out = {}
    for ch in CHANNELS:
        n = len(_bands(ch))
        level = rng.uniform(0.01, 10.0, (1, 3, n))
        out[ch] = level * rng.lognormal(0.0, 0.1, (int(seconds / HOP), 3, n))
    return out


def _feed(out: TrendOutput, seconds: int, seed: int = 0) -> float:
    """Hand ``seconds`` of rated load over and write once a second; process CPU s spent."""
    windows = _windows(seconds, seed)
    bands = {ch: _bands(ch) for ch in CHANNELS}
    empty = {ch: FeatureBatch(np.empty(0), *(np.empty((0, len(b))),) * 3, b)
             for ch, b in bands.items()}
    states = [ChannelState(ch, 0.0, "normal") for ch in CHANNELS]
    per_window = BLOCKS * HOP
    cpu = time.process_time()
    for s in range(seconds):
        for k in range(int(1 / HOP)):
            i = s * int(1 / HOP) + k
            t = (i + 1) * HOP
            out.publish_operating(OperatingPoint(t, 1487.0, 1.3, "N·m", "mesh", True,
                                                 "1487 rpm"))
            for ch, w in windows.items():
                for _ in range(int(per_window) - 1):
                    out.publish_features(ch, empty[ch])
                out.publish_features(ch, FeatureBatch(np.array([t]), w[i, 0][None],
                                                      w[i, 1][None], w[i, 2][None], bands[ch]))
        out.publish_state(states)
        out.flush()
    return time.process_time() - cpu


def _bare_sqlite(path: Path, seconds: int) -> float:
    """CPU s of inserting the same windows as (t, float32 blob) rows, a transaction a second."""
    windows = _windows(seconds, 0)
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("PRAGMA journal_mode = WAL")
    db.execute("PRAGMA synchronous = NORMAL")
    for name in (*CHANNELS, OPERATING):
        db.execute(f"CREATE TABLE {name} (t INTEGER PRIMARY KEY, value BLOB)")
    cpu = time.process_time()
    for s in range(seconds):
        db.execute("BEGIN")
        for k in range(int(1 / HOP)):
            i = s * int(1 / HOP) + k
            t = round((T0 + (i + 1) * HOP) * 1e6)
            db.execute(f"INSERT INTO {OPERATING} VALUES (?, ?)",
                       (t, np.array([1487.0, 1.3], "<f4").tobytes()))
            for ch, w in windows.items():
                db.execute(f"INSERT INTO {ch} VALUES (?, ?)",
                           (t, w[i].astype("<f4").tobytes()))
        db.execute("COMMIT")
    cpu = time.process_time() - cpu
    db.close()
    return cpu


def _output(folder: Path, url: str | None) -> TrendOutput:
    context = OutputContext(rig=RIG, channels=tuple(CHANNELS), state_dir=folder)
    # the writes come from _feed, once a second of stream; the thread stays idle
    options = {"interval": 60.0} | ({"url": url} if url else {})
    return TrendOutput.from_config("trends", options, context).open()


def _server_cpu(pg) -> float:
    """CPU s the PostgreSQL server's processes have used so far."""
    pid = int((pg.data / "postmaster.pid").read_text(encoding="utf-8").split()[0])
    main = psutil.Process(pid)
    total = 0.0
    for p in (main, *main.children(recursive=True)):
        try:
            c = p.cpu_times()
            total += c.user + c.system
        except psutil.NoSuchProcess:
            continue
    return total


def _write_cost(folder: Path, seconds: int, pg=None) -> Result:
    out = _output(folder, pg.url if pg else None)
    server = _server_cpu(pg) if pg else 0.0
    try:
        cpu = _feed(out, seconds)
    finally:
        out.close()
    where = "PostgreSQL on 127.0.0.1" if pg else "embedded SQLite"
    share = cpu / seconds
    if pg:
        note = (f"the server's own CPU {100 * (_server_cpu(pg) - server) / seconds:.2f} % "
                "of a core beside it")
    else:
        bare = _bare_sqlite(folder / "bare.sqlite", seconds) / seconds
        note = (f"{share / bare:.1f}× a bare sqlite3 insert of the same windows, one "
                f"transaction a second ({100 * bare:.3f} % of a core)")
    return Result(SUITE, f"write cost at rated load (VS 25.6 kHz + AE 2 MHz), {where}",
                  100 * share, "% of a core", "one core at real time", share, WRITE_TARGET,
                  higher_is_better=False,
                  note=f"{seconds} s of stream, a write a second with its rollups; {note}")


def _history(store: TrendStore, group: str, k: int, level: str, span: float, seed: int
             ) -> tuple[np.ndarray, ...]:
    """Write ``span`` s of aggregates of ``level`` for a group of ``k`` columns, in a day's
    transactions; return them ``(t, n, min, mean, max)``."""
    step = next(lv.step for lv in store.levels if lv.name == level)
    rng = np.random.default_rng(seed)
    t = T0 + step * np.arange(int(span / step))
    n = np.full(len(t), int(step / HOP))
    mean = rng.uniform(0.01, 10.0, (1, k)) * rng.lognormal(0.0, 0.1, (len(t), k))
    lo, hi = mean * 0.9, mean * 1.1
    state = np.zeros((len(t), 3), np.int64)
    columns = band_columns([b.name for b in _bands(group)])
    per = max(1, int(86400 / step))
    for i in range(0, len(t), per):
        j = slice(i, i + per)
        store.put_buckets(HISTORY, group, columns, level, (t[j], n[j], lo[j], mean[j], hi[j],
                                                       state[j]))
    return t, n, lo, mean, hi


def _table_bytes(store: TrendStore, rig: str, level: str, group: str) -> tuple[float, int]:
    """Bytes and rows of a group's level table (SQLite: its b-tree pages)."""
    lv = next(x for x in store.levels if x.name == level)
    (gid, _), = store.groups(rig)[group]
    table = store.table(lv, gid)
    rows = store._fetch(f"SELECT count(*) FROM {table}")[0][0]
    if hasattr(store, "path"):
        size = store._fetch("SELECT sum(pgsize) FROM dbstat WHERE name = ?", (table,))[0][0]
    else:
        size = store._fetch("SELECT sum(pg_total_relation_size(c.oid)) FROM pg_inherits i "
                            "JOIN pg_class c ON c.oid = i.inhrelid WHERE i.inhparent = "
                            "CAST(? AS regclass)", (table,))[0][0]
    return float(size or 0), int(rows)


def _rated_hour(store: TrendStore, seconds: int) -> None:
    """``seconds`` of rated load written straight to the store (the trend clock's times)."""
    windows = _windows(seconds, 1)
    per = int(1 / HOP)
    for s in range(seconds):
        t = T0 + s + HOP * np.arange(1, per + 1)
        rows = [Rows(OPERATING, OPERATING_COLUMNS, t, np.tile(np.float32([1487.0, 1.3]),
                                                               (per, 1)),
                     np.full((per, 3), -1, np.int8))]
        for ch, w in windows.items():
            values = w[s * per:(s + 1) * per].reshape(per, -1).astype(np.float32)
            rows.append(Rows(ch, band_columns([b.name for b in _bands(ch)]), t, values,
                             np.zeros((per, 3), np.int8)))
        store.write(Batch(RIG, rows), now=t[-1])


def _disk(store: TrendStore, name: str) -> list[Result]:
    """Bytes per channel-day and at steady state, per channel, from bytes per row."""
    results = []
    kept = {lv.name: lv.retention / (lv.step or HOP) for lv in LEVELS}  # rows at steady state
    day = {lv.name: 86400 / (lv.step or HOP) for lv in LEVELS}
    for ch in (*CHANNELS, OPERATING):
        k = len(OPERATING_COLUMNS) if ch == OPERATING else 3 * len(_bands(ch))
        per_row = {}
        for lv in LEVELS:
            # the long histories give the coarse levels' rows; a table of a few rows would
            # be mostly page slack
            rig = HISTORY if ch == "vs" and lv.name in ("1m", "1h") else RIG
            size, rows = _table_bytes(store, rig, lv.name, ch)
            if rows >= 100:
                per_row[lv.name] = size / rows
        per_row.setdefault("1m", per_row["1s"])  # the same layout
        per_row.setdefault("1h", per_row["1m"])
        payload = {lv.name: 4 * k * (1 if lv.raw else 3) + (0 if lv.raw else 4) for lv in LEVELS}
        steady, bare = (sum(kept[n] * b[n] for n in per_row) for b in (per_row, payload))
        daily, bare_daily = (sum(day[n] * b[n] for n in per_row) for b in (per_row, payload))
        what = {ch: f"{ch} ({len(_bands(ch))} bands, {k} series)"
                for ch in CHANNELS} | {OPERATING: "the rig's operating point"}
        rows_note = ", ".join(f"{n} {per_row[n]:.0f}" for n in per_row)
        target = DISK_TARGET / bare if ch == "vs" and name == "embedded" else None
        results += [
            Result(SUITE, f"bytes per channel-day, {what[ch]}, {name}", daily / 1e6, "MB",
                   "float32 payload of the same rows", daily / bare_daily,
                   higher_is_better=False,
                   note=f"every level's rows of a day; bytes per row: {rows_note}"),
            Result(SUITE, f"disk at the default retentions, {what[ch]}, {name}", steady / 1e6,
                   "MB", "float32 payload of the same rows", steady / bare, target,
                   higher_is_better=False,
                   note="a day of windows, a week of seconds, a year of minutes, ten years of "
                        "hours" + ("; target ≤ 500 MB" if target else ""))]
    return results


def _query(store: TrendStore, folder: Path, span: float, name: str, repeat: int
           ) -> Result:
    """One band feature over ``span`` s of 1-minute aggregates, against ``np.load``."""
    t, n, lo, mean, hi = _history(store, "vs", 3 * len(_bands("vs")), "1m", span, 2)
    _history(store, "vs", 3 * len(_bands("vs")), "1h", 10 * YEAR, 3)
    files = []
    for key, a in (("t", t), ("n", n), ("agg", np.stack([lo, mean, hi], -1).astype("<f4"))):
        files.append(folder / f"{name}-{key}.npy")
        np.save(files[-1], a)
    ref = best_time(lambda: [np.load(f) for f in files], repeat, 0.0)
    end = T0 + span
    ours = best_time(lambda: store.trend(HISTORY, "vs", "d2.peak", T0, end, level="1m",
                                         now=end), repeat, 0.0)
    got = store.trend(HISTORY, "vs", "d2.peak", T0, end, level="1m", now=end)
    if len(got) != len(t) or not np.allclose(got.mean, mean[:, 1], rtol=1e-6):
        raise RuntimeError(f"{name}: the query returned other values than were written")
    days = span / 86400
    return Result(SUITE, f"query one band feature over {days:g} days of 1-min aggregates, "
                  f"{name}", ours, "s", f"np.load of the channel's rows ({1e3 * ref:.0f} ms)",
                  ours / ref, QUERY_TARGET / ref if name == "embedded" else None,
                  higher_is_better=False,
                  note=f"{len(t)} rows of {3 * len(_bands('vs'))} series; best of {repeat}"
                       + ("; target < 1 s" if name == "embedded" else ""))


def _suite(folder: Path, quick: bool, pg=None) -> list[Result]:
    name = "PostgreSQL" if pg else "embedded"
    seconds = 30 if quick else 120
    results = [_write_cost(folder / name, seconds, pg)]
    with open_store(pg.url if pg else folder / name / "rated.sqlite") as store:
        _rated_hour(store, 600 if quick else 3600)
        year = YEAR if not (pg and quick) else 30 * 86400.0
        results.append(_query(store, folder, year, name, 3))
        results += _disk(store, name)
    return results


def run(quick: bool = False) -> list[Result]:
    from monitor.trends.server import PostgresMissing, TemporaryPostgres

    with tempfile.TemporaryDirectory(prefix="gearwatch-bench-") as tmp:
        folder = Path(tmp)
        results = _suite(folder, quick)
        try:
            import psycopg  # noqa: F401
        except ImportError:
            psycopg = None
        try:
            if psycopg is None:
                raise PostgresMissing("psycopg is not installed (pip install "
                                      "'gearwatch[postgresql]')")
            with TemporaryPostgres() as pg:
                results += _suite(folder, quick, pg)
        except PostgresMissing as exc:
            print(f"trends: PostgreSQL not measured: {exc}", file=sys.stderr)
            results.append(Result(SUITE, "PostgreSQL figures", math.nan, "",
                                  note=f"not measured: {exc}"))
    return results

