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
    fleet = subprocess.Popen([sys.executable, "-m", "monitor", "fleet", "--no-table",
                              "--connect", endpoint, "--web", str(port)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rig = Outputs.from_config({"zenoh": {"mode": "client", "connect": [endpoint],
                                         "listen": []}},
                              rig="paper", channels=["vs"], journal=Journal(tmp_path / "j"))
    try:
        assert f"fleet page: http://127.0.0.1:{port}/" in fleet.stdout.readline()
        rig.open()
        rig.publish_alarm(make_alarm(0))  # sent now, or fetched from the history

        def shown():
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/fleet",
                                            timeout=2) as reply:
                    rigs = json.load(reply)["rigs"]
            except (urllib.error.URLError, OSError):
                return None
            return rigs and rigs[0]["channels"] and rigs[0]["channels"][0]["active"]

        assert wait_for(shown, 30, fleet), fleet.stdout.read() if fleet.poll() else ""
        (active,) = shown()
        assert active["id"] == "paper/vs/0" and active["text"] == "d3 rms alert"
    finally:
        rig.close()
        rig.journal.close()
        status, out = stop(fleet)
        stop(router)
    assert status == 0, out
