"""``gearwatch view``: a recording in rerun's web viewer, opened in a real headless Chromium, and
the viewer's one-line refusals.

What the viewer holds is read back from the page itself: the WebHandle the rerun page keeps as
``window._handle`` encodes its active recording and blueprint as RRD bytes, which
``rr.chunk.RrdReader`` reads like any file.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import rerun as rr
from browser import Browser, chromium_path
from PIL import Image

from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.events import ChannelState
from monitor.net import free_port
from monitor.outputs import OutputContext, create_output

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"

RECORDING = ("(() => { try { return window._handle.save_recording(); } "
             "catch (e) { return null; } })()")


def listeners(port: int) -> list[psutil._common.sconn]:
    """The sockets listening on ``port``, with the process of each."""
    return [c for c in psutil.net_connections("inet")
            if c.status == psutil.CONN_LISTEN and c.laddr.port == port]


def listening(port: int) -> set[str]:
    """The addresses something listens on at ``port``."""
    return {c.laddr.ip for c in listeners(port)}


def still_serving(servers: set[int], *ports: int) -> set[int]:
    """Which of the processes ``servers`` still listen on any of ``ports``: a freed port
    that another test's server took since (the suite runs in parallel) is not theirs."""
    return {c.pid for port in ports for c in listeners(port)} & servers


def shown(browser: Browser, url: str, tmp_path: Path, wanted: set[str], timeout: float = 150.0):
    """Open ``url``; once the viewer holds every entity path in ``wanted``, return the
    recording it shows (read back), the names of the views of its blueprint and a screenshot."""
    browser.open(url)
    browser.wait_for("window._handle !== undefined", timeout)  # the app started
    deadline = time.monotonic() + timeout
    while True:
        assert not browser.evaluate("window._handle.has_panicked()")
        if browser.evaluate(f"{RECORDING} !== null"):
            held = tmp_path / "held.rrd"
            held.write_bytes(browser.bytes(RECORDING))
            reader = rr.chunk.RrdReader(str(held))
            try:
                paths = {c.entity_path for c in reader.stream()}
            except ValueError:  # the recording made, none of its chunks in yet
                paths = set()
            if wanted <= paths:
                break
        assert time.monotonic() < deadline, "the viewer did not receive the recording"
        time.sleep(1.0)
    blueprint = tmp_path / "blueprint.rbl"
    blueprint.write_bytes(browser.bytes("window._handle.save_blueprint()"))
    names = set()
    for chunk in rr.chunk.RrdReader(str(blueprint)).stream(
            store=rr.chunk.RrdReader(str(blueprint)).blueprints()[0]):
        batch = chunk.to_record_batch()
        for column in batch.schema.names:
            if column.endswith(":display_name"):
                names.update(v for row in batch.column(column).to_pylist() for v in row or [])
    return reader, names, browser.screenshot(tmp_path / "viewer.png")


