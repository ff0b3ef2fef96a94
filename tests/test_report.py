"""Report plots: every PNG written, valid and with something drawn in it."""

from __future__ import annotations

import numpy as np

from offline_model.diagnostics import HEALTHY, CaseRun, ChannelSetup, Settings, Study
from offline_model.report import write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def study_with_levels() -> Study:
    """A VS study (6 levels) whose levels and signals are drawn from a fixed generator."""
    rng = np.random.default_rng(1)
    runs = {}
    for k, case in enumerate((HEALTHY, "tip_1mm", "tip_2mm")):
        levels = np.abs(rng.normal(1.0, 0.2, (7, 3))) * (1 + 0.3 * k)
        runs[case] = CaseRun(case, {"vs": levels}, {"vs": np.ones((7, 3))}, {"vs": 2.0},
                             {"vs": rng.normal(0, 1 + k, 1000)})
    return Study("hand rig", "0" * 64, {"vs": ChannelSetup("vs", 10_000.0, 6)},
                 ("tip_1mm", "tip_2mm"), Settings(), runs)


def test_report_writes_valid_pngs(tmp_path):
    paths = write_report(study_with_levels(), tmp_path / "report")
    names = sorted(p.name for p in paths)
    assert names == sorted(["mesh_stiffness.png", "vs_peak_bands.png", "vs_p2p_bands.png",
                            "vs_rms_bands.png", "vs_ratios.png", "vs_signal.png"])
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC, p
        assert len(data) > 15_000, p  # axes, bars and labels, not an empty canvas
