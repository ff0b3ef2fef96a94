"""The nonlinear gear-pair dynamics (paper eqs. 1–8, 17–22) with its drive train.

Ten degrees of freedom: the rotations of the motor φm, gear 1 φ2, gear 2 φ3 and the load φL
(state indices PHI_M, PHI_1, PHI_2, PHI_L); the gear centres q1, q2 (gear 1, horizontal and
vertical) and q3, q4 (gear 2); and the vertical motion z1, z2 of each bearing housing, where
the sensors sit. Gear 2 turns the other way (φ3 < 0 in
running), as in eq. 2.

Per step the mesh uses the current centres: a_w = |(a0 + q3 − q1, q4 − q2)|, ψ1 its angle,
cos α_w = (r_b1 + r_b2)/a_w. A force along the line of action acts on a gear with
the lever arm r'_w cos α_w = r_b, so eqs. 1–2 are used with the base radii; the rotation
terms are then exact for any centre distance (the involute's property). The dead zone of eq. 8
has half-width δ0 (half the backlash) on the driving flank; a larger centre distance opens
the flanks by Δa sin α_w each: on the driving flank this is the projection of the centre
displacements in eq. 3; the back flank's line of action is the mirror image about the line of
centres, so there the radial projection changes sign. Back-flank (rattle) contact uses the
same stiffness table, as the flanks are alike.

Each shaft may carry an unbalance U (kg·m) at a phase β to its gear's angle: the gear centre
feels U ω² along (cos(φ + β), sin(φ + β)) in the (horizontal, vertical) plane (the unbalance's
own weight torque, U g ≈ 4e-4 N·m for a balance grade G6.3, is left out). The direction is
turned by each step's rotation instead of calling cos and sin every step (an error of 2e-3 rad
over an hour at 1487 rpm), and set exactly whenever the state or the unbalance is set.

Bearings follow eqs. 17–18 per coordinate, with the damping scaled by the penetration rate
at the start of each contact (Lankarani–Nikravesh), never below ``impact_velocity``. The
housings sit on a linear spring and damper, their motion measured from rest under their own
weight; their accelerations are the sensor signals.

The motor follows its Kloss curve or a PI speed controller; input and output shafts are
torsional springs with damping; the load machine is an inertia with a torque. The speed
controller's reference and the load torque are parameters that may ramp linearly at a given
rate inside a run (`GearModel.set_speed_reference`, `GearModel.set_load_torque`), so a test
rig changing its operating point is followed without a restart.

Integration is the explicit leapfrog (velocity Verlet) at a fixed step, compiled with numba
(``error_model="numpy"``: divisions carry no Python zero-division check, the divisors are
masses, inertias and a centre distance).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit

from .rig import Rig, kloss_torque
from .stiffness import MeshStiffness, mesh_stiffness

GRAVITY = 9.80665

# state layout: positions then velocities, then the speed controller's integral
PHI_M, PHI_1, PHI_2, PHI_L, Q1, Q2, Q3, Q4, Z1, Z2 = range(10)
N_DOF = 10
N_STATE = 2 * N_DOF + 1
INTEGRAL = 2 * N_DOF

# parameter vector layout
(P_RB1, P_RB2, P_A0, P_ERR, P_D0, P_CM, P_JM, P_J1, P_J2, P_JL, P_M1, P_M2, P_K1, P_C1,
 P_K2, P_C2, P_KB, P_DB, P_AB, P_VMIN, P_MH, P_KH, P_CH, P_KIND, P_SYNC, P_TK, P_SK,
 P_WREF, P_KP, P_KI, P_TL, P_G, P_STEP, P_NTAB, P_IJM, P_IJ1, P_IJ2, P_IJL, P_IM1, P_IM2,
 P_IMH, P_ISTEP, P_DWREF, P_DTL, P_U1, P_U2, P_BETA1, P_BETA2) = range(48)
N_PARAM = 48

# mesh record columns
MESH_COLUMNS = ("force", "te", "deflection", "stiffness", "contact", "speed", "journals")
# rows of the per-step record: housing accelerations (m/s²), the output shaft's torque
# (N·m, positive when it drives the load), gear 1's angle (rad, whole turns unwound), the
# mesh force (N)
STEP_ROWS = ("acc1", "acc2", "torque", "angle", "force")

jit = njit(cache=True, error_model="numpy")


@jit
def _bearing(x, v, clearance, kb, ab, vin):
    """Eq. 17–18 force on the journal for relative displacement x and velocity v."""
    if x > clearance:
        e = x - clearance
        f = -kb * e * math.sqrt(e) * (1.0 + ab * v / vin)
        return min(f, 0.0)
    if x < -clearance:
        e = -x - clearance
        f = kb * e * math.sqrt(e) * (1.0 - ab * v / vin)
        return max(f, 0.0)
    return 0.0


@jit
def _grid(phi1, p):
    """Table index and interpolation weight of gear-1 angle ``phi1``."""
    u = phi1 * p[P_ISTEP]
    f = math.floor(u)
    i = int(f)
    n = int(p[P_NTAB])
    # angles are unwound between chunks, so a loop of a turn or two replaces a division
    while i >= n:
        i -= n
    while i < 0:
        i += n
    return i, u - f


@jit
def _lookup(table, phi1, p):
    i, w = _grid(phi1, p)
    return table[i] + w * (table[i + 1] - table[i])


@jit
def _count(table, phi1, p):
    return table[_grid(phi1, p)[0]]


@jit
def _motor_torque(y, p):
    w = y[N_DOF + PHI_M]
    if p[P_KIND] == 0.0:
        return kloss_torque(w, p[P_SYNC], p[P_TK], p[P_SK])
    t = p[P_KP] * (p[P_WREF] - w) + p[P_KI] * y[INTEGRAL]
    return min(max(t, -p[P_TK]), p[P_TK])


@jit
def mesh_state(y, p, ktab):
    """Mesh quantities at state ``y``: (F, δ, δ̃, k, s, c, contact side).

    θ = ψ1 − α_w is the line-of-action direction of eqs. 1–2, and (s, c) the factors of the
    centre forces: (sin θ, cos θ) on the driving flank (eqs. 19–22), (−sin θ, cos θ) on the
    back flank, whose line of action is the mirror image about the line of centres. Contact
    side is +1 on the driving flank, −1 on the back flank, 0 inside the backlash or without
    a tooth pair.
    """
    v = N_DOF
    dr = p[P_ERR] + y[Q3] - y[Q1]
    ax = p[P_A0] + dr
    az = y[Q4] - y[Q2]
    inv_aw = 1.0 / math.sqrt(ax * ax + az * az)
    ca = min((p[P_RB1] + p[P_RB2]) * inv_aw, 1.0)
    sa = math.sqrt(1.0 - ca * ca)
    cpsi, spsi = ax * inv_aw, az * inv_aw
    st = spsi * ca - cpsi * sa
    ct = cpsi * ca + spsi * sa
    rot = -p[P_RB1] * y[PHI_1] - p[P_RB2] * y[PHI_2]
    drot = -p[P_RB1] * y[v + PHI_1] - p[P_RB2] * y[v + PHI_2]
    ddr = y[v + Q3] - y[v + Q1]
    daz = y[v + Q4] - y[v + Q2]
    # eqs. 1–3 with the error and centre displacements projected on the line of action
    delta = rot - dr * st + az * ct
    d0 = p[P_D0]
    k = _lookup(ktab, y[PHI_1], p)
    f = 0.0
    dtil = 0.0
    side = 0.0
    sr = st
    if k > 0.0:
        if delta < -d0:
            dtil = delta + d0
            f = max(-k * dtil - p[P_CM] * (drot - ddr * st + daz * ct), 0.0)
            side = 1.0
        else:
            back = rot + dr * st + az * ct  # the back flank also opens with the distance
            if back > d0:
                dtil = back - d0
                f = min(-k * dtil - p[P_CM] * (drot + ddr * st + daz * ct), 0.0)
                side = -1.0
                sr = -st
    return f, delta, dtil, k, sr, ct, side


@jit
def rotations(y, p):
    """cos and sin of each unbalance's angle φ + β: (c1, s1, c2, s2), gear 1 then gear 2."""
    a1, a2 = y[PHI_1] + p[P_BETA1], y[PHI_2] + p[P_BETA2]
    return math.cos(a1), math.sin(a1), math.cos(a2), math.sin(a2)