def assert_drawn(png: Path) -> None:
    """The page shows more than a flat background or an error text: the plots are drawn."""
    pixels = np.asarray(Image.open(png).convert("RGB"), dtype=np.int32)
    colours = len(np.unique(pixels.reshape(-1, 3) // 8, axis=0))
    assert colours > 200, f"{png}: {colours} colours, a page with no plots"


def test_view_web_serves_a_replayed_recording_to_a_browser(tmp_path):
    chromium_path()
    rrd = tmp_path / "onset.rrd"  # healthy, then the 2 mm tip: alarms to show
    made = subprocess.run([sys.executable, "-m", "monitor", "replay",
                           str(REPLAY_DATA / "onset_tip_2mm.npz"), "--rrd", str(rrd)],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    port, grpc = free_port(), free_port()
    view = subprocess.Popen([sys.executable, "-m", "monitor", "view", "--web", str(rrd),
                             "--port", str(port), "--grpc-port", str(grpc)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [view.stdout.readline() for _ in range(3)]
        url = lines[1].strip()
        assert url == (f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
                       "%2Fproxy"), lines
        assert listening(port) == listening(grpc) == {"127.0.0.1"}
        servers = {c.pid for c in listeners(port) + listeners(grpc)}
        with Browser() as browser:
            held, views, png = shown(browser, url, tmp_path,
                                     {"/vs/signal", "/vs/features/d1", "/vs/alarms"})
        served = rr.chunk.RrdReader(str(rrd)).recordings()[0]
        assert held.recordings()[0].recording_id == served.recording_id
        # the project's layout, not the viewer's guess
        assert {"vs signal", "vs bands", "vs d1 features", "vs alarms", "operating"} <= views
        assert_drawn(png)
        view.send_signal(signal.SIGINT)
        assert view.wait(timeout=60) == 0  # it stops rerun's server first (up to 10 s)
    finally:
        if view.poll() is None:
            view.kill()
            view.wait()
    assert not still_serving(servers, port, grpc), "the servers ended with the command"


def test_serve_web_shows_the_live_monitor_in_a_browser(tmp_path):
    chromium_path()
    ctx = OutputContext(rig="paper", channels=("vs",))
    port, web = free_port(), free_port()
    out = create_output("rerun", {"serve_web": True, "port": port, "web_port": web,
                                    "batch_seconds": 0.0}, ctx)
    bands = band_table(1000.0, 2)
    t = np.arange(5) * 0.1 + 0.2
    ones = np.ones((5, len(bands)))
    with out:
        assert out.web.url.startswith(f"http://127.0.0.1:{web}/?url=")
        assert listening(port) == listening(web) == {"127.0.0.1"}
        servers = {c.pid for c in listeners(web)}
        out.set_thresholds("vs", np.full((len(bands), 3), 2.0), np.full((len(bands), 3), 3.0))
        out.publish_features("vs", FeatureBatch(t, ones, 2 * ones, 0.5 * ones, bands))
        out.log_signal("vs", 0.0, 1000.0, np.sin(np.arange(700) * 0.3))
        out.publish_state([ChannelState("vs", t=0.7, level="normal", dropped_samples=0)])
        with Browser() as browser:
            _, views, _ = shown(browser, out.web.url, tmp_path,
                                {"/vs/signal", "/vs/features/d1", "/vs/features/d1/limits"})
        assert {"vs signal", "vs d1 features", "vs a2 features"} <= views
        child = out.web.process
    assert child.poll() is not None and not still_serving(servers, web), \
        "the web server ended with the output"


def test_view_without_a_display_names_the_web_viewer(tmp_path):
    rrd = tmp_path / "ok.rrd"
    with create_output("rerun", {"path": str(rrd)}, OutputContext(rig="p", channels=("vs",))):
        pass
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-m", "monitor", "view", str(rrd)],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "gearwatch: error: no display for the rerun viewer (DISPLAY and WAYLAND_DISPLAY are "
        f"unset): 'gearwatch view --web {rrd}' shows it in a browser")


@pytest.mark.parametrize("argv, message", [
    (["--bind", "rig-pc"], "key '--bind': expected an IP address such as 127.0.0.1"),
    (["--port", "0"], "key '--port': expected a port from 1 to 65535, got 0"),
])
def test_view_web_mistakes_are_one_line(tmp_path, argv, message):
    rrd = tmp_path / "ok.rrd"
    with create_output("rerun", {"path": str(rrd)}, OutputContext(rig="p", channels=("vs",))):
        pass
    proc = subprocess.run([sys.executable, "-m", "monitor", "view", "--web", str(rrd), *argv],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"gearwatch: error: {message}") and proc.stderr.count("\n") == 1


def test_view_web_refuses_a_port_in_use(tmp_path):
    rrd = tmp_path / "ok.rrd"
    with create_output("rerun", {"path": str(rrd)}, OutputContext(rig="p", channels=("vs",))):
        pass
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "monitor", "view", "--web", str(rrd),
                               "--port", str(port)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"gearwatch: error: key '--port': 127.0.0.1:{port} is in use; "
                                   "choose another port")
