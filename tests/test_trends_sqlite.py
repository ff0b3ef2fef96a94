"""The embedded trend store: a file of its owner's, bounded on disk, and whole after SIGKILL at
any moment, losing at most the last second."""

from __future__ import annotations

import os
import random
import signal
import sqlite3
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from monitor.trends.levels import with_retention
from monitor.trends.records import Batch, Rows, band_columns
from monitor.trends.sqlite import SqliteStore

TESTS = Path(__file__).resolve().parent
COLUMNS = band_columns(["d1", "d2", "d3", "d4", "d5", "d6", "a6"])  # a VS channel's 21


def test_the_file_is_its_owners_alone(tmp_path):
    with SqliteStore(tmp_path / "state" / "trends.sqlite") as store:
        store.rigs()
    assert stat.S_IMODE((tmp_path / "state" / "trends.sqlite").stat().st_mode) == 0o600


def test_disk_stops_growing_once_every_level_is_past_its_retention(tmp_path):
    levels = with_retention({"raw": "2m", "1s": "5m", "1m": "1h"})
    path = tmp_path / "trends.sqlite"
    rng = np.random.default_rng(0)
    pages = {}
    with SqliteStore(path, levels) as store:
        t0 = 1_750_000_000.0
        for s in range(100 * 60):  # 100 minutes of a VS channel, a write a second
            t = t0 + s + 0.1 * np.arange(1, 11)
            values = rng.lognormal(0, 0.3, (10, len(COLUMNS))).astype(np.float32)
            store.write(Batch("rig", [Rows("vs", COLUMNS, t, values,
                                           np.zeros((10, 3), np.int8))]), now=t[-1])
            if s + 1 in (70 * 60, 100 * 60):
                db = store._connection()
                db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                used = db.execute("PRAGMA page_count").fetchone()[0] - db.execute(
                    "PRAGMA freelist_count").fetchone()[0]
                pages[s + 1] = (os.path.getsize(path), used)
        rows = {name: store._fetch(f"SELECT count(*) FROM trend_{name}_1")[0][0]
                for name in ("raw", "1s", "1m", "1h")}
    # each level holds its retention (and up to a minute more: retention runs once a minute)
    assert 1200 <= rows["raw"] <= 1800 and 300 <= rows["1s"] <= 360
    assert 60 <= rows["1m"] <= 61 and rows["1h"] == 2
    (size70, used70), (size100, used100) = pages[70 * 60], pages[100 * 60]
    assert size100 <= 1.05 * size70, pages  # freed pages are taken again
    assert used100 <= 1.05 * used70, pages


def _run_and_kill(state: Path, seed: int, after: float, writing: bool
                  ) -> tuple[int, list[float], float]:
    """Start the writer and kill it with SIGKILL ``after`` s after it started, or with
    ``writing`` after its first window; return how many windows it handed over, when each was
    reported (monotonic s), and when it was killed."""
    proc = subprocess.Popen([sys.executable, str(TESTS / "trends_writer.py"), str(state),
                             str(seed)], stdout=subprocess.PIPE, text=True, cwd=TESTS)
    reported: list[float] = []
    first = threading.Event()

    def read() -> None:
        for _ in proc.stdout:
            reported.append(time.monotonic())
            first.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if writing:
        assert first.wait(60), "the writer never started"
    time.sleep(after)
    killed = time.monotonic()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    reader.join(timeout=10)
    return len(reported), reported, killed


def test_sigkill_at_any_moment_leaves_a_store_that_opens_and_lost_at_most_the_last_second(
        tmp_path):
    state = tmp_path / "state"
    random.seed(14)
    last = 0.0  # the newest window of the runs before, Unix s
    handed_total = 0
    for run in range(6):
        # while the interpreter starts or the store opens, then at moments of writing
        writing = run >= 2
        handed, reported, killed = _run_and_kill(
            state, run, random.uniform(0.0, 3.0) if writing else random.uniform(0.1, 1.5),
            writing)
        with SqliteStore(state / "trends.sqlite") as store:
            assert store._fetch("PRAGMA integrity_check") == [("ok",)]
            t = store.trend("crash", "vs", "d1.peak", last + 1e-3, 1e12, level="raw").t \
                if store.rigs() else np.empty(0)
            # every window handed over more than a second (and a margin for a busy machine)
            # before the kill is there, in order and without a gap
            safe = sum(r < killed - 1.5 for r in reported)
            assert safe <= len(t) <= handed + 1, (run, safe, len(t), handed)
            assert np.allclose(np.diff(t), 0.1, atol=1e-5)
            if len(t):
                # each level is the rollup of what is below it: the same transaction (the
                # first second may hold the run before's last windows too)
                start = np.floor(t[0])
                seconds = store.trend("crash", "vs", "d1.peak", start, t[-1] + 1, level="1s")
                below = store.trend("crash", "vs", "d1.peak", start, t[-1] + 1, level="raw")
                assert seconds.n.sum() == len(below)
                alarms = store.alarms("crash", "vs", t[0] - 1, t[-1] + 1)
                assert len(alarms) <= handed // 20 + 1
                last = t[-1]
        handed_total += handed
    assert handed_total > 60  # the runs did write, and were killed while writing


def test_a_reader_is_not_held_up_by_a_writer_mid_transaction(tmp_path):
    path = tmp_path / "trends.sqlite"
    with SqliteStore(path) as store:
        store.write(Batch("rig", [Rows("vs", COLUMNS, np.array([1e9]),
                                       np.ones((1, len(COLUMNS)), np.float32),
                                       np.zeros((1, 3), np.int8))]), now=1e9)
        other = sqlite3.connect(path, isolation_level=None)
        # without write-ahead logging an exclusive lock would shut every reader out
        other.execute("BEGIN EXCLUSIVE")
        other.execute("DELETE FROM trend_raw_1")
        assert len(store.trend("rig", "vs", "d1.peak", 0, 2e9, level="raw")) == 1
        other.execute("ROLLBACK")
        other.close()
