"""`monitor.fleet.web`: the fleet page in a real headless Chromium, updated live."""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest
from browser import Browser, chromium_path
from test_fleet_state import alarm

from monitor.fleet.state import Fleet
from monitor.fleet.web import FleetServer

ROWS = ("Array.from(document.querySelectorAll('#rows tr'))"
        ".map(r => Array.from(r.cells).map(c => c.textContent))")


@pytest.fixture
def fleet():
    fleet = Fleet()
    fleet.alive("rig-a", True)
    fleet.status({"rig": "rig-a", "operating": {"speed_rpm": 1487.0, "bin": "", "steady": True},
                  "channels": {"vs": {"level": "alert", "health": "ok", "mode": "armed",
                                      "bin": "", "progress": 1.0, "lag": 0.03}}})
    fleet.alarm(alarm(0, rig="rig-a"))
    fleet.alive("rig-b", True)
    fleet.alarm(alarm(0, "normal", "alert", rig="rig-b", channel="ae"))
    return fleet


@pytest.fixture
def server(fleet):
    server = FleetServer(fleet).start()
    yield server
    server.stop()


def test_the_snapshot_is_served_as_json_on_loopback(server, fleet):
    assert server.url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(server.url + "fleet.json", timeout=5) as reply:
        assert json.load(reply)["rigs"] == fleet.snapshot()["rigs"]
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(server.url + "other", timeout=5)
    assert err.value.code == 404


def test_the_page_shows_every_rig_and_follows_each_change_live(server, fleet):
    chromium_path()
    with Browser() as browser:
        browser.open(server.url)
        rows = browser.wait_for(ROWS, 15, until=lambda v: v is not None and len(v) == 2)
        assert rows == [
            ["rig-a", "alive", "1487 rpm", "vs", "alert", "ok", "armed", "0.03 s",
             "d2 peak alert ×1.80"],
            ["rig-b", "alive", "", "ae", "", "", "", "", ""]]
        # after the page has loaded, only its event stream can bring these
        fleet.alarm(alarm(1, "danger", "alert", band="d3", rig="rig-a"))
        fleet.alive("rig-b", False)
        rows = browser.wait_for(ROWS, 15, until=lambda v: "gone" in v[1][1])
        assert rows[0][8] == "d3 peak danger ×1.80; d2 peak alert ×1.80"
        assert rows[1][1].startswith("gone ")
        assert "2 rigs, 2 active alarms" in browser.evaluate(
            "document.getElementById('summary').textContent")
