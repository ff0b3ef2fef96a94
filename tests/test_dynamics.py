"""The gear-pair equations of motion: statics, steady running, dead zones, energy."""

import cmath
import dataclasses
import math

import numpy as np
import pytest

from offline_model.defects import Imbalance
from offline_model.dynamics import (
    N_DOF,
    PHI_1,
    PHI_2,
    PHI_L,
    PHI_M,
    Q1,
    Q2,
    Q3,
    Q4,
    STEP_ROWS,
    Z1,
    GearModel,
    mesh_state,
    rotations,
)
from offline_model.rig import load_rig

DT = 1e-6
RIG = load_rig()


@pytest.fixture(scope="module")
def running():
    """The paper rig after 50 ms, then 100 ms of mesh record at 100 kHz."""
    model = GearModel(RIG)
    model.advance(50_000, DT)
    _, mesh, _ = model.advance(100_000, DT, mesh_every=10)
    return model, mesh


def test_mean_mesh_force_carries_the_load_torque(running):
    _, mesh = running
    assert mesh[:, 0].mean() == pytest.approx(RIG.load_torque / RIG.pair.rb2, rel=0.01)


def test_static_mesh_deflection_is_load_over_mesh_stiffness(running):
    _, mesh = running
    force = RIG.load_torque / RIG.pair.rb2
    # the mesh mode (≈ 6.5 kHz) is far above the mesh frequency: quasi-static deflection
    assert -mesh[:, 2].mean() == pytest.approx(force * np.mean(1 / mesh[:, 3]), rel=0.03)
    assert -mesh[:, 2].mean() == pytest.approx(force / 2.21e8, rel=0.08)


def test_steady_speed_is_the_rigs(running):
    _, mesh = running
    assert mesh[:, 5].mean() * 30 / math.pi == pytest.approx(1487.0, rel=2e-4)
    # driving flank in contact all the time, one or two pairs
    assert set(np.unique(mesh[:, 4])) == {1.0, 2.0}


def test_a_heavier_load_slows_the_induction_motor_and_not_the_speed_controlled_drive():
    speeds = {}
    for kind in ("kloss", "speed_control"):
        rig = dataclasses.replace(RIG, motor_kind=kind, load_torque=4.0)
        model = GearModel(rig)
        model.advance(150_000, DT)
        _, mesh, _ = model.advance(50_000, DT, mesh_every=10)
        speeds[kind] = mesh[:, 5].mean() * 30 / math.pi
    slip_speed = 1500 * (1 - 4.0 / RIG.load_torque * (1 - 1487 / 1500))
    assert speeds["kloss"] == pytest.approx(slip_speed, rel=2e-3)  # linear Kloss region
    assert speeds["speed_control"] == pytest.approx(1487.0, rel=1e-3)


def test_inside_the_backlash_there_is_no_mesh_force():
    model = GearModel(RIG)
    p, y = model.p, model.y.copy()
    force, delta, deflection, k, st, ct, side = mesh_state(y, p, model._ktab)
    assert side == 1 and force > 0 and deflection < 0
    assert force == pytest.approx(RIG.load_torque / RIG.pair.rb2, rel=1e-6)
    y[PHI_2] -= RIG.backlash / 2 / RIG.pair.rb2  # turn gear 2 back into the dead zone
    force, *_, side = mesh_state(y, p, model._ktab)
    assert force == 0 and side == 0
    y[PHI_2] -= RIG.backlash / RIG.pair.rb2  # and onto the back flank
    force, *_, side = mesh_state(y, p, model._ktab)
    assert force < 0 and side == -1


def test_centre_distance_growth_opens_both_flanks():
    model = GearModel(RIG)
    p, y = model.p, model.y.copy()
    y[[Q1, Q2, Q3, Q4]] = 0.0
    _, delta0, *_ = mesh_state(y, p, model._ktab)
    y[Q3] = 20e-6  # gear 2 moves away along the line of centres
    _, delta1, _, _, st, ct, _ = mesh_state(y, p, model._ktab)
    aw = RIG.pair.centre_distance + 20e-6
    alpha_w = math.acos((RIG.pair.rb1 + RIG.pair.rb2) / aw)
    assert st == pytest.approx(-math.sin(alpha_w)) and ct == pytest.approx(math.cos(alpha_w))
    assert delta1 - delta0 == pytest.approx(20e-6 * math.sin(alpha_w), rel=1e-6)


