"""Time-varying mesh stiffness by Kuang & Yang (paper eqs. 9–16), every tooth pair on its own.

Eq. 12 is printed with two wrong signs; the corrected A2 = 2.637 − 1.222 z + 0.02217 z² −
0.0001179 z³ gives the expected fall of stiffness from root to tip. A tooth pair's stiffness
is its two teeth in series (eq. 15); pairs in contact at the same time add (eq. 16).

The whole roll period (lcm(z1, z2) mesh cycles: one revolution for equal gears) is tabulated
on a fine grid of gear-1 roll distance r_b1 φ1, so a defect on one tooth appears once per
revolution and the dynamics only interpolate a table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.errors import ConfigError

from .geometry import GearPair

#: Largest table: 32 MB of float64 stiffness.
MAX_POINTS = 4_000_000


def ky_coefficients(z: float) -> tuple[float, float, float, float]:
    """Kuang & Yang's A0 … A3 for a gear of ``z`` teeth (eqs. 10–13, corrected A2)."""
    a0 = 3.867 + 1.612 * z - 0.02916 * z**2 + 0.0001553 * z**3
    a1 = 17.060 + 0.7289 * z - 0.01728 * z**2 + 0.0000999 * z**3
    a2 = 2.637 - 1.222 * z + 0.02217 * z**2 - 0.0001179 * z**3
    a3 = -6.330 - 1.033 * z + 0.02068 * z**2 - 0.0001130 * z**3
    return a0, a1, a2, a3


def ky_K(r, z: int, module: float, rw: float, x: float = 0.0):
    """Kuang & Yang's tooth stiffness K (eq. 9), N/(mm·µm), loaded at radius ``r`` (m)."""
    a0, a1, a2, a3 = ky_coefficients(z)
    return (a0 + a1 * x) + (a2 + a3 * x) * (np.asarray(r) - rw) / ((1.0 + x) * module)


def tooth_stiffness(r, z: int, module: float, face_width: float, rw: float, x: float = 0.0):
    """One tooth's stiffness k = K b 10⁹ (eq. 14), N/m, with b in m."""
    return ky_K(r, z, module, rw, x) * face_width * 1e9


def _series(k1, k2):
    total = k1 + k2
    return np.divide(k1 * k2, total, out=np.zeros_like(total), where=total > 0)


@dataclass(frozen=True)
class PairContact:
    """Where tooth pair n touches: ``s_lo``–``s_hi`` on the line of action, m from T1."""

    n: int
    teeth: tuple[int, int]
    s_lo: float
    s_hi: float


def pair_contacts(pair: GearPair, defects=()) -> list[PairContact]:
    """Contact span of every tooth pair of the roll period, shortened by tip removals."""
    out = []
    for n in range(pair.mesh_cycles):
        t1, t2 = pair.pair_teeth(n)
        loss1 = sum(d.tip_loss(pair) for d in defects if d.gear == 1 and d.tooth == t1)
        loss2 = sum(d.tip_loss(pair) for d in defects if d.gear == 2 and d.tooth == t2)
        s_lo = max(pair.s_start_for_tip(pair.ra2 - loss2), pair.s_start)
        s_hi = min(pair.s_end_for_tip(pair.ra1 - loss1), pair.s_end)
        out.append(PairContact(n, (t1, t2), s_lo, s_hi))
    return out


def pair_stiffness(pair: GearPair, contact: PairContact, s, defects=()) -> np.ndarray:
    """Stiffness of one tooth pair at line-of-action positions ``s`` (m), N/m; 0 off contact."""
    s = np.asarray(s, dtype=float)
    r1, r2 = pair.radius1(s), pair.radius2(s)
    k1 = tooth_stiffness(r1, pair.z1, pair.module, pair.face_width, pair.rw1, pair.x1)
    k2 = tooth_stiffness(r2, pair.z2, pair.module, pair.face_width, pair.rw2, pair.x2)
    t1, t2 = contact.teeth
    for d in defects:
        if d.gear == 1 and d.tooth == t1:
            k1 = k1 * d.stiffness_factor(pair, r1)
        elif d.gear == 2 and d.tooth == t2:
            k2 = k2 * d.stiffness_factor(pair, r2)
    k = _series(k1, k2)
    return np.where((s >= contact.s_lo) & (s <= contact.s_hi), k, 0.0)


def _check_teeth(pair: GearPair, defects) -> None:
    for d in defects:
        z = pair.z1 if d.gear == 1 else pair.z2
        if d.tooth >= z:
            raise ConfigError(f"gear {d.gear} has {z} teeth (0 … {z - 1}), got tooth "
                              f"{d.tooth}", key="tooth")


