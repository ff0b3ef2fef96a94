"""Kuang & Yang mesh stiffness of the paper's gear pair: tooth, pair and mesh values."""

import numpy as np
import pytest

from offline_model.defects import Crack, TipRemoval
from offline_model.geometry import GearPair
from offline_model.stiffness import (
    ky_coefficients,
    ky_K,
    mesh_stiffness,
    pair_contacts,
    pair_stiffness,
    tooth_stiffness,
)

PAPER = GearPair(30, 30, 2.5e-3, 10e-3)


@pytest.fixture(scope="module")
def healthy():
    return mesh_stiffness(PAPER)


def test_coefficients_for_30_teeth_with_the_corrected_a2():
    assert ky_coefficients(30) == pytest.approx((30.18, 26.07, -17.25, -21.76), abs=5e-3)


def test_single_tooth_stiffness_falls_from_root_to_tip():
    r = [PAPER.radius1(PAPER.s_start), PAPER.rw1, PAPER.ra1]
    K = ky_K(np.array(r), 30, PAPER.module, PAPER.rw1)
    assert K == pytest.approx([41.4, 30.2, 12.9], abs=0.05)
    # k = K b 1e9 N/m with b in metres
    k = tooth_stiffness(PAPER.rw1, 30, PAPER.module, PAPER.face_width, PAPER.rw1)
    assert k == pytest.approx(ky_coefficients(30)[0] * 0.01 * 1e9)


def test_a_pair_is_its_two_teeth_in_series():
    contact = pair_contacts(PAPER)[0]
    pitch_point = PAPER.line_of_action / 2  # both teeth at their pitch radius
    k_tooth = tooth_stiffness(PAPER.rw1, 30, PAPER.module, PAPER.face_width, PAPER.rw1)
    assert pair_stiffness(PAPER, contact, pitch_point) == pytest.approx(k_tooth / 2)
    assert pair_stiffness(PAPER, contact, PAPER.s_end + 1e-6) == 0.0


def test_mesh_stiffness_extremes_and_mean(healthy):
    stats = healthy.stats()
    assert stats["min"] == pytest.approx(1.49e8, rel=0.01)
    assert stats["max"] == pytest.approx(2.65e8, rel=0.01)
    assert stats["mean"] == pytest.approx(2.21e8, rel=0.01)


def test_stiffness_is_positive_everywhere_and_one_or_two_pairs_carry(healthy):
    assert (healthy.k > 0).all()
    assert set(np.unique(healthy.contacts)) == {1, 2}
    assert (healthy.contacts[:-1] == 2).mean() == pytest.approx(0.654, abs=1e-3)


def test_table_covers_one_revolution_and_interpolates(healthy):
    assert healthy.period == pytest.approx(2 * np.pi * PAPER.rb1)
    assert healthy.at(2 * np.pi + 0.1) == pytest.approx(healthy.at(0.1))
    assert healthy.at(healthy.angles[1000]) == pytest.approx(healthy.k[1000])


def test_two_mm_tip_removal_lowers_the_minimum_to_about_1e8():
    tip = mesh_stiffness(PAPER, (TipRemoval(2.0),))
    assert tip.stats()["min"] == pytest.approx(1.01e8, rel=0.01)
    # the sliver of double contact left is 0.117 mm of roll
    assert tip.shortest_zone() * 1e3 == pytest.approx(0.117, abs=2e-3)


def test_a_defect_on_one_tooth_acts_once_per_revolution(healthy):
    tip = mesh_stiffness(PAPER, (TipRemoval(1.0, tooth=7),))
    changed = np.flatnonzero(tip.k != healthy.k)
    roll = changed * healthy.step
    assert roll.max() - roll.min() < PAPER.path_of_contact  # one stretch only
    # tooth 7 is in the recess of its path near 7 base pitches + the approach zone
    assert roll.min() > 7 * PAPER.base_pitch
    assert (tip.k <= healthy.k).all()
    assert 2.2e-3 < (changed.size * healthy.step) < 2.25e-3  # the 2.217 mm of lost contact


def test_a_crack_scales_that_tooth_over_its_whole_path(healthy):
    cracked = mesh_stiffness(PAPER, (Crack(severity=0.5, gear=2, tooth=3),))
    changed = cracked.k != healthy.k
    assert changed.sum() * healthy.step == pytest.approx(PAPER.path_of_contact, abs=2e-6)
    assert (cracked.k[changed] < healthy.k[changed]).all()
    assert (cracked.contacts == healthy.contacts).all()


def test_tooth_outside_the_gear_is_refused():
    from monitor.errors import ConfigError

    with pytest.raises(ConfigError, match="tooth"):
        mesh_stiffness(PAPER, (TipRemoval(1.0, tooth=30),))


def test_a_hunting_tooth_pair_gets_a_bounded_table():
    pair = GearPair(31, 67, 2.5e-3, 10e-3)  # pairing repeats after 2077 mesh cycles
    table = mesh_stiffness(pair)
    assert table.k.size <= 4_000_001
    assert table.period == pytest.approx(2077 * pair.base_pitch)
    assert (table.k > 0).all()
