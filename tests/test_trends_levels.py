"""Trend levels: durations, retentions, exact rollups and the level a span is read from."""

from __future__ import annotations

import numpy as np
import pytest

from monitor.errors import ConfigError
from monitor.trends.levels import LEVELS, choose_level, parse_duration, rollup, with_retention

DAY = 86400.0


def test_durations():
    assert parse_duration("90s") == 90
    assert parse_duration("30m") == 1800
    assert parse_duration("1.5h") == 5400
    assert parse_duration("7d") == 7 * DAY
    assert parse_duration("2w") == 14 * DAY
    assert parse_duration("10y") == 3650 * DAY
    assert parse_duration(12) == 12.0
    for bad in ("7", "7 days", "-1d", "0s", "", True):
        with pytest.raises(ConfigError, match="k.r"):
            parse_duration(bad, "rig.toml", "k.r")


def test_the_default_retentions_are_a_day_a_week_a_year_ten_years():
    assert [(lv.name, lv.step, lv.retention) for lv in LEVELS] == [
        ("raw", 0, DAY), ("1s", 1, 7 * DAY), ("1m", 60, 365 * DAY), ("1h", 3600, 3650 * DAY)]


def test_retentions_are_checked_against_their_neighbours():
    levels = with_retention({"raw": "2d", "1h": "20y"})
    assert [lv.retention for lv in levels] == [2 * DAY, 7 * DAY, 365 * DAY, 7300 * DAY]
    with pytest.raises(ConfigError, match=r"key 'outputs.trends.retention.raw'.*at most as long"):
        with_retention({"raw": "8d"}, "rig.toml", "outputs.trends.retention")
    with pytest.raises(ConfigError, match=r"retention.1m'.*at least one 1h bucket"):
        with_retention({"raw": "5m", "1s": "10m", "1m": "30m"}, "rig.toml",
                       "outputs.trends.retention")
    with pytest.raises(ConfigError, match=r"retention.1d'.*levels are raw, 1s, 1m, 1h"):
        with_retention({"1d": "2d"}, "rig.toml", "outputs.trends.retention")


def _windows(seconds: int, k: int = 4, seed: int = 0, nan: float = 0.02):
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.cumsum(rng.uniform(0.05, 0.15, seconds * 10))
    v = rng.lognormal(0, 1, (len(t), k))
    v[rng.random(v.shape) < nan] = np.nan  # windows with a non-finite sample
    state = rng.integers(-1, 3, (len(t), 3))
    return t, v, state


def test_rollup_of_windows_is_count_min_mean_max_per_bucket():
    t, v, state = _windows(30)
    bt, n, lo, mean, hi, st = rollup(t, np.ones(len(t), np.int64), v, v, v, state, 1.0)
    assert np.all(np.diff(bt) > 0) and np.all(bt == np.floor(bt))
    for i, b in enumerate(bt):
        inside = (t >= b) & (t < b + 1)
        assert n[i] == inside.sum()
        np.testing.assert_allclose(lo[i], np.nanmin(v[inside], axis=0))
        np.testing.assert_allclose(mean[i], np.nanmean(v[inside], axis=0))
        np.testing.assert_allclose(hi[i], np.nanmax(v[inside], axis=0))
        assert np.array_equal(st[i], state[inside].max(axis=0))


def test_rollup_of_rollups_equals_the_rollup_of_the_windows():
    t, v, state = _windows(400, nan=0.0)
    ones = np.ones(len(t), np.int64)
    seconds = rollup(t, ones, v, v, v, state, 1.0)
    direct = rollup(t, ones, v, v, v, state, 60.0)
    stacked = rollup(*seconds, 60.0)
    for a, b in zip(direct, stacked, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12)


def test_a_bucket_of_non_finite_windows_is_nan():
    t = np.array([0.1, 0.2, 1.1])
    v = np.array([[np.nan], [np.nan], [2.0]])
    _, n, lo, mean, hi, _ = rollup(t, np.ones(3, np.int64), v, v, v, np.zeros((3, 1)), 1.0)
    assert n.tolist() == [2, 1]
    assert np.isnan([lo[0, 0], mean[0, 0], hi[0, 0]]).all() and mean[1, 0] == 2.0


@pytest.mark.parametrize(("span", "level"), [
    (600, "raw"), (3600, "1s"), (DAY, "1m"), (21 * DAY, "1m"), (365 * DAY, "1h"),
    (3650 * DAY, "1h")])
def test_the_level_for_a_span_gives_at_least_a_thousand_points(span, level):
    now = 1e10
    assert choose_level(LEVELS, now - span, now, now).name == level


def test_the_level_for_a_span_still_holds_its_start():
    now = 1e10
    # a minute two days ago: the windows are gone, its seconds are not
    assert choose_level(LEVELS, now - 2 * DAY, now - 2 * DAY + 60, now).name == "1s"
    # ten days ago: only minutes and hours are left
    assert choose_level(LEVELS, now - 10 * DAY, now - 10 * DAY + 60, now).name == "1m"
    # before even the hours: the coarsest level is the best there is
    assert choose_level(LEVELS, now - 20 * 365 * DAY, now, now).name == "1h"
