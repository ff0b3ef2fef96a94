"""Benchmark suite 'trends' on small data (figures are checked for shape, not speed)."""

from __future__ import annotations

from monitor.bench import trends
from monitor.trends import open_store


def test_the_embedded_figures(tmp_path):
    cost = trends._write_cost(tmp_path / "written", seconds=5)
    assert cost.unit == "% of a core" and 0 < cost.value < 100 and cost.target == 0.02
    assert "a bare sqlite3 insert" in cost.note
    with open_store(tmp_path / "rated.sqlite") as store:
        trends._rated_hour(store, 120)
        query = trends._query(store, tmp_path, 7 * 86400, "embedded", repeat=1)
        disk = {r.name: r for r in trends._disk(store, "embedded")}
    assert query.unit == "s" and query.value > 0 and query.ratio > 0
    assert "10080 rows of 21 series" in query.note
    vs = disk["disk at the default retentions, vs (7 bands, 21 series), embedded"]
    # from the bytes per row: more than the float32 payload, by its keys and page slack
    assert 1.0 < vs.ratio < 2.0 and vs.value > 300
    assert vs.target is not None
    day = disk["bytes per channel-day, vs (7 bands, 21 series), embedded"]
    assert 1.0 < day.ratio < 2.0 and "bytes per row: raw" in day.note
    assert {r.target for r in disk.values() if r is not vs} == {None}
    assert len(disk) == 6  # per day and at steady state: VS, AE, the operating point
