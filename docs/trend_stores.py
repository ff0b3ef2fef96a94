"""Measure the candidate embedded trend stores: SQLite, DuckDB and Parquet.

    pip install duckdb && python3 docs/trend_stores.py      # about two minutes on two cores

The same synthetic rated load for each (a VS channel of 7 bands and an AE channel of 10 bands,
21 and 30 float32 series, 10 windows a second each, one write a second) and the same year of
1-minute aggregates (count, min, mean, max of the VS channel's 21 series), each store laid out
as it is best used:

- SQLite: ``monitor.trends.sqlite.SqliteStore`` itself (a row per window or bucket, the
  series a float32 BLOB; the rollups to 1 s, 1 min and 1 h in the same transaction);
- DuckDB: a table per channel and level with a FLOAT column per series, windows appended from
  Arrow, the touched buckets rolled up by SQL (DELETE and INSERT … SELECT … GROUP BY);
- Parquet (pyarrow): a file per channel and second for the windows (a file cannot be appended
  to; rollups left out, so its write cost is a lower bound), a file per month of 1-min
  aggregates with a column per series, zstd.

Printed as a Markdown table: process CPU per second of stream (share of a core); bytes per
VS window, measured on a day of windows written at once (Parquet also as written, a file a
second, before any compaction) and per 1-min row; and the time to read one series of a year
of 1-min aggregates. The data are noise-like, so the columnar stores' compression gains little here;
on a real rig's smoother features they would gain more.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from monitor.trends.records import Batch, Rows, band_columns
from monitor.trends.sqlite import SqliteStore

SERIES = {"vs": 21, "ae": 30}
SECONDS = 120
DAY = 864_000  # VS windows
YEAR = 525_600  # minutes
T0 = 1_749_996_000.0


def windows(seconds: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {ch: (rng.uniform(0.01, 10, (1, k)) * rng.lognormal(0, 0.1, (seconds * 10, k))
                 ).astype(np.float32) for ch, k in SERIES.items()}


def day_of_windows() -> tuple[np.ndarray, np.ndarray]:
    """A day of the VS channel's windows: times and (DAY, 21) float32 values."""
    return T0 + 0.1 * np.arange(1, DAY + 1), windows(DAY // 10)["vs"]


def year_of_minutes(k: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(1)
    t = T0 + 60 * np.arange(YEAR)
    mean = (rng.uniform(0.01, 10, (1, k)) * rng.lognormal(0, 0.1, (YEAR, k)))
    return t, np.full(YEAR, 600), mean * 0.9, mean, mean * 1.1


def cpu(fn) -> float:
    start = time.process_time()
    fn()
    return time.process_time() - start


def best(fn, repeat: int = 3) -> float:
    out = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - start)
    return out


def sqlite(folder: Path) -> dict:
    w = windows(SECONDS)
    columns = {ch: tuple(f"s{i}" for i in range(k)) for ch, k in SERIES.items()}
    store = SqliteStore(folder / "trends.sqlite")

    def write():
        for s in range(SECONDS):
            t = T0 + s + 0.1 * np.arange(1, 11)
            store.write(Batch("rig", [Rows(ch, columns[ch], t, w[ch][10 * s:10 * s + 10],
                                           np.zeros((10, 3), np.int8)) for ch in SERIES]),
                        now=t[-1])

    spent = cpu(write)
    day_t, day = day_of_windows()
    cols = tuple(f"s{i}" for i in range(21))
    for i in range(0, DAY, 36_000):  # an hour a transaction
        j = slice(i, i + 36_000)
        store.write(Batch("day", [Rows("vs", cols, day_t[j], day[j],
                                       np.zeros((len(day[j]), 3), np.int8))]), now=day_t[0])
    t, n, lo, mean, hi = year_of_minutes(21)
    for i in range(0, YEAR, 1440):
        j = slice(i, i + 1440)
        store.put_buckets("year", "vs", band_columns(["d1", "d2", "d3", "d4", "d5", "d6",
                                                      "a6"]), "1m",
                          (t[j], n[j], lo[j], mean[j], hi[j], np.zeros((1440, 3), np.int64)))
    size = dict(store._fetch("SELECT name, sum(pgsize) FROM dbstat GROUP BY name"))
    (raw_id,), = store._fetch("SELECT id FROM trend_channels WHERE rig = 'day'")
    (minute_id,), = store._fetch("SELECT id FROM trend_channels WHERE rig = 'year'")
    raw, minute = f"trend_raw_{raw_id}", f"trend_1m_{minute_id}"
    query = best(lambda: store.trend("year", "vs", "d2.peak", T0, T0 + 60 * YEAR, level="1m"))
    store.close()
    return {"cpu": spent / SECONDS, "raw": size[raw] / DAY, "minute": size[minute] / YEAR,
            "query": query}


def duck(folder: Path) -> dict:
    w = windows(SECONDS)
    db = duckdb.connect(str(folder / "trends.duckdb"))
    db.execute("SET threads = 1")
    for ch, k in SERIES.items():
        cols = ", ".join(f"s{i} FLOAT" for i in range(k))
        aggs = ", ".join(f"s{i}_min FLOAT, s{i}_mean FLOAT, s{i}_max FLOAT" for i in range(k))
        db.execute(f"CREATE TABLE {ch}_raw (t DOUBLE, {cols})")
        for level in ("1s", "1m", "1h"):
            db.execute(f"CREATE TABLE {ch}_{level} (t DOUBLE, n INTEGER, {aggs})")
    finer = {"1s": ("raw", 1), "1m": ("1s", 60), "1h": ("1m", 3600)}

    def roll(ch: str, k: int, level: str, start: float, end: float) -> None:
        src, step = finer[level]
        if src == "raw":
            sel = ", ".join(f"min(s{i}), avg(s{i}), max(s{i})" for i in range(k))
            n = "count(*)"
        else:
            sel = ", ".join(f"min(s{i}_min), sum(s{i}_mean * n) / sum(n), max(s{i}_max)"
                            for i in range(k))
            n = "sum(n)"
        b0, b1 = start // step * step, (end // step + 1) * step
        db.execute(f"DELETE FROM {ch}_{level} WHERE t >= ? AND t < ?", (b0, b1))
        db.execute(f"INSERT INTO {ch}_{level} SELECT floor(t / {step}) * {step} AS b, {n}, "
                   f"{sel} FROM {ch}_{src} WHERE t >= ? AND t < ? GROUP BY b", (b0, b1))

    def write():
        for s in range(SECONDS):
            t = T0 + s + 0.1 * np.arange(1, 11)
            db.execute("BEGIN")
            for ch, k in SERIES.items():
                db.register("batch", pa.table({"t": t, **{f"s{i}": w[ch][10 * s:10 * s + 10, i]
                                                          for i in range(k)}}))
                db.execute(f"INSERT INTO {ch}_raw SELECT * FROM batch")
                for level in ("1s", "1m", "1h"):
                    roll(ch, k, level, t[0], t[-1])
            db.execute("COMMIT")

    spent = cpu(write)
    db.execute("CHECKPOINT")
    before = os.path.getsize(folder / "trends.duckdb")
    day_t, day = day_of_windows()
    db.register("day", pa.table({"t": day_t, **{f"s{i}": day[:, i] for i in range(21)}}))
    db.execute("CREATE TABLE day_raw AS SELECT * FROM day")
    db.execute("CHECKPOINT")
    raw = (os.path.getsize(folder / "trends.duckdb") - before) / DAY
    before = os.path.getsize(folder / "trends.duckdb")
    t, n, lo, mean, hi = year_of_minutes(21)
    db.register("year", pa.table({"t": t, "n": n.astype(np.int32), **{
        f"s{i}_{what}": a[:, i].astype(np.float32) for i in range(21)
        for what, a in (("min", lo), ("mean", mean), ("max", hi))}}))
    db.execute("CREATE TABLE year_1m AS SELECT * FROM year")
    db.execute("CHECKPOINT")
    minute = (os.path.getsize(folder / "trends.duckdb") - before) / YEAR
    query = best(lambda: db.execute(
        "SELECT t, n, s1_min, s1_mean, s1_max FROM year_1m WHERE t >= ? AND t < ? ORDER BY t",
        (T0, T0 + 60 * YEAR)).fetchnumpy())
    db.close()
    return {"cpu": spent / SECONDS, "raw": raw, "minute": minute, "query": query}


def parquet(folder: Path) -> dict:
    w = windows(SECONDS)

    def write():
        for s in range(SECONDS):
            t = T0 + s + 0.1 * np.arange(1, 11)
            for ch, k in SERIES.items():
                pq.write_table(pa.table({"t": t, **{f"s{i}": w[ch][10 * s:10 * s + 10, i]
                                                    for i in range(k)}}),
                               folder / f"{ch}-{s}.parquet", compression="zstd")

    spent = cpu(write)
    written = sum(f.stat().st_size for f in folder.glob("vs-*.parquet")) / (SECONDS * 10)
    day_t, day = day_of_windows()
    pq.write_table(pa.table({"t": day_t, **{f"s{i}": day[:, i] for i in range(21)}}),
                   folder / "day.parquet", compression="zstd")
    raw = (folder / "day.parquet").stat().st_size / DAY
    t, n, lo, mean, hi = year_of_minutes(21)
    months = np.array_split(np.arange(YEAR), 12)
    for m, idx in enumerate(months):
        pq.write_table(pa.table({"t": t[idx], "n": n[idx].astype(np.int32), **{
            f"s{i}_{what}": a[idx, i].astype(np.float32) for i in range(21)
            for what, a in (("min", lo), ("mean", mean), ("max", hi))}}),
            folder / f"year-{m:02d}.parquet", compression="zstd")
    minute = sum(f.stat().st_size for f in folder.glob("year-*.parquet")) / YEAR
    files = sorted(folder.glob("year-*.parquet"))
    query = best(lambda: [pq.read_table(f, columns=["t", "n", "s1_min", "s1_mean", "s1_max"])
                          for f in files])
    return {"cpu": spent / SECONDS, "raw": raw, "minute": minute, "query": query,
            "written": written}


def main() -> None:
    print("| store | write CPU at rated load | bytes per window (VS) | bytes per 1-min row "
          "(VS) | one series over a year of 1-min rows |")
    print("|---|---|---|---|---|")
    for name, fn in (("SQLite (the store)", sqlite), ("DuckDB", duck),
                     ("Parquet (no rollups)", parquet)):
        with tempfile.TemporaryDirectory() as tmp:
            r = fn(Path(tmp))
        written = f" ({r['written']:.0f} as written)" if "written" in r else ""
        print(f"| {name} | {100 * r['cpu']:.2f} % of a core | {r['raw']:.0f}{written} | "
              f"{r['minute']:.0f} | {r['query']:.3f} s |", flush=True)


if __name__ == "__main__":
    main()
