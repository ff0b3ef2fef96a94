"""`gearwatch bench scale --quick` runs end to end (figures are checked for shape, not speed)."""

import json
import subprocess
import sys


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