@dataclass(frozen=True, eq=False)
class MeshStiffness:
    """Mesh stiffness over one roll period, tabulated against gear-1 roll distance.

    Attributes
    ----------
    pair : GearPair
    defects : tuple
    step : float
        Grid spacing of roll distance r_b1 φ1, m.
    k : ndarray
        Mesh stiffness at roll ``i * step`` (last entry repeats the first), N/m.
    contacts : ndarray of int8
        Tooth pairs in contact at each grid point.
    slide : ndarray
        Distance of the contacts from the pitch point, weighted by each pair's share of the
        load (its share of the stiffness), m (0 where no pair touches): the sliding speed of
        the flanks is (ω1 + ω2) × slide.
    """

    pair: GearPair
    defects: tuple
    step: float
    k: np.ndarray
    contacts: np.ndarray
    slide: np.ndarray

    @property
    def period(self) -> float:
        """Roll period, m."""
        return self.pair.roll_period

    def roll(self, phi1):
        """Roll distance within the period for gear-1 angle ``phi1`` (rad), m."""
        return np.mod(self.pair.rb1 * np.asarray(phi1, dtype=float), self.period)

    def at(self, phi1) -> np.ndarray:
        """Mesh stiffness at gear-1 angle ``phi1`` (rad), N/m (linear interpolation)."""
        x = self.roll(phi1) / self.step
        return np.interp(x, np.arange(self.k.size), self.k)

    @property
    def angles(self) -> np.ndarray:
        """Gear-1 angle of each grid point, rad."""
        return np.arange(self.k.size) * self.step / self.pair.rb1

    def shortest_zone(self) -> float:
        """Roll length of the shortest stretch with a constant number of pairs in contact, m.

        A time step must be a small fraction of it divided by the roll speed r_b1 ω1.
        """
        change = np.flatnonzero(np.diff(self.contacts[:-1]) != 0)
        if change.size < 2:
            return self.period
        runs = np.diff(np.concatenate([change, [change[0] + self.k.size - 1]]))
        return float(runs.min() * self.step)

    def stats(self) -> dict[str, float]:
        """Min, max and mean of the mesh stiffness over the period, N/m."""
        k = self.k[:-1]
        return {"min": float(k.min()), "max": float(k.max()), "mean": float(k.mean())}


def mesh_stiffness(pair: GearPair, defects=(), step: float = 1e-6) -> MeshStiffness:
    """Tabulate the mesh stiffness of ``pair`` with ``defects`` over a roll period.

    Parameters
    ----------
    pair : GearPair
    defects : sequence of defects
    step : float
        Roll-distance grid spacing, m. 1 µm is 0.2 µs of roll at the paper's speed, far finer
        than any contact zone (the shortest, 2 mm tip removal, is 117 µm). Pairs whose tooth
        pairing repeats only after many revolutions get a coarser grid of `MAX_POINTS`.
    """
    defects = tuple(defects)
    _check_teeth(pair, defects)
    period = pair.roll_period
    n_grid = min(int(math.ceil(period / step)), MAX_POINTS)
    step = period / n_grid
    k = np.zeros(n_grid + 1)
    moment = np.zeros(n_grid + 1)  # Σ k_i |s_i − s_pitch|
    count = np.zeros(n_grid + 1, dtype=np.int8)
    for c in pair_contacts(pair, defects):
        # pair n is at s = s_start + roll − n p_b (mod period); visit only its span
        lo = c.n * pair.base_pitch + (c.s_lo - pair.s_start)
        hi = c.n * pair.base_pitch + (c.s_hi - pair.s_start)
        if hi < lo:
            continue
        idx = np.arange(int(math.floor(lo / step)), int(math.ceil(hi / step)) + 1)
        s = pair.s_start + idx * step - c.n * pair.base_pitch
        kp = pair_stiffness(pair, c, s, defects)
        wrapped = np.mod(idx, n_grid)
        np.add.at(k, wrapped, kp)
        np.add.at(moment, wrapped, kp * np.abs(s - pair.pitch_point))
        np.add.at(count, wrapped, (kp > 0).astype(np.int8))
    k[-1], count[-1], moment[-1] = k[0], count[0], moment[0]
    slide = np.divide(moment, k, out=np.zeros_like(k), where=k > 0)
    return MeshStiffness(pair, defects, step, k, count, slide)