@jit
def rhs(y, p, ktab, vin, c1, s1, c2, s2, dy):
    """Write dy/dt of state ``y`` into ``dy`` and return the mesh force (N); ``vin`` are the
    bearings' impact rates, (c1, s1), (c2, s2) the unbalances' directions (`rotations`)."""
    v = N_DOF
    for i in range(N_DOF):
        dy[i] = y[v + i]
    f, _, _, _, st, ct, _ = mesh_state(y, p, ktab)
    db, kb, ab = p[P_DB], p[P_KB], p[P_AB]
    fb1 = _bearing(y[Q1], y[v + Q1], db, kb, ab, vin[0])
    fb2 = _bearing(y[Q2] - y[Z1], y[v + Q2] - y[v + Z1], db, kb, ab, vin[1])
    fb3 = _bearing(y[Q3], y[v + Q3], db, kb, ab, vin[2])
    fb4 = _bearing(y[Q4] - y[Z2], y[v + Q4] - y[v + Z2], db, kb, ab, vin[3])
    t1 = p[P_K1] * (y[PHI_M] - y[PHI_1]) + p[P_C1] * (y[v + PHI_M] - y[v + PHI_1])
    t2 = p[P_K2] * (y[PHI_2] - y[PHI_L]) + p[P_C2] * (y[v + PHI_2] - y[v + PHI_L])
    dy[v + PHI_M] = (_motor_torque(y, p) - t1) * p[P_IJM]
    dy[v + PHI_1] = (t1 - f * p[P_RB1]) * p[P_IJ1]
    dy[v + PHI_2] = (-f * p[P_RB2] - t2) * p[P_IJ2]
    dy[v + PHI_L] = (t2 + p[P_TL]) * p[P_IJL]
    g = p[P_G]
    u1 = p[P_U1] * y[v + PHI_1] * y[v + PHI_1]
    u2 = p[P_U2] * y[v + PHI_2] * y[v + PHI_2]
    dy[v + Q1] = (f * st + fb1 + u1 * c1) * p[P_IM1]  # eq. 19
    dy[v + Q2] = (-f * ct + fb2 + u1 * s1) * p[P_IM1] - g  # eq. 20
    dy[v + Q3] = (-f * st + fb3 + u2 * c2) * p[P_IM2]  # eq. 21
    dy[v + Q4] = (f * ct + fb4 + u2 * s2) * p[P_IM2] - g  # eq. 22
    kh, ch, imh = p[P_KH], p[P_CH], p[P_IMH]
    dy[v + Z1] = (-fb2 - kh * y[Z1] - ch * y[v + Z1]) * imh
    dy[v + Z2] = (-fb4 - kh * y[Z2] - ch * y[v + Z2]) * imh
    dy[INTEGRAL] = p[P_WREF] - y[v + PHI_M]
    return f


