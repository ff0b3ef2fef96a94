"""`gearwatch router`: Zenoh's router with the lab's configuration, on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from test_daemon import wait_for

from monitor.fleet.router import router_config
from monitor.net import free_port

LAB = Path(__file__).resolve().parents[1] / "examples" / "lab-router.json5"


def login(endpoint: str, user: str, password: str) -> zenoh.Session:
    cfg = zenoh.Config()
    for path, value in (("mode", "client"), ("connect/endpoints", [endpoint]),
                        ("scouting/multicast/enabled", False),
                        ("transport/auth/usrpwd/user", user),
                        ("transport/auth/usrpwd/password", password)):
        cfg.insert_json5(path, json.dumps(value))
    return zenoh.open(cfg)


@pytest.fixture
def lab(tmp_path):
    """The example lab router, on tcp/127.0.0.1 instead of TLS, with a users file here."""
    users = tmp_path / "lab-users.txt"
    users.write_text("paper-rig:rig-secret\nalice:alice-secret\nfleet:fleet-secret\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = router_config([endpoint], LAB)
    cfg.insert_json5("transport/link/tls", "{}")
    cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    with zenoh.open(cfg):
        yield endpoint


def test_the_lab_router_lets_rigs_and_operators_speak_only_for_themselves(lab):
    with (login(lab, "paper-rig", "rig-secret") as rig,
          login(lab, "alice", "alice-secret") as alice,
          login(lab, "fleet", "fleet-secret") as fleet):
        seen, commands = [], []
        fleet.declare_subscriber("gearwatch/**", lambda s: seen.append(str(s.key_expr)))
        rig.declare_subscriber("gearwatch/paper-rig/ack/*",
                               lambda s: commands.append(str(s.key_expr)))
        time.sleep(0.5)  # the subscriptions reach the router
        rig.put("gearwatch/paper-rig/vs/alarm", b"{}")
        rig.put("gearwatch/rig-2/vs/alarm", b"{}")  # another rig's key: dropped
        alice.put("gearwatch/paper-rig/ack/alice", b"{}")
        alice.put("gearwatch/paper-rig/ack/bob", b"{}")  # in another's name: dropped
        fleet.put("gearwatch/paper-rig/ack/fleet", b"{}")  # a viewer, no operator: dropped
        assert wait_for(lambda: "gearwatch/paper-rig/ack/alice" in commands, 5)
        time.sleep(0.5)  # what was dropped had as long to arrive
        assert commands == ["gearwatch/paper-rig/ack/alice"]
        assert "gearwatch/paper-rig/vs/alarm" in seen
        assert "gearwatch/rig-2/vs/alarm" not in seen
    with pytest.raises(zenoh.ZError):
        login(lab, "fleet", "not-the-password")


def test_a_router_configuration_zenoh_cannot_read_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "router.json5"
    bad.write_text("{ mode: ")
    proc = subprocess.run([sys.executable, "-m", "monitor", "router", "--config", str(bad)],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"gearwatch: error: {bad}: not a usable Zenoh configuration")


def test_the_router_listens_on_loopback_unless_told_otherwise():
    cfg = router_config()
    assert json.loads(cfg.get_json("mode")) == "router"
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
