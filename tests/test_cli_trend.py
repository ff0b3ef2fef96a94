"""``gearwatch trend`` on the history ``gearwatch replay --trends`` kept of a recording whose
tooth tip breaks half-way: the summary, the CSV, the plot, and mistakes in one line."""

from __future__ import annotations

import csv
import dataclasses
import io
import sqlite3
import time
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from monitor.cli import main
from monitor.trends import open_store

RECORDING = Path(__file__).resolve().parents[1] / "replay_data" / "onset_tip_2mm.npz"


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("trend") / "trends.sqlite"
    assert main(["replay", str(RECORDING), "--baseline-seconds", "2", "--trends",
                 str(path)]) == 0
    return path


def trend(*args: str) -> int:
    return main(["trend", *args])


def test_the_replay_kept_every_window_and_the_summary_says_so(store, capsys):
    with open_store(store) as s:
        windows = len(s.trend("replay", "vs", "d4.peak", 0, 1e12, level="raw"))
        alarms = [a for _, a in s.alarms("replay", "vs", 0, 1e12)]
    assert windows == 76  # 8 s of stream, a window every 0.1 s after the filters settle
    assert trend("--store", str(store), "--channel", "vs", "--band", "d4") == 0
    line = capsys.readouterr().out.strip()
    mine = sum(a["band"] == "d4" and a["feature"] == "peak" for a in alarms)
    assert line.startswith("replay vs d4.peak from ") and "1m aggregates" in line
    assert f"of {windows} windows" in line and line.endswith(f"; {mine} alarms")
    assert "alert " in line and "danger " in line


def test_csv_holds_the_points_of_the_level_asked(store, tmp_path, capsys):
    out = tmp_path / "d4.csv"
    assert trend("--store", str(store), "--channel", "vs", "--band", "d4", "--feature",
                 "p2p", "--since", "1h", "--level", "raw", "--csv", str(out)) == 0
    rows = list(csv.DictReader(out.open()))
    with open_store(store) as s:
        raw = s.trend("replay", "vs", "d4.p2p", 0, 1e12, level="raw")
    assert [float(r["mean"]) for r in rows] == pytest.approx(raw.mean.tolist(), rel=1e-6)
    assert [float(r["unix_s"]) for r in rows] == pytest.approx(raw.t.tolist(), abs=1e-5)
    assert rows[0]["time"].endswith("Z") and {r["n"] for r in rows} == {"1"}
    capsys.readouterr()
    assert trend("--store", str(store), "--channel", "vs", "--band", "d4", "--since", "1h",
                 "--csv", "-") == 0
    seconds = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))  # CSV alone
    assert sum(int(r["n"]) for r in seconds) == len(rows) and 8 <= len(seconds) <= 10


def test_the_plot_draws_the_series_its_levels_and_alarms(store, tmp_path):
    png = tmp_path / "d2.png"
    assert trend("--store", str(store), "--channel", "vs", "--band", "d2", "--since", "1h",
                 "--level", "raw", "--plot", str(png)) == 0
    image = matplotlib.image.imread(png)[..., :3]
    assert image.shape[0] > 300 and image.shape[1] > 800

    def pixels(rgb: str) -> int:
        colour = np.array([int(rgb[i:i + 2], 16) / 255 for i in (0, 2, 4)])
        return int((np.abs(image - colour).max(axis=-1) < 0.1).sum())  # antialiased

    from monitor import plotstyle

    assert pixels(plotstyle.VALUE[1:]) > 200  # the series
    assert pixels(plotstyle.COLOURS["danger"][1:]) > 100  # the danger level
    assert pixels(plotstyle.COLOURS["alert"][1:]) > 100  # the alert level, the alert alarms


def test_the_plot_zooms_to_the_data_at_the_finest_level_that_fills_them(store):
    """Over the default day the summary reads minutes; the picture, the replay's 8 s of
    windows, with the limits and every alarm of the span."""
    from monitor.cli.trend import OPTIONS, _pictured
    from monitor.trends.query import TrendRequest

    request = TrendRequest.make("vs", "d4", "peak", "1d", "now", names=OPTIONS)
    with open_store(store) as s:
        latest = s.last_times("replay")["vs"]
        request = dataclasses.replace(request, end=max(request.end, latest + 1e-3))
        day = s.trend("replay", "vs", "d4.peak", request.start, request.end)
        trend, limits, alarms = _pictured(s, "replay", request, time.time())
        everything = s.alarms("replay", "vs", 0, 1e12)
    assert day.level.name == "1m" and len(day) <= 2  # what the picture used to be
    assert trend.level.raw and len(trend) == 76
    assert trend.t[-1] - trend.t[0] == pytest.approx(7.5, abs=0.01)
    assert len(limits[0]) >= 1 and len(alarms) == len(everything)


