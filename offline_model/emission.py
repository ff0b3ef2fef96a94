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
from numba import njit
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


@njit(cache=True, error_model="numpy")
def _source(force, angle, prev, fs, table, per_rad, mu, factor, density, wave, noise, power,
            out):
    """Friction power (W, into ``power``) and unfiltered emission (m/s², into ``out``) of every
    step; ``prev`` is the angle before the first, ``per_rad`` the table's points per radian of
    gear 1."""
    n_tab = table.size - 1
    for i in range(force.size):
        omega = abs(angle[i] - (prev if i == 0 else angle[i - 1])) * fs
        u = angle[i] * per_rad
        j = int(math.floor(u))
        w = u - math.floor(u)
        while j >= n_tab:  # angles are unwound every chunk: a turn or two at most
            j -= n_tab
        while j < 0:
            j += n_tab
        slide = table[j] + w * (table[j + 1] - table[j])
        power[i] = mu * abs(force[i]) * omega * factor * slide
        out[i] = math.sqrt(density * power[i] * fs / 2.0) * noise[i] + wave * force[i]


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
        self._table = np.ascontiguousarray(stiffness.slide, dtype=float)
        self._per_rad = stiffness.pair.rb1 / stiffness.step

    def _prev_angle(self, angle: np.ndarray) -> float:
        """The last angle of the previous chunk, on this chunk's turn."""
        prev = angle[0] if self._prev is None else self._prev
        prev += self._unwound * round((angle[0] - prev) / self._unwound)
        self._prev = float(angle[-1])
        return prev

    def _run(self, force: np.ndarray, angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(friction power W, unfiltered emission m/s²) of one chunk."""
        s = self.source
        power, out = np.empty(force.size), np.empty(force.size)
        _source(np.ascontiguousarray(force, dtype=float),
                np.ascontiguousarray(angle, dtype=float), self._prev_angle(angle), self.fs,
                self._table, self._per_rad, s.friction, self._sliding, s.density_per_watt,
                s.wave_transmission / s.gear_mass, self.rng.standard_normal(force.size),
                power, out)
        return power, out

    def friction_power(self, force: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """μ |F| (ω1 + ω2) × slide at every step of a chunk, W (the speed from the angle's
        steps); the chunk is consumed as `push` would."""
        return self._run(force, angle)[0]

    def push(self, force: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Surface acceleration at the sensor for one chunk of the mesh force (N) and gear
        1's angle (rad) at every step, m/s²."""
        return self._filter.push(self._run(force, angle)[1])
