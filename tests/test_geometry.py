"""The paper's gear pair against its published geometry (z = 30, m = 2.5 mm, α = 20°)."""

import math

import numpy as np
import pytest

from offline_model.geometry import GearPair

PAPER = GearPair(30, 30, 2.5e-3, 10e-3)


def test_radii_pitch_and_contact_ratio_of_the_paper_pair():
    assert PAPER.rb1 * 1e3 == pytest.approx(35.238, abs=5e-4)
    assert PAPER.r1 * 1e3 == pytest.approx(37.5)
    assert PAPER.ra1 * 1e3 == pytest.approx(40.0)
    assert PAPER.rw1 == pytest.approx(PAPER.r1)  # unshifted: working = reference pitch
    assert PAPER.base_pitch * 1e3 == pytest.approx(7.380, abs=5e-4)
    assert PAPER.path_of_contact * 1e3 == pytest.approx(12.20, abs=5e-3)
    assert PAPER.contact_ratio == pytest.approx(1.654, abs=5e-4)
    assert PAPER.double_contact_fraction == pytest.approx(0.654, abs=5e-4)


def test_lowest_contact_radius_puts_the_profile_between_minus_0651_and_plus_1_module():
    r_low = PAPER.radius1(PAPER.s_start)
    assert r_low * 1e3 == pytest.approx(35.874, abs=5e-4)
    assert (r_low - PAPER.rw1) / PAPER.module == pytest.approx(-0.651, abs=1e-3)
    assert (PAPER.radius1(PAPER.s_end) - PAPER.rw1) / PAPER.module == pytest.approx(1.0)


def test_mesh_frequency_at_1487_rpm():
    assert PAPER.mesh_frequency(1487) == pytest.approx(743.5)


def test_zones_split_the_path_into_double_single_double():
    (a0, a1), (b0, b1), (c0, c1) = PAPER.zones
    assert a0 == PAPER.s_start and c1 == PAPER.s_end and a1 == b0 and b1 == c0
    single = b1 - b0
    assert single / PAPER.base_pitch == pytest.approx(1 - PAPER.double_contact_fraction)
    assert (c1 - c0) * 1e3 == pytest.approx(4.826, abs=5e-3)  # the recess double zone


@pytest.mark.parametrize("h_mm, lost_mm", [(1.0, 2.217), (2.0, 4.706)])
def test_tip_removal_shortens_the_contact_path(h_mm, lost_mm):
    lost = PAPER.s_end - PAPER.s_end_for_tip(PAPER.ra1 - h_mm * 1e-3)
    assert lost * 1e3 == pytest.approx(lost_mm, abs=1e-3)


def test_double_contact_vanishes_at_2045_mm_tip_removal():
    # the shortened tooth must still be in contact when the next one enters at s_start + p_b
    last_tip = math.hypot(PAPER.rb1, PAPER.s_start + PAPER.base_pitch)
    assert (PAPER.ra1 - last_tip) * 1e3 == pytest.approx(2.045, abs=5e-3)


def test_each_pair_enters_one_base_pitch_after_the_previous():
    s = PAPER.contact_positions(0.0)
    assert s.shape == (30,)
    assert s[0] == pytest.approx(PAPER.s_start)
    # turning gear 1 by one base pitch of roll brings pair 1 to the start of contact
    s = PAPER.contact_positions(PAPER.base_pitch / PAPER.rb1)
    assert s[1] == pytest.approx(PAPER.s_start)
    assert s[0] == pytest.approx(PAPER.s_start + PAPER.base_pitch)
    in_contact = (s >= PAPER.s_start) & (s <= PAPER.s_end)
    assert in_contact.sum() == 2


def test_pairs_in_contact_alternate_between_one_and_two_over_a_revolution():
    phi = np.linspace(0, 2 * math.pi, 20001)
    s = PAPER.contact_positions(phi)
    n = ((s >= PAPER.s_start) & (s <= PAPER.s_end)).sum(axis=1)
    assert set(np.unique(n)) == {1, 2}
    assert (n == 2).mean() == pytest.approx(PAPER.double_contact_fraction, abs=2e-3)


def test_positive_profile_shift_widens_the_working_pressure_angle_and_centre_distance():
    shifted = GearPair(30, 30, 2.5e-3, 10e-3, x1=0.3, x2=0.2)
    assert shifted.working_pressure_angle > PAPER.working_pressure_angle
    assert shifted.centre_distance > PAPER.centre_distance
    # inv α_w = inv α + 2 tan α (x1 + x2)/(z1 + z2)
    a, aw = shifted.pressure_angle, shifted.working_pressure_angle
    assert math.tan(aw) - aw == pytest.approx(math.tan(a) - a + 2 * math.tan(a) * 0.5 / 60)


def test_unequal_gears_repeat_after_lcm_mesh_cycles():
    pair = GearPair(20, 30, 2.5e-3, 10e-3)
    assert pair.mesh_cycles == 60
    assert pair.pair_teeth(25) == (5, 25)
    assert pair.roll_period == pytest.approx(60 * pair.base_pitch)
