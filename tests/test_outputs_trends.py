"""The trend output of a running monitor: every window, limit and alarm the pipeline hands its
outputs ends up in the store, on the trend clock."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from disks import fill, small_disk

from drivers.replay import ReplaySource
from monitor.detection.profile import builtin_profile
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.errors import ConfigError
from monitor.events import ChannelState, OperatingPoint
from monitor.outputs import Journal, Output, OutputContext, OutputError, Outputs, create_output
from monitor.outputs.trends import TrendOutput
from monitor.runtime.validation import default_config, replay
from monitor.trends import open_store

RECORDING = Path(__file__).resolve().parents[1] / "replay_data" / "onset_tip_2mm.npz"


class Collector(Output):
    """What the monitor handed its outputs, to hold the store against."""

    kind = "collector"

    def __init__(self, context: OutputContext):
        super().__init__("collector", context)
        self.features, self.limits, self.alarms, self.points = [], [], [], []

    def open(self) -> Collector:
        return self

    def publish_alarm(self, alarm) -> bool:
        self.alarms.append(alarm)
        return True

    def publish_features(self, channel, batch) -> None:
        if len(batch.t):
            self.features.append(batch)

    def publish_operating(self, point) -> None:
        self.points.append(point)

    def set_thresholds(self, channel, alert, danger, reference=None) -> None:
        self.limits.append((np.array(alert), np.array(danger)))

    def close(self) -> None:
        pass


def test_a_replay_keeps_every_window_limit_and_alarm(tmp_path):
    with ReplaySource(RECORDING) as src:
        specs = src.channels
    state = tmp_path / "state"
    cfg = default_config("builtin", specs, builtin_profile(), 2.0, str(state))
    context = OutputContext(rig="replay", channels=("vs",), state_dir=state)
    trends = TrendOutput.from_config("trends", {}, context)
    seen = Collector(context)
    report = replay([RECORDING], cfg, Outputs([trends, seen],
                                              Journal(tmp_path / "outputs" / "alarms.jsonl")))
    with open_store(state / "trends.sqlite") as store:
        stream = np.concatenate([b.t for b in seen.features])
        raw = {f: store.trend("replay", "vs", f"d4.{f}", 0, 1e12, level="raw")
               for f in ("peak", "p2p", "rms")}
        assert len(raw["peak"]) == len(stream) > 70
        # on the trend clock the stream keeps its spacing
        np.testing.assert_allclose(np.diff(raw["peak"].t), np.diff(stream), atol=2e-6)
        for f, got in raw.items():
            sent = np.concatenate([getattr(b, f)[:, 3] for b in seen.features])
            np.testing.assert_array_equal(got.mean, sent.astype(np.float32))
        start, end = raw["peak"].t[0], raw["peak"].t[-1] + 1
        t, alert, danger = store.limits("replay", "vs", "d4.peak", start, end)
        assert alert.tolist() == [np.float32(lim[0][3, 0]) for lim in seen.limits]
        assert danger.tolist() == [np.float32(lim[1][3, 0]) for lim in seen.limits]
        alarms = store.alarms("replay", "vs", start - 10, end)
        assert [a["id"] for _, a in alarms] == [a.id for a in seen.alarms] != []
        assert [a.id for a in seen.alarms] == [a.id for a in report.alarms]
        speed = store.trend("replay", "operating", "speed_rpm", 0, 1e12, level="raw")
        assert len(speed) == len(seen.points) > 0
        np.testing.assert_allclose(speed.mean, [p.speed_rpm for p in seen.points], rtol=1e-6)
    assert not trends.spool.path.exists()


def test_each_window_carries_the_channels_latest_state(tmp_path):
    context = OutputContext(rig="rig", channels=("vs",), state_dir=tmp_path)
    out = TrendOutput.from_config("trends", {"interval": 60.0}, context).open()
    bands = band_table(1000.0, 2)
    try:
        for i, (level, health, mode) in enumerate((("normal", "ok", "learning"),
                                                   ("danger", "ok", "armed"),
                                                   ("sensor_fault", "flatline", "armed"))):
            out.publish_state([ChannelState("vs", i, level, health, mode=mode)])
            v = np.ones((1, 3))
            out.publish_features("vs", FeatureBatch(np.array([i + 0.1]), v, v, v, bands))
            out.publish_operating(OperatingPoint(i + 0.1, 1400.0 + i, None))
    finally:
        out.close()  # writes what is left
    with open_store(tmp_path / "trends.sqlite") as store:
        codes = store._fetch("SELECT level, health, mode FROM trend_raw_1 ORDER BY t")
        load = store.trend("rig", "operating", "load", 0, 1e12, level="raw")
    assert codes == [(0, 0, 1), (2, 0, 0), (3, 2, 0)]
    assert np.isnan(load.mean).all() and len(load) == 3


def test_configuration_mistakes_name_their_key(tmp_path):
    context = OutputContext(rig="rig", channels=("vs",), state_dir=tmp_path)

    def build(table, ctx=context):
        return create_output("trends", table, ctx, "rig.toml")

    with pytest.raises(ConfigError, match=r"key 'outputs.trends.url'.*either path"):
        build({"path": "t.sqlite", "url": "postgresql://db/x"})
    with pytest.raises(ConfigError, match=r"key 'outputs.trends.url'.*postgresql://user"):
        build({"url": "mysql://db/x"})
    with pytest.raises(ConfigError, match=r"retention.1s'.*expected a duration"):
        build({"retention": {"1s": "a week"}})
    with pytest.raises(ConfigError, match=r"key 'outputs.trends.interval'"):
        build({"interval": 0.0})
    with pytest.raises(ConfigError, match=r"key 'outputs.trends.keep'.*allowed keys"):
        build({"keep": "1d"})
    clash = OutputContext(rig="rig", channels=("vs", "operating"), state_dir=tmp_path)
    with pytest.raises(ConfigError, match=r"key 'outputs.trends'.*'operating'"):
        build({}, clash)


def test_a_file_that_cannot_be_a_store_stops_the_start(tmp_path):
    (tmp_path / "trends.sqlite").mkdir()
    out = create_output("trends", {}, OutputContext(rig="rig", channels=("vs",),
                                                    state_dir=tmp_path))
    with pytest.raises(OutputError, match="outputs.trends: cannot open the trend store"):
        out.open()


def hand_window(out: TrendOutput, i: int) -> None:
    v = np.full((1, 3), float(i))
    out.publish_features("vs", FeatureBatch(np.array([0.1 * (i + 1)]), v, v, v,
                                            band_table(1000.0, 2)))


@pytest.mark.parametrize("damage", ["cut short", "garbled"])
def test_a_damaged_store_is_moved_aside_and_a_fresh_one_started(tmp_path, damage, caplog):
    context = OutputContext(rig="rig", channels=("vs",), state_dir=tmp_path)
    out = TrendOutput.from_config("trends", {"interval": 60.0}, context).open()
    for i in range(200):
        hand_window(out, i)
    out.close()
    path = tmp_path / "trends.sqlite"
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 3] if damage == "cut short"
                     else data[:100] + b"\x5a" * 4096 + data[4196:])
    out = TrendOutput.from_config("trends", {"interval": 60.0}, context).open()
    try:
        assert out.trouble() == "history degraded"
        hand_window(out, 7)
        out.flush()
    finally:
        out.close()
    (aside,) = tmp_path.glob("trends.sqlite.damaged-*")
    assert aside.read_bytes()[:100] == data[:100]  # the damaged history is kept as it was
    with open_store(path) as store:  # the fresh one has what came after
        assert store.trend("rig", "vs", "d1.peak", 0, 1e12, level="raw").mean.tolist() == [7.0]
    said = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert len(said) == 1 and "a fresh store started" in said[0]


def test_a_full_disk_is_told_once_and_its_end_once(tmp_path, caplog):
    state = tmp_path / "state"
    unmount = small_disk(state, "1m")
    caplog.set_level("INFO", logger="monitor.outputs.trends")
    context = OutputContext(rig="rig", channels=("vs",), state_dir=state)
    out = TrendOutput.from_config("trends", {"interval": 60.0, "retry_initial": 0.01,
                                             "retry_max": 0.02}, context).open()
    try:
        hand_window(out, 0)
        out.flush()
        fill(state / "filler")
        for i in range(1, 60):  # a store that reads fine but takes nothing
            hand_window(out, i)
            out.flush()
            time.sleep(0.005)
        assert out.trouble() == "history degraded"
        (state / "filler").unlink()
        time.sleep(0.05)
        hand_window(out, 60)
        out.flush()
        assert out.trouble() is None
    finally:
        out.close()
        subprocess.run(unmount, check=False)
    said = [r.getMessage() for r in caplog.records]
    assert sum("database or disk is full" in m for m in said) == 1, said
    assert sum("writable again" in m for m in said) == 1, said
    back = next(m for m in said if "writable again" in m)
    assert back.endswith("windows could be neither written nor spooled meanwhile")


def test_a_store_found_damaged_while_running_is_moved_aside_and_written_anew(tmp_path):
    context = OutputContext(rig="rig", channels=("vs",), state_dir=tmp_path)
    out = TrendOutput.from_config("trends", {"interval": 60.0}, context).open()
    try:
        for i in range(200):
            hand_window(out, i)
        out.flush()
        path = tmp_path / "trends.sqlite"
        out._store.close()  # checkpointed into the file, which a bad sector then garbles
        data = path.read_bytes()
        path.write_bytes(data[:100] + b"\x5a" * (len(data) - 100))
        hand_window(out, 500)
        out.flush()
        assert out.trouble() == "history degraded" and not out.spool.path.exists()
    finally:
        out.close()
    assert len(list(tmp_path.glob("trends.sqlite.damaged-*"))) == 1
    with open_store(tmp_path / "trends.sqlite") as store:
        assert store.trend("rig", "vs", "d1.peak", 0, 1e12, level="raw").mean.tolist() == [500.0]
