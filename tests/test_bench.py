"""The bench harness, and `gearwatch bench dsp --quick --json` (figure shapes, never speed)."""

from __future__ import annotations

import json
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
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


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
        "ok",
    }
    for r in dsp_quick:
        assert set(r) == keys and r["suite"] == "dsp" and r["value"] > 0
        if r["reference"] is not None:
            assert r["ratio"] > 0
    targeted = [r for r in dsp_quick if r["target"] is not None]
    assert len(targeted) == 6  # DWT ≥4×, two pipelines ≥3×, three real-time figures
    assert all(isinstance(r["ok"], bool) for r in targeted)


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
        "gearwatch: error: unknown bench suite 'nosuch'; choose from dsp, model, drivers, daemon, "
        "scale"
    ]