@jit
def _update_impacts(y, p, vin, touching):
    """Record the penetration rate of every bearing contact that has just begun."""
    v = N_DOF
    db = p[P_DB]
    for j in range(4):
        if j == 0:
            x, xd = y[Q1], y[v + Q1]
        elif j == 1:
            x, xd = y[Q2] - y[Z1], y[v + Q2] - y[v + Z1]
        elif j == 2:
            x, xd = y[Q3], y[v + Q3]
        else:
            x, xd = y[Q4] - y[Z2], y[v + Q4] - y[v + Z2]
        now = abs(x) > db
        if now and not touching[j]:
            vin[j] = max(abs(xd), p[P_VMIN])
        touching[j] = now


@jit
def integrate(y, a, vin, touching, p, ktab, ctab, dt, n_steps, mesh_every, phase,
              steps, mesh):
    """Advance state ``y`` by ``n_steps`` leapfrog steps of ``dt`` seconds, in place.

    Kick–drift–kick (velocity Verlet): half a step of acceleration, a full step of position,
    one right-hand side, half a step of acceleration. The damping forces are evaluated with
    the half-step velocity, a relative error of order ζ ω dt (≈ 1e-3 here). ``a`` holds the
    last right-hand side (and, past the state, the mesh force it found and the unbalances'
    directions) and is carried between calls, so the result does not depend on how a run is
    chunked. One right-hand
    side per step, symplectic for the undamped system.
    The speed reference and the load torque in ``p`` move by their rates every step.

    Writes the `STEP_ROWS` at the start of every step into ``steps`` (rows × n_steps) and,
    every ``mesh_every`` steps (first after ``phase`` steps), a row of `MESH_COLUMNS` into
    ``mesh``. Returns (rows written, steps to the next row).
    """
    v = N_DOF
    h = 0.5 * dt
    rows = 0
    c1, s1, c2, s2 = a[N_STATE + 1], a[N_STATE + 2], a[N_STATE + 3], a[N_STATE + 4]
    for s in range(n_steps):
        steps[0, s] = a[v + Z1]
        steps[1, s] = a[v + Z2]
        steps[2, s] = -(p[P_K2] * (y[PHI_2] - y[PHI_L])
                        + p[P_C2] * (y[v + PHI_2] - y[v + PHI_L]))
        steps[3, s] = y[PHI_1]
        steps[4, s] = a[N_STATE]
        if phase == 0:
            f, delta, dtil, k, _, _, side = mesh_state(y, p, ktab)
            mesh[rows, 0] = f
            mesh[rows, 1] = delta
            mesh[rows, 2] = dtil
            mesh[rows, 3] = k
            mesh[rows, 4] = side * _count(ctab, y[PHI_1], p)
            mesh[rows, 5] = y[v + PHI_1]
            mesh[rows, 6] = 4 - np.sum(touching)
            rows += 1
            phase = mesh_every
        phase -= 1
        for i in range(N_DOF):
            y[v + i] += h * a[v + i]
        for i in range(N_DOF):
            y[i] += dt * y[v + i]
        # turn the unbalances by this step's rotation (error O(d³) per step)
        d1, d2 = dt * y[v + PHI_1], dt * y[v + PHI_2]
        h1, h2 = 1.0 - 0.5 * d1 * d1, 1.0 - 0.5 * d2 * d2
        c1, s1 = c1 * h1 - s1 * d1, s1 * h1 + c1 * d1
        c2, s2 = c2 * h2 - s2 * d2, s2 * h2 + c2 * d2
        p[P_WREF] += dt * p[P_DWREF]
        p[P_TL] += dt * p[P_DTL]
        y[INTEGRAL] += dt * (p[P_WREF] - y[v + PHI_M])
        a[N_STATE] = rhs(y, p, ktab, vin, c1, s1, c2, s2, a)
        for i in range(N_DOF):
            y[v + i] += h * a[v + i]
        _update_impacts(y, p, vin, touching)
    a[N_STATE + 1], a[N_STATE + 2], a[N_STATE + 3], a[N_STATE + 4] = c1, s1, c2, s2
    return rows, phase


