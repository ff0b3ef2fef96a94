"""`gearwatch demo` end to end: alarms raised, received on Zenoh and CAN, recording written."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

from notices import errors


def test_demo_raises_alarms_and_writes_a_recording(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "monitor", "demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    raised = int(re.search(r"(\d+) band alarms raised", text).group(1))
    zenoh = int(re.search(r"Zenoh session received (\d+)", text).group(1))
    frames = int(re.search(r"carried (\d+) alarm frames", text).group(1))
    assert raised >= 1
    journal = (out / "state" / "alarms.jsonl").read_text().count('{"alarm"')
    assert zenoh == journal and frames == journal
    # every rising VS alarm names the nearest defect or says it is unsure; AE names none
    # (its ratios are not predicted)
    from monitor.detection.channel_profile import UNKNOWN
    from monitor.detection.profile import builtin_profile

    cases = {s.case for s in builtin_profile().channel("vs").signatures} | {UNKNOWN}
    rising = [a for a in map(json.loads, (out / "state" / "alarms.jsonl").open())
              if "alarm" in a and a["alarm"]["level"] in ("alert", "danger")
              and a["alarm"]["previous"] == "normal"]
    assert rising
    for a in (r["alarm"] for r in rising):
        if a["channel"] == "vs":
            assert a["defect"]["case"] in cases and 0 < a["defect"]["confidence"] <= 1
        else:
            assert a["defect"] is None
    # the guesses in the order named, beside what the rig really had; every frame counted
    named = re.findall(r"(\w+) by (\d+) \(", text.split("as the VS alarms named it:", 1)[1])
    assert {case for case, _ in named} <= cases and named
    assert sum(int(n) for _, n in named) == sum(a["channel"] == "vs" for a in
                                               (r["alarm"] for r in rising))
    assert "the rig had healthy from 0 s, tip_1mm from 14 s, tip_2mm from 22 s." in text
    # the rig had a tip removal: what the alarms named for sure is one, never another defect
    assert {case for case, _ in named} - {UNKNOWN} <= {"tip_1mm", "tip_2mm"}
    total = int(re.search(r"alarm frames among (\d+) frames \(", text).group(1))
    kinds = re.search(r"alarm frames among \d+ frames \(([^)]*)\)", text).group(1)
    assert sum(int(part.split()[0]) for part in kinds.split(", ")) == total
    assert f"{frames} GW_Alarm" in kinds

    import rerun as rr

    recording = out / "gearwatch-demo.rrd"
    assert str(recording) in text
    paths = {str(c.entity_path) for c in rr.chunk.RrdReader(str(recording)).stream()}
    assert any("vs" in p for p in paths) and any("ae" in p for p in paths)


def test_a_first_run_compiles_before_the_clock_starts(tmp_path):
    """With an empty numba cache every kernel compiles (~20 s here): the stall clock waits
    for it, so a fresh install's first demo raises no sensor fault and logs no error."""
    out = tmp_path / "demo"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    proc = subprocess.run([sys.executable, "-m", "monitor", "demo", "--out", str(out),
                           "--duration", "6"], capture_output=True, text=True, timeout=600,
                          env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert any((tmp_path / "numba-cache").rglob("*.nbi")), "nothing was compiled"
    assert "tip_1mm from 2.8 s, tip_2mm from 4.4 s" in proc.stdout  # the schedule scaled
    assert " ERROR " not in proc.stderr + proc.stdout, proc.stderr
    assert "sensor_fault" not in (out / "state" / "alarms.jsonl").read_text()


def test_the_schedule_and_baseline_scale_with_the_duration(tmp_path):
    from monitor.net import free_port
    from monitor.runtime.demo import demo_config

    cfg = demo_config(tmp_path, free_port(), duration=6.0)
    assert cfg.sources["rig"]["options"]["schedule"] == [[0.0, "healthy"], [2.8, "tip_1mm"],
                                                          [4.4, "tip_2mm"]]
    assert cfg.sources["rig"]["options"]["duration"] == 6.0
    assert cfg.thresholds["baseline_seconds"] == 1.6  # learned before the first defect


def test_a_duration_too_short_is_a_one_line_error(tmp_path):
    for value in ("0", "-3", "2.5", "nan"):
        proc = subprocess.run([sys.executable, "-m", "monitor", "demo", "--out",
                               str(tmp_path / "demo"), "--duration", value],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2
        assert errors(proc.stderr) == ("gearwatch: error: key '--duration': expected at least "
                                       "3 s of "
                               f"simulated rig (a baseline, then two defects), got {value}\n")
        assert not (tmp_path / "demo").exists(), "nothing is made for a demo that cannot run"


def test_demo_web_serves_the_live_monitor_while_it_runs(tmp_path):
    import pytest

    from monitor.net import port_in_use

    if port_in_use("127.0.0.1", 9090) or port_in_use("127.0.0.1", 9876):
        pytest.skip("ports 9090 and 9876, which the demo's web viewer takes, are in use")
    proc = subprocess.run([sys.executable, "-m", "monitor", "demo", "--out", str(tmp_path),
                           "--duration", "4", "--web"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert ("rerun's web viewer, while the demo runs: http://127.0.0.1:9090/?url=rerun%2Bhttp"
            "%3A%2F%2F127.0.0.1%3A9876%2Fproxy") in proc.stdout
    assert not port_in_use("127.0.0.1", 9090), "the web viewer ended with the demo"
