"""Safe learning: a new bin's baseline against the bins learned near it."""

from __future__ import annotations

import numpy as np

from monitor.detection.acceptance import between_visits, disagreement, nearest
from monitor.detection.baseline import Baseline

RNG = np.random.default_rng(7)
HEALTHY = np.exp(RNG.normal(0.0, 1.0, (7, 3)))  # 6 levels: d1 … d6, a6


def baseline(median, key, spread=0.05, n=200) -> Baseline:
    z = np.zeros((7, 3))
    return Baseline("vs", 10_000.0, 6, "reconstructed", 0.2, 0.1, 0.1 * n, n, 0.2, 0.1 * n,
                    np.asarray(median, float), np.full((7, 3), spread), z, z, key=key,
                    label=f"bin {key}")


def test_a_load_step_that_lifts_every_feature_together_agrees():
    learned = [baseline(HEALTHY, (0, 0))]
    lifted = HEALTHY * 1.25 * np.exp(RNG.normal(0.0, 0.05, HEALTHY.shape))
    assert disagreement(baseline(lifted, (0, 2)), learned) is None


def test_a_defect_that_changes_the_bands_shape_is_refused_and_named():
    learned = [baseline(HEALTHY, (0, 0))]
    broken = HEALTHY.copy()
    broken[1] *= 2.5  # d2 up …
    broken[4] *= 0.4  # … d5 down
    why = disagreement(baseline(broken, (0, 2)), learned)
    assert why is not None and why.endswith("of the prediction from bin bin (0, 0)")
    assert {w.split()[0] for w in why.split(", ")[:3]} <= {"d2", "d5"}


def test_the_model_s_prediction_scales_the_neighbour():
    learned = [baseline(HEALTHY, (0, 0))]
    expected = np.ones((7, 3))
    expected[2] = 3.0  # the model foresees d3 three times as strong at the new point
    shifted = HEALTHY.copy()
    shifted[2] *= 3.0
    assert disagreement(baseline(shifted, (1, 0)), learned) is not None
    assert disagreement(baseline(shifted, (1, 0)), learned, expected) is None


def test_the_nearest_bin_within_one_speed_bin_is_the_reference():
    a, b, c = baseline(HEALTHY, (0, 0)), baseline(HEALTHY, (1, 3)), baseline(HEALTHY, (5, 0))
    assert nearest((1, 1), [a, b, c]) is a  # one bin away on either axis
    assert nearest((1, 3), [a, c]) is a
    assert nearest((3, 0), [a, c]) is None  # speeds too far apart to compare
    # so a bin far from every learned speed is accepted, whatever its features
    assert disagreement(baseline(HEALTHY * np.linspace(0.2, 5, 21).reshape(7, 3), (3, 0)),
                        [a, c]) is None


def test_a_short_baseline_s_uncertainty_widens_what_agrees():
    learned = [baseline(HEALTHY, (0, 0), spread=0.8, n=20)]
    moved = HEALTHY.copy()
    moved[0] *= 1.9  # beyond ×1.6, but within three standard errors of two noisy medians
    assert disagreement(baseline(moved, (0, 1), spread=0.8, n=20), learned) is None
    tight = [baseline(HEALTHY, (0, 0))]
    assert disagreement(baseline(moved, (0, 1)), tight) is not None


def test_a_bin_s_visits_agree_through_a_load_change_and_not_through_a_defect():
    before = baseline(HEALTHY, (0, 1))
    heavier = HEALTHY * 1.15 * np.exp(RNG.normal(0.0, 0.05, HEALTHY.shape))
    assert between_visits(before, baseline(heavier, (0, 1))) is None
    broken = HEALTHY.copy()
    broken[0] *= 3.0  # a tooth's impacts ring in d1
    why = between_visits(before, baseline(broken, (0, 1)))
    assert why is not None and why.startswith("d1 ") and why.endswith("of its windows up to 20.0 s")
