"""Simulated sensor signals of a rig: the dynamics integrated at a fixed step, seen through
the sensors, anti-aliased and resampled to any output rate, streamed in chunks.

Channels: ``"vs"`` the AS-065 accelerometer on gear 1's bearing housing (vertical, m/s²),
``"vs2"`` the same on gear 2's housing, ``"ae"`` the R15a AE sensor on gear 1's housing (V).

Each channel's high-rate housing acceleration runs through its sensor and an 8th-order
elliptic anti-alias filter (pass band to 0.45 of the output rate, 80 dB stop band), both as
stateful filters, and is then read at the output instants k/fs by linear interpolation
(exact decimation when the step divides the output period; otherwise the interpolation
error is below 1 % at the top of the band since the model runs ≥ 10× faster). Sensor noise
comes from a generator seeded per channel, so a run is the same for a given seed however it
is chunked.

Examples
--------
>>> sim = simulate(load_rig(), duration=0.05, transient=0.05)   # doctest: +SKIP
>>> sim.signals["vs"].shape, sim.fs["vs"]
((500,), 10000.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from monitor.errors import ConfigError

from .dynamics import MESH_COLUMNS, GearModel
from .rig import Rig
from .sensors import SosStream
from .stiffness import mesh_stiffness

DEFAULT_RATES = {"vs": 10_000.0, "ae": 100_000.0}
CHANNELS = ("vs", "vs2", "ae")
#: largest step: at 1 µs the 2 mm tip-removal's double-contact sliver (21 µs) takes 21 steps
MAX_STEP = 1e-6
_STEPS_PER_ZONE = 10
_CHUNK = 0.02  # s of model time per integrator call: bounds memory in long runs


@dataclass
class Simulation:
    """A finished simulation.

    Attributes
    ----------
    signals : dict
        Channel name → samples (m/s² for "vs"/"vs2", V for "ae").
    fs : dict
        Channel name → sampling rate, Hz.
    t0 : float
        Model time of every channel's first sample (the discarded transient), s.
    mesh : dict
        Point samples of the mesh at ``mesh_fs``: ``t`` (s, same origin as the signals) and
        `MESH_COLUMNS` — ``force`` N, ``te`` transmission error δ m, ``deflection`` δ̃ m,
        ``stiffness`` N/m, ``contact`` pairs touching (negative: back flank, 0: none),
        ``speed`` of gear 1 rad/s.
    mesh_fs : float
        Hz.
    """

    signals: dict
    fs: dict
    t0: float
    mesh: dict
    mesh_fs: float


class _Channel:
    """One output channel: sensor and anti-alias filters, resampling, noise."""

    def __init__(self, sensor, rate: float, fs_in: float, rng: np.random.Generator):
        aa = signal.ellip(8, 0.1, 80.0, 0.45 * rate, fs=fs_in, output="sos")
        self.filter = SosStream(np.vstack([sensor.sos(fs_in), aa]))
        self.ratio = fs_in / rate
        self.noise = sensor.noise_rms
        self.rng = rng
        self.k = 0  # next output sample
        self.prev = 0.0  # last filtered input sample of the previous chunk

    def push(self, x: np.ndarray, i0: int, emit: bool) -> np.ndarray:
        """Filter input samples ``i0 …`` and return the output samples they complete."""
        y = self.filter.push(x)
        z = np.concatenate([[self.prev], y])
        self.prev = y[-1]
        if not emit:
            return np.empty(0)
        last = i0 + x.size - 1
        k_end = math.floor(last / self.ratio + 1e-9) + 1
        pos = np.arange(self.k, k_end) * self.ratio
        self.k = k_end
        j = np.floor(pos + 1e-9).astype(np.int64)
        w = np.clip(pos - j, 0.0, None)
        at = j - i0 + 1  # index into z
        nxt = np.minimum(at + 1, z.size - 1)
        out = z[at] + w * (z[nxt] - z[at])
        if self.noise:
            out = out + self.noise * self.rng.standard_normal(out.size)
        return out


class Simulator:
    """The rig running for as long as it is asked, with its state carried between calls.

    Parameters
    ----------
    rig : Rig
    defects : sequence of defects
    rates : dict
        Channel → output rate, Hz (default ``{"vs": 10 kHz, "ae": 100 kHz}``).
    seed : int
        Seed of the sensor noise.
    dt : float
        Integration step, s (≤ 1 µs, and small against the shortest contact zone).
    transient : float
        Model time run and discarded before the first output sample, s.
    mesh_rate : float
        Rate of the point-sampled mesh record, Hz.

    Attributes
    ----------
    t : float
        Stream time of the next output sample, s (0 at the end of the transient).
    mesh : dict
        The mesh record of the last `advance` (see `Simulation.mesh`).
    """

    def __init__(self, rig: Rig, defects=(), rates: dict | None = None, seed: int = 0,
                 dt: float = 1e-6, transient: float = 0.5, mesh_rate: float = 100_000.0):
        rates = dict(DEFAULT_RATES if rates is None else rates)
        if not 0 < dt <= MAX_STEP:
            raise ConfigError(f"expected a step in (0, {MAX_STEP:g}] s, got {dt!r}", key="dt")
        fs_in = 1.0 / dt
        for name, rate in rates.items():
            if name not in CHANNELS:
                raise ConfigError(f"unknown channel; channels are {', '.join(CHANNELS)}",
                                  key=f"rates.{name}")
            if not 0 < rate <= fs_in / 10:
                raise ConfigError(f"expected a rate in (0, {fs_in / 10:g}] Hz for dt = {dt:g} "
                                  f"s, got {rate!r}", key=f"rates.{name}")
        if not 0 < mesh_rate <= fs_in:
            raise ConfigError(f"expected a mesh rate in (0, {fs_in:g}] Hz, got {mesh_rate!r}",
                              key="mesh_rate")
        if not transient >= 0:
            raise ConfigError(f"expected a transient >= 0 s, got {transient!r}", key="transient")
        self.rig, self.dt, self.rates, self.seed = rig, dt, rates, seed
        self.defects = tuple(defects)
        self.model = GearModel(rig, self.defects)
        self._check_step()
        self.mesh_every = max(1, round(fs_in / mesh_rate))
        self.mesh_fs = fs_in / self.mesh_every
        sensors = {"vs": rig.accelerometer, "vs2": rig.accelerometer, "ae": rig.ae_sensor}
        self._channels = {
            name: _Channel(sensors[name], rate, fs_in,
                           np.random.default_rng([seed, CHANNELS.index(name)]))
            for name, rate in rates.items()}
        self._step = 0  # input samples since the end of the transient
        self._phase = 0
        self.mesh: dict = {}
        self._run(round(transient / dt), emit=False)
        self._step = 0
        self._phase = 0
        self._requested = 0.0  # stream time asked for so far, s

    @property
    def t(self) -> float:
        return self._step * self.dt

    @property
    def fs(self) -> dict:
        """Channel → output rate, Hz."""
        return dict(self.rates)

    def _check_step(self) -> None:
        zone = self.model.stiffness.shortest_zone() / (self.rig.pair.rb1 * self.rig.speed)
        if self.dt > zone / _STEPS_PER_ZONE:
            raise ConfigError(f"step {self.dt:g} s would cross the shortest contact zone "
                              f"({zone * 1e6:.1f} µs) in fewer than {_STEPS_PER_ZONE} steps",
                              key="dt")

    def set_defects(self, defects) -> None:
        """Change the gear's defects from the next step on; the motion carries on."""
        self.defects = tuple(defects)
        self.model.set_stiffness(mesh_stiffness(self.rig.pair, self.defects))
        self._check_step()

    def _run(self, n_steps: int, emit: bool) -> dict:
        out = {name: [] for name in self._channels}
        mesh_rows, mesh_t = [], []
        chunk = max(1, round(_CHUNK / self.dt))
        done = 0
        while done < n_steps:
            n = min(chunk, n_steps - done)
            first_row = self._phase
            acc1, acc2, mesh, self._phase = self.model.advance(n, self.dt, self.mesh_every,
                                                               self._phase)
            i0 = self._step
            for name, ch in self._channels.items():
                x = acc2 if name == "vs2" else acc1
                out[name].append(ch.push(x, i0, emit))
            if emit:
                mesh_rows.append(mesh)
                mesh_t.append((i0 + first_row + np.arange(len(mesh)) * self.mesh_every)
                              * self.dt)
            self._step += n
            done += n
        signals = {name: np.concatenate(v) if v else np.empty(0) for name, v in out.items()}
        if emit:
            rows = np.concatenate(mesh_rows) if mesh_rows else np.empty((0, len(MESH_COLUMNS)))
            self.mesh = {"t": np.concatenate(mesh_t) if mesh_t else np.empty(0),
                         **{c: rows[:, i] for i, c in enumerate(MESH_COLUMNS)}}
        return signals

    def advance(self, seconds: float) -> dict:
        """Run ``seconds`` more of model time; return each channel's new output samples."""
        if not seconds >= 0:
            raise ConfigError(f"expected a duration >= 0 s, got {seconds!r}", key="seconds")
        # steps are counted against the total asked for, so short calls do not drift
        self._requested += seconds
        return self._run(round(self._requested / self.dt) - self._step, emit=True)


def simulate(rig: Rig, defects=(), duration: float = 2.0, rates: dict | None = None,
             seed: int = 0, dt: float = 1e-6, transient: float = 0.5,
             mesh_rate: float = 100_000.0) -> Simulation:
    """Simulate ``duration`` s of the rig after a discarded ``transient``.

    Returns
    -------
    Simulation
    """
    sim = Simulator(rig, defects, rates, seed, dt, transient, mesh_rate)
    signals = sim.advance(duration)
    return Simulation(signals, sim.fs, round(transient / dt) * dt, sim.mesh, sim.mesh_fs)
