"""Involute spur-gear pair geometry: radii, line of action, contact ratio and tooth positions.

All lengths are in metres and angles in radians. Gear 1 drives. Positions on the line of
action are measured from T1, the point where the line of action touches gear 1's base circle;
the contact runs from ``s_start`` (gear 2's tip circle) to ``s_end`` (gear 1's tip circle).

Examples
--------
>>> g = GearPair(30, 30, 2.5e-3, 10e-3)
>>> round(g.rb1 * 1e3, 3), round(g.contact_ratio, 3)
(35.238, 1.654)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


def involute(alpha: float) -> float:
    """inv α = tan α − α."""
    return math.tan(alpha) - alpha


def _inverse_involute(value: float) -> float:
    alpha = (3.0 * value) ** (1.0 / 3.0)  # series start, then Newton
    for _ in range(50):
        step = (involute(alpha) - value) / math.tan(alpha) ** 2
        alpha -= step
        if abs(step) < 1e-15:
            break
    return alpha


@dataclass(frozen=True)
class GearPair:
    """A pair of external involute spur gears in mesh.

    Parameters
    ----------
    z1, z2 : int
        Teeth of the driving gear (1) and the driven gear (2).
    module : float
        Module, m.
    face_width : float
        Face width b, m.
    pressure_angle : float
        Standard pressure angle α, rad.
    addendum : float
        Addendum coefficient h_a* (tip radius r + m (h_a* + x)).
    x1, x2 : float
        Profile-shift coefficients; the pair runs at the zero-backlash working centre distance.
    """

    z1: int
    z2: int
    module: float
    face_width: float
    pressure_angle: float = math.radians(20.0)
    addendum: float = 1.0
    x1: float = 0.0
    x2: float = 0.0

    @property
    def teeth(self) -> tuple[int, int]:
        return (self.z1, self.z2)

    @property
    def r1(self) -> float:
        """Reference (pitch) radius of gear 1, m."""
        return self.module * self.z1 / 2.0

    @property
    def r2(self) -> float:
        return self.module * self.z2 / 2.0

    @property
    def rb1(self) -> float:
        """Base radius of gear 1, m."""
        return self.r1 * math.cos(self.pressure_angle)

    @property
    def rb2(self) -> float:
        return self.r2 * math.cos(self.pressure_angle)

    @property
    def ra1(self) -> float:
        """Tip radius of gear 1, m."""
        return self.r1 + self.module * (self.addendum + self.x1)

    @property
    def ra2(self) -> float:
        return self.r2 + self.module * (self.addendum + self.x2)

    @cached_property
    def working_pressure_angle(self) -> float:
        """α_w from inv α_w = inv α + 2 tan α (x1 + x2)/(z1 + z2), rad."""
        a = self.pressure_angle
        inv = involute(a) + 2.0 * math.tan(a) * (self.x1 + self.x2) / (self.z1 + self.z2)
        return a if inv == involute(a) else _inverse_involute(inv)

    @property
    def centre_distance(self) -> float:
        """Working centre distance a_w = (r_b1 + r_b2)/cos α_w, m."""
        return (self.rb1 + self.rb2) / math.cos(self.working_pressure_angle)

    @property
    def rw1(self) -> float:
        """Working pitch radius of gear 1, m."""
        return self.rb1 / math.cos(self.working_pressure_angle)

    @property
    def rw2(self) -> float:
        return self.rb2 / math.cos(self.working_pressure_angle)

    @property
    def base_pitch(self) -> float:
        """p_b = π m cos α, m."""
        return math.pi * self.module * math.cos(self.pressure_angle)

    @property
    def line_of_action(self) -> float:
        """Length T1T2 between the base-circle tangent points, m."""
        return self.centre_distance * math.sin(self.working_pressure_angle)

    def s_end_for_tip(self, ra1: float) -> float:
        """Where gear 1's tooth of tip radius ``ra1`` leaves contact (from T1), m."""
        return math.sqrt(max(ra1**2 - self.rb1**2, 0.0))

    def s_start_for_tip(self, ra2: float) -> float:
        """Where gear 2's tooth of tip radius ``ra2`` enters contact (from T1), m."""
        return self.line_of_action - math.sqrt(max(ra2**2 - self.rb2**2, 0.0))

    @property
    def pitch_point(self) -> float:
        """The pitch point on the line of action (where the flanks roll without sliding), m
        from T1."""
        return self.rb1 * math.tan(self.working_pressure_angle)

    @property
    def s_start(self) -> float:
        """Start of contact on the line of action, m from T1."""
        return self.s_start_for_tip(self.ra2)

    @property
    def s_end(self) -> float:
        """End of contact, m from T1."""
        return self.s_end_for_tip(self.ra1)

    @property
    def path_of_contact(self) -> float:
        """Length of the path of contact, m."""
        return self.s_end - self.s_start

    @property
    def contact_ratio(self) -> float:
        """ε = path of contact / base pitch."""
        return self.path_of_contact / self.base_pitch

    @property
    def double_contact_fraction(self) -> float:
        """Share of each mesh period with two pairs in contact (for 1 < ε < 2)."""
        return min(max(self.contact_ratio - 1.0, 0.0), 1.0)

    @property
    def zones(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """(double, single, double) contact zones of one tooth's path, m from T1.

        Valid for 1 ≤ ε ≤ 2: a tooth shares the load at the start until its predecessor
        leaves, carries it alone, then shares it again once the next tooth enters.
        """
        s0, s1, pb = self.s_start, self.s_end, self.base_pitch
        return (s0, s1 - pb), (s1 - pb, s0 + pb), (s0 + pb, s1)

    def radius1(self, s):
        """Radius on gear 1 of the contact point at ``s`` (m from T1), m."""
        return np.sqrt(self.rb1**2 + np.square(s))

    def radius2(self, s):
        """Radius on gear 2 of the contact point at ``s``, m."""
        return np.sqrt(self.rb2**2 + np.square(self.line_of_action - np.asarray(s)))

    def base_tooth_thickness(self, gear: int) -> float:
        """Chordal-free tooth thickness on the base circle of ``gear`` (1 or 2), m.

        s_b = r_b (s/r + 2 inv α) with the reference thickness s = m (π/2 + 2 x tan α).
        """
        z, x, rb = (self.z1, self.x1, self.rb1) if gear == 1 else (self.z2, self.x2, self.rb2)
        a = self.pressure_angle
        s = self.module * (math.pi / 2.0 + 2.0 * x * math.tan(a))
        return rb * (s / (self.module * z / 2.0) + 2.0 * involute(a))

    @property
    def mesh_cycles(self) -> int:
        """Mesh cycles before the same tooth pair meets again: lcm(z1, z2)."""
        return math.lcm(self.z1, self.z2)

    @property
    def roll_period(self) -> float:
        """Roll distance r_b1 φ1 after which the tooth pairing repeats, m."""
        return self.mesh_cycles * self.base_pitch

    def pair_teeth(self, n: int) -> tuple[int, int]:
        """Teeth (gear 1, gear 2) of the n-th tooth pair to enter mesh."""
        return n % self.z1, n % self.z2

    def contact_positions(self, phi1) -> np.ndarray:
        """Position on the line of action of every tooth pair at gear-1 angle ``phi1``.

        Tooth pair n (gear-1 tooth n mod z1 with gear-2 tooth n mod z2) enters contact at
        r_b1 φ1 = n p_b, so its contact point is s = s_start + (r_b1 φ1 − n p_b) modulo the
        roll period. A pair is in contact while s_start ≤ s ≤ s_end (for healthy teeth).

        Parameters
        ----------
        phi1 : float or array
            Rotation of gear 1, rad.

        Returns
        -------
        ndarray, shape (..., mesh_cycles)
            s of each pair, m from T1.
        """
        roll = self.rb1 * np.asarray(phi1, dtype=float)[..., None]
        n = np.arange(self.mesh_cycles) * self.base_pitch
        return self.s_start + np.mod(roll - n, self.roll_period)

    def mesh_frequency(self, rpm1: float) -> float:
        """Mesh frequency at gear-1 speed ``rpm1``, Hz."""
        return self.z1 * rpm1 / 60.0
