"""Trend stores, SQLite and a real PostgreSQL server alike: what is written comes back, at
every level, within its retention."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from monitor.trends import TrendError
from monitor.trends.levels import rollup, with_retention
from monitor.trends.records import Batch, Limits, Rows, band_columns
from monitor.trends.sqlite import SqliteStore

T0 = 1_750_000_000.0  # Unix s
COLUMNS = band_columns(["d1", "d2", "a2"])
_databases = itertools.count()


@pytest.fixture(scope="module")
def postgres():
    """A PostgreSQL server of this machine's packages on 127.0.0.1, for this module."""
    pytest.importorskip("psycopg")
    from monitor.trends.server import PostgresMissing, TemporaryPostgres

    try:
        with TemporaryPostgres() as pg:
            yield pg
    except PostgresMissing as exc:
        pytest.skip(str(exc))


def fresh_database(pg) -> str:
    """The URL of a new, empty database on the server."""
    import psycopg

    name = f"trends_{next(_databases)}"
    with psycopg.connect(pg.url, autocommit=True) as db:
        db.execute(f"CREATE DATABASE {name}")
    return pg.url.rsplit("/", 1)[0] + f"/{name}"


@pytest.fixture(params=["sqlite", "postgresql"])
def make_store(request, tmp_path):
    """``make_store(levels=None)``: a new empty store of the kind under test."""
    made = []

    def make(levels=None):
        kw = {} if levels is None else {"levels": levels}
        if request.param == "sqlite":
            store = SqliteStore(tmp_path / f"trends-{len(made)}.sqlite", **kw)
        else:
            from monitor.trends.postgres import PostgresStore

            store = PostgresStore(fresh_database(request.getfixturevalue("postgres")), **kw)
        made.append(store)
        return store

    yield make
    for store in made:
        store.close()


def windows(seconds: float, start: float = T0, seed: int = 0, columns=COLUMNS):
    """Windows every 0.1 s from ``start``: times, float32 values, state codes."""
    rng = np.random.default_rng(seed)
    t = start + 0.05 + 0.1 * np.arange(round(seconds * 10))
    values = rng.lognormal(0, 0.5, (len(t), len(columns))).astype(np.float32)
    state = rng.integers(0, 3, (len(t), 3)).astype(np.int8)
    return t, values, state


def write_per_second(store, t, values, state, group="vs", columns=COLUMNS, rig="rig"):
    """The windows in one batch per second, as the writer thread would."""
    for s in np.unique(np.floor(t)):
        i = np.floor(t) == s
        store.write(Batch(rig, [Rows(group, columns, t[i], values[i], state[i])]),
                    now=t[i][-1])


def test_every_window_comes_back_and_every_level_is_its_rollup(make_store):
    store = make_store()
    t, values, state = windows(150)
    write_per_second(store, t, values, state)
    raw = store.trend("rig", "vs", "d2.p2p", T0, T0 + 200, level="raw")
    col = COLUMNS.index("d2.p2p")
    np.testing.assert_allclose(raw.t, t, rtol=0, atol=1e-6)  # kept to the microsecond
    np.testing.assert_array_equal(raw.mean, values[:, col])
    assert raw.n.tolist() == [1] * len(t)
    expect = (t, np.ones(len(t), np.int64), values, values, values, state)
    for name, step in (("1s", 1.0), ("1m", 60.0), ("1h", 3600.0)):
        expect = rollup(*expect, step)
        got = store.trend("rig", "vs", "d2.p2p", T0, T0 + 200, level=name)
        np.testing.assert_array_equal(got.t, expect[0])
        np.testing.assert_array_equal(got.n, expect[1])
        for a, b in zip((got.min, got.mean, got.max), expect[2:5], strict=True):
            np.testing.assert_allclose(a, b[:, col], rtol=1e-6)
    assert store.last_times("rig") == {"vs": pytest.approx(t[-1], abs=1e-6)}


def test_the_level_is_chosen_for_the_span(make_store):
    store = make_store()
    write_per_second(store, *windows(120))
    assert store.trend("rig", "vs", "d1.peak", T0, T0 + 600, now=T0 + 600).level.name == "raw"
    assert store.trend("rig", "vs", "d1.peak", T0, T0 + 3600, now=T0 + 3600).level.name == "1s"
    day = store.trend("rig", "vs", "d1.peak", T0, T0 + 86400, now=T0 + 86400)
    assert day.level.name == "1m" and day.n.sum() == 1200


def test_each_level_is_kept_for_its_retention(make_store):
    levels = with_retention({"raw": "30s", "1s": "2m", "1m": "1h"})
    store = make_store(levels)
    t, values, state = windows(600)
    write_per_second(store, t, values, state)  # retention runs once a minute of `now`
    end = t[-1]
    raw = store.trend("rig", "vs", "d1.rms", T0, end + 1, level="raw")
    seconds = store.trend("rig", "vs", "d1.rms", T0, end + 1, level="1s")
    minutes = store.trend("rig", "vs", "d1.rms", T0, end + 1, level="1m")
    # the last pass ran within a minute of the end, and kept what it found within retention
    assert end - 30 - 60 <= raw.t[0] and raw.t[-1] == t[-1]
    assert end - 120 - 60 <= seconds.t[0] and len(seconds) < 200
    assert minutes.n.sum() == len(t)  # an hour: nothing dropped yet


