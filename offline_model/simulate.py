"""Simulated sensor signals of a rig: the dynamics integrated at a fixed step, seen through
the sensors, anti-aliased and resampled to any output rate, streamed in chunks.

Channels: ``"vs"`` the AS-065 accelerometer on gear 1's bearing housing (vertical, m/s²),
``"vs2"`` the same on gear 2's housing, ``"ae"`` the R15a AE sensor on gear 1's housing (V):
the housing's vibration plus the contact's acoustic emission (`offline_model.emission`),
``"tacho"`` a TTL pulse train of gear 1 (0/5 V, `pulses_per_rev` per turn) and ``"torque"``
the output shaft's torque as a torque flange measures it (N·m).

Each analogue channel's high-rate input runs through its sensor and an 8th-order elliptic
anti-alias filter (pass band to 0.45 of the output rate, 80 dB stop band), both as stateful
filters, and is then read at the output instants k/fs by linear interpolation (exact
decimation when the step divides the output period; otherwise the interpolation error is
below 1 % at the top of the band since the model runs ≥ 10× faster). A rate the step divides
exactly may come as close as a fifth of the model's rate (200 kHz at 1 µs: an AE channel that
resolves the R15a's 75 kHz resonance). Sensor noise comes from
a generator seeded per channel, so a run is the same for a given seed however it is chunked.
The tacho reads gear 1's angle at the output instants: high over the first half of every
pulse period, as an encoder disc or a reflective mark with a 50 % duty cycle gives.

The operating point may change while the rig runs (`Simulator.set_operation`): the speed
controller's reference and the load torque move linearly to new values, inside the
integrator, so a ramp is smooth and the motion carries on.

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

from .dynamics import MESH_COLUMNS, STEP_ROWS, GearModel
from .emission import EmissionStream
from .rig import Rig
from .sensors import SosStream
from .stiffness import MeshStiffness, mesh_stiffness

DEFAULT_RATES = {"vs": 10_000.0, "ae": 100_000.0}
CHANNELS = ("vs", "vs2", "ae", "tacho", "torque")


def sensor_of(name: str) -> str:
    """The channel of `CHANNELS` an output reads: ``"ae@200k"`` is a second output of the AE
    sensor (at another rate), ``"ae"`` the first."""
    return name.split("@", 1)[0]
#: the row of the integrator's per-step record each channel reads
_ROW = {"vs": "acc1", "vs2": "acc2", "ae": "acc1", "tacho": "angle", "torque": "torque"}
#: largest step: at 1 µs the 2 mm tip-removal's double-contact sliver (21 µs) takes 21 steps
MAX_STEP = 1e-6
#: the model runs at least this many times faster than an interpolated output, and at least
#: `MIN_DECIMATION` times faster than an output it decimates exactly
MIN_RATIO, MIN_DECIMATION = 10, 5
STEPS_PER_ZONE = 10
_CHUNK = 0.02  # s of model time per integrator call: bounds memory in long runs
TTL_HIGH = 5.0  # V


def check_step(rig: Rig, stiffness: MeshStiffness, dt: float, speed_rpm: float) -> None:
    """Refuse a step ``dt`` (s) that crosses the shortest contact zone of ``stiffness`` in
    fewer than `STEPS_PER_ZONE` steps when gear 1 turns at ``speed_rpm``.

    Raises
    ------
    ConfigError
        On key ``dt``.
    """
    zone = stiffness.shortest_zone() / (rig.pair.rb1 * speed_rpm * math.pi / 30.0)
    if dt > zone / STEPS_PER_ZONE:
        raise ConfigError(f"step {dt:g} s would cross the shortest contact zone "
                          f"({zone * 1e6:.1f} µs at {speed_rpm:g} rpm) in fewer than "
                          f"{STEPS_PER_ZONE} steps", key="dt")


@dataclass
class Simulation:
    """A finished simulation.

    Attributes
    ----------
    signals : dict
        Channel name → samples (m/s² for "vs"/"vs2", V for "ae" and "tacho", N·m for
        "torque").
    fs : dict
        Channel name → sampling rate, Hz.
    t0 : float
        Model time of every channel's first sample (the discarded transient), s.
    mesh : dict
        Point samples of the mesh at ``mesh_fs``: ``t`` (s, same origin as the signals) and
        `MESH_COLUMNS` — ``force`` N, ``te`` transmission error δ m, ``deflection`` δ̃ m,
        ``stiffness`` N/m, ``contact`` pairs touching (negative: back flank, 0: none),
        ``speed`` of gear 1 rad/s, ``journals`` free (of the four journal coordinates, those
        inside their bearing clearance).
    mesh_fs : float
        Hz.
    """

    signals: dict
    fs: dict
    t0: float
    mesh: dict
    mesh_fs: float


def _dc_gain(sos: np.ndarray) -> float:
    """Gain at 0 Hz of second-order sections."""
    return float(np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)))


class _Sampler:
    """Reads a high-rate input at the output instants k/fs (linear interpolation)."""

    def __init__(self, rate: float, fs_in: float):
        self.ratio = fs_in / rate
        self.k = 0  # next output sample
        self.prev = 0.0  # last input sample of the previous chunk

    def sample(self, y: np.ndarray, i0: int, emit: bool) -> np.ndarray:
        """The output samples that input samples ``i0 …`` (``y``) complete."""
        z = np.concatenate([[self.prev], y])
        self.prev = y[-1]
        if not emit:
            return np.empty(0)
        last = i0 + y.size - 1
        k_end = math.floor(last / self.ratio + 1e-9) + 1
        pos = np.arange(self.k, k_end) * self.ratio
        self.k = k_end
        j = np.floor(pos + 1e-9).astype(np.int64)
        w = np.clip(pos - j, 0.0, None)
        at = j - i0 + 1  # index into z
        nxt = np.minimum(at + 1, z.size - 1)
        return z[at] + w * (z[nxt] - z[at])


class _Channel(_Sampler):
    """An analogue channel: sensor and anti-alias filters, resampling, noise."""

    def __init__(self, sensor, rate: float, fs_in: float, rng: np.random.Generator):
        super().__init__(rate, fs_in)
        aa = signal.ellip(8, 0.1, 80.0, 0.45 * rate, fs=fs_in, output="sos")
        sos = sensor.sos(fs_in)
        if _dc_gain(sos) > 0.5:
            # A static measurand (torque) is calibrated at DC, where the even-order elliptic
            # filter's pass-band ripple would read it 1.2 % low.
            aa[0, :3] /= _dc_gain(aa)
        self.filter = SosStream(np.vstack([sos, aa]))
        self.noise = sensor.noise_rms
        self.rng = rng

    def push(self, x: np.ndarray, i0: int, emit: bool) -> np.ndarray:
        """Filter input samples ``i0 …`` and return the output samples they complete."""
        out = self.sample(self.filter.push(x), i0, emit)
        if self.noise and out.size:
            out = out + self.noise * self.rng.standard_normal(out.size)
        return out


class _Tacho(_Sampler):
    """Gear 1's pulse train from its angle: `TTL_HIGH` over the first half of each pulse."""

    def __init__(self, rate: float, fs_in: float, pulses_per_rev: int):
        super().__init__(rate, fs_in)
        self.pulses = pulses_per_rev

    def push(self, x: np.ndarray, i0: int, emit: bool) -> np.ndarray:
        # the model unwinds whole turns between chunks: bring the last angle onto this turn
        self.prev += 2 * math.pi * round((x[0] - self.prev) / (2 * math.pi))
        angle = self.sample(x, i0, emit)
        return np.where(np.mod(angle * self.pulses / (2 * math.pi), 1.0) < 0.5, TTL_HIGH, 0.0)


