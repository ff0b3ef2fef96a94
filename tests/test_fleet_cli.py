"""``gearwatch fleet`` as people run it: through a router, its page on loopback, SIGTERM."""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.error
import urllib.request

from alarms import make_alarm
from test_daemon import wait_for
from test_fleet_watch import start_router, stop

from monitor.net import free_port
from monitor.outputs import Journal, Outputs


def test_the_fleet_command_shows_a_rig_through_a_router_until_sigterm(tmp_path):
    endpoint, port = f"tcp/127.0.0.1:{free_port()}", free_port()
    router = start_router(endpoint)
    rig = Outputs.from_config({"zenoh": {"mode": "client", "connect": [endpoint],
                                         "listen": []}},
                              rig="paper", channels=["vs"], journal=Journal(tmp_path / "j"))
    rig.open()
    rig.publish_alarm(make_alarm(0))  # no fleet yet: kept in the rig's journal
    fleet = subprocess.Popen([sys.executable, "-m", "monitor", "fleet", "--no-table",
                              "--connect", endpoint, "--web", str(port)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert f"fleet page: http://127.0.0.1:{port}/" in fleet.stdout.readline()

        def shown(n: int):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/fleet",
                                            timeout=2) as reply:
                    rigs = json.load(reply)["rigs"]
            except (urllib.error.URLError, OSError):
                return None
            active = rigs and rigs[0]["channels"] and rigs[0]["channels"][0]["active"]
            return active if active and len(active) == n else None

        # fetched from the rig's history when the fleet sees it appear
        assert wait_for(lambda: shown(1), 30, fleet), fleet.stdout.read() if fleet.poll() else ""
        rig.publish_alarm(make_alarm(1, band="d2", level="danger"))  # sent, or fetched later
        assert wait_for(lambda: shown(2), 30, fleet), fleet.stdout.read() if fleet.poll() else ""
        danger, alert = shown(2)  # worst first
        assert (danger["id"], danger["text"]) == ("paper/vs/1", "d2 rms danger")
        assert (alert["id"], alert["text"]) == ("paper/vs/0", "d3 rms alert")
    finally:
        rig.close()
        rig.journal.close()
        status, out = stop(fleet)
        stop(router)
    assert status == 0, out
