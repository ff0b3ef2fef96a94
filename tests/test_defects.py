"""Tooth defects, the default cases and their descriptions."""

import numpy as np
import pytest

from monitor.errors import ConfigError
from offline_model.defects import (
    BENDING_SHARE,
    CASES,
    Crack,
    Imbalance,
    Pitting,
    TipRemoval,
    case_info,
    describe,
)
from offline_model.geometry import GearPair
from offline_model.stiffness import mesh_stiffness

PAPER = GearPair(30, 30, 2.5e-3, 10e-3)


def test_cases_are_the_papers_tip_removals_a_crack_pitting_and_an_unbalance():
    assert set(CASES) == {"healthy", "tip_1mm", "tip_2mm", "crack", "pitting", "imbalance"}
    assert CASES["healthy"] == ()
    assert CASES["tip_2mm"] == (TipRemoval(2.0, gear=1, tooth=0),)
    assert CASES["imbalance"] == (Imbalance(250.0, gear=1),)


def test_an_unbalance_leaves_the_mesh_stiffness_alone():
    healthy, unbalanced = (mesh_stiffness(PAPER, d, step=1e-5) for d in ((), (Imbalance(500.0),)))
    np.testing.assert_array_equal(healthy.k, unbalanced.k)
    assert Imbalance(250.0).unbalance == pytest.approx(2.5e-4)  # kg·m
    assert Imbalance(1.0, phase_deg=90.0).phase == pytest.approx(np.pi / 2)
    with pytest.raises(ConfigError, match="unbalance >= 0"):
        Imbalance(-1.0)
    with pytest.raises(ConfigError, match="driving"):
        Imbalance(1.0, gear=3)


@pytest.mark.parametrize("name, kind, size, unit", [
    ("healthy", "healthy", 0.0, ""),
    ("tip_1mm", "tip_removal", 1.0, "mm"),
    ("tip_2mm", "tip_removal", 2.0, "mm"),
    ("crack", "crack", 1.0, "mm"),
    ("pitting", "pitting", 0.5, ""),
    ("imbalance", "imbalance", 250.0, "g·mm"),
])
def test_case_info_gives_type_and_size(name, kind, size, unit):
    info = case_info(name)
    assert (info.kind, info.size, info.unit) == (kind, size, unit)


def test_mixed_cases_and_descriptions():
    both = (TipRemoval(0.5), Crack(severity=0.2, gear=2, tooth=4))
    info = case_info("mine", both)
    assert info.kind == "mixed" and info.size == 0.5
    assert describe(both) == ("tip removal 0.5 mm on gear 1 tooth 0; "
                              "crack severity 0.2 on gear 2 tooth 4")
    assert describe(()) == "healthy"
    with pytest.raises(ConfigError, match="unknown case"):
        case_info("broken")


def test_crack_depth_becomes_a_stiffness_loss_through_the_root_section():
    s_b = PAPER.base_tooth_thickness(1)
    assert s_b * 1e3 == pytest.approx(4.74, abs=0.01)
    a = 1e-3 / s_b
    expected = 1 / (1 - BENDING_SHARE + BENDING_SHARE / (1 - a) ** 3)
    assert Crack(depth_mm=1.0).factor(PAPER) == pytest.approx(expected)
    assert 0.6 < expected < 0.7
    assert Crack(severity=0.25).factor(PAPER) == 0.75
    with pytest.raises(ConfigError, match="cuts through"):
        Crack(depth_mm=5.0).factor(PAPER)


def test_pitting_scales_only_its_band_of_the_profile():
    pit = Pitting(0.4, r_from_mm=-1.0, r_to_mm=0.5)
    r = PAPER.rw1 + np.array([-1.5, -0.5, 0.4, 0.8]) * 1e-3
    assert pit.stiffness_factor(PAPER, r) == pytest.approx([1.0, 0.6, 0.6, 1.0])


@pytest.mark.parametrize("make, key", [
    (lambda: TipRemoval(-1.0), "depth_mm"),
    (lambda: TipRemoval(1.0, gear=3), "gear"),
    (lambda: TipRemoval(1.0, tooth=-2), "tooth"),
    (lambda: Crack(), "severity"),
    (lambda: Crack(severity=0.2, depth_mm=1.0), "severity"),
    (lambda: Crack(severity=1.5), "severity"),
    (lambda: Pitting(1.2), "severity"),
    (lambda: Pitting(0.5, r_from_mm=1.0, r_to_mm=0.0), "r_from_mm"),
])
def test_impossible_defects_are_refused_naming_the_value(make, key):
    with pytest.raises(ConfigError) as err:
        make()
    assert err.value.key == key
