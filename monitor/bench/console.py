"""Benchmark suite 'console': the operator's console with a hall of rigs, in a real browser.

`RIGS` rigs of `CHANNELS` channels each (the monitor's own outputs: an alarm journal and a
Zenoh client session; the first rig also a trend store holding a year of history) send band
features at `FEATURE_RATE` per channel, their channel states every second and now and then an
alarm, through one Zenoh router on 127.0.0.1, to two ``gearwatch console`` processes. Headless
Chromium (the OS package, driven by playwright) opens their pages. Figures:

- **hall**: from opening the hall to every rig's tile drawn (target < 2 s);
- **trend**: a year of one band feature, from the click to the chart drawn (target < 1 s);
- **alarm → screen**: from an alarm's raise at a rig to its tile's colour on the hall
  (median and worst of `ALARMS`; target < 1 s);
- **acknowledge**: from the click on one console's page to the rig's journal, and to the
  outcome on the other console's page (target < 1 s each);
- **CPU**: the first console's process, with its hall and a rig's page open, over
  `CPU_SECONDS` (target ≤ 10 % of a core).

Other processes on a shared machine take the cores at any moment: the note of each figure says
how busy the machine was meanwhile.
"""

from __future__ import annotations

import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil
import zenoh
from playwright.sync_api import sync_playwright

from monitor.bench import Result
from monitor.console.users import hash_password
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.errors import GearwatchError
from monitor.events import Alarm, ChannelState
from monitor.fleet.router import router_config
from monitor.net import free_port
from monitor.outputs import Journal, Outputs
from monitor.trends.records import band_columns
from monitor.trends.sqlite import SqliteStore

SUITE = "console"
RIGS = 50
QUICK_RIGS = 10
CHANNELS = ("vs", "ae", "vs2", "ae2")
FEATURE_RATE = 10.0  # feature messages per channel and second
ALARMS = 10
CPU_SECONDS = 10.0
YEAR = 365 * 86400.0
TIMEOUT_MS = 30_000
PASSWORD = "bench-secret"


def year_of_history(store, rig: str, channel: str, bands: list[str], now: float) -> int:
    """Write a year of hourly aggregates of ``channel`` up to an hour before ``now``, and its
    last 30 days by the minute too (as the store's rollup keeps them): a slow rise of every
    band with a daily swing. Returns the hourly buckets written."""
    columns = band_columns(bands)
    start = np.floor((now - YEAR) / 3600.0) * 3600.0

    def buckets(step: float, first: float) -> tuple[np.ndarray, ...]:
        t = np.arange(first, now - 3600.0, step)
        mean = 1.0 + 0.3 * (t - start) / YEAR + 0.05 * np.sin(2 * np.pi * t / 86400.0)
        mean = mean[:, None] * np.ones(len(columns))
        return (t, np.full(len(t), int(step * 10)), 0.9 * mean, mean, 1.1 * mean,
                np.zeros((len(t), 3), np.int64))

    hours = buckets(3600.0, start)
    store.put_buckets(rig, channel, columns, "1h", hours)
    store.put_buckets(rig, channel, columns, "1m", buckets(60.0, now - 30 * 86400.0))
    return len(hours[0])


def chromium() -> str:
    """The OS package's Chromium, or why the suite cannot run."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        raise GearwatchError("bench suite 'console' needs Chromium from the OS packages "
                             "(apt-get install chromium)")
    return path


@dataclass
class Figures:
    hall: float = float("nan")  # s
    trend: float = float("nan")  # s, in the page: fetch and draw
    trend_points: int = 0
    trend_level: str = ""
    alarm: list[float] = field(default_factory=list)  # s, raise to tile
    ack_rig: float = float("nan")  # s, click to the rig's journal
    ack_other: float = float("nan")  # s, click to the other console's page
    cpu: float = float("nan")  # cores, the first console's process
    busy: float = float("nan")  # cores, the whole machine meanwhile


class _Rigs:
    """The rigs' publishers on a thread: features, states, and the alarms asked for."""

    def __init__(self, outputs: list[Outputs]):
        self.outputs, self.stop = outputs, threading.Event()
        self.acks: dict[str, float] = {}  # acknowledged alarm id (or "") -> when journaled
        self._lock = threading.Lock()
        self._seq = [0] * len(outputs)
        self._bands = band_table(25_600.0, 6)
        self._thread = threading.Thread(target=self._run, name="bench-rigs", daemon=True)

    def start(self) -> _Rigs:
        for out in self.outputs:
            for ch in CHANNELS:
                limits = np.full((len(self._bands), 3), 2.0)
                out.set_thresholds(ch, limits, 2 * limits, limits / 2)
        self._thread.start()
        return self

    def alarm(self, i: int, level: str = "danger") -> Alarm:
        """Raise an alarm on rig ``i``'s first channel now."""
        out = self.outputs[i]
        rig = out.outputs[0].context.rig
        with self._lock:
            seq = self._seq[i]
            self._seq[i] += 1
        alarm = Alarm(id=f"{rig}/vs/{seq}", rig=rig, channel="vs", seq=seq, t=float(seq),
                      window=0.2, level=level, previous="normal", band="d2", feature="peak",
                      ratio=2.4, latched=True, wall_time=time.time())
        with self._lock:
            out.publish_alarm(alarm)
        return alarm

    def _run(self) -> None:
        rng, t, tick = random.Random(0), 0.0, 0
        rows = len(self._bands)
        while not self.stop.wait(1.0 / FEATURE_RATE):
            t += 1.0 / FEATURE_RATE
            tick += 1
            with self._lock:
                for out in self.outputs:
                    for ch in CHANNELS:
                        row = np.array([[rng.uniform(0.5, 1.5) for _ in range(rows)]])
                        out.publish_features(ch, FeatureBatch(np.array([t]), row, 2 * row,
                                                              row / 2, self._bands))
                    if tick % int(FEATURE_RATE) == 0:
                        out.publish_state([ChannelState(ch, t, "normal") for ch in CHANNELS])
                        out.poll()

    def close(self) -> None:
        self.stop.set()
        self._thread.join(timeout=10.0)


