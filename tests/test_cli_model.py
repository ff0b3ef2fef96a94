"""``gearwatch model``: simulate to a replayable file, sensitivity table, thresholds profile."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from drivers.manifest import sidecar_path
from drivers.replay import ReplaySource
from monitor.cli import main
from monitor.detection.profile import load_profile

#: short runs: 0.5 s after 0.2 s of start-up (at the nominal point and every grid point),
#: 0.1 s windows
SHORT = ["--duration", "0.5", "--grid-duration", "0.5", "--transient", "0.2", "--window", "0.1",
         "--hop", "0.05"]


def test_sensitivity_json_gives_bands_with_healthy_levels_and_ratios():
    out = subprocess.run(
        [sys.executable, "-m", "monitor", "model", "sensitivity", "--json",
         "--case", "tip_1mm", "--case", "tip_2mm", *SHORT],
        capture_output=True, text=True, timeout=300, check=True)
    table = json.loads(out.stdout)
    assert table["channel"] == "vs" and table["cases"] == ["tip_1mm", "tip_2mm"]
    bands = table["bands"]
    assert [b["band"] for b in bands] == ["d1", "d2", "d3", "d4", "d5", "d6", "a6"]
    d1 = bands[0]
    assert (d1["f_lo"], d1["f_hi"]) == (2500.0, 5000.0)
    assert set(d1["healthy"]) == {"peak", "p2p", "rms"}
    assert set(d1["ratios"]) == {"tip_1mm", "tip_2mm"}
    assert set(d1["ratios"]["tip_2mm"]) == {"peak", "p2p", "rms"}
    assert bands[1]["ratios"]["tip_2mm"]["peak"] > 1.0


def test_thresholds_writes_a_profile_the_monitor_loads(tmp_path, capsys):
    out = tmp_path / "profile.json"
    code = main(["model", "thresholds", "--quiet", "--workers", "1", "--channel", "vs",
                 "--case", "tip_2mm", *SHORT, "--out", str(out)])
    assert code == 0
    profile = load_profile(out)
    assert list(profile.channels) == ["vs"] and profile.cases == ("tip_2mm",)
    assert profile.provenance.duration == 0.5 and profile.window == 0.1
    assert profile.provenance.grid_duration == 0.5 and profile.operation.speed_rpm == 1487.0
    assert len(profile.channel("vs").grid.points) == 9  # the paper rig's operating grid
    printed = capsys.readouterr().out
    assert "vs: 9 operating points (1041–1487 rpm, 1.01–1.51 N·m)" in printed
    assert "wrote" in printed


def test_simulate_writes_a_recording_the_replay_driver_reads(tmp_path):
    path = tmp_path / "tip.npz"
    assert main(["model", "simulate", "--case", "tip_1mm", "--duration", "0.3",
                 "--transient", "0.1", "--onset", "0.1", "--out", str(path)]) == 0
    with ReplaySource(path, block_size=1000) as src:
        (spec,) = src.channels
        blocks = list(src)
        labels = src.recordings[0].labels
    assert (spec.name, spec.kind, spec.fs, spec.units) == ("vs", "vs", 10_000.0, "m/s^2")
    x = np.concatenate([b.samples for b in blocks])
    assert x.size == 3000 and np.all(np.isfinite(x)) and x.std() > 0
    assert (labels.condition, labels.defect, labels.onset) == ("defect", "tip", 0.1)
    assert labels.size == pytest.approx(1e-3)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sensitivity", "--channel", "xy"], "--channel"),
        (["sensitivity", "--channel", "vs:abc"], "FS must be a number"),
        (["sensitivity", "--channel", "vs", "--channel", "ae"], "one channel"),
        (["thresholds", "--case", "dent", "--out", "p.json"],
         "key '--case': unknown defect case 'dent'"),
        (["simulate", "--case", "dent", "--out", "x.npz"], "key '--case': unknown defect case"),
        (["simulate", "--out", "x.npz", "--duration", "-1"], "--duration"),
        (["simulate", "--out", "x.wav"], "expected a .npz"),
        (["simulate", "--out", "x.npz", "--seed", "-3"], "--seed"),
        (["thresholds", "--window", "0.15", "--out", "p.json"], "whole multiple"),
        (["thresholds", "--grid-duration", "0", "--out", "p.json"], "--grid-duration"),
        (["sensitivity", "--channel", "ae", "--window", "0.01", "--hop", "0.01"],
         "too short for 9 levels"),
        (["report", "--rig", "no_such_rig.toml", "--out", "r"], "no_such_rig.toml"),
        (["thresholds", "--uncertainty", "--samples", "0", "--out", "p.json"], "--samples"),
        (["regimes", "--case", "dent"], "key '--case': unknown defect case 'dent'"),
        (["regimes", "--load", "30"], "breakdown torque"),
        (["regimes", "--deceleration", "-5"], "--deceleration"),
    ],
)
def test_mistakes_are_one_line_errors(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(["model", *argv, "--quiet"] if argv[0] != "simulate" else
                ["model", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gearwatch: error:") and message in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("case", "condition", "defect", "size"),
    [("healthy", "healthy", None, None), ("crack", "defect", "crack", 1e-3),
     ("pitting", "defect", "pitting", None)],
)
def test_simulate_labels_each_case_for_replay_scoring(tmp_path, case, condition, defect, size):
    path = tmp_path / f"{case}.npz"
    assert main(["model", "simulate", "--case", case, "--duration", "0.05", "--transient",
                 "0.05", "--channel", "ae", "--out", str(path)]) == 0
    with ReplaySource(path) as src:
        (spec,) = src.channels
        labels = src.recordings[0].labels
    assert (spec.name, spec.fs, spec.units) == ("ae", 100_000.0, "V")
    assert (labels.condition, labels.defect, labels.size) == (condition, defect, size)


def test_compare_sets_the_model_beside_the_paper_and_checks_its_conclusions(capsys):
    assert main(["model", "compare", "--quiet", "--json", "--duration", "0.5",
                 "--transient", "0.2"]) == 0
    out = json.loads(capsys.readouterr().out)
    bands = {(r["kind"], r["band"], r["feature"]) for r in out["rows"]}
    assert ("vs", "1250–2500 Hz", "peak") in bands and ("vs", "raw", "rms") in bands
    assert ("ae", "25000–50000 Hz", "peak") in bands
    against = {(s["channel"], s["against"]) for s in out["distances"]}
    assert against >= {("vs", "model"), ("vs", "experiment"), ("ae@200k", "experiment"),
                       ("ae", "experiment")}
    assert {c["status"] for c in out["claims"]} <= {"reproduced", "not reproduced",
                                                    "not tested"}
    assert any("shaft imbalance" in c["text"] for c in out["claims"])


def test_regimes_prints_the_share_of_each_contact_regime(tmp_path, capsys):
    plot = tmp_path / "regimes.png"
    assert main(["model", "regimes", "--json", "--case", "tip_2mm", "--load", "0.05",
                 "--load", "1.26", "--duration", "0.1", "--deceleration", "480",
                 "--plot", str(plot)]) == 0
    rows = json.loads(capsys.readouterr().out)
    light, nominal = rows
    assert (light["case"], light["load_torque"]) == ("tip_2mm", 0.05)
    assert light["back"] > 0.5 and nominal["back"] == 0.0  # the drive slows the load down
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_sensitivity_with_uncertainty_gives_each_ratio_its_range():
    out = subprocess.run(
        [sys.executable, "-m", "monitor", "model", "sensitivity", "--json", "--uncertainty",
         "--samples", "2", "--case", "tip_2mm", *SHORT],
        capture_output=True, text=True, timeout=300, check=True)
    table = json.loads(out.stdout)
    assert table["samples"] == 2
    d2 = table["bands"][1]
    assert d2["low"]["tip_2mm"]["peak"] <= d2["ratios"]["tip_2mm"]["peak"] <= d2["high"][
        "tip_2mm"]["peak"]
    assert set(table["raw"]["low"]["tip_2mm"]) == {"peak", "p2p", "rms"}


def test_simulate_leaves_an_unbalance_unlabelled(tmp_path):
    path = tmp_path / "imbalance.npz"
    assert main(["model", "simulate", "--case", "imbalance", "--duration", "0.05",
                 "--transient", "0.05", "--out", str(path)]) == 0
    with ReplaySource(path) as src:
        assert src.recordings[0].labels is None
    assert "labels tooth defects only" in sidecar_path(path).read_text()
