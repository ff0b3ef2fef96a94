"""The commands a Windows rig PC runs, here with what CPython on Windows lacks taken away.

Each command runs in a process of its own under ``tests/windows_standin`` (its
``sitecustomize``): no POSIX-only module, no ``os.fchmod``/``os.pread``/affinity, no folder
``os.open``, no ``Popen(pass_fds=…)``, no ``DISPLAY``, and ``monitor.portable.WINDOWS`` set.
A POSIX-only call that comes back into the project fails one of these.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from notices import errors

ROOT = Path(__file__).resolve().parents[1]
STANDIN = Path(__file__).resolve().parent / "windows_standin"
REPLAY_DATA = ROOT / "replay_data"


def standin(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``python *args`` under the stand-in; its output, having failed the test on a
    traceback or a non-zero exit."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PYTHONPATH"] = os.pathsep.join([str(STANDIN), str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, encoding="utf-8", timeout=timeout)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return proc


PROBE = """
import json, os, subprocess, sys, tempfile
project = {"__name__": "monitor.probe", "os": os, "subprocess": subprocess}
found = {}
try:
    exec("import fcntl", dict(project))
    found["fcntl"] = "imports"
except ModuleNotFoundError as exc:
    found["fcntl"] = str(exc)
found["pread"] = eval("hasattr(os, 'pread') or hasattr(os, 'fchmod')", dict(project))
try:
    exec("os.open(tempfile.gettempdir(), os.O_RDONLY)", {**project, "tempfile": tempfile})
    found["folder"] = "opened"
except PermissionError:
    found["folder"] = "refused"
try:
    exec("subprocess.Popen([sys.executable, '-c', ''], pass_fds=(1,))", {**project, "sys": sys})
    found["pass_fds"] = "started"
except ValueError as exc:
    found["pass_fds"] = str(exc)
import monitor.portable
found["windows"] = monitor.portable.WINDOWS
found["display"] = os.environ.get("DISPLAY")
print(json.dumps(found))
"""


def test_the_stand_in_takes_away_what_windows_lacks(tmp_path):
    found = json.loads(standin("-c", PROBE, cwd=tmp_path).stdout)
    assert found == {"fcntl": "No module named 'fcntl' (not on Windows)", "pread": False,
                     "folder": "refused", "pass_fds": "pass_fds not supported on Windows",
                     "windows": True, "display": None}


def test_demo(tmp_path):
    proc = standin("-m", "monitor", "demo", "--duration", "3", "--out", "demo", cwd=tmp_path)
    # a desktop is there on Windows: the native viewer is what it suggests
    assert "open it with 'gearwatch view demo/gearwatch-demo.rrd'" in proc.stdout
    state = tmp_path / "demo" / "state"
    assert (state / "alarms.jsonl").is_file() and (state / "baseline-vs.json").is_file()


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """A replay of a healthy and a defect recording, with trends and a report."""
    folder = tmp_path_factory.mktemp("replay")
    (folder / "two.toml").write_text(f"""
[[channels]]
column = "vs"
name = "vs"
kind = "vs"
units = "m/s^2"

[[recordings]]
file = {json.dumps(str(REPLAY_DATA / "healthy.npz"))}
labels = {{ condition = "healthy" }}

[[recordings]]
file = {json.dumps(str(REPLAY_DATA / "tip_2mm.npz"))}
labels = {{ condition = "defect", defect = "tip", size = 0.002, onset = 0.0 }}
""", encoding="utf-8")
    proc = standin("-m", "monitor", "replay", "two.toml", "--baseline-seconds", "4",
                   "--trends", "trends.sqlite", "--report", "report", cwd=folder)
    return folder, proc


def test_replay_with_trends_and_report(replayed):
    folder, proc = replayed
    assert "detection rate 100%" in proc.stdout
    assert "report: report" in proc.stdout and (folder / "report" / "index.html").is_file()
    assert (folder / "trends.sqlite").stat().st_size > 0


def test_trend_of_the_replay(replayed):
    folder, _ = replayed
    proc = standin("-m", "monitor", "trend", "--store", "trends.sqlite", "--channel", "vs",
                   "--band", "d2", "--since", "1h", "--level", "raw", "--plot", "d2.png",
                   cwd=folder)
    assert "vs d2.peak" in proc.stdout and "windows" in proc.stdout
    assert (folder / "d2.png").read_bytes().startswith(b"\x89PNG")


def test_dbc(tmp_path):
    proc = standin("-m", "monitor", "dbc", "-o", "gearwatch.dbc", cwd=tmp_path)
    assert (tmp_path / "gearwatch.dbc").read_text(encoding="utf-8").startswith("VERSION")
    assert errors(proc.stderr) == ""


def test_run(tmp_path):
    """The daemon with every output on, the rerun recorder in its own process."""
    (tmp_path / "rig.toml").write_text("""
[rig]
name = "standin"
state_dir = "state"

[thresholds]
profile = "builtin"
mode = "learned"
baseline_seconds = 1.0

[sources.rig]
driver = "simulated"

[sources.rig.options]
schedule = [[0.0, "healthy"], [3.5, "tip_2mm"]]
duration = 4.5
realtime = false
channels = { vs = { noise = 0.05, input_range = 200.0, adc_bits = 16 } }

[channels.vs]
source = "rig"
levels = 6
window = 0.2
hop = 0.1

[outputs.zenoh]
listen = ["tcp/127.0.0.1:0"]

[outputs.can]
interface = "virtual"
channel = "standin"

[outputs.rerun]
path = "run.rrd"

[outputs.trends]
""", encoding="utf-8")
    standin("-m", "monitor", "run", "--config", "rig.toml", cwd=tmp_path)
    journal = (tmp_path / "state" / "alarms.jsonl").read_text(encoding="utf-8").splitlines()
    assert any(line.startswith('{"alarm"') for line in journal)  # the defect was seen
    assert (tmp_path / "state" / "trends.sqlite").stat().st_size > 0

    import rerun as rr

    assert rr.chunk.RrdReader(str(tmp_path / "run.rrd")).recordings()  # the recorder's