class Simulator:
    """The rig running for as long as it is asked, with its state carried between calls.

    Parameters
    ----------
    rig : Rig
    defects : sequence of defects
    rates : dict
        Channel → output rate, Hz (default ``{"vs": 10 kHz, "ae": 100 kHz}``); a channel
        may be given twice, the second as ``CHANNEL@LABEL`` (`sensor_of`). The same sensor
        signal feeds both, each with its own anti-alias filter and noise.
    seed : int
        Seed of the sensor noise (a channel's noise also depends on its sensor only, so
        two outputs of one sensor share it) and of the emission.
    dt : float
        Integration step, s (≤ 1 µs, and small against the shortest contact zone).
    transient : float
        Model time run and discarded before the first output sample, s.
    mesh_rate : float
        Rate of the point-sampled mesh record, Hz.
    pulses_per_rev : int
        Pulses per turn of gear 1 on the ``"tacho"`` channel.

    Attributes
    ----------
    t : float
        Stream time of the next output sample, s (0 at the end of the transient).
    mesh : dict
        The mesh record of the last `advance` (see `Simulation.mesh`).
    """

    def __init__(self, rig: Rig, defects=(), rates: dict | None = None, seed: int = 0,
                 dt: float = 1e-6, transient: float = 0.5, mesh_rate: float = 100_000.0,
                 pulses_per_rev: int = 1):
        rates = dict(DEFAULT_RATES if rates is None else rates)
        if not 0 < dt <= MAX_STEP:
            raise ConfigError(f"expected a step in (0, {MAX_STEP:g}] s, got {dt!r}", key="dt")
        fs_in = 1.0 / dt
        for name, rate in rates.items():
            if sensor_of(name) not in CHANNELS:
                raise ConfigError(f"unknown channel; channels are {', '.join(CHANNELS)} "
                                  "(or CHANNEL@LABEL for another output of one)",
                                  key=f"rates.{name}")
            ratio = fs_in / rate if rate > 0 else 0.0
            exact = abs(ratio - round(ratio)) < 1e-9 * ratio and ratio >= MIN_DECIMATION
            if not (ratio >= MIN_RATIO or exact):
                raise ConfigError(f"expected a rate in (0, {fs_in / MIN_RATIO:g}] Hz for dt = "
                                  f"{dt:g} s, or the step rate over a whole number >= "
                                  f"{MIN_DECIMATION}; got {rate!r}", key=f"rates.{name}")
        if not 0 < mesh_rate <= fs_in:
            raise ConfigError(f"expected a mesh rate in (0, {fs_in:g}] Hz, got {mesh_rate!r}",
                              key="mesh_rate")
        if not transient >= 0:
            raise ConfigError(f"expected a transient >= 0 s, got {transient!r}", key="transient")
        if isinstance(pulses_per_rev, bool) or not (isinstance(pulses_per_rev, int)
                                                    and pulses_per_rev >= 1):
            raise ConfigError(f"expected a whole number >= 1, got {pulses_per_rev!r}",
                              key="pulses_per_rev")
        self.rig, self.dt, self.rates, self.seed = rig, dt, rates, seed
        self.defects = tuple(defects)
        self.model = GearModel(rig, self.defects)
        self._emission = EmissionStream(rig.emission, self.model.stiffness, fs_in,
                                        np.random.default_rng([seed, len(CHANNELS)]))
        # per quantity of the operating point: (steps left of its ramp, its target)
        self._ramps = {"speed": (0, self.model.speed_reference),
                       "load": (0, self.model.load_torque)}
        self._check_step()
        self.mesh_every = max(1, round(fs_in / mesh_rate))
        self.mesh_fs = fs_in / self.mesh_every
        sensors = {"vs": rig.accelerometer, "vs2": rig.accelerometer, "ae": rig.ae_sensor,
                   "torque": rig.torque_sensor}
        self._channels = {
            name: _Tacho(rate, fs_in, pulses_per_rev) if sensor_of(name) == "tacho" else
            _Channel(sensors[sensor_of(name)], rate, fs_in,
                     np.random.default_rng([seed, CHANNELS.index(sensor_of(name))]))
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

    @property
    def operation(self) -> tuple[float, float]:
        """The operating point asked for now: speed reference of gear 1 (rpm; the rig's
        speed on a Kloss motor) and load torque (N·m), on their ramp if one is running."""
        return self.model.speed_reference * 30.0 / math.pi, self.model.load_torque

    def _top_speed(self) -> float:
        """Highest speed reference until the operating point changes again, rpm."""
        left, target = self._ramps["speed"]
        w = self.model.speed_reference
        return (max(w, target) if left else w) * 30.0 / math.pi

    def _check_step(self) -> None:
        check_step(self.rig, self.model.stiffness, self.dt, self._top_speed())

    def set_defects(self, defects) -> None:
        """Change the gear's defects from the next step on; the motion carries on."""
        stiffness = mesh_stiffness(self.rig.pair, defects)
        check_step(self.rig, stiffness, self.dt, self._top_speed())
        self.defects = tuple(defects)
        self.model.set_defects(self.defects, stiffness)
        self._emission.set_stiffness(stiffness)

    def set_operation(self, speed_rpm: float | None = None, load_torque: float | None = None,
                      ramp: float = 0.0) -> None:
        """Move the operating point from the next step on, linearly over ``ramp`` s (0: at
        once): gear 1's speed reference to ``speed_rpm`` and the load machine's torque to
        ``load_torque`` (N·m). Each quantity ramps on its own: None leaves it as it is (on
        its ramp, if one runs), and a new target starts from wherever its ramp has got to.
        The motion carries on; the speed controller follows the reference.

        Raises
        ------
        ConfigError
            A speed for a rig without speed control (``motor.kind = "kloss"``: see
            `offline_model.rig.Rig.driven_at`), a value out of range, or a step too coarse
            for the shortest contact zone at the highest speed of the ramp.
        """
        r = self.rig
        if speed_rpm is not None:
            if r.motor_kind != "speed_control":
                raise ConfigError("a mains-fed induction motor (motor.kind = 'kloss') cannot "
                                  "change speed; run the rig on its speed-controlled drive",
                                  key="speed_rpm")
            if not (math.isfinite(speed_rpm) and speed_rpm > 0):
                raise ConfigError(f"expected a speed > 0 rpm, got {speed_rpm!r}",
                                  key="speed_rpm")
            top = max(self.model.speed_reference * 30.0 / math.pi, speed_rpm)
            check_step(r, self.model.stiffness, self.dt, top)
        if load_torque is not None and not (math.isfinite(load_torque)
                                            and 0 <= load_torque < r.breakdown_torque):
            raise ConfigError(f"expected a load torque in [0, {r.breakdown_torque:g}) N·m "
                              f"(the motor's breakdown torque), got {load_torque!r}",
                              key="load_torque")
        if not (math.isfinite(ramp) and ramp >= 0):
            raise ConfigError(f"expected a ramp >= 0 s, got {ramp!r}", key="ramp")
        n = round(ramp / self.dt)
        if speed_rpm is not None:
            self._ramp_to("speed", speed_rpm * math.pi / 30.0, n)
        if load_torque is not None:
            self._ramp_to("load", float(load_torque), n)

    def _ramp_to(self, quantity: str, target: float, n_steps: int) -> None:
        model = self.model
        now, move = ((model.speed_reference, model.set_speed_reference) if quantity == "speed"
                     else (model.load_torque, model.set_load_torque))
        self._ramps[quantity] = (n_steps, target)
        if n_steps:
            move(now, (target - now) / (n_steps * self.dt))
        else:
            move(target)

    def _run(self, n_steps: int, emit: bool) -> dict:
        out = {name: [] for name in self._channels}
        row = {name: STEP_ROWS.index(_ROW[sensor_of(name)]) for name in self._channels}
        ae = any(sensor_of(name) == "ae" for name in self._channels)
        mesh_rows, mesh_t = [], []
        chunk = max(1, round(_CHUNK / self.dt))
        done = 0
        while done < n_steps:
            # a ramp ends on a chunk's last step, exactly at its target
            n = min(chunk, n_steps - done, *(left for left, _ in self._ramps.values() if left))
            first_row = self._phase
            steps, mesh, self._phase = self.model.advance(n, self.dt, self.mesh_every,
                                                          self._phase)
            for quantity, (left, target) in self._ramps.items():
                if left == n:  # the ramp is over: at its target, still
                    self._ramp_to(quantity, target, 0)
                elif left:
                    self._ramps[quantity] = (left - n, target)
            i0 = self._step
            if ae:  # the sensor's surface carries the housing's motion and the emission
                at_ae = steps[STEP_ROWS.index("acc1")] + self._emission.push(
                    steps[STEP_ROWS.index("force")], steps[STEP_ROWS.index("angle")])
            for name, ch in self._channels.items():
                x = at_ae if sensor_of(name) == "ae" else steps[row[name]]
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