def _console(endpoint: str, port: int, users: Path | None, log: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", "monitor", "console", "--connect", endpoint, "--port",
            str(port)] + (["--users", str(users)] if users else [])
    with log.open("w") as out:  # the console's own copy stays open
        return subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT)


def _wait_http(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    import urllib.request

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise GearwatchError(f"the console ended with {proc.returncode}")
        try:
            urllib.request.urlopen(url + "api/me", timeout=2).close()
            return
        except OSError:
            time.sleep(0.2)
    raise GearwatchError(f"the console did not answer on {url} within {timeout:g} s")


def measure(folder: Path, rigs: int = RIGS, cpu_seconds: float = CPU_SECONDS) -> Figures:
    """Every figure of the suite, on ``rigs`` rigs (see the module)."""
    browser_path = chromium()
    figures = Figures()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    users = folder / "users.toml"
    users.write_text(f'[users.alice]\npassword = "{hash_password(PASSWORD)}"\n',
                     encoding="utf-8")
    bands = [b.name for b in band_table(25_600.0, 6)]
    with ExitStack() as stack:
        router = zenoh.open(router_config([endpoint]))
        stack.callback(router.close)
        outputs = []
        for i in range(rigs):
            name = f"load-{i:02d}"
            (folder / name).mkdir()
            table = {"zenoh": {"mode": "client", "connect": [endpoint], "listen": []}}
            if i == 0:
                with SqliteStore(folder / name / "trends.sqlite") as store:
                    year_of_history(store, name, "vs", bands, time.time())
                table["trends"] = {}
            journal = Journal(folder / name / "alarms.jsonl")
            stack.callback(journal.close)

            def on_ack(request: dict, journal=journal) -> list:
                journal.acknowledge(**{k: request.get(k) for k in
                                       ("id", "channel", "band", "feature", "by")})
                publishers.acks[request.get("id") or ""] = time.time()
                return []

            out = Outputs.from_config(table, rig=name, channels=list(CHANNELS),
                                      journal=journal, on_ack=on_ack)
            out.open()
            stack.callback(out.close)
            outputs.append(out)
        publishers = _Rigs(outputs).start()
        stack.callback(publishers.close)
        ports = free_port(), free_port()
        consoles = [_console(endpoint, ports[0], users, folder / "console-a.log"),
                    _console(endpoint, ports[1], None, folder / "console-b.log")]
        for proc in consoles:
            stack.callback(_stop, proc)
        urls = [f"http://127.0.0.1:{p}/" for p in ports]
        for url, proc in zip(urls, consoles, strict=True):
            _wait_http(url, proc)
        pw = stack.enter_context(sync_playwright())
        browser = pw.chromium.launch(executable_path=browser_path,
                                     args=["--no-sandbox", "--disable-gpu"], timeout=60_000)
        stack.callback(browser.close)
        a, b = browser.new_context(), browser.new_context()
        hall = a.new_page()
        hall.set_default_timeout(TIMEOUT_MS)
        # every rig seen by the consoles first: the hall's time is the page's, not the start's
        _wait_rigs(urls, rigs)
        opened = time.monotonic()
        hall.goto(urls[0])
        hall.wait_for_function(f"document.querySelectorAll('.tile').length >= {rigs}")
        figures.hall = time.monotonic() - opened

        for k in range(ALARMS):
            i = 1 + k % (rigs - 1)
            alarm = publishers.alarm(i)
            hall.wait_for_selector(f".tile[data-rig='{alarm.rig}'][data-state='danger']")
            figures.alarm.append(time.time() - alarm.wall_time)

        trend = a.new_page()
        trend.set_default_timeout(TIMEOUT_MS)
        trend.goto(f"{urls[0]}rig/load-00/vs?band=d2&feature=peak&span=3600")
        trend.wait_for_function("document.body.dataset.loaded === '1'")
        trend.click(f"button[data-span='{YEAR:.0f}']")
        trend.wait_for_function("document.body.dataset.loaded === '2'")
        figures.trend = float(trend.get_attribute("body", "data-ms")) / 1e3
        figures.trend_points = int(trend.get_attribute("body", "data-points"))
        figures.trend_level = trend.get_attribute("body", "data-level")
        trend.close()

        # the CPU of the first console with its hall and a rig's page open
        rig_page = a.new_page()
        rig_page.set_default_timeout(TIMEOUT_MS)
        rig_page.goto(f"{urls[0]}login")
        rig_page.fill("#user", "alice")
        rig_page.fill("#password", PASSWORD)
        rig_page.click("#submit")
        rig_page.wait_for_url(urls[0])
        rig_page.goto(f"{urls[0]}rig/load-01")
        rig_page.wait_for_selector("tr[data-alarm] button[data-cmd='ack-alarm']")
        process = psutil.Process(consoles[0].pid)
        psutil.cpu_percent(None)
        c0, w0 = process.cpu_times(), time.monotonic()
        time.sleep(cpu_seconds)
        c1, w1 = process.cpu_times(), time.monotonic()
        figures.busy = psutil.cpu_percent(None) / 100 * psutil.cpu_count()
        figures.cpu = (c1.user + c1.system - c0.user - c0.system) / (w1 - w0)

        other = b.new_page()
        other.set_default_timeout(TIMEOUT_MS)
        other.goto(urls[1])
        other.wait_for_selector("body[data-ready='1']")
        other.wait_for_function(f"document.querySelectorAll('.tile').length >= {rigs}")
        alarm_id = rig_page.get_attribute("tr[data-alarm]", "data-alarm")
        # the click as the page takes it (playwright's own checks before a click take longer
        # than the click)
        clicked = time.time()
        rig_page.evaluate("document.querySelector(\"tr[data-alarm] button[data-cmd='ack-alarm']\")"
                          ".click()")
        other.wait_for_selector("#feed .item[data-outcome='done']")
        figures.ack_other = time.time() - clicked
        deadline = time.monotonic() + 10
        while alarm_id not in publishers.acks and time.monotonic() < deadline:
            time.sleep(0.01)
        figures.ack_rig = publishers.acks.get(alarm_id, float("nan")) - clicked
    return figures


def _wait_rigs(urls: list[str], rigs: int, timeout: float = 60.0) -> None:
    import json
    import urllib.request

    deadline = time.monotonic() + timeout
    for url in urls:
        while True:
            with urllib.request.urlopen(url + "api/fleet", timeout=5) as reply:
                seen = [r for r in json.load(reply)["rigs"] if r["alive"] and r["channels"]]
            if len(seen) >= rigs:
                break
            if time.monotonic() > deadline:
                raise GearwatchError(f"{url}: {len(seen)} of {rigs} rigs seen in {timeout:g} s")
            time.sleep(0.2)


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


def run(quick: bool = False) -> list[Result]:
    rigs = QUICK_RIGS if quick else RIGS
    with tempfile.TemporaryDirectory(prefix="gearwatch-bench-console-") as tmp:
        f = measure(Path(tmp), rigs, cpu_seconds=4.0 if quick else CPU_SECONDS)
    load = f"{rigs} rigs × {len(CHANNELS)} channels"
    busy = f"the machine busy {f.busy:.2f} cores meanwhile"
    median = statistics.median(f.alarm)
    return [
        Result(SUITE, f"hall of {load}: opened to every tile drawn", f.hall, "s",
               "2 s target", f.hall / 2.0, 1.0, higher_is_better=False,
               note=f"headless Chromium; features at {FEATURE_RATE:g} Hz per channel through "
               "one router"),
        Result(SUITE, "a year's trend of one band: click to chart drawn", f.trend, "s",
               "1 s target", f.trend / 1.0, 1.0, higher_is_better=False,
               note=f"level {f.trend_level}, {f.trend_points} points, from the rig's trend "
               "queryable (SQLite), in the page's own clock"),
        Result(SUITE, f"alarm raised at a rig → its tile on the hall, median of {len(f.alarm)}",
               1e3 * median, "ms", "1 s target", median / 1.0, 1.0, higher_is_better=False,
               note=f"worst {1e3 * max(f.alarm):.0f} ms"),
        Result(SUITE, "acknowledge: click on one console → the rig's journal", 1e3 * f.ack_rig,
               "ms", "1 s target", f.ack_rig / 1.0, 1.0, higher_is_better=False),
        Result(SUITE, "acknowledge: click on one console → its outcome on the other's page",
               1e3 * f.ack_other, "ms", "1 s target", f.ack_other / 1.0, 1.0,
               higher_is_better=False),
        Result(SUITE, f"console process CPU, hall and a rig's page open, {load}",
               100 * f.cpu, "% of a core", "10 % of a core", f.cpu / 0.10, 1.0,
               higher_is_better=False, note=busy),
    ]