def test_energy_is_conserved_without_damping_or_drive():
    rig = dataclasses.replace(
        RIG, mesh_damping_ratio=0.0, shaft_damping_ratio=0.0, housing_damping_ratio=0.0,
        restitution=1.0, motor_kind="speed_control", speed_gain=0.0,
        speed_integral_gain=0.0, load_torque=0.0, speed_rpm=1e-3)
    model = GearModel(rig)
    y, v = model.y.copy(), N_DOF
    turn = 2.4e-3 / rig.pair.rb1  # into the middle of a double-contact zone
    y[[PHI_M, PHI_1]] += turn
    y[[PHI_2, PHI_L]] -= turn * rig.pair.rb1 / rig.pair.rb2
    kick = {Q1: 0.02, Q2: -0.05, Q4: 0.04, Z1: 0.03, PHI_1: 0.05}
    for i, dv in kick.items():
        y[v + i] += dv
    model.set_state(y)
    e0 = model.energy()
    scale = 0.5 * (rig.mass1 * (0.02**2 + 0.05**2) + rig.mass2 * 0.04**2
                   + rig.housing_mass * 0.03**2)
    drift = []
    for _ in range(20):
        model.advance(1000, DT)
        drift.append(model.energy() - e0)
    assert np.max(np.abs(drift)) < 2e-3 * scale
    # and it did move: the bearings and the mesh traded that energy back and forth
    assert np.ptp(model.y[[Q1, Q2, Q3, Q4]]) > 1e-6


def test_the_induction_motor_pulls_the_train_back_to_speed():
    model = GearModel(RIG)
    y = model.y.copy()
    y[N_DOF:N_DOF + 4] *= 0.95  # every rotation 5 % slow
    model.set_state(y)
    model.advance(100_000, DT)  # the Kloss slope settles it in ≈ 8 ms
    _, mesh, _ = model.advance(20_000, DT, mesh_every=10)
    assert mesh[:, 5].mean() * 30 / math.pi == pytest.approx(1487.0, rel=5e-4)


def test_every_step_records_the_housings_the_output_torque_and_the_angle(running):
    model, _ = running
    steps, _, _ = model.advance(20_000, DT)
    record = dict(zip(STEP_ROWS, steps, strict=True))
    assert steps.shape == (5, 20_000)
    # the shaft to the load carries the load torque on average, the mesh its force
    assert record["torque"].mean() == pytest.approx(RIG.load_torque, rel=0.01)
    assert record["force"].mean() == pytest.approx(RIG.load_torque / RIG.pair.rb2, rel=0.01)
    # gear 1 turns at the rig's speed, one step at a time
    assert np.diff(record["angle"]).mean() == pytest.approx(RIG.speed * DT, rel=1e-3)
    assert np.std(record["acc1"]) > 0.01 and np.std(record["acc2"]) > 0.01


def test_the_speed_controller_follows_a_ramping_reference_and_the_load_its_torque():
    rig = RIG.driven_at(1487.0, RIG.load_torque)
    model = GearModel(rig)
    model.advance(50_000, DT)
    w0, w1 = rig.speed, 1100 * math.pi / 30
    model.set_speed_reference(w0, (w1 - w0) / 0.2)  # 387 rpm down in 0.2 s
    model.set_load_torque(2.0)
    model.advance(200_000, DT)
    assert model.speed_reference == pytest.approx(w1, rel=1e-9)
    model.set_speed_reference(w1)  # and hold it
    model.advance(150_000, DT)
    steps, mesh, _ = model.advance(50_000, DT, mesh_every=10)
    assert mesh[:, 5].mean() * 30 / math.pi == pytest.approx(1100.0, rel=1e-3)
    assert model.load_torque == 2.0
    assert steps[STEP_ROWS.index("torque")].mean() == pytest.approx(2.0, rel=0.01)
    assert mesh[:, 0].mean() == pytest.approx(2.0 / RIG.pair.rb2, rel=0.01)


def test_an_unbalance_pushes_its_gear_centre_with_u_omega_squared_at_its_angle():
    defects = (Imbalance(1000.0, gear=1, phase_deg=30.0),)  # 1 g·m on the driving shaft
    plain = GearModel(dataclasses.replace(RIG, unbalance1=0.0, unbalance2=0.0))
    heavy = GearModel(dataclasses.replace(RIG, unbalance1=0.0, unbalance2=0.0), defects)
    y = plain.y.copy()
    y[PHI_1] = 0.4
    diff = heavy.rate(y) - plain.rate(y)
    force = 1e-3 * y[N_DOF + PHI_1] ** 2  # U ω², N
    angle = 0.4 + math.radians(30.0)
    assert diff[N_DOF + Q1] == pytest.approx(force * math.cos(angle) / RIG.mass1, rel=1e-9)
    assert diff[N_DOF + Q2] == pytest.approx(force * math.sin(angle) / RIG.mass1, rel=1e-9)
    assert diff[N_DOF + Q3] == diff[N_DOF + Q4] == 0.0
    # the rig's residual unbalance and an added one add as vectors
    residual = GearModel(RIG, defects).unbalance[0]
    assert residual == pytest.approx(RIG.unbalance1 + 1e-3 * cmath.exp(1j * math.radians(30)))


def test_the_unbalance_turns_with_its_gear_step_by_step():
    model = GearModel(RIG, (Imbalance(250.0),))
    for _ in range(5):
        model.advance(100_000, DT)  # half a second: 12 turns
    turned = model.a[-4:]
    # a second-order turn per step: 3e-7 rad after 500 000 steps, 2e-3 rad in an hour
    assert turned == pytest.approx(rotations(model.y, model.p), abs=1e-6)
