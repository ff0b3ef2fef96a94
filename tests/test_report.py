"""Report plots: every PNG written, valid and drawn; band labels that fit, one colour per
case, bands not monitored marked."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from monitor.detection.profile import Operation
from offline_model.diagnostics import (
    HEALTHY,
    CaseRun,
    ChannelSetup,
    Settings,
    Study,
    StudyGrid,
)
from offline_model.regimes import RegimeRow
from offline_model.report import (
    UNMONITORED,
    case_colour,
    feature_figure,
    monitored,
    ratio_figure,
    regimes_plot,
    write_report,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CASES = ("tip_1mm", "tip_2mm", "crack", "pitting", "imbalance")
VS = ChannelSetup("vs", 10_000.0, 6)


def study_with_levels(seed: int = 1, operation: Operation | None = None,
                      setup: ChannelSetup = VS,
                      cases=("tip_1mm", "tip_2mm")) -> Study:
    """A study of one channel whose levels and signals are drawn from a fixed generator."""
    rng = np.random.default_rng(seed)
    n = setup.levels + 1
    runs = {}
    for k, case in enumerate((HEALTHY, *cases)):
        levels = np.abs(rng.normal(1.0, 0.2, (n, 3))) * (1 + 0.3 * k)
        runs[case] = CaseRun(case, {"vs": levels}, {"vs": np.ones((n, 3))}, {"vs": 2.0},
                             {"vs": rng.normal(0, 1 + k, 1000)}, {"vs": np.ones(3) + k})
    return Study("hand rig", "0" * 64, {"vs": setup}, cases, Settings(), runs, operation)


def test_report_writes_valid_pngs(tmp_path):
    paths = write_report(study_with_levels(), tmp_path / "report")
    names = sorted(p.name for p in paths)
    assert names == sorted(["mesh_stiffness.png", "vs_peak_bands.png", "vs_p2p_bands.png",
                            "vs_rms_bands.png", "vs_ratios.png", "vs_signal.png",
                            "vs_detectability.png"])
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


def tick_boxes(ax):
    fig = ax.figure
    fig.tight_layout()
    renderer = fig.canvas.get_renderer()
    return [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()]


@pytest.mark.parametrize("levels", [6, 9, 10, 13])
def test_band_labels_do_not_overlap_at_any_level_count(levels):
    study = study_with_levels(setup=ChannelSetup("vs", 2.0 ** (levels + 4) * 100, levels))
    fig = ratio_figure(study, "vs")
    boxes = tick_boxes(fig.axes[-1])
    assert len(boxes) == levels + 1
    for left, right in zip(boxes, boxes[1:], strict=False):
        assert left.x1 < right.x0, (levels, left, right)
    plt.close(fig)


def bar_colours(fig) -> dict[str, tuple]:
    """Face colour of each labelled bar container of the first axes."""
    ax = fig.axes[0]
    return {c.get_label(): c.patches[0].get_facecolor() for c in ax.containers
            if c.get_label() in (HEALTHY, *CASES)}


def test_a_case_keeps_its_colour_in_every_plot():
    assert len({case_colour(c) for c in (HEALTHY, *CASES)}) == len(CASES) + 1
    full = study_with_levels(cases=CASES)
    some = study_with_levels(cases=("pitting", "tip_2mm"))
    seen = [bar_colours(f) for f in (feature_figure(full, "vs", "peak"),
                                     ratio_figure(full, "vs"),
                                     feature_figure(some, "vs", "p2p"), ratio_figure(some, "vs"))]
    for case in ("tip_2mm", "pitting"):
        assert len({c[case] for c in seen}) == 1, case
    assert seen[0]["tip_1mm"] != seen[0]["tip_2mm"]
    plt.close("all")


def test_bands_not_monitored_are_shaded_and_their_labels_greyed():
    study = study_with_levels()
    for run in study.runs.values():
        run.levels["vs"][-2:] = 1e-6  # d6 and a6 lie 120 dB below the signal
    watched = monitored(study, "vs")[:, 0]  # peak
    assert watched.any() and not watched.all()
    fig = feature_figure(study, "vs", "peak")
    ax = fig.axes[0]
    shade = plt.matplotlib.colors.to_rgb(UNMONITORED)
    shaded = [p for p in ax.patches if np.allclose(p.get_facecolor()[:3], shade)]
    assert len(shaded) == int((~watched).sum())
    grey = [t.get_color() == "0.55" for t in ax.get_xticklabels()]
    assert grey == list(~watched)
    assert "not monitored" in [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)


def test_the_regimes_plot_draws_a_line_per_case(tmp_path):
    rows = [RegimeRow(c, 1487.0, t, 80.0, 1 - s, s, 0.0, s / 2, 1.0, 2.0)
            for c, s0 in (("healthy", 0.0), ("imbalance", 0.1)) for t, s in
            ((0.1, s0), (1.0, s0 / 2), (5.0, 0.0))]
    path = regimes_plot(rows, tmp_path / "regimes.png")
    assert path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 20_000
