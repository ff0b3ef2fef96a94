"""Contact regimes: where backlash and bearing clearance act on the paper rig."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from offline_model.defects import CASES, TipRemoval
from offline_model.dynamics import MESH_COLUMNS
from offline_model.regimes import regime_fractions, run_regimes, sweep
from offline_model.rig import load_rig

RIG = load_rig()
SHORT = {"duration": 0.15, "transient": 0.1}


def test_shares_of_a_mesh_record():
    contact = np.array([1, 2, 2, 0, -1, 1, 1, 1])
    journals = np.array([0, 0, 0, 1, 2, 0, 0, 0])
    shares = regime_fractions({"contact": contact, "journals": journals})
    assert shares == {"driving": 0.75, "separated": 0.125, "back": 0.125,
                      "journal_free": 0.25}
    rows = np.zeros((8, len(MESH_COLUMNS)))
    rows[:, MESH_COLUMNS.index("contact")] = contact
    rows[:, MESH_COLUMNS.index("journals")] = journals
    assert regime_fractions(rows) == shares


@pytest.mark.parametrize("case", ["healthy", "tip_1mm", "tip_2mm", "crack", "pitting"])
def test_in_steady_running_no_load_parts_the_flanks(case):
    for load in (0.1, RIG.load_torque, 5.0):  # every excitation grows with the load
        shares, force = run_regimes(RIG.driven_at(RIG.speed_rpm, load), CASES[case], **SHORT)
        assert shares["driving"] == 1.0, load
        assert force.min() > 0.1 * load / RIG.pair.rb2
        if load >= RIG.load_torque:
            assert shares["journal_free"] == 0.0


def test_the_residual_unbalance_floats_the_horizontal_journals_of_a_light_load():
    # at 0.1 N·m the mesh presses the journals sideways with 1 N, the G6.3 unbalance pulls
    # with 1 N at the shaft speed
    light = RIG.driven_at(RIG.speed_rpm, 0.1)
    shares, _ = run_regimes(light, **SHORT)
    assert shares["journal_free"] > 0.1
    balanced = light.varied({"imbalance.shaft1_g_mm": 0.0, "imbalance.shaft2_g_mm": 0.0})
    shares, _ = run_regimes(balanced.driven_at(RIG.speed_rpm, 0.1), **SHORT)
    assert shares["journal_free"] == 0.0


def test_rattle_comes_when_the_drive_slows_a_light_load_faster_than_its_torque_holds_it():
    # J α > T: the load's inertia (3.8e-3 kg·m² with gear 2) at 480 rpm/s needs 0.19 N·m
    light = RIG.driven_at(RIG.speed_rpm, 0.05)
    rattle, _ = run_regimes(light, deceleration=480.0, **SHORT)
    assert rattle["back"] > 0.5 and rattle["separated"] > 0.0
    steady, _ = run_regimes(light, **SHORT)
    assert steady["back"] == 0.0
    nominal, _ = run_regimes(RIG.driven_at(RIG.speed_rpm, RIG.load_torque),
                             deceleration=480.0, **SHORT)
    assert nominal["back"] == 0.0 and nominal["driving"] == 1.0
    # more backlash, a longer flight between the flanks and a harder landing on the back
    wide, force = run_regimes(dataclasses.replace(light, backlash=2 * light.backlash),
                              deceleration=480.0, **SHORT)
    _, force_80 = run_regimes(light, deceleration=480.0, **SHORT)
    assert wide["separated"] > rattle["separated"] and force.min() < force_80.min() < 0


def test_a_tip_removal_past_the_double_contact_loses_contact_once_per_turn():
    for load in (0.1, RIG.load_torque):
        rig = RIG.driven_at(RIG.speed_rpm, load)
        kept, f2 = run_regimes(rig, (TipRemoval(2.0),), **SHORT)   # 0.117 mm still shared
        lost, f25 = run_regimes(rig, (TipRemoval(2.5),), **SHORT)  # 0.9 mm with no pair
        assert kept["separated"] == 0.0
        assert 0.05 < lost["separated"] < 0.2 and f25.max() > 3 * f2.max()


def test_an_unbalance_lifts_the_journals_of_a_light_load_only():
    rows = sweep(RIG, ["imbalance"], loads=(0.2, RIG.load_torque), speeds=(RIG.speed_rpm,),
                 **SHORT)
    light, nominal = rows
    assert light.journal_free > 0.2 and nominal.journal_free == 0.0
    assert (light.case, light.load_torque, light.backlash_um) == ("imbalance", 0.2, 80.0)
