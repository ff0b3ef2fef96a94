"""Load on the fabric: 50 rig publishers (features at 10 Hz, alarms in bursts) through one
Zenoh router on loopback into the fleet view, the router restarted half-way. Delivery is
checked here; its latency is a figure of `gearwatch bench scale`, printed here as well."""

from __future__ import annotations

import statistics

from monitor.bench.scale import FABRIC_RIGS, fabric


def test_fifty_rigs_lose_no_alarm_and_show_none_twice_across_a_router_restart(tmp_path):
    f = fabric(tmp_path, rigs=FABRIC_RIGS, seconds=6.0)
    assert len(f.raised) > 5 * FABRIC_RIGS  # every rig burst at least once
    assert f.features > FABRIC_RIGS * 6.0 * 5  # features kept flowing at about 10 Hz
    assert f.lost == 0 and f.twice == 0
    down, back = f.outage
    assert any(down <= t <= back for t in f.raised.values()), "nothing raised in the outage"
    lat = sorted(f.latencies)
    print(f"{len(f.raised)} alarms of {FABRIC_RIGS} rigs, {f.features} feature messages: "
          f"latency median {1e3 * statistics.median(lat):.1f} ms, "
          f"p95 {1e3 * lat[int(0.95 * (len(lat) - 1))]:.1f} ms; 0 lost, 0 shown twice")
