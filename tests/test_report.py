"""Report plots: every PNG written, valid and with something drawn in it."""

from __future__ import annotations

import numpy as np

from monitor.detection.profile import Operation
from offline_model.diagnostics import (
    HEALTHY,
    CaseRun,
    ChannelSetup,
    Settings,
    Study,
    StudyGrid,
)
from offline_model.report import write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def study_with_levels(seed: int = 1, operation: Operation | None = None) -> Study:
    """A VS study (6 levels) whose levels and signals are drawn from a fixed generator."""
    rng = np.random.default_rng(seed)
    runs = {}
    for k, case in enumerate((HEALTHY, "tip_1mm", "tip_2mm")):
        levels = np.abs(rng.normal(1.0, 0.2, (7, 3))) * (1 + 0.3 * k)
        runs[case] = CaseRun(case, {"vs": levels}, {"vs": np.ones((7, 3))}, {"vs": 2.0},
                             {"vs": rng.normal(0, 1 + k, 1000)})
    return Study("hand rig", "0" * 64, {"vs": ChannelSetup("vs", 10_000.0, 6)},
                 ("tip_1mm", "tip_2mm"), Settings(), runs, operation)


def test_report_writes_valid_pngs(tmp_path):
    paths = write_report(study_with_levels(), tmp_path / "report")
    names = sorted(p.name for p in paths)
    assert names == sorted(["mesh_stiffness.png", "vs_peak_bands.png", "vs_p2p_bands.png",
                            "vs_rms_bands.png", "vs_ratios.png", "vs_signal.png"])
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC, p
        assert len(data) > 15_000, p  # axes, bars and labels, not an empty canvas


def test_a_study_over_an_operating_grid_adds_the_grid_plot(tmp_path):
    speeds, loads = (1000.0, 1250.0, 1500.0), (1.0, 1.5)
    points = tuple(study_with_levels(k, Operation(30, 30, s, t))
                   for k, (s, t) in enumerate((s, t) for s in speeds for t in loads))
    study = study_with_levels(operation=Operation(30, 30, 1500.0, 1.5))
    study.grid = StudyGrid(speeds, loads, points)
    paths = write_report(study, tmp_path)
    (grid,) = [p for p in paths if p.name == "vs_grid.png"]
    assert grid.read_bytes()[:8] == PNG_MAGIC and grid.stat().st_size > 30_000
