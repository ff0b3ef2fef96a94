"""`gearwatch bench daemon --quick` runs end to end (figures are checked for shape, not speed)."""

import json
import subprocess
import sys


def test_bench_daemon_reports_every_figure():
    proc = subprocess.run([sys.executable, "-m", "monitor", "bench", "daemon", "--quick",
                           "--json"], capture_output=True, text=True, timeout=600)
    assert proc.stdout, proc.stderr[-3000:]  # the figures, or why there are none
    figures = json.loads(proc.stdout)
    # a missed target is exit status 1 (a busy machine misses some)
    assert proc.returncode == (1 if any(r["ok"] is False for r in figures) else 0), proc.stderr
    results = {r["name"].split(":")[0]: r for r in figures}
    assert set(results) == {"rated load CPU", "rated load dropped samples",
                            "alarm latency window end → Zenoh, median",
                            "rated load CPU with the VS order channel (TSA indicators)",
                            "alarm latency with the VS order channel, median",
                            "resident memory growth over 5 min of daemon run, Zenoh + CAN",
                            "resident memory growth over 5 min of daemon run, Zenoh + CAN + "
                            "rerun rotated every 600 s"}
    assert 0 < results["rated load CPU"]["value"] < 200  # % of a core
    assert results["alarm latency window end → Zenoh, median"]["value"] > 0  # alarms arrived
    # with the order channel on, the bands' alarms arrive all the same
    assert results["alarm latency with the VS order channel, median"]["value"] > 0
    assert all(r["ratio"] is not None and r["target"] is not None for r in results.values())
