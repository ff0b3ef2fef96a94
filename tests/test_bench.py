"""The bench harness, and `gearwatch bench dsp --quick --json` (figure shapes, never speed)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from monitor.bench import Result, best_time


def test_ok_compares_the_ratio_with_the_target_in_its_direction():
    assert Result("s", "fast", 1.0, "MS/s", "ref", ratio=4.2, target=4.0).ok is True
    assert Result("s", "slow", 1.0, "MS/s", "ref", ratio=3.9, target=4.0).ok is False
    assert (
        Result("s", "small", 1.0, "B", "ref", ratio=0.5, target=0.8, higher_is_better=False).ok
        is True
    )
    assert Result("s", "reference", 1.0, "MS/s").ok is None


def test_as_dict_carries_every_field_and_ok():
    d = Result("dsp", "x", 2.0, "MS/s", "ref", 1.5, 1.0, note="n").as_dict()
    assert d == {
        "suite": "dsp",
        "name": "x",
        "value": 2.0,
        "unit": "MS/s",
        "reference": "ref",
        "ratio": 1.5,
        "target": 1.0,
        "higher_is_better": True,
        "note": "n",
        "target_text": "",
        "meaning": "",
        "ok": True,
    }


def test_best_time_is_the_fastest_round_per_call():
    calls = []
    t = best_time(lambda: calls.append(1), repeat=3, min_time=0.001)
    assert 0 < t < 0.001
    assert len(calls) > 3  # warm-up plus at least one call per round


@pytest.fixture(scope="module")
def dsp_quick():
    proc = subprocess.run(
        [sys.executable, "-m", "monitor", "bench", "dsp", "--quick", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    results = json.loads(proc.stdout)
    # a missed target is exit status 1 (a busy machine misses some)
    assert proc.returncode == (1 if any(r["ok"] is False for r in results) else 0), proc.stderr
    return results


def test_dsp_suite_reports_every_figure_as_a_positive_ratio(dsp_quick):
    names = [r["name"] for r in dsp_quick]
    for block in (256, 4096, 65536):
        for what in ("streaming DWT", "pipeline coefficients", "pipeline reconstructed"):
            assert f"{what} L=9, {block}-sample blocks" in names
    assert any("2 MHz AE channel, coefficients" in n for n in names)
    assert any("25.6 kHz VS channel" in n for n in names)
    keys = {
        "suite",
        "name",
        "value",
        "unit",
        "reference",
        "ratio",
        "target",
        "higher_is_better",
        "note",
        "target_text",
        "meaning",
        "ok",
    }
    for r in dsp_quick:
        assert set(r) == keys and r["suite"] == "dsp" and r["value"] > 0
        if r["reference"] is not None:
            assert r["ratio"] > 0
    targeted = [r for r in dsp_quick if r["target"] is not None]
    # DWT ≥ 2× and ≥ 5×, two pipelines ≥ 3×, three real-time figures, the roofline's share
    assert len(targeted) == 8
    assert all(isinstance(r["ok"], bool) for r in targeted)


def test_dsp_suite_measures_the_roofline_and_each_kernels_share_of_it(dsp_quick):
    by_name = {r["name"]: r for r in dsp_quick}
    peak = by_name["FMA roofline, float64, one core"]
    assert peak["unit"] == "GFMA/s" and peak["value"] > 0.1
    share = by_name["streaming DWT L=9, 4096-sample blocks, roofline"]
    assert share["target"] == 0.30 and share["ok"] is (share["ratio"] >= 0.30)
    assert share["value"] == pytest.approx(100 * share["ratio"])
    # the share is the DWT's rate times the FMAs it needs per sample, over the roofline
    dwt = by_name["streaming DWT L=9, 4096-sample blocks"]
    per_sample = float(re.search(r"needs ([\d.]+) multiply-adds", peak["note"]).group(1))
    assert share["ratio"] == pytest.approx(dwt["value"] * 1e6 * per_sample
                                           / (peak["value"] * 1e9), rel=1e-3)
    for block in (256, 4096, 65536):
        for what in ("streaming DWT", "pipeline coefficients"):
            assert re.search(r"; [\d.]+ % of the FMA roofline$",
                             by_name[f"{what} L=9, {block}-sample blocks"]["note"])


def test_an_unknown_suite_is_a_one_line_error():
    proc = subprocess.run(
        [sys.executable, "-m", "monitor", "bench", "nosuch"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "gearwatch: error: unknown bench suite 'nosuch'; choose from dsp, model, drivers, "
        "daemon, trends, scale, console"
    ]


def test_targets_read_as_people_write_them():
    assert Result("d", "x", 5.0, "MS/s", "pywt", 4.2, 4.0).target_label == "≥ 4×"
    assert Result("d", "x", 5.0, "MS/s", "pywt", 4.2, 4.0).ratio_meaning == "× pywt"
    rss = Result("d", "rss", 150.0, "MiB", "file size", 0.05, 0.1, False,
                 target_text="< 200 MB for 2 GB", meaning="RSS above a tiny file's, ÷ its size")
    assert rss.target_label == "< 200 MB for 2 GB"
    assert rss.ratio_meaning == "RSS above a tiny file's, ÷ its size"
    assert Result("d", "t", 3.0, "s", "30 s budget", 0.1, 1.0, False).ratio_meaning == (
        "of 30 s budget")


def test_the_table_fits_100_columns_and_says_what_each_ratio_is(dsp_quick):
    from dataclasses import fields

    from monitor.cli.bench import table

    names = {f.name for f in fields(Result)}
    results = [Result(**{k: v for k, v in r.items() if k in names}) for r in dsp_quick]
    text = table(results)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    # every figure but the roofline itself is a ratio
    assert sum(line.lstrip().startswith("ratio: ") for line in lines) == len(results) - 1
    assert sum(line.lstrip().startswith("note: ") for line in lines) == sum(
        bool(r.note) for r in results) > 0
    for r in results:
        if r.target is not None:
            assert re.search(rf"  {re.escape(r.target_label)} +({'ok' if r.ok else 'MISSED'})$",
                             text, re.M), r.name
            assert re.fullmatch(r"[≥≤] \d+(\.\d+)?( %|×)", r.target_label)
    missed = sum(r.ok is False for r in results)
    assert lines[-1].startswith(f"8 figures with a target, {missed} missed")


def test_the_measured_runs_log_lines_are_held_back_and_counted(capsys):
    import logging

    from monitor.cli import main  # noqa: F401  (the command's logging, as gearwatch sets it)
    from monitor.cli.bench import held_back

    handler = logging.StreamHandler()
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        with held_back() as held:
            logging.getLogger("monitor.runtime.channel").warning("a short baseline")
            logging.getLogger("monitor.runtime.daemon").error("a source failed")
        logging.getLogger("monitor.runtime.channel").warning("after the bench")
    finally:
        root.removeHandler(handler)
    err = capsys.readouterr().err
    assert held.count == 1 and "a short baseline" not in err
    assert "a source failed" in err and "after the bench" in err