def test_limits_in_force_at_the_start_and_every_change(make_store):
    store = make_store()
    write_per_second(store, *windows(10))
    col = COLUMNS.index("d2.peak")
    for k, at in enumerate((T0 - 100, T0 + 5, T0 + 50)):
        alert = np.full(len(COLUMNS), np.nan, np.float32)
        alert[col] = 1.0 + k
        store.write(Batch("rig", limits=[Limits("vs", COLUMNS, at, alert, 2 * alert)]),
                    now=T0)
    t, alert, danger = store.limits("rig", "vs", "d2.peak", T0, T0 + 20)
    assert t.tolist() == [T0 - 100, T0 + 5] and alert.tolist() == [1.0, 2.0]
    assert danger.tolist() == [2.0, 4.0]
    _, other, _ = store.limits("rig", "vs", "d1.peak", T0, T0 + 20)
    assert np.isnan(other).all()  # no limit on that feature


def test_alarms_are_kept_once_beside_the_windows(make_store):
    store = make_store()
    alarm = {"id": "rig/vs/7", "channel": "vs", "level": "danger", "band": "d2",
             "feature": "peak", "value": 3.5, "threshold": 2.0, "ratio": float("nan")}
    for _ in range(2):  # sent again after a restart: dropped by id
        store.write(Batch("rig", alarms=[(T0 + 3, alarm)]), now=T0)
    got = store.alarms("rig", "vs", T0, T0 + 10)
    assert len(got) == 1 and got[0][0] == T0 + 3
    assert got[0][1] == {**alarm, "ratio": None}
    assert store.alarms("rig", "vs", T0 + 4, T0 + 10) == []


def test_writing_a_batch_twice_changes_nothing(make_store):
    store = make_store()
    t, values, state = windows(3)
    batch = Batch("rig", [Rows("vs", COLUMNS, t, values, state)])
    store.write(batch, now=T0)
    before = store.trend("rig", "vs", "a2.rms", T0, T0 + 10, level="1s")
    store.write(batch, now=T0)
    after = store.trend("rig", "vs", "a2.rms", T0, T0 + 10, level="1s")
    assert after.n.tolist() == before.n.tolist() == [10, 10, 10]
    np.testing.assert_array_equal(after.mean, before.mean)


def test_a_channel_whose_bands_change_keeps_both_histories(make_store):
    store = make_store()
    write_per_second(store, *windows(5))
    wider = band_columns(["d1", "d2", "d3", "a3"])
    write_per_second(store, *windows(5, start=T0 + 10, columns=wider), columns=wider)
    both = store.trend("rig", "vs", "d2.peak", T0, T0 + 20, level="raw")
    assert len(both) == 100 and np.all(np.diff(both.t) > 0)
    assert len(store.trend("rig", "vs", "a3.peak", T0, T0 + 20, level="raw")) == 50
    assert [cols for _, cols in store.groups("rig")["vs"]] == [COLUMNS, wider]


def test_what_the_store_lacks_is_named(make_store):
    store = make_store()
    write_per_second(store, *windows(1))
    with pytest.raises(TrendError, match=r"no trends of 'ae' on rig 'rig'; it has vs"):
        store.trend("rig", "ae", "d1.peak", T0, T0 + 1)
    with pytest.raises(TrendError, match=r"no trends of 'vs' on rig 'other'; it has none"):
        store.trend("other", "vs", "d1.peak", T0, T0 + 1)
    with pytest.raises(TrendError, match=r"no series 'd9.peak'; it has a2.p2p, a2.peak"):
        store.trend("rig", "vs", "d9.peak", T0, T0 + 1)
    with pytest.raises(TrendError, match=r"unknown level '1d'; the levels are raw, 1s"):
        store.trend("rig", "vs", "d1.peak", T0, T0 + 1, level="1d")
    assert store.rigs() == ["rig"]


def test_history_from_elsewhere_goes_straight_to_its_level(make_store):
    store = make_store()
    t = T0 + 60 * np.arange(1440.0)
    mean = np.linspace(1, 2, 1440)[:, None] * np.ones((1, len(COLUMNS)))
    buckets = (t, np.full(1440, 600), mean / 2, mean, mean * 2, np.zeros((1440, 3), np.int64))
    store.put_buckets("rig", "vs", COLUMNS, "1m", buckets)
    got = store.trend("rig", "vs", "d1.rms", T0, T0 + 86400, level="1m")
    np.testing.assert_allclose(got.mean, mean[:, 0], rtol=1e-6)
    np.testing.assert_allclose(got.max, 2 * mean[:, 0], rtol=1e-6)
    with pytest.raises(TrendError, match="aggregate levels"):
        store.put_buckets("rig", "vs", COLUMNS, "raw", buckets)