def test_a_pause_in_the_data_breaks_the_line_where_they_resume():
    from monitor.trends.levels import LEVELS
    from monitor.trends.plot import resumes
    from monitor.trends.store import Trend

    t = np.r_[np.arange(0.0, 8.0, 0.1), 600.0 + np.arange(0.0, 8.0, 0.1)]
    ones = np.ones(len(t))
    trend = Trend("rig", "vs", "d4.peak", LEVELS[0], t, ones.astype(int), ones, ones, ones)
    assert resumes(trend).tolist() == [80]


def test_the_operating_point_and_a_configuration_file(store, tmp_path, capsys):
    config = tmp_path / "rig.toml"
    config.write_text(f"""
[rig]
name = "replay"
state_dir = "state"
[sources.rec]
driver = "replay"
[channels.vs]
source = "rec"
[outputs.trends]
path = "{store}"
""")
    assert trend("--config", str(config), "--feature", "speed_rpm", "--since", "1h") == 0
    line = capsys.readouterr().out
    assert line.startswith("replay operating speed_rpm from") and "mean 1487" in line


@pytest.mark.parametrize(("args", "message"), [
    (["--channel", "vs", "--band", "d4"], "give --config (the daemon's configuration) or "
                                          "--store"),
    (["--store", "nowhere.sqlite", "--channel", "vs", "--band", "d4"],
     "nowhere.sqlite: no trend store there"),
    (["--store", "{store}", "--channel", "ae", "--band", "d4"],
     "no trends of 'ae' on rig 'replay'; it has operating, vs"),
    (["--store", "{store}", "--channel", "vs", "--band", "d4", "--since", "yesterday"],
     "--since must be Unix seconds, an ISO date or time"),
    (["--store", "{store}", "--channel", "vs", "--band", "d4", "--since", "now",
      "--until", "1h"], "the span must end after it starts: --since "),
    (["--store", "{store}", "--channel", "vs", "--band", "d4", "--plot", "/missing/x.png"],
     "--plot /missing/x.png: No such file or directory"),
    (["--store", "{store}", "--channel", "vs", "--band", "d4", "--csv", "/missing/x.csv"],
     "--csv /missing/x.csv: No such file or directory"),
    (["--store", "{store}", "--channel", "vs"], "the band feature 'peak' needs a band, e.g. d2"),
    (["--store", "{store}", "--channel", "vs", "--band", "d4", "--feature", "kurtosis"],
     "--feature must be one of peak, p2p, rms, speed_rpm, load"),
    (["--store", "{store}", "--channel", "vs", "--band", "d4", "--rig", "other"],
     "no trends of 'vs' on rig 'other'"),
])
def test_mistakes_are_one_line(store, capsys, args, message):
    assert trend(*(a.format(store=store) for a in args)) == 2
    err = capsys.readouterr().err
    assert err.startswith("gearwatch: error: ") and message in err and err.count("\n") == 1


def test_a_configuration_without_trends_says_so(tmp_path, capsys):
    config = tmp_path / "rig.toml"
    config.write_text('[rig]\nname = "r"\n[sources.s]\ndriver = "replay"\n'
                      '[channels.vs]\nsource = "s"\n')
    assert trend("--config", str(config), "--channel", "vs", "--band", "d2") == 2
    assert "key 'outputs': no [outputs.trends] table" in capsys.readouterr().err


def test_a_file_that_is_no_trend_store_is_left_alone(tmp_path, capsys):
    other = tmp_path / "other.sqlite"
    sqlite3.connect(other).execute("CREATE TABLE mine (x)").connection.commit()
    assert trend("--store", str(other), "--channel", "vs", "--band", "d2") == 2
    assert "not a trend store (no trend_channels table)" in capsys.readouterr().err
    tables = sqlite3.connect(other).execute("SELECT name FROM sqlite_master").fetchall()
    assert tables == [("mine",)]


def test_a_server_that_does_not_answer_is_one_line(capsys):
    pytest.importorskip("psycopg")
    from monitor.net import free_port

    url = f"postgresql://gearwatch@127.0.0.1:{free_port()}/postgres"  # nobody listens
    assert trend("--store", url, "--channel", "vs", "--band", "d2") == 2
    err = capsys.readouterr().err
    assert err.startswith("gearwatch: error: PostgreSQL 127.0.0.1:") and err.count("\n") == 1
    assert "Connection refused" in err