def _damping(ratio: float, k: float, m: float) -> float:
    return 2.0 * ratio * math.sqrt(k * m)


class GearModel:
    """The rig's equations of motion with their state, advanced in chunks.

    Parameters
    ----------
    rig : Rig
    defects : sequence of defects
    stiffness : MeshStiffness, optional
        Mesh stiffness table to use instead of the one built from ``rig`` and ``defects``.

    Attributes
    ----------
    y : ndarray
        State (`N_STATE`,): positions (rad, m) then velocities, then the speed integral.
    t : float
        Time since the start, s.
    """

    def __init__(self, rig: Rig, defects=(), stiffness: MeshStiffness | None = None):
        self.rig = rig
        self.defects = tuple(defects)
        self.set_stiffness(stiffness or mesh_stiffness(rig.pair, defects))
        self.p = self._parameters()
        self._set_unbalance(self.p)
        self.y = self.static_state()
        self.vin = np.empty(4)
        self.touching = np.zeros(4, dtype=np.bool_)
        # the last right-hand side, then its mesh force and the unbalances' (cos, sin)
        self.a = np.zeros(N_STATE + 5)
        self.set_state(self.y)
        self.t = 0.0

    def set_state(self, y: np.ndarray) -> None:
        """Continue from state ``y`` (layout as `y`); bearing contacts start afresh."""
        self.y = np.array(y, dtype=float)
        self.vin[:] = self.rig.impact_velocity
        self.touching[:] = False
        _update_impacts(self.y, self.p, self.vin, self.touching)
        self.a[N_STATE + 1:] = rotations(self.y, self.p)
        self.a[N_STATE] = self._rate(self.y, self.a)

    def _rate(self, y: np.ndarray, dy: np.ndarray) -> float:
        return rhs(y, self.p, self._ktab, self.vin, *rotations(y, self.p), dy)

    def rate(self, y: np.ndarray) -> np.ndarray:
        """dy/dt at state ``y`` with the bearings' current impact rates (for other
        integrators)."""
        dy = np.empty(N_STATE)
        self._rate(np.asarray(y, dtype=float), dy)
        return dy

    def set_stiffness(self, stiffness: MeshStiffness) -> None:
        """Swap the mesh stiffness table (a defect appears or changes); state is kept."""
        self.stiffness = stiffness
        self._ktab = np.ascontiguousarray(stiffness.k, dtype=float)
        self._ctab = np.ascontiguousarray(stiffness.contacts, dtype=float)
        if hasattr(self, "p"):
            self._set_table(self.p)

    def set_defects(self, defects, stiffness: MeshStiffness | None = None) -> None:
        """Change the defects from the next step on (tooth defects through the mesh
        stiffness, ``stiffness`` if it is given already; added unbalances through the shaft
        forces); the state is kept."""
        self.defects = tuple(defects)
        self.set_stiffness(stiffness or mesh_stiffness(self.rig.pair, self.defects))
        self._set_unbalance(self.p)

    @property
    def unbalance(self) -> tuple[complex, complex]:
        """Each shaft's unbalance as U e^{iβ} (kg·m): the rig's residual plus the defects'."""
        r = self.rig
        total = [r.unbalance1 * cmath.exp(1j * r.unbalance_phase1),
                 r.unbalance2 * cmath.exp(1j * r.unbalance_phase2)]
        for d in self.defects:
            if d.kind == "imbalance":
                total[d.gear - 1] += d.unbalance * cmath.exp(1j * d.phase)
        return total[0], total[1]

    def _set_unbalance(self, p: np.ndarray) -> None:
        (u1, u2) = self.unbalance
        p[P_U1], p[P_BETA1] = abs(u1), cmath.phase(u1)
        p[P_U2], p[P_BETA2] = abs(u2), cmath.phase(u2)
        if hasattr(self, "y"):
            self.a[N_STATE + 1:] = rotations(self.y, p)

    def _set_table(self, p: np.ndarray) -> None:
        p[P_STEP], p[P_NTAB] = self.stiffness.step, self.stiffness.k.size - 1
        p[P_ISTEP] = self.rig.pair.rb1 / self.stiffness.step

    @property
    def mesh_damping(self) -> float:
        """Mesh damping coefficient c of eq. 7, N·s/m: the rig's damping ratio on the
        equivalent mass and the healthy mean stiffness (a defect does not change c)."""
        r = self.rig
        rb1, rb2 = r.pair.rb1, r.pair.rb2
        me = r.inertia1 * r.inertia2 / (r.inertia1 * rb2**2 + r.inertia2 * rb1**2)
        k_mean = mesh_stiffness(r.pair, step=1e-5).stats()["mean"]
        return _damping(r.mesh_damping_ratio, k_mean, me)

    def _parameters(self) -> np.ndarray:
        r = self.rig
        pair = r.pair
        p = np.zeros(N_PARAM)
        p[P_RB1], p[P_RB2] = pair.rb1, pair.rb2
        p[P_A0], p[P_ERR] = pair.centre_distance, r.centre_distance_error
        p[P_D0] = r.backlash / 2.0
        p[P_CM] = self.mesh_damping
        p[P_JM], p[P_J1], p[P_J2], p[P_JL] = (r.motor_inertia, r.inertia1, r.inertia2,
                                              r.load_inertia)
        p[P_M1], p[P_M2] = r.mass1, r.mass2
        j_in = r.motor_inertia * r.inertia1 / (r.motor_inertia + r.inertia1)
        j_out = r.inertia2 * r.load_inertia / (r.inertia2 + r.load_inertia)
        p[P_K1], p[P_C1] = r.input_stiffness, _damping(r.shaft_damping_ratio,
                                                       r.input_stiffness, j_in)
        p[P_K2], p[P_C2] = r.output_stiffness, _damping(r.shaft_damping_ratio,
                                                        r.output_stiffness, j_out)
        p[P_KB], p[P_DB] = r.bearing_stiffness, r.bearing_clearance / 2.0
        p[P_AB] = r.bearing_damping * (1.0 - r.restitution**2)
        p[P_VMIN] = r.impact_velocity
        p[P_MH], p[P_KH] = r.housing_mass, r.housing_stiffness
        p[P_CH] = _damping(r.housing_damping_ratio, r.housing_stiffness, r.housing_mass)
        p[P_KIND] = 0.0 if r.motor_kind == "kloss" else 1.0
        p[P_SYNC], p[P_TK], p[P_SK] = r.sync_speed, r.breakdown_torque, r.breakdown_slip
        p[P_WREF], p[P_KP], p[P_KI] = r.speed, r.speed_gain, r.speed_integral_gain
        p[P_TL], p[P_G] = r.load_torque, GRAVITY
        self._set_table(p)
        for inv, val in ((P_IJM, P_JM), (P_IJ1, P_J1), (P_IJ2, P_J2), (P_IJL, P_JL),
                         (P_IM1, P_M1), (P_IM2, P_M2), (P_IMH, P_MH)):
            p[inv] = 1.0 / p[val]
        return p

    def static_state(self) -> np.ndarray:
        """The state of steady running at the rig's speed under its load (gear 1 at φ = 0).

        Bearings and housings carry the gears' weight and the mesh force, the mesh is
        compressed by F/k, the shafts are twisted by their torques; the short transient
        left (the mesh stiffness varies) is discarded by the simulation.
        """
        r, p = self.rig, self.p
        rb1, rb2 = p[P_RB1], p[P_RB2]
        force = r.load_torque / rb2
        db, kb, kh = p[P_DB], p[P_KB], p[P_KH]

        def journal(load):  # displacement giving a bearing reaction ``load`` (N)
            return -math.copysign(db + (abs(load) / kb) ** (2.0 / 3.0), load) if load else 0.0

        y = np.zeros(N_STATE)
        st, ct = -math.sin(r.pair.working_pressure_angle), math.cos(
            r.pair.working_pressure_angle)
        for _ in range(3):  # the direction depends weakly on where the centres settle
            y[Q1] = journal(-force * st)
            fb2 = force * ct + r.mass1 * GRAVITY
            y[Z1] = -fb2 / kh
            y[Q2] = y[Z1] + journal(fb2)
            y[Q3] = journal(force * st)
            fb4 = r.mass2 * GRAVITY - force * ct
            y[Z2] = -fb4 / kh
            y[Q4] = y[Z2] + journal(fb4)
            *_, st, ct, _ = mesh_state(y, p, self._ktab)
        k0 = _lookup(self._ktab, 0.0, p)
        dr = p[P_ERR] + y[Q3] - y[Q1]
        target = -p[P_D0] - force / k0
        y[PHI_2] = (-dr * st + (y[Q4] - y[Q2]) * ct - target) / rb2
        torque_in = r.load_torque * rb1 / rb2
        y[PHI_M] = torque_in / p[P_K1]
        y[PHI_L] = y[PHI_2] + r.load_torque / p[P_K2]
        w = r.speed
        y[N_DOF + PHI_M] = y[N_DOF + PHI_1] = w
        y[N_DOF + PHI_2] = y[N_DOF + PHI_L] = -w * rb1 / rb2
        if p[P_KI] > 0:
            y[INTEGRAL] = torque_in / p[P_KI]
        return y

    @property
    def speed_reference(self) -> float:
        """Speed the speed controller holds gear 1's motor at now, rad/s."""
        return float(self.p[P_WREF])

    @property
    def load_torque(self) -> float:
        """Torque of the load machine now, N·m."""
        return float(self.p[P_TL])

    def set_speed_reference(self, speed: float, rate: float = 0.0) -> None:
        """Hold the motor at ``speed`` (rad/s) from the next step on, the reference then moving
        at ``rate`` (rad/s²) until set again; only ``kind = "speed_control"`` follows it."""
        self.p[P_WREF], self.p[P_DWREF] = speed, rate

    def set_load_torque(self, torque: float, rate: float = 0.0) -> None:
        """Load the output with ``torque`` (N·m) from the next step on, then moving at
        ``rate`` (N·m/s) until set again."""
        self.p[P_TL], self.p[P_DTL] = torque, rate

    def advance(self, n_steps: int, dt: float, mesh_every: int = 10,
                phase: int = 0) -> tuple[np.ndarray, np.ndarray, int]:
        """Integrate ``n_steps`` steps of ``dt`` s.

        Returns
        -------
        steps : ndarray, shape (len(STEP_ROWS), n_steps)
            At every step: vertical acceleration of the housings of gear 1 and gear 2 (m/s²),
            torque in the output shaft (N·m), gear 1's angle (rad, whole turns unwound
            between calls) and the mesh force (N).
        mesh : ndarray, shape (rows, len(MESH_COLUMNS))
            Mesh force N, transmission error δ m, deflection δ̃ m, stiffness N/m, contact
            (pairs touching, negative on the back flank), gear-1 speed rad/s and journals
            free (of the four journal coordinates, those inside their bearing clearance),
            every ``mesh_every`` steps starting ``phase`` steps in.
        phase : int
            Steps to the next mesh row, for the following call.
        """
        steps = np.empty((len(STEP_ROWS), n_steps))
        mesh = np.empty((n_steps // mesh_every + 1, len(MESH_COLUMNS)))
        rows, phase = integrate(self.y, self.a, self.vin, self.touching, self.p, self._ktab,
                                self._ctab, dt, n_steps, mesh_every, phase, steps, mesh)
        self.t += n_steps * dt
        self._unwind()
        return steps, mesh[:rows], phase

    def _unwind(self) -> None:
        # Subtract whole roll periods from the angles so they stay small in long runs; the
        # mesh, shafts and stiffness table see exactly the same relative positions.
        pair = self.rig.pair
        turns = math.floor(self.y[PHI_1] / (2 * math.pi * pair.mesh_cycles / pair.z1))
        if turns:
            d1 = turns * 2 * math.pi * pair.mesh_cycles / pair.z1
            d2 = turns * 2 * math.pi * pair.mesh_cycles / pair.z2
            self.y[[PHI_M, PHI_1]] -= d1
            self.y[[PHI_2, PHI_L]] += d2

    def energy(self) -> float:
        """Mechanical energy of the state: kinetic, elastic and gravitational, J."""
        y, p, r = self.y, self.p, self.rig
        v = y[N_DOF:2 * N_DOF]
        inertia = np.array([p[P_JM], p[P_J1], p[P_J2], p[P_JL], p[P_M1], p[P_M1], p[P_M2],
                            p[P_M2], p[P_MH], p[P_MH]])
        e = 0.5 * float(inertia @ v**2)
        e += 0.5 * p[P_K1] * (y[PHI_M] - y[PHI_1]) ** 2 + 0.5 * p[P_K2] * (y[PHI_2]
                                                                            - y[PHI_L]) ** 2
        _, _, dtil, k, *_ = mesh_state(y, p, self._ktab)
        e += 0.5 * k * dtil**2
        for x in (y[Q1], y[Q2] - y[Z1], y[Q3], y[Q4] - y[Z2]):
            pen = max(abs(x) - p[P_DB], 0.0)
            e += p[P_KB] * pen**2.5 / 2.5
        e += 0.5 * p[P_KH] * (y[Z1] ** 2 + y[Z2] ** 2)
        e += GRAVITY * (r.mass1 * y[Q2] + r.mass2 * y[Q4])
        return e
