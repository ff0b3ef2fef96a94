"""rerun output: write an .rrd, read it back with rr.chunk.RrdReader and check what is in it."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import psutil
import pyarrow as pa
import pytest
import rerun as rr

from monitor.cli import main
from monitor.cli.view import check_recording
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.dsp.pipeline import BandSignals
from monitor.errors import ConfigError
from monitor.events import Alarm, ChannelState, OperatingPoint
from monitor.net import free_port
from monitor.outputs import Journal, OutputContext, OutputError, Outputs, create_output
from monitor.outputs.recorder import TOKEN_BYTES, _proves
from monitor.outputs.recorder_main import NICE
from monitor.outputs.rerun import _index, _scalars

CTX = OutputContext(rig="paper", channels=("vs",))


def read_back(path) -> dict[str, dict[str, list]]:
    """``{entity path: {column: values}}`` of the temporal data of a recording."""
    out: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            col = batch.column(name)
            if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):  # ns
                col = col.cast(pa.int64())
            out[chunk.entity_path][name] += col.to_pylist()
    return out


def seconds(column: list) -> np.ndarray:
    return np.array(column) * 1e-9


@pytest.mark.parametrize("process", [True, False], ids=["recorder", "in-process"])
def test_recording_holds_signal_bands_features_limits_alarms_and_states(tmp_path, process):
    path = tmp_path / "run.rrd"
    fs = 1000.0
    bands = band_table(fs, 2)
    out = create_output("rerun", {"path": str(path), "signal_rate": 1000.0,
                                  "batch_seconds": 10.0, "process": process}, CTX)
    with out:
        samples = np.sin(np.arange(100) / 5.0)
        out.log_signal("vs", 2.0, fs, samples)
        quarter = samples[::4]  # d1 at fs, scaled by a half; d2 and a2 at fs / 4
        out.log_bands("vs", BandSignals(
            bands, t0=np.array([1.997, 1.99, 1.98]), fs=np.array([fs, fs / 4, fs / 4]),
            samples=np.concatenate([samples, quarter, quarter]),
            bounds=np.array([0, 100, 125, 150]), scales=np.array([0.5, 1.0, 1.0])))
        limits = np.full((3, 3), np.nan)
        limits[1, 2] = 0.3
        out.set_thresholds("vs", limits, limits * 2)
        rms = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
        out.publish_features(
            "vs",
            FeatureBatch(t=np.array([2.05, 2.1]), peak=rms * 2, p2p=rms * 3, rms=rms, bands=bands),
        )
        assert out.publish_alarm(
            Alarm(
                id="paper/vs/0",
                rig="paper",
                channel="vs",
                seq=0,
                t=2.1,
                window=0.1,
                level="danger",
                previous="normal",
                band="d2",
                feature="rms",
                value=0.5,
                threshold=0.3,
                source="model",
            )
        )
        out.publish_state([ChannelState("vs", t=2.1, level="danger", dropped_samples=0,
                                        lag=0.25)])
    rec = read_back(path)

    sig = rec["/vs/signal"]
    assert np.allclose(sig["Scalars:scalars"], [[v] for v in samples])
    assert np.allclose(seconds(sig["time"]), 2.0 + np.arange(100) / fs)

    d1 = rec["/vs/bands/d1"]
    assert np.allclose(seconds(d1["time"]), 1.997 + np.arange(100) / fs)
    assert np.allclose(d1["Scalars:scalars"], [[v] for v in samples * 0.5])
    a2 = rec["/vs/bands/a2"]  # coefficients at fs/4
    assert np.allclose(seconds(a2["time"]), 1.98 + np.arange(25) * 4 / fs)
    assert np.allclose(a2["Scalars:scalars"], [[v] for v in samples[::4]])

    feats = rec["/vs/features/d2"]
    assert np.allclose(seconds(feats["time"]), [2.05, 2.1])
    assert np.allclose(feats["Scalars:scalars"], [[0.4, 0.6, 0.2], [1.0, 1.5, 0.5]])
    lim = rec["/vs/features/d2/limits"]
    assert np.allclose(lim["Scalars:scalars"], [[0.3, 0.6], [0.3, 0.6]])
    assert "/vs/features/d1/limits" not in rec

    assert rec["/vs/alarms"]["TextLog:text"] == [["normal → danger: d2 rms 0.5 vs 0.3 (model)"]]
    assert rec["/vs/alarms"]["TextLog:level"] == [["ERROR"]]
    assert rec["/vs/state/level"]["Scalars:scalars"] == [[2.0]]
    assert rec["/vs/state/progress"]["Scalars:scalars"] == [[1.0]]
    assert rec["/vs/state/lag"]["Scalars:scalars"] == [[0.25]]
    assert rec["/vs/state/mode"]["TextLog:text"] == [["armed"]]

    reader = rr.chunk.RrdReader(path)
    assert reader.recordings()[0].application_id == "gearwatch"
    assert reader.blueprints(), "the recording carries its layout"


def test_a_slow_channel_s_features_go_in_batches_of_ten_windows_a_second(tmp_path):
    """An order channel's TSA rows come every few revolutions: a batch of one second waits
    for ten of them, since each send costs the recorder a call per indicator."""
    bands = band_table(1000.0, 2)
    one = np.ones((1, len(bands)))

    def row(t):
        return FeatureBatch(np.array([t]), one, one, one, bands)

    path = tmp_path / "run.rrd"
    opts = {"path": str(path), "batch_seconds": 1.0, "process": False}
    with create_output("rerun", opts, CTX) as out:
        sent = []
        send = out.rec.send_columns
        out.rec.send_columns = lambda entity, **kw: (sent.append(entity), send(entity, **kw))
        for k in range(4):  # 1.2 s of rows 0.4 s apart: not yet ten
            out.publish_features("vs.tsa", row(0.4 * k))
        for k in range(11):  # 1 s of windows 0.1 s apart: sent
            out.publish_features("vs", row(0.1 * k))
        assert {e.split("/")[0] for e in sent} == {"vs"}
    # what waited is recorded as the output closes
    assert len(read_back(path)["/vs.tsa/features/d1"]["time"]) == 4


def test_the_recorder_outlives_signals_to_the_process_group_and_a_lost_monitor(tmp_path):
    """SIGTERM or SIGINT to the whole group reach the recorder too: the monitor closes it,
    with every call it sent recorded; a monitor gone outright leaves a readable recording."""
    bands = band_table(1000.0, 2)
    ones = np.ones((2, len(bands)))
    batch = FeatureBatch(np.array([0.1, 0.2]), ones, 2 * ones, 0.5 * ones, bands)
    path = tmp_path / "run.rrd"
    with create_output("rerun", {"path": str(path), "batch_seconds": 0.0}, CTX) as out:
        out.publish_features("vs", batch)
        recorder = psutil.Process(out._recorder._process.pid)  # not another test's child
        assert recorder.nice() == min(19, psutil.Process().nice() + NICE)  # yields the cores
        recorder.send_signal(signal.SIGTERM)
        recorder.send_signal(signal.SIGINT)
        out.publish_features("vs", FeatureBatch(batch.t + 1.0, *(ones,) * 3, bands))
    assert not recorder.is_running()
    assert np.allclose(seconds(read_back(path)["/vs/features/d1"]["time"]), [0.1, 0.2, 1.1, 1.2])

    lost = tmp_path / "lost.rrd"
    out = create_output("rerun", {"path": str(lost), "batch_seconds": 0.0}, CTX).open()
    out.publish_features("vs", batch)
    recorder = psutil.Process(out._recorder._process.pid)
    time.sleep(0.5)  # sent: calls go in batches of at most a quarter of a second
    out._recorder._conn.close()  # as a killed monitor's end of the pipe closes
    recorder.wait(30)
    assert np.allclose(seconds(read_back(lost)["/vs/features/d1"]["time"]), [0.1, 0.2])
    out.close()  # nothing left to close: no error


def test_only_a_peer_that_sends_the_token_is_taken_for_the_recorder():
    token = os.urandom(TOKEN_BYTES)
    for sent, taken in ((token, True), (os.urandom(TOKEN_BYTES), False),
                        (token[:-1], False)):  # then it hangs up
        ours, theirs = socket.socketpair()
        with ours, theirs:
            theirs.sendall(sent)
            theirs.shutdown(socket.SHUT_WR)
            assert _proves(ours, token) is taken


def test_alarms_are_refused_once_the_recorder_is_gone(tmp_path, caplog):
    alarm = Alarm(id="paper/vs/0", rig="paper", channel="vs", seq=0, t=0.3, window=0.1,
                  level="alert", previous="normal")
    with create_output("rerun", {"path": str(tmp_path / "run.rrd")}, CTX) as out:
        psutil.Process(out._recorder._process.pid).kill()
        for _ in range(20):  # calls go in batches: the first after the kill may be held
            if not out.publish_alarm(alarm):
                break
            time.sleep(0.1)
        assert not out.publish_alarm(alarm)  # the journal keeps it for later
    assert "the recording process ended" in caplog.text


def test_operating_point_modes_and_alarm_direction_read_back(tmp_path):
    path = tmp_path / "run.rrd"
    points = [
        OperatingPoint(t=1.0, speed_rpm=1100.0, load=0.8, load_units="N·m",
                       speed_source="tacho", steady=True, bin="1100 rpm"),
        OperatingPoint(t=1.1, speed_rpm=1102.0, load=0.8, speed_source="tacho", bin="1100 rpm"),
        OperatingPoint(t=1.2, speed_rpm=1300.0, speed_source="tacho", steady=False,
                       bin="1100 rpm"),  # a ramp: load unknown
        OperatingPoint(t=1.3, speed_rpm=1487.0, load=1.2, speed_source="tacho",
                       bin="1487 rpm"),
    ]
    states = [
        ChannelState("vs", t=1.0, level="normal", mode="learning", bin="1100 rpm", progress=0.2),
        ChannelState("vs", t=1.1, level="normal", mode="learning", bin="1100 rpm", progress=0.6),
        ChannelState("vs", t=1.2, level="normal", mode="transient", bin="1100 rpm"),
        ChannelState("vs", t=1.3, level="normal", mode="waiting", bin="1487 rpm", progress=0.0),
    ]
    fall = Alarm(id="paper/vs/3", rig="paper", channel="vs", seq=3, t=1.3, window=0.2,
                 level="alert", previous="normal", band="d3", feature="p2p", value=0.5,
                 threshold=0.6, source="baseline", direction="fall", test="cusum", ratio=0.62,
                 speed_rpm=1487.0, load=1.2, bin="1487 rpm")
    with create_output("rerun", {"path": str(path)}, CTX) as out:
        for point, state in zip(points, states, strict=True):
            out.publish_operating(point)
            out.publish_state([state])
        out.publish_alarm(fall)
    rec = read_back(path)

    speed = rec["/operating/speed_rpm"]
    assert np.allclose(seconds(speed["time"]), [1.0, 1.1, 1.2, 1.3])
    assert speed["Scalars:scalars"] == [[1100.0], [1102.0], [1300.0], [1487.0]]
    load = rec["/operating/load"]
    assert np.allclose(seconds(load["time"]), [1.0, 1.1, 1.3])  # unknown during the ramp
    assert load["Scalars:scalars"] == [[0.8], [0.8], [1.2]]
    assert rec["/operating/bin"]["TextLog:text"] == [  # each change, once
        ["1100 rpm, steady, speed from tacho"],
        ["1100 rpm, moving, speed from tacho"],
        ["1487 rpm, steady, speed from tacho"],
    ]
    mode = rec["/vs/state/mode"]
    assert mode["TextLog:text"] == [
        ["learning at 1100 rpm (20%)"], ["transient at 1100 rpm"], ["waiting at 1487 rpm"]]
    assert np.allclose(seconds(mode["time"]), [1.0, 1.2, 1.3])
    assert rec["/vs/state/progress"]["Scalars:scalars"] == [[0.2], [0.6], [1.0], [0.0]]
    assert rec["/vs/alarms"]["TextLog:text"] == [
        ["normal → alert: d3 p2p fall 0.5 vs 0.6 (baseline, cusum, ×0.62 at 1487 rpm)"]]
    assert rr.chunk.RrdReader(path).blueprints()


def test_memory_limit_is_checked_on_load():
    for good in ("1GiB", "500 MB", "1.5GB", "25%"):
        create_output("rerun", {"serve": True, "memory_limit": good}, CTX)
    for bad in ("lots", "500mb", "100", "150%"):
        with pytest.raises(ConfigError, match=r"rig.toml: key 'outputs.rerun.memory_limit': "
                                              r"expected data the gRPC server keeps"):
            create_output("rerun", {"serve": True, "memory_limit": bad}, CTX, file="rig.toml")
    with pytest.raises(ConfigError, match=r"key 'outputs.rerun.memory_limit': expected a string"):
        create_output("rerun", {"serve": True, "memory_limit": 1000}, CTX)


def test_spawn_without_a_display_fails_in_one_line(monkeypatch, caplog):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    port = free_port()
    out = create_output("rerun", {"spawn": True, "port": port}, CTX)
    with pytest.raises(OutputError) as err:
        out.open()
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("outputs.rerun: cannot spawn the rerun viewer: no display")
    assert f"serve = true' and connect a viewer to rerun+http://127.0.0.1:{port}/proxy" in message
    out.close()
    assert not [r for r in caplog.records if r.levelname in ("ERROR", "CRITICAL")]
    assert not viewers(port), "no viewer was left behind"


def viewers(port: int) -> list[psutil.Process]:
    """The rerun viewer processes started for ``port``."""
    return [p for p in psutil.process_iter(["cmdline"])
            if p.info["cmdline"] and f"--port={port}" in p.info["cmdline"]]


@pytest.fixture
def display(monkeypatch):
    """A virtual X display (Xvfb) with a software Vulkan driver, as DISPLAY."""
    if shutil.which("Xvfb") is None or not list(Path("/usr/share/vulkan/icd.d").glob("lvp_*")):
        pytest.skip("needs Xvfb and Mesa's software Vulkan driver (apt: xvfb mesa-vulkan-drivers)")
    read, write = os.pipe()
    xvfb = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-nolisten", "tcp"],
                            pass_fds=[write], stderr=subprocess.DEVNULL)
    os.close(write)
    try:
        with os.fdopen(read) as fh:
            number = fh.readline().strip()  # Xvfb writes it once it is ready
        assert number, "Xvfb did not start"
        monkeypatch.setenv("DISPLAY", f":{number}")
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        yield f":{number}"
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=10)


def test_spawned_viewer_listens_on_loopback_only(display, tmp_path, capfd):
    port = free_port()
    out = create_output("rerun", {"spawn": True, "port": port}, CTX)
    try:
        with out:
            assert out.url == f"rerun+http://127.0.0.1:{port}/proxy"
            assert out.publish_alarm(Alarm(id="paper/vs/0", rig="paper", channel="vs", seq=0,
                                           t=0.1, window=0.2, level="alert", previous="normal"))
            listening = {c.laddr.ip for p in viewers(port) for c in p.net_connections("inet")
                         if c.status == psutil.CONN_LISTEN}
            capfd.readouterr()
        assert listening == {"127.0.0.1"}
        assert "ERROR" not in capfd.readouterr().err  # closing says nothing alarming
    finally:
        for p in viewers(port):  # the viewer outlives the monitor, as a person's window would
            p.kill()


def test_fast_signal_is_reduced_to_its_envelope(tmp_path):
    path = tmp_path / "fast.rrd"
    fs = 100_000.0
    x = np.random.default_rng(1).normal(size=10_000)
    x[1234] = 50.0
    with create_output(
        "rerun", {"path": str(path), "signal_rate": 10_000.0, "bands": False}, CTX
    ) as out:
        out.log_signal("vs", 0.0, fs, x)
    values = np.array(read_back(path)["/vs/signal"]["Scalars:scalars"]).ravel()
    assert len(values) <= 10_000 * (len(x) / fs) + 2
    assert values.max() == 50.0 and values.min() == x.min()


def test_band_signals_are_put_together_for_an_output_that_records_them_only(tmp_path):
    rrd = str(tmp_path / "run.rrd")
    with Journal(tmp_path / "alarms.jsonl") as journal:
        def outputs(table):
            return Outputs.from_config(table, rig="paper", channels=("vs",), journal=journal)

        assert outputs({"rerun": {"path": rrd}}).takes_bands
        assert not outputs({"rerun": {"path": rrd, "bands": False}}).takes_bands
        assert not outputs({"can": {"interface": "virtual", "channel": "gw-bands"}}).takes_bands


def test_a_sink_is_required_and_spawn_excludes_serve():
    with pytest.raises(ConfigError, match="needs a sink"):
        create_output("rerun", {}, CTX)
    with pytest.raises(ConfigError, match="choose one"):
        create_output("rerun", {"spawn": True, "serve": True}, CTX)
    with pytest.raises(ConfigError, match="key 'outputs.rerun.port'"):
        create_output("rerun", {"serve": True, "port": 0}, CTX)


def test_unwritable_path_is_an_output_error(tmp_path):
    (tmp_path / "file").write_text("")
    out = create_output("rerun", {"path": str(tmp_path / "file" / "run.rrd")}, CTX)
    with pytest.raises(OutputError, match="outputs.rerun: cannot write"):
        out.open()
    nested = tmp_path / "runs" / "today" / "run.rrd"
    with create_output("rerun", {"path": str(nested)}, CTX):
        pass
    assert check_recording(nested) == "gearwatch"


def test_grpc_server_binds_loopback_only():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with create_output("rerun", {"serve": True, "port": port}, CTX) as out:
        assert out.url == f"rerun+http://127.0.0.1:{port}/proxy"
        with socket.create_connection(("127.0.0.1", port), timeout=5.0):
            pass
        me = psutil.Process()  # the server is in the recording's process, a child
        listening = {
            c.laddr.ip
            for p in (me, *me.children())
            for c in p.net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN and c.laddr.port == port
        }
    assert listening == {"127.0.0.1"}


def test_view_refuses_a_missing_or_invalid_file(tmp_path, capsys):
    assert main(["view", str(tmp_path / "none.rrd")]) == 2
    assert "none.rrd: no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.rrd"
    bad.write_text("not a recording")
    assert main(["view", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.rrd: not a rerun recording" in err and "Traceback" not in err


def test_view_accepts_a_recording_the_output_wrote(tmp_path):
    path = tmp_path / "ok.rrd"
    with create_output("rerun", {"path": str(path)}, CTX):
        pass
    assert check_recording(path) == "gearwatch"


def test_recordings_rotate_with_stream_time_each_with_its_layout(tmp_path):
    path = tmp_path / "run.rrd"
    bands = band_table(1000.0, 2)
    out = create_output("rerun", {"path": str(path), "rotate": 10.0, "batch_seconds": 0.0}, CTX)
    limits = np.full((3, 3), np.nan)
    limits[0, 0] = 1.0
    with out:
        out.set_thresholds("vs", limits, limits * 2)
        for t in np.arange(0.1, 25.0, 0.5):  # 25 s of stream: three recordings
            ones = np.ones((1, 3))
            out.publish_features("vs", FeatureBatch(np.array([t]), ones, ones, ones, bands))
            out.publish_state([ChannelState("vs", t=t, level="normal", dropped_samples=0)])
    files = [path, tmp_path / "run-1.rrd", tmp_path / "run-2.rrd"]
    assert sorted(tmp_path.iterdir()) == sorted(files)
    for k, f in enumerate(files):
        t = seconds(read_back(f)["/vs/features/d1"]["time"])
        assert 10 * k <= t.min() and t.max() < 10 * (k + 1)  # its own stretch of stream
        reader = rr.chunk.RrdReader(f)
        assert reader.blueprints(), "every recording carries its layout"
        static = {c.entity_path for c in reader.stream() if c.is_static}
        assert {"/vs/features/d1", "/vs/features/d1/limits", "/vs/state/level"} <= static
        assert len(read_back(f)["/vs/features/d1/limits"]["Scalars:scalars"]) == len(t)


@pytest.mark.parametrize("shape", [(2000,), (10, 3)])
def test_columns_built_directly_are_the_ones_rerun_builds(shape):
    t = 1234.5678 + 1e-3 * np.arange(shape[0])  # a stream time whose nanoseconds round
    values = np.random.default_rng(0).random(shape)
    ((ours,), (theirs,)) = (_index(t), [rr.TimeColumn("time", duration=t)])
    assert ours.timeline_name() == theirs.timeline_name()
    assert ours.as_arrow_array().equals(theirs.as_arrow_array())
    ((ours,), (theirs,)) = (_scalars(values), rr.Scalars.columns(scalars=values))
    assert ours.component_descriptor() == theirs.component_descriptor()
    assert ours.as_arrow_array().equals(theirs.as_arrow_array())
