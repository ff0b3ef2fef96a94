"""`gearwatch bench scale --quick` runs end to end (figures are checked for shape, not speed)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from monitor.bench import scale


def test_bench_scale_reports_every_figure():
    proc = subprocess.run([sys.executable, "-m", "monitor", "bench", "scale", "--quick",
                           "--json"], capture_output=True, text=True, timeout=600)
    assert proc.stdout, proc.stderr[-3000:]  # the figures, or why there are none
    results = {r["name"]: r for r in json.loads(proc.stdout)}
    missed = any(r["ok"] is False for r in results.values())
    assert proc.returncode == (1 if missed else 0), proc.stderr
    assert set(results) == {
        "fleet view of 50 rigs: alarm latency raise → fleet, median",
        "fleet view of 50 rigs: alarms lost or shown twice across a router restart",
        "AE channels at 2 MHz (+ as many VS at 25.6 kHz) held in real time, all outputs",
        "CPU of 2 AE at 2 MHz + 2 VS at real time, all outputs",
        "AE channels at 2 MHz (+ as many VS at 25.6 kHz) held in real time, rerun without "
        "signals",
        "AE channels at 10 MHz (+ as many VS at 25.6 kHz) held in real time, all outputs",
        "rate of 2 AE at 2 MHz + 2 VS as fast as possible, 1 worker on 1 core",
        "rate of 2 AE at 2 MHz + 2 VS as fast as possible, 1 worker on 2 cores",
        "rate of 2 AE at 2 MHz + 2 VS as fast as possible, 2 workers on 2 cores",
        "parallel efficiency, 2 workers on 2 cores against 1 on 1, 2 AE at 2 MHz + 2 VS",
        "gain of a second worker on 2 cores, 2 AE at 2 MHz + 2 VS",
        "serial share of one worker's time, 2 AE at 2 MHz + 2 VS",
        "rate of 1 AE at 10 MHz + 1 VS as fast as possible, 1 worker on 1 core",
        "rate of 1 AE at 10 MHz + 1 VS as fast as possible, 1 worker on 2 cores",
        "rate of 1 AE at 10 MHz + 1 VS as fast as possible, 2 workers on 2 cores",
        "parallel efficiency, 2 workers on 2 cores against 1 on 1, 1 AE at 10 MHz + 1 VS",
        "gain of a second worker on 2 cores, 1 AE at 10 MHz + 1 VS",
        "serial share of one worker's time, 1 AE at 10 MHz + 1 VS",
        "this machine's ceiling: parallel efficiency of the AE pipeline alone at 2 MHz, 2 "
        "threads on 2 cores against 1 on 1",
        "this machine's ceiling: parallel efficiency of the AE pipeline alone at 10 MHz, 2 "
        "threads on 2 cores against 1 on 1"}
    assert all(r["ratio"] is not None for r in results.values())
    assert results["fleet view of 50 rigs: alarms lost or shown twice across a router "
                   "restart"]["value"] == 0
    assert all(r["value"] > 0 for name, r in results.items() if name.startswith("rate"))
    assert all(0 < r["value"] < 100 for name, r in results.items() if name.startswith("serial"))
    # the pipeline alone, beside each pair of the efficiency it puts in context
    ceilings = [r for name, r in results.items() if name.startswith("this machine's ceiling")]
    assert all(r["value"] > 0 and "median of 1" in r["note"] for r in ceilings)
    assert all("the machine's ceiling beside them" in r["note"] for name, r in results.items()
               if name.startswith("parallel efficiency"))
    # each run says what the hypervisor took meanwhile, as well as other processes
    assert all("others" in r["note"] and "stolen" in r["note"] for name, r in results.items()
               if name.startswith(("rate", "AE channels")))


@pytest.mark.parametrize("how", ["threads", "process"])
def test_on_cores_pins_and_restores_per_thread_on_linux_and_per_process_on_windows(
        monkeypatch, how):
    monkeypatch.setattr(scale, "_pinning", lambda: how)  # "process": psutil, as on Windows
    before = os.sched_getaffinity(0)
    with scale._on_cores(1):
        assert os.sched_getaffinity(0) == {min(before)}
    assert os.sched_getaffinity(0) == before


def test_on_cores_pins_nothing_where_the_platform_cannot(monkeypatch):
    monkeypatch.setattr(scale, "_pinning", lambda: "")  # macOS
    before = os.sched_getaffinity(0)
    with scale._on_cores(1):
        assert os.sched_getaffinity(0) == before
    assert "not pinned" in scale.UNPINNED


def test_a_channel_alias_is_a_hard_link_where_no_symbolic_link_may_be_made(
        tmp_path, monkeypatch):
    def refused(self, target):  # Windows, for a user who is no administrator
        raise OSError(1314, "A required privilege is not held by the client")

    monkeypatch.setattr(Path, "symlink_to", refused)
    path = tmp_path / "ae.npy"
    path.write_bytes(b"samples")
    Path(f"{path}.toml").write_text('name = "ae"\n', encoding="utf-8")
    link = scale._alias(path, "ae7")
    assert link.read_bytes() == b"samples" and os.path.samefile(link, path)
    assert Path(f"{link}.toml").read_text(encoding="utf-8") == 'name = "ae7"\n'
