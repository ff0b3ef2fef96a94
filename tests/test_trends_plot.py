"""`monitor.trends.plot`: the trend history of a replay of the shipped recordings, drawn."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image

from monitor.cli import main
from monitor.trends import open_store
from monitor.trends.plot import plot_trend, resumes

MANIFEST = Path(__file__).resolve().parents[1] / "replay_data" / "manifest.toml"


def test_each_recording_of_a_replay_starts_where_the_line_breaks(tmp_path):
    store = tmp_path / "trends.sqlite"
    assert main(["replay", str(MANIFEST), "--baseline-seconds", "4", "--trends",
                 str(store)]) == 0
    with open_store(store) as s:
        trend = s.trend("replay", "vs", "d2.peak", 0, 1e12, level="raw")
        limits = s.limits("replay", "vs", "d2.peak", 0, 1e12)
        alarms = s.alarms("replay", "vs", 0, 1e12)
    starts = resumes(trend)
    assert len(starts) == 4  # five recordings, each a pipeline started afresh
    assert len(trend) == 5 * 76 and list(starts) == [76, 152, 228, 304]
    png = tmp_path / "d2.png"
    plot_trend(trend, limits, alarms, png)
    assert matplotlib.image.imread(png).shape[1] > 800
