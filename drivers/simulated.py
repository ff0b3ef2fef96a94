"""A simulated rig (kind ``"simulated"``): the offline gear model as an acquisition source.

The nonlinear gear-dynamics model (`offline_model.simulate.Simulator`) runs in chunks with its
state carried, so a run of any length streams in bounded memory. A defect schedule switches
the model's tooth defects at given stream times (``healthy`` 0–10 s, ``tip_1mm`` from 10 s,
``tip_2mm`` from 20 s …, by the case names of `offline_model.defects.CASES`). An operation
schedule changes the operating point: from each entry's time the speed of gear 1 and the
load torque move to its targets by a linear ramp of ``ramp`` s (0: a step) and stay there::

    operation = [{at = 0, speed_rpm = 1487, load_torque_Nm = 1.26},
                 {at = 10, speed_rpm = 1100, ramp = 5},
                 {at = 20, load_torque_Nm = 1.45}]

Speed and load ramp on their own, so a load step may come in the middle of a speed ramp.
A test rig that changes speed runs a speed-controlled drive, so with an operation schedule
the rig's motor is its speed controller (the rig file's gains), whatever its ``kind``; the
run starts at the first entry's point when it is at 0 s without a ramp, else at the rig's.
Each channel then passes the digitiser: extra white noise at its input, clipping at ± its
input range and rounding to its ADC resolution, so the paper's 10-bit saturation can be
reproduced with ``adc_bits=10`` and a tight ``input_range``.

Channels: ``vs`` is the AS-065 accelerometer on gear 1's bearing housing, m/s², at 10 kHz by
default; ``vs2`` the same on gear 2's housing; ``ae`` the output of the resonant AE sensor
(R15a, ~75 kHz), V, at 100 kHz by default; ``tacho`` a TTL pulse train of gear 1, 0/5 V,
``pulses_per_rev`` pulses per turn (default 1), high for the first half of each; ``torque``
the output shaft's torque from a torque flange, N·m. The rig's sensor models add their own
noise; the ``noise`` setting here is extra noise at the digitiser input.

Examples
--------
>>> src = SimulatedSource(schedule=[(0, "healthy"), (10, "tip_1mm")], duration=20.0,
...                       channels={"vs": {"adc_bits": 10, "input_range": 20.0}})
... # doctest: +SKIP
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from monitor.errors import ConfigError
from monitor.kernels import announce_compile
from monitor.schema import Field, check
from offline_model.defects import CASES
from offline_model.rig import Rig, load_rig
from offline_model.simulate import Simulator, check_step
from offline_model.stiffness import mesh_stiffness

from .base import Block, ChannelSpec, G, Source, SourceConfigError

_NONE_OR_POSITIVE = dict(default=None, minimum=0, exclusive=True)


def _digitiser(units: str, fs: float = 10_000.0) -> dict[str, Field]:
    return {
        "fs": Field(float, default=fs, minimum=0, exclusive=True, doc="sampling rate, Hz"),
        "noise": Field(float, default=0.0, minimum=0, doc=f"white noise added, {units} RMS"),
        "input_range": Field((float, type(None)), **_NONE_OR_POSITIVE,
                             doc=f"digitiser full scale, ± {units}"),
        "adc_bits": Field((int, type(None)), default=None, minimum=1, maximum=32,
                          doc="digitiser resolution, bits"),
    }


def _vs_settings(where: str) -> dict[str, Field]:
    return {**_digitiser("m/s²"),
            "sensitivity": Field(float, default=0.1 / G, minimum=0, exclusive=True,
                                 doc=f"sensitivity of the accelerometer on {where}, V per m/s²")}


_CHANNEL = {
    "vs": _vs_settings("gear 1's bearing housing"),
    "vs2": _vs_settings("gear 2's bearing housing"),
    "ae": _digitiser("V", fs=100_000.0),
    "tacho": {**_digitiser("V"),
              "pulses_per_rev": Field(int, default=1, minimum=1,
                                      doc="pulses per turn of gear 1")},
    "torque": _digitiser("N·m"),
}
_UNITS = {"vs": "m/s^2", "vs2": "m/s^2", "ae": "V", "tacho": "V", "torque": "N.m"}
_KINDS = {"vs": "vs", "vs2": "vs", "ae": "ae", "tacho": "tacho", "torque": "load"}
_NAMES = ", ".join(map(repr, _CHANNEL))

_OPTIONS = {
    "seed": Field(int, minimum=0, doc="seed of the model and of the added noise"),
    "realtime": Field(bool, doc="pace blocks to the wall clock"),
    "duration": Field((float, type(None)), **_NONE_OR_POSITIVE, doc="stream length, s"),
    "block": Field(float, minimum=0, exclusive=True, doc="block length, s"),
    "transient": Field(float, minimum=0, doc="start-up simulated and discarded, s"),
    "dt": Field(float, minimum=0, exclusive=True, doc="integration step, s"),
}

_CHANGE = {
    "at": Field(float, minimum=0, doc="start, s of stream time"),
    "speed_rpm": Field(float, default=None, minimum=0, exclusive=True,
                       doc="speed of gear 1, rpm"),
    "load_torque_Nm": Field(float, default=None, minimum=0, doc="load torque, N·m"),
    "ramp": Field(float, default=0.0, minimum=0, doc="time to reach the targets, s"),
}


class Change(NamedTuple):
    """One entry of an operation schedule: from ``at`` s move to ``speed_rpm`` (gear 1) and
    ``load_torque`` (N·m) linearly over ``ramp`` s; None keeps a value."""

    at: float
    speed_rpm: float | None
    load_torque: float | None
    ramp: float


def _digitise(x: np.ndarray, input_range: float | None, bits: int | None) -> np.ndarray:
    """Clip to ±``input_range`` and round to a ``bits``-bit mid-tread ADC (in place)."""
    if input_range is None:
        return x
    if bits is None:
        return np.clip(x, -input_range, input_range, out=x)
    lsb = 2.0 * input_range / 2**bits
    codes = np.floor(x / lsb + 0.5)
    np.clip(codes, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1, out=codes)
    return np.multiply(codes, lsb, out=codes)


class SimulatedSource(Source):
    """Blocks from the offline gear model, with defect and operation schedules and a digitiser
    per channel.

    Parameters
    ----------
    rig : Rig, str, Path or None
        The rig: a `Rig`, a rig TOML file, or None for the shipped paper rig.
    schedule : str or sequence of (float, str)
        A case name for the whole run, or ``(start time in s, case name)`` pairs (or tables
        ``{at = 10.0, case = "tip_1mm"}``) in increasing time; before the first start the
        gear is healthy.
    operation : sequence of mappings, optional
        The operating point over time: tables ``{at, speed_rpm, load_torque_Nm, ramp}`` in
        increasing ``at`` (s), each with a speed of gear 1 (rpm), a load torque (N·m) or both,
        reached linearly over ``ramp`` s (default 0). Speed and load ramp on their own: an
        entry may change one while the other is still on its way. None runs the rig as its
        file says, at one point.
    channels : sequence of str or mapping of str to dict
        Any of ``"vs"``, ``"vs2"``, ``"ae"``, ``"tacho"``, ``"torque"``; a mapping gives each
        channel's settings: ``fs`` (Hz), ``noise`` (RMS in the channel's units),
        ``input_range`` (± in its units: clip), ``adc_bits`` (quantise; needs
        ``input_range``), for the accelerometers ``sensitivity`` (V per m/s², default AS-065;
        carried in the `ChannelSpec`, as samples are in m/s²) and for the tacho
        ``pulses_per_rev``. Default ``vs`` and ``ae`` with ideal digitisers.
    seed : int
        Seed of the sensor models' noise and of the added noise: a run is reproducible.
    realtime : bool
        Deliver each block no earlier than its end time after the first block started.
    duration : float or None
        Stream length, s; None runs until closed.
    block : float
        Block length, s; the rates must give a whole number of samples per block.
    transient : float
        Start-up simulated and discarded before stream time 0, s.
    dt : float
        Integration step of the model, s.
    """

    kind = "simulated"

    def __init__(self, rig: Rig | str | Path | None = None,
                 schedule: str | Sequence = "healthy",
                 channels: Sequence[str] | Mapping[str, Mapping] = ("vs", "ae"),
                 seed: int = 0, realtime: bool = False, duration: float | None = 10.0,
                 block: float = 0.1, transient: float = 0.5, dt: float = 1e-6,
                 operation: Sequence[Mapping] | None = None):
        super().__init__()
        where = "simulated source"
        try:
            opts = check(dict(seed=seed, realtime=realtime, duration=duration, block=block,
                              transient=transient, dt=dt), _OPTIONS)
            self._settings = self._channel_settings(channels)
            self.operation = self._operation(operation)
        except ConfigError as exc:
            raise SourceConfigError(f"option {exc.key}: {exc.message}", where=where) from None
        self.seed, self.realtime, self.duration = opts["seed"], opts["realtime"], opts["duration"]
        self.block, self.transient, self.dt = opts["block"], opts["transient"], opts["dt"]
        self.schedule = self._schedule(schedule, where)
        try:
            self.rig = rig if isinstance(rig, Rig) else load_rig(rig)
        except ConfigError as exc:
            raise SourceConfigError(f"rig: {exc}", where=where) from None
        for i, change in enumerate(self.operation):
            if change.load_torque is not None and \
                    not change.load_torque < self.rig.breakdown_torque:
                raise SourceConfigError(
                    f"option operation[{i}].load_torque_Nm: {change.load_torque:g} N·m stalls "
                    f"the motor (breakdown torque {self.rig.breakdown_torque:g} N·m)",
                    where=where)
        self._specs = tuple(
            ChannelSpec(name, _KINDS[name], s["fs"], _UNITS[name], s.get("sensitivity"),
                        s["input_range"], s["adc_bits"], s.get("pulses_per_rev"))
            for name, s in self._settings.items())
        # One tick of the base clock is a whole number of samples of every channel.
        rates = [s["fs"] for s in self._settings.values()]
        if any(r != int(r) for r in rates):
            raise SourceConfigError(f"sampling rates must be whole Hz, got {rates}", where=where)
        self._base = math.gcd(*(int(r) for r in rates))
        self._ticks_per_block = round(self.block * self._base)
        if self._ticks_per_block < 1 or abs(self._ticks_per_block - self.block * self._base) \
                > 1e-9 * self._base:
            raise SourceConfigError(f"option block: {self.block:g} s is not a whole number of "
                                    f"samples at {', '.join(f'{r:g}' for r in rates)} Hz",
                                    where=where)
        self._sim: Simulator | None = None

    @staticmethod
    def _channel_settings(channels) -> dict[str, dict]:
        if isinstance(channels, str):
            channels = (channels,)
        if not isinstance(channels, Mapping):
            channels = dict.fromkeys(channels, {})
        if not channels:
            raise ConfigError(f"no channel configured; expected {_NAMES}", key="channels")
        out = {}
        for name, settings in channels.items():
            if name not in _CHANNEL:
                raise ConfigError(f"unknown channel {name!r}; expected {_NAMES}",
                                  key="channels")
            out[name] = check(dict(settings), _CHANNEL[name], prefix=f"channels.{name}")
            if out[name]["adc_bits"] is not None and out[name]["input_range"] is None:
                raise ConfigError("adc_bits needs input_range (the ADC's full scale)",
                                  key=f"channels.{name}.adc_bits")
        return out

    @staticmethod
    def _operation(entries) -> tuple[Change, ...]:
        if entries is None:
            return ()
        if isinstance(entries, (str, Mapping)) or not isinstance(entries, Sequence):
            raise ConfigError(f"expected a list of {{at, speed_rpm, load_torque_Nm, ramp}} "
                              f"tables, got {entries!r}", key="operation")
        out: list[Change] = []
        for i, entry in enumerate(entries):
            key = f"operation[{i}]"
            e = check(dict(entry) if isinstance(entry, Mapping) else entry, _CHANGE,
                      prefix=key)
            for k in ("at", "ramp", "speed_rpm", "load_torque_Nm"):
                if e[k] is not None and not math.isfinite(e[k]):
                    raise ConfigError(f"expected a finite number, got {e[k]!r}",
                                      key=f"{key}.{k}")
            if e["speed_rpm"] is None and e["load_torque_Nm"] is None:
                raise ConfigError("give speed_rpm, load_torque_Nm or both", key=key)
            if out and not e["at"] > out[-1].at:
                raise ConfigError(f"must come after the previous entry's {out[-1].at:g} s",
                                  key=f"{key}.at")
            out.append(Change(e["at"], e["speed_rpm"], e["load_torque_Nm"], e["ramp"]))
        return tuple(out)

    @staticmethod
    def _schedule(schedule, where: str) -> tuple[tuple[float, str], ...]:
        if isinstance(schedule, str):
            schedule = [(0.0, schedule)]
        try:
            entries = [(float(e["at"]), e["case"]) if isinstance(e, Mapping) else
                       (float(e[0]), e[1]) for e in schedule if len(e) == 2]
            if len(entries) != len(schedule):
                raise ValueError
        except (TypeError, ValueError, KeyError):
            raise SourceConfigError(f"option schedule: expected a case name, (start s, case) "
                                    f"pairs or {{at, case}} tables, got {schedule!r}",
                                    where=where) from None
        if not entries or entries[0][0] > 0.0:
            entries.insert(0, (0.0, "healthy"))
        for i, (t, case) in enumerate(entries):
            if case not in CASES:
                raise SourceConfigError(f"option schedule[{i}]: unknown case {case!r}; known "
                                        f"cases are: {', '.join(CASES)}", where=where)
            if not (math.isfinite(t) and t >= 0.0) or (i and t <= entries[i - 1][0]):
                raise SourceConfigError(f"option schedule[{i}]: start {t!r} s must be finite, "
                                        f">= 0 and after the previous entry", where=where)
        return tuple(entries)

    @property
    def channels(self) -> tuple[ChannelSpec, ...]:
        return self._specs

    def _model_rig(self) -> Rig:
        """The rig as the model runs it: on its speed-controlled drive when the operating
        point changes, starting at the schedule's first point if it is at 0 s and steady."""
        if not self.operation:
            return self.rig
        first = self.operation[0]
        start = first.at == 0.0 and first.ramp == 0.0
        speed = first.speed_rpm if start and first.speed_rpm is not None else self.rig.speed_rpm
        load = (first.load_torque if start and first.load_torque is not None
                else self.rig.load_torque)
        return self.rig.driven_at(speed, load)

    def prepare(self) -> None:
        # the model's kernels compile on their first call: one step of each is enough
        rates = {name: s["fs"] for name, s in self._settings.items()}
        tacho = self._settings.get("tacho", {}).get("pulses_per_rev", 1)
        with announce_compile("gear model"):
            Simulator(self._model_rig(), rates=rates, dt=self.dt, transient=self.dt,
                      pulses_per_rev=tacho).advance(1 / self._base)

    def _open(self) -> None:
        rates = {name: s["fs"] for name, s in self._settings.items()}
        tacho = self._settings.get("tacho", {}).get("pulses_per_rev", 1)
        rig = self._model_rig()
        try:
            # The model runs and discards the start-up transient in bounded chunks itself.
            self._sim = Simulator(rig, defects=CASES[self.schedule[0][1]], rates=rates,
                                  seed=self.seed, dt=self.dt, transient=self.transient,
                                  pulses_per_rev=tacho)
            # every scheduled defect at the highest scheduled speed: refused now, not later
            top = max([rig.speed_rpm, *(c.speed_rpm for c in self.operation if c.speed_rpm)])
            for case in dict.fromkeys(case for _, case in self.schedule):
                check_step(rig, mesh_stiffness(rig.pair, CASES[case]), self.dt, top)
        except ConfigError as exc:
            raise SourceConfigError(f"option {exc.key}: {exc.message}",
                                    where="simulated source") from None
        self._rngs = {name: np.random.default_rng([self.seed, 0xADC, i])
                      for i, name in enumerate(self._settings)}
        self._stream = self._run(self._sim)

    def _close(self) -> None:
        self._sim = None

    def _blocks(self) -> Iterator[Block]:
        # One stream per opening: iterating again continues where the last loop stopped.
        return self._stream

    def _run(self, sim: Simulator) -> Iterator[Block]:
        base = self._base
        # (tick, order, what): at one tick the operating point moves before a defect appears
        events = sorted([(round(c.at * base), 0, c) for c in self.operation]
                        + [(round(t * base), 1, case) for t, case in self.schedule[1:]],
                        key=lambda e: e[:2])
        total = None if self.duration is None else round(self.duration * base)
        emitted = dict.fromkeys(self._settings, 0)  # samples per channel since stream time 0
        tick, seq, wall0 = 0, 0, time.monotonic()
        while (total is None or tick < total) and self._sim is sim:
            end = tick + (self._ticks_per_block if total is None else
                          min(self._ticks_per_block, total - tick))
            pieces = {name: [] for name in self._settings}
            while tick < end:
                while events and events[0][0] <= tick:
                    _, _, what = events.pop(0)
                    if isinstance(what, Change):
                        sim.set_operation(what.speed_rpm, what.load_torque, what.ramp)
                    else:
                        sim.set_defects(CASES[what])
                stop = min(end, events[0][0]) if events else end
                out = sim.advance((stop - tick) / base)
                for name in pieces:
                    pieces[name].append(np.asarray(out[name], dtype=np.float64))
                tick = stop
            blocks = []
            for name, s in self._settings.items():
                x = np.concatenate(pieces[name])
                if s["noise"] > 0.0:
                    x += self._rngs[name].normal(0.0, s["noise"], x.size)
                x = _digitise(x, s["input_range"], s["adc_bits"])
                blocks.append(Block(name, emitted[name] / s["fs"], s["fs"], x, seq,
                                    new_segment=seq == 0))
                emitted[name] += x.size
            if self.realtime:
                time.sleep(max(0.0, wall0 + tick / base - time.monotonic()))
            seq += 1
            yield from blocks
