"""`monitor.console.app` in a real headless Chromium (playwright) against a lab on 127.0.0.1:
a router, a rig daemon with a year of trend history, two lighter rigs, two consoles. The hall,
a drill-down to a rig, a year's trend with zoom and pan, the alarm history, and an
acknowledge round trip from one console's page to the rig's journal and the other console's
page. Each page's screenshot goes to docs/_static/console/."""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request

import pytest
from alarms import make_alarm
from console_lab import RIG, SCREENSHOTS, TIMEOUT_MS, YEAR, chromium, start_lab, stop_lab
from test_daemon import wait_for


@pytest.fixture(scope="module")
def browser():
    path = chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=path, args=["--no-sandbox", "--disable-gpu"],
                               timeout=60_000)
        yield b
        b.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory, browser):
    lab = start_lab(tmp_path_factory.mktemp("console"))
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    yield lab
    stop_lab(lab)


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    yield page
    context.close()


def fetch(url: str):
    with urllib.request.urlopen(url, timeout=10) as reply:
        return json.load(reply)


def test_the_hall_shows_every_rig_coloured_by_its_worst_state_and_follows_it_live(lab, page):
    page.goto(lab.url)
    page.wait_for_selector(".tile[data-rig='rig-c']")
    assert page.locator(".tile").evaluate_all("ts => ts.map(t => t.dataset.rig)") == [
        "rig-a", "rig-b", "rig-c"]
    # sent before any console listened: fetched from the rig's history
    page.wait_for_selector(".tile[data-rig='rig-c'][data-state='danger']")
    tile = page.locator(".tile[data-rig='rig-c']")
    assert "d3 rms danger" in tile.inner_text()
    assert page.locator(".tile[data-rig='rig-a']").get_attribute("data-seen") == "alive"
    # only the page's event stream can bring this
    lab.rigs[0].publish_alarm(make_alarm(0, rig="rig-b", id="rig-b/vs/0", level="alert",
                                         wall_time=time.time()))
    page.wait_for_selector(".tile[data-rig='rig-b'][data-state='alert']")
    page.screenshot(path=SCREENSHOTS / "hall.png")


def test_a_rig_shows_each_band_against_its_baseline_and_limits_live(lab, page):
    page.goto(lab.url)
    page.click(".tile[data-rig='rig-a']")
    page.wait_for_url(f"{lab.url}rig/{RIG}")
    # armed once learned: the limits and the baseline they stand on are shown
    assert wait_for(lambda: lab.fleets[0].detail(RIG)["baselines"].get("vs"), 60, lab.daemon)
    section = page.locator("section[data-channel='vs']")
    cell = section.locator("tr[data-band='d2'] td[data-feature='peak']")
    cell.locator(".mark.base").wait_for()
    cell.locator(".mark.danger").wait_for()
    t0 = float(section.get_attribute("data-t") or 0)
    page.wait_for_function(
        f"Number(document.querySelector(\"section[data-channel='vs']\").dataset.t) > {t0}")
    value = float(cell.get_attribute("data-value"))
    detail = lab.fleets[0].detail(RIG)
    assert value > 0
    base = detail["baselines"]["vs"]["d2"]["peak"]
    alert, danger = detail["thresholds"]["vs"]["d2"]["peak"]
    assert 0 < base <= alert <= danger
    page.screenshot(path=SCREENSHOTS / "rig.png", full_page=True)


def test_a_year_of_trend_is_drawn_at_the_level_of_its_span_and_zooms_and_pans(lab, page):
    page.goto(f"{lab.url}rig/{RIG}/vs?band=d2&feature=peak&span={YEAR:.0f}")
    page.wait_for_function("document.body.dataset.loaded === '1'")
    body = page.locator("body")
    assert body.get_attribute("data-level") == "1h"
    # the year written, and the hours the daemon has added since it started
    assert lab.year_buckets <= int(body.get_attribute("data-points")) <= lab.year_buckets + 3
    print(f"a year of d2 peak: {body.get_attribute('data-points')} points in "
          f"{body.get_attribute('data-ms')} ms")
    page.locator("#chart canvas").wait_for()
    page.screenshot(path=SCREENSHOTS / "trend.png", full_page=True)
    # drag across the last twentieth of the chart: a span of about 18 days, at 1 min
    over = page.locator("#chart .u-over").bounding_box()
    y = over["y"] + over["height"] / 2
    page.mouse.move(over["x"] + over["width"] * 0.95, y)
    page.mouse.down()
    page.mouse.move(over["x"] + over["width"] * 0.999, y, steps=5)
    page.mouse.up()
    page.wait_for_function("document.body.dataset.loaded === '2'")
    assert body.get_attribute("data-level") in ("1m", "1s")
    page.click("#back")  # half the span back: still history
    page.wait_for_function("document.body.dataset.loaded === '3'")
    assert int(body.get_attribute("data-points")) > 0
    page.click("button[data-span='60']")  # the last minute: the daemon's own windows
    page.wait_for_function("document.body.dataset.loaded === '4'")
    assert body.get_attribute("data-level") == "raw"


def test_the_history_pages_and_filters_the_rigs_alarms(lab, page):
    assert wait_for(lambda: lab.fleets[0].rigs[RIG].alarms >= 3, 60, lab.daemon)
    every = fetch(f"{lab.url}api/history")
    alarms = [i for i in every["items"] if i["kind"] == "alarm"]
    assert {a["rig"] for a in alarms} == {"rig-a", "rig-b", "rig-c"}
    times = [i["wall_time"] for i in every["items"]]
    assert times == sorted(times, reverse=True)
    two = fetch(f"{lab.url}api/history?rig={RIG}&size=2&page=1")
    assert two["pages"] >= 2 and len(two["items"]) == 2
    assert all(i["rig"] == RIG for i in two["items"])
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"{lab.url}api/history?level=worse", timeout=10)
    assert err.value.code == 400
    page.goto(f"{lab.url}alarms")
    page.wait_for_function("document.body.dataset.loaded === '1'")
    assert page.locator("tr[data-kind='alarm']").count() >= 5
    page.select_option("#f-level", "danger")
    page.fill("#f-rig", "rig-c")
    page.click("#filters button[type=submit]")
    page.wait_for_function("document.body.dataset.loaded === '2'")
    rows = page.locator("#rows tr").evaluate_all("rs => rs.map(r => r.cells[1].textContent)")
    assert rows == ["rig-c"]
    page.fill("#f-rig", "")
    page.select_option("#f-level", "")
    page.click("#filters button[type=submit]")
    page.wait_for_function("document.body.dataset.loaded === '3'")
    page.screenshot(path=SCREENSHOTS / "alarms.png", full_page=True)
