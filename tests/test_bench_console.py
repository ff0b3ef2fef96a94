"""`gearwatch bench console --quick` runs end to end (figures are checked for shape, not
speed): a hall of rigs through a router, two console processes, headless Chromium."""

import json
import subprocess
import sys

import pytest
from console_lab import chromium

from monitor.bench.console import CHANNELS, QUICK_RIGS


def test_bench_console_reports_every_figure():
    chromium()
    proc = subprocess.run([sys.executable, "-m", "monitor", "bench", "console", "--quick",
                           "--json"], capture_output=True, text=True, timeout=300)
    assert proc.stdout, proc.stderr[-3000:]
    results = {r["name"]: r for r in json.loads(proc.stdout)}
    load = f"{QUICK_RIGS} rigs × {len(CHANNELS)} channels"
    assert set(results) == {
        f"hall of {load}: opened to every tile drawn",
        "a year's trend of one band: click to chart drawn",
        "alarm raised at a rig → its tile on the hall, median of 10",
        "acknowledge: click on one console → the rig's journal",
        "acknowledge: click on one console → its outcome on the other's page",
        f"console process CPU, hall and a rig's page open, {load}",
    }
    for r in results.values():
        assert r["value"] > 0 and r["ok"] is not None, r
    assert "level 1h, 876" in results["a year's trend of one band: click to chart drawn"][
        "note"]
    missed = any(r["ok"] is False for r in results.values())
    assert proc.returncode == (1 if missed else 0), proc.stderr


pytestmark = pytest.mark.timeout(300)
