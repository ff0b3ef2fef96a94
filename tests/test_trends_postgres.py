"""The trend history on a real PostgreSQL server (the OS packages' binaries, on 127.0.0.1):
partitioned by time, shared by rigs, and nothing lost while the server restarts."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest
from alarms import make_alarm

from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.outputs.base import OutputContext
from monitor.outputs.trends import TrendOutput
from monitor.trends.records import Batch, Rows, band_columns

psycopg = pytest.importorskip("psycopg")

from monitor.trends.postgres import PostgresStore  # noqa: E402
from monitor.trends.server import PostgresMissing, TemporaryPostgres  # noqa: E402

BANDS = band_table(10_000.0, 3)
FAST = {"interval": 0.2, "retry_initial": 0.1, "retry_max": 0.5, "timeout": 2.0}


@pytest.fixture(scope="module")
def pg():
    try:
        with TemporaryPostgres() as server:
            yield server
    except PostgresMissing as exc:
        pytest.skip(str(exc))


class Feeder:
    """Hands a trend output windows of channel vs (stream time 0.1 s apart) and alarms."""

    def __init__(self, out: TrendOutput, rig: str):
        self.out, self.rig = out, rig
        self.values: list[np.ndarray] = []
        self.alarms: list[str] = []
        self.rng = np.random.default_rng(0)

    def feed(self, seconds: float) -> None:
        """Hand over ``seconds`` of windows, 20 a second of wall time."""
        for _ in range(round(seconds * 20)):
            v = self.rng.uniform(1.0, 2.0, (1, len(BANDS)))
            t = 0.1 * (len(self.values) + 1)
            self.out.publish_features("vs", FeatureBatch(np.array([t]), v, v, v, BANDS))
            self.values.append(v[0])
            if len(self.values) % 25 == 0:
                alarm = make_alarm(len(self.alarms), rig=self.rig, t=t,
                                   id=f"{self.rig}/vs/{len(self.alarms)}")
                self.out.publish_alarm(alarm)
                self.alarms.append(alarm.id)
            time.sleep(0.05)


def output(pg, rig: str, state) -> TrendOutput:
    context = OutputContext(rig=rig, channels=("vs",), state_dir=state)
    return TrendOutput.from_config("trends", {"url": pg.url, **FAST}, context)


def held(pg, rig: str, feeder: Feeder) -> None:
    """The server holds every window and alarm ``feeder`` handed over, once."""
    with PostgresStore(pg.url) as store:
        raw = store.trend(rig, "vs", "d2.peak", 0, 1e12, level="raw")
        # in order, none lost, none twice
        np.testing.assert_array_equal(raw.mean, np.float32([v[1] for v in feeder.values]))
        assert np.all(np.diff(raw.t) > 0)
        seconds = store.trend(rig, "vs", "d2.peak", 0, 1e12, level="1s")
        assert seconds.n.sum() == len(feeder.values)
        got = [a["id"] for _, a in store.alarms(rig, "vs", 0, 1e12)]
        assert sorted(got) == sorted(feeder.alarms) and len(got) == len(set(got))


def test_a_server_restart_mid_run_loses_nothing(pg, tmp_path, caplog):
    caplog.set_level(logging.INFO, "monitor.outputs.trends")
    out = output(pg, "restarted", tmp_path / "state").open()
    feeder = Feeder(out, "restarted")
    try:
        feeder.feed(1.5)
        pg.stop()  # sessions cut, mid-transaction or not
        feeder.feed(1.5)
        assert len(out.spool) > 0  # what the server could not take waits on disk
        pg.start()
        feeder.feed(1.5)
    finally:
        out.close()
    assert not out.spool.path.exists()
    assert "keeping trends in" in caplog.text and "writable again" in caplog.text
    held(pg, "restarted", feeder)


def test_a_monitor_down_with_its_server_gets_everything_there_once_both_are_back(pg, tmp_path):
    pg.stop()
    try:
        late = output(pg, "late", tmp_path / "late").open()  # the monitor starts anyway
        feeder = Feeder(late, "late")
        feeder.feed(1.0)
        late.close()  # and stops before the server is back: its trends wait on disk
        assert late.spool.path.stat().st_size > 0
    finally:
        pg.start()
    late = feeder.out = output(pg, "late", tmp_path / "late").open()  # the spool goes first
    other = output(pg, "other", tmp_path / "other").open()  # rigs share a server
    second = Feeder(other, "other")
    try:
        feeder.feed(1.0)
        second.feed(1.0)
    finally:
        late.close()
        other.close()
    assert not late.spool.path.exists()
    held(pg, "late", feeder)
    held(pg, "other", second)
    with PostgresStore(pg.url) as store:
        assert {"late", "other"} <= set(store.rigs())


def test_levels_are_partitioned_by_time_and_retention_drops_old_partitions(pg):
    columns = band_columns([b.name for b in BANDS])
    t0 = 1_750_000_000.0
    with PostgresStore(pg.url) as store:
        def write(at: float) -> None:
            t = at + 0.1 * np.arange(1, 11)
            store.write(Batch("parts", [Rows("vs", columns, t, np.ones((10, len(columns)),
                                                                       np.float32),
                                             np.zeros((10, 3), np.int8))]), now=t[-1])

        write(t0)
        (gid, _), = store.groups("parts")["vs"]

        def partitions(level: str) -> list[str]:
            return [r[0] for r in store._fetch(
                "SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
                "WHERE i.inhparent = CAST(? AS regclass) ORDER BY 1", (f"trend_{level}_{gid}",))]

        day = int(t0 // 86400)
        assert partitions("raw") == [f"trend_raw_{gid}_p{day}"]
        assert partitions("1m") == [f"trend_1m_{gid}_p{day // 30}"]
        store._retained = -np.inf  # the next write runs retention
        write(t0 + 10 * 86400)  # ten days on: a day of windows, a week of seconds kept
        assert partitions("raw") == [f"trend_raw_{gid}_p{day + 10}"]
        assert partitions("1s") == [f"trend_1s_{gid}_p{day + 10}"]
        minutes = store.trend("parts", "vs", "d1.peak", t0, t0 + 11 * 86400, level="1m")
        assert minutes.n.tolist() == [10, 10]


def test_the_server_binaries_are_found_where_the_windows_installer_puts_them(
        tmp_path, monkeypatch):
    from monitor import portable
    from monitor.trends.server import binaries

    for version in ("9.6", "15", "16"):
        folder = tmp_path / "PostgreSQL" / version / "bin"
        folder.mkdir(parents=True)
        for tool in ("pg_ctl.exe", "initdb.exe"):
            (folder / tool).write_bytes(b"")
    monkeypatch.setattr(portable, "WINDOWS", True)
    monkeypatch.setenv("ProgramFiles", str(tmp_path))
    assert binaries() == tmp_path / "PostgreSQL" / "16" / "bin"  # the newest
