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
from console_lab import RIG, SCREENSHOTS, TIMEOUT_MS, chromium, log_in, start_lab, stop_lab
from test_daemon import wait_for

from monitor.bench.console import YEAR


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
    rig_a = page.locator(".tile[data-rig='rig-a']")
    assert rig_a.get_attribute("data-seen") == "alive"
    # what the fleet's table showed: operating point, and per channel state, mode, health, lag
    page.wait_for_selector(".tile[data-rig='rig-a'] .line:has-text('lag ')")
    # the speed is known once the mesh line has been tracked for a while, which a busy
    # machine may take longer for than the first status
    page.wait_for_selector(".tile[data-rig='rig-a'] .line:has-text(' rpm')")
    assert "1487 rpm" in rig_a.inner_text()
    assert "vs · " in rig_a.inner_text() and " · ok · " in rig_a.inner_text()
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
    first, second = (fetch(f"{lab.url}api/history?rig={RIG}&size=2&page={n}") for n in (0, 1))
    assert first["pages"] >= 2 and len(first["items"]) == 2
    assert len(second["items"]) == min(2, first["total"] - 2)
    pages = first["items"] + second["items"]
    assert all(i["rig"] == RIG for i in pages)
    assert len({i["id"] for i in pages}) == len(pages)  # no entry on two pages
    assert pages[1]["wall_time"] >= pages[2]["wall_time"]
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


def test_an_acknowledge_from_the_page_reaches_the_rig_its_journal_and_the_other_console(
        lab, browser, page):
    def latched():
        return [a for ch in lab.fleets[0].detail(RIG)["channels"] for a in ch["active"]]

    # the defect from 5 s to 8 s raised levels that stay latched after it, to the stream's end
    assert wait_for(lambda: lab.fleets[0].rigs[RIG].channels["vs"].get("t", 0.0) >= 11.5, 60,
                    lab.daemon)
    assert latched(), "no latched alarm to acknowledge"
    other = browser.new_context().new_page()  # the second console, logged in as nobody
    other.set_default_timeout(TIMEOUT_MS)
    try:
        other.goto(lab.consoles[1].url)
        other.wait_for_selector("body[data-ready='1']")
        log_in(page, lab.url, "alice")
        page.goto(f"{lab.url}rig/{RIG}")
        first = page.locator("tr[data-alarm] button[data-cmd='ack-alarm']").first
        alarm_id = page.locator("tr[data-alarm]").first.get_attribute("data-alarm")
        clicked = time.monotonic()
        first.click()
        page.wait_for_selector("#feed .item[data-outcome='done']")
        other.wait_for_selector("#feed .item[data-outcome='done']")
        print(f"acknowledge of {alarm_id}: on the other console's page "
              f"{1e3 * (time.monotonic() - clicked):.0f} ms after the click")
        assert f"acknowledge {alarm_id} by alice: done" in other.inner_text("#feed")
        assert [(a["id"], a["by"]) for a in lab.journal_acks()] == [(alarm_id, "alice")]
        # the whole rig (its levels stay while the CUSUM still holds them raised)
        page.click("button[data-cmd='ack-rig']")
        page.wait_for_selector("#feed .item:has-text('acknowledge everything by alice: done')")
        assert [(a["id"], a["by"]) for a in lab.journal_acks()] == [(alarm_id, "alice"),
                                                                    (None, "alice")]

        # an alarm the rig does not have: refused, and shown so
        page.evaluate(f"command('{RIG}', 'ack', {{id: '{RIG}/vs/999999'}})")
        page.wait_for_selector("#feed .item[data-outcome='refused']")
        assert "no alarm 'rig-a/vs/999999'" in page.inner_text("#feed")

        # forget the learned bins, confirmed in the dialog
        page.once("dialog", lambda d: d.accept())
        page.click("section[data-channel='vs'] button[data-cmd='forget']")
        page.wait_for_selector("#feed .item:has-text('forgot 1 bin')")
        # and learn the bin the rig is in again
        page.click("section[data-channel='vs'] button[data-cmd='learn']")
        page.wait_for_selector("#feed .item:has-text('learn vs by alice: done (vs: ')")

        # the history shows the commands with their operator and outcome
        page.goto(f"{lab.url}alarms?rig={RIG}")
        page.wait_for_function("document.body.dataset.loaded === '1'")
        rows = page.locator("tr[data-kind='command']").evaluate_all(
            "rs => rs.map(r => [r.dataset.outcome, r.cells[5].textContent])")
        assert [o for o, _ in rows] == ["done", "done", "refused", "done", "done"]
        assert all(by.startswith("alice") for _, by in rows)
        page.screenshot(path=SCREENSHOTS / "history-commands.png", full_page=True)
    finally:
        other.context.close()

    # without a login the console gives no command
    request = urllib.request.Request(f"{lab.url}api/command", method="POST",
                                     data=json.dumps({"rig": RIG, "command": "ack"}).encode())
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(request, timeout=10)
    assert err.value.code == 401
