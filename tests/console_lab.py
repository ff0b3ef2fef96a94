"""A small lab on 127.0.0.1 for the console's tests: a Zenoh router, one rig daemon (simulated
gear, latched alarms, a trend store holding a year of history written here), two lighter rigs
(the monitor's outputs, as the fleet's tests use), two consoles with a users file, and a
headless Chromium driven by playwright.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from alarms import make_alarm
from test_daemon import wait_for
from test_fleet_watch import start_router, stop

from monitor.bench.console import year_of_history
from monitor.console.server import Console
from monitor.console.users import Logins, hash_password, load_users
from monitor.fleet.state import Fleet
from monitor.fleet.watch import Watcher, client_config
from monitor.net import free_port
from monitor.outputs import Journal, Outputs
from monitor.trends.sqlite import SqliteStore

RIG = "rig-a"
BANDS = ("d1", "d2", "d3", "d4", "d5", "d6", "a6")
PASSWORDS = {"alice": "alice-secret", "bob": "bob-secret"}
SCREENSHOTS = Path(__file__).resolve().parents[1] / "docs" / "_static" / "console"
TIMEOUT_MS = 15_000


def chromium() -> str:
    """The OS package's Chromium; skips where there is none or no playwright."""
    pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install playwright)")
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        pytest.skip("needs Chromium from the OS packages (apt-get install chromium)")
    return path


def rig_toml(state: Path, router: str) -> str:
    """A simulated gear: healthy (learned from about 2 s on), then a 2 mm tip removal from
    5 s to 8 s, healthy again to 12 s; its alarms are latched until acknowledged."""
    return f"""
[rig]
name = "{RIG}"
state_dir = "{state}"

[thresholds]
baseline_seconds = 3.0

[detector]
latch = true

[sources.sim]
driver = "simulated"

[sources.sim.options]
schedule = [[0.0, "healthy"], [5.0, "tip_2mm"], [8.0, "healthy"]]
duration = 12.0
realtime = true
seed = 0
channels = {{ vs = {{ noise = 0.05 }} }}

[channels.vs]
source = "sim"

[outputs.zenoh]
mode = "client"
connect = ["{router}"]
listen = []

[outputs.trends]
"""


def write_year(path: Path, now: float) -> int:
    """A year of channel ``vs``'s history in a SQLite store (`year_of_history`)."""
    with SqliteStore(path) as store:
        return year_of_history(store, RIG, "vs", list(BANDS), now)


@dataclass
class Lab:
    router: str
    state: Path
    daemon: subprocess.Popen
    fleets: list[Fleet]
    consoles: list[Console]
    rigs: list[Outputs]
    year_buckets: int
    closers: list = field(default_factory=list)

    @property
    def url(self) -> str:
        return self.consoles[0].url

    def journal_acks(self) -> list[dict]:
        import json

        return [json.loads(line)["ack"] for line in
                (self.state / "alarms.jsonl").read_text().splitlines() if '"ack"' in line]


def start_lab(tmp: Path, consoles: int = 2) -> Lab:
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(router_ep)
    closers = [lambda: stop(router)]
    try:
        state = tmp / RIG
        state.mkdir()
        buckets = write_year(state / "trends.sqlite", time.time())
        config = tmp / f"{RIG}.toml"
        config.write_text(rig_toml(state, router_ep))
        daemon = subprocess.Popen(
            [sys.executable, "-m", "monitor", "run", "--config", str(config), "--forever"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        closers.append(lambda: stop(daemon))
        users = tmp / "users.toml"
        users.write_text("".join(f'[users.{u}]\npassword = "{hash_password(p)}"\n'
                                 for u, p in PASSWORDS.items()))
        rigs = []
        for name in ("rig-b", "rig-c"):
            out = Outputs.from_config({"zenoh": {"mode": "client", "connect": [router_ep],
                                                 "listen": []}}, rig=name, channels=["vs"],
                                      journal=Journal(tmp / f"{name}.jsonl"))
            out.open()
            closers.append(lambda o=out: (o.close(), o.journal.close()))
            rigs.append(out)
        fleets, made = [], []
        for _ in range(consoles):
            fleet = Fleet()
            watcher = Watcher(fleet, client_config([router_ep]), poll=0.5, resync=2.0)
            closers.append(watcher.close)
            console = Console(fleet, watcher.session, logins=Logins(load_users(users))).start()
            closers.append(console.stop)
            fleets.append(fleet)
            made.append(console)
        lab = Lab(router_ep, state, daemon, fleets, made, rigs, buckets, closers)
        assert wait_for(lambda: {"rig-a", "rig-b", "rig-c"} <= set(fleets[0].alive_rigs()),
                        60, daemon), daemon.stdout.read() if daemon.poll() is not None else ""
        # rig-c in danger; sent again (the journal's retry) until the consoles listen
        rigs[1].publish_alarm(make_alarm(0, rig="rig-c", id="rig-c/vs/0", level="danger",
                                         wall_time=time.time()))
        assert wait_for(lambda: (rigs[1].poll(), all(f.rigs["rig-c"].alarms for f in fleets))[1],
                        30)
        return lab
    except BaseException:
        for close in reversed(closers):
            close()
        raise


def stop_lab(lab: Lab) -> None:
    for close in reversed(lab.closers):
        close()


def log_in(page, base: str, user: str) -> None:
    page.goto(base + "login")
    page.fill("#user", user)
    page.fill("#password", PASSWORDS[user])
    page.click("#submit")
    page.wait_for_url(base, timeout=TIMEOUT_MS)
    page.wait_for_selector(f"#who:has-text('{user}')", timeout=TIMEOUT_MS)
