"""Acoustic emission of the tooth contact: the elastic waves the R15a sensor hears.

The model's AE channel is not the housing's vibration alone. Two sources at the contact add
surface acceleration at the sensor, both high-passed at ``f_lo`` (below it the lumped model's
own modes carry the motion, and AE is by convention the part above the audible range):

Sliding
    Dry flanks slide past each other at (ω1 + ω2) |s − s_pitch| (zero at the pitch point);
    asperity contacts radiate a small fraction ``radiated_fraction`` η of the friction power
    P = μ |F| (ω1 + ω2) × slide (`offline_model.stiffness.MeshStiffness.slide`: the distance
    from the pitch point weighted by each pair's share of the load) as broadband elastic
    waves, which fill the housing (mass M, structural loss factor η_s) as a diffuse field.
    Its mean-square velocity in the octave around the sensor's resonance balances that power,
    v² = η P / (2π f_r η_s M); a white acceleration density S_a over the octave gives that
    velocity with S_a = 2√2 π η P / (η_s M), in (m/s²)²/Hz, whatever f_r. It is drawn as
    Gaussian noise, seeded, whose variance follows P step by step.
Force changes
    A tooth pair entering or leaving mesh changes the contact force within microseconds;
    a point force on an elastic body radiates in proportion to its change. A share
    ``wave_transmission`` T of the force, past the shaft, bearing and housing joints, moves
    the gear body's mass m: a = T F / m, high-passed like the sliding part.

A removed tip hands its load early to the next pair, itself near the start of its path and
sliding about as fast, so the friction power hardly changes; what changes is the sudden load
transfer, once per revolution.

The emission is added to the housing's acceleration at the AE sensor's input only: an
accelerometer's channel is anti-aliased far below ``f_lo``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from .sensors import SosStream
from .stiffness import MeshStiffness


@dataclass(frozen=True)
class EmissionSource:
    """The contact's acoustic emission as the rig file describes it.

    Attributes
    ----------
    friction : float
        Coefficient of friction of the dry flanks μ.
    radiated_fraction : float
        Share of the friction power radiated as elastic waves η.
    loss_factor : float
        Structural loss factor of the housing around the sensor's resonance η_s.
    housing_mass : float
        Mass the diffuse field fills, kg.
    wave_transmission : float
        Share T of a contact-force change that reaches the sensor's housing.
    gear_mass : float
        Mass the force change moves, kg.
    f_lo : float
        High-pass corner of the emission (second order), Hz.
    """

    friction: float = 0.3
    radiated_fraction: float = 1e-6
    loss_factor: float = 0.01
    housing_mass: float = 2.0
    wave_transmission: float = 0.1
    gear_mass: float = 0.85
    f_lo: float = 20_000.0

    @property
    def density_per_watt(self) -> float:
        """White acceleration density of the sliding emission per watt of friction power,
        (m/s²)²/Hz/W."""
        return (2.0 * math.sqrt(2.0) * math.pi * self.radiated_fraction
                / (self.loss_factor * self.housing_mass))


class EmissionStream:
    """The emission at the integrator's rate, chunk by chunk, with its state carried.

    Parameters
    ----------
    source : EmissionSource
    stiffness : MeshStiffness
        The mesh the force acts through (its `slide` table); `set_stiffness` swaps it.
    fs : float
        Rate of the inputs and output (the integrator's), Hz.
    rng : numpy.random.Generator
    """

    def __init__(self, source: EmissionSource, stiffness: MeshStiffness, fs: float,
                 rng: np.random.Generator):
        self.source, self.fs, self.rng = source, fs, rng
        self.set_stiffness(stiffness)
        pair = stiffness.pair
        self._sliding = 1.0 + pair.z1 / pair.z2  # (ω1 + ω2) / ω1
        self._unwound = 2.0 * math.pi * pair.mesh_cycles / pair.z1  # see GearModel._unwind
        self._filter = SosStream(signal.butter(4, source.f_lo, "highpass", fs=fs,
                                               output="sos"))
        self._prev = None  # last angle of the previous chunk

    def set_stiffness(self, stiffness: MeshStiffness) -> None:
        """The mesh changed (a defect appeared): slide along its table from now on."""
        self.stiffness = stiffness

    def friction_power(self, force: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """μ |F| (ω1 + ω2) × slide at every step, W (the speed from the angle's steps)."""
        prev = angle[0] if self._prev is None else self._prev
        prev += self._unwound * round((angle[0] - prev) / self._unwound)
        omega = np.diff(angle, prepend=prev) * self.fs
        self._prev = angle[-1]
        st = self.stiffness
        slide = np.interp(st.roll(angle) / st.step, np.arange(st.slide.size), st.slide)
        return self.source.friction * np.abs(force) * np.abs(omega) * self._sliding * slide

    def push(self, force: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Surface acceleration at the sensor for one chunk of the mesh force (N) and gear
        1's angle (rad) at every step, m/s²."""
        s = self.source
        power = self.friction_power(force, angle)
        sigma = np.sqrt(s.density_per_watt * power * self.fs / 2.0)
        x = sigma * self.rng.standard_normal(force.size)
        x += s.wave_transmission / s.gear_mass * force
        return self._filter.push(x)
