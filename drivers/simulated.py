"""A simulated rig (kind ``"simulated"``): the offline gear model as an acquisition source.

The nonlinear gear-dynamics model (`offline_model.simulate.Simulator`) runs in chunks with its
state carried, so a run of any length streams in bounded memory. A defect schedule switches
the model's tooth defects at given stream times (``healthy`` 0–10 s, ``tip_1mm`` from 10 s,
``tip_2mm`` from 20 s …, by the case names of `offline_model.defects.CASES`). Each channel
then passes the digitiser: extra white noise at its input, clipping at ± its input range
and rounding to its ADC resolution, so the paper's 10-bit saturation can be reproduced with
``adc_bits=10`` and a tight ``input_range``.

Channels: ``vs`` is the AS-065 accelerometer on gear 1's bearing housing, m/s², at 10 kHz by
default; ``vs2`` the same on gear 2's housing; ``ae`` the output of the resonant AE sensor
(R15a, ~75 kHz), V, at 100 kHz by default. The rig's sensor models add their own noise; the
``noise`` setting here is extra noise at the digitiser input.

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

import numpy as np

from monitor.errors import ConfigError
from monitor.schema import Field, check
from offline_model.defects import CASES
from offline_model.rig import Rig, load_rig
from offline_model.simulate import Simulator

from .base import Block, ChannelSpec, G, Source, SourceConfigError

_NONE_OR_POSITIVE = dict(default=None, minimum=0, exclusive=True)

def _vs_settings(where: str) -> dict[str, Field]:
    return {
        "fs": Field(float, default=10_000.0, minimum=0, exclusive=True, doc="sampling rate, Hz"),
        "noise": Field(float, default=0.0, minimum=0, doc="white noise added, m/s² RMS"),
        "sensitivity": Field(float, default=0.1 / G, minimum=0, exclusive=True,
                             doc=f"sensitivity of the accelerometer on {where}, V per m/s²"),
        "input_range": Field((float, type(None)), **_NONE_OR_POSITIVE,
                             doc="digitiser full scale, ± m/s²"),
        "adc_bits": Field((int, type(None)), default=None, minimum=1, maximum=32,
                          doc="digitiser resolution, bits"),
    }


_CHANNEL = {
    "vs": _vs_settings("gear 1's bearing housing"),
    "vs2": _vs_settings("gear 2's bearing housing"),
    "ae": {
        "fs": Field(float, default=100_000.0, minimum=0, exclusive=True,
                    doc="sampling rate, Hz"),
        "noise": Field(float, default=0.0, minimum=0, doc="white noise added, V RMS"),
        "input_range": Field((float, type(None)), **_NONE_OR_POSITIVE,
                             doc="digitiser full scale, ± V"),
        "adc_bits": Field((int, type(None)), default=None, minimum=1, maximum=32,
                          doc="digitiser resolution, bits"),
    },
}
_UNITS = {"vs": "m/s^2", "vs2": "m/s^2", "ae": "V"}
_KINDS = {"vs": "vs", "vs2": "vs", "ae": "ae"}

_OPTIONS = {
    "seed": Field(int, minimum=0, doc="seed of the model and of the added noise"),
    "realtime": Field(bool, doc="pace blocks to the wall clock"),
    "duration": Field((float, type(None)), **_NONE_OR_POSITIVE, doc="stream length, s"),
    "block": Field(float, minimum=0, exclusive=True, doc="block length, s"),
    "transient": Field(float, minimum=0, doc="start-up simulated and discarded, s"),
    "dt": Field(float, minimum=0, exclusive=True, doc="integration step, s"),
}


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
    """Blocks from the offline gear model, with a defect schedule and a digitiser per channel.

    Parameters
    ----------
    rig : Rig, str, Path or None
        The rig: a `Rig`, a rig TOML file, or None for the shipped paper rig.
    schedule : str or sequence of (float, str)
        A case name for the whole run, or ``(start time in s, case name)`` pairs (or tables
        ``{at = 10.0, case = "tip_1mm"}``) in increasing time; before the first start the
        gear is healthy.
    channels : sequence of str or mapping of str to dict
        Any of ``"vs"``, ``"vs2"``, ``"ae"``; a mapping gives each channel's settings: ``fs``
        (Hz), ``noise`` (RMS in the channel's units), ``input_range`` (± in its units: clip),
        ``adc_bits`` (quantise; needs ``input_range``) and, for the accelerometers,
        ``sensitivity`` (V per m/s², default AS-065; carried in the `ChannelSpec`, as
        samples are in m/s²). Default ``vs`` and ``ae`` with ideal digitisers.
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
                 block: float = 0.1, transient: float = 0.5, dt: float = 1e-6):
        super().__init__()
        where = "simulated source"
        try:
            opts = check(dict(seed=seed, realtime=realtime, duration=duration, block=block,
                              transient=transient, dt=dt), _OPTIONS)
            self._settings = self._channel_settings(channels)
        except ConfigError as exc:
            raise SourceConfigError(f"option {exc.key}: {exc.message}", where=where) from None
        self.seed, self.realtime, self.duration = opts["seed"], opts["realtime"], opts["duration"]
        self.block, self.transient, self.dt = opts["block"], opts["transient"], opts["dt"]
        self.schedule = self._schedule(schedule, where)
        try:
            self.rig = rig if isinstance(rig, Rig) else load_rig(rig)
        except ConfigError as exc:
            raise SourceConfigError(f"rig: {exc}", where=where) from None
        self._specs = tuple(
            ChannelSpec(name, _KINDS[name], s["fs"], _UNITS[name], s.get("sensitivity"),
                        s["input_range"], s["adc_bits"]) for name, s in self._settings.items())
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
            raise ConfigError("no channel configured; expected 'vs', 'vs2' or 'ae'",
                              key="channels")
        out = {}
        for name, settings in channels.items():
            if name not in _CHANNEL:
                raise ConfigError(f"unknown channel {name!r}; expected 'vs', 'vs2' or 'ae'",
                                  key="channels")
            out[name] = check(dict(settings), _CHANNEL[name], prefix=f"channels.{name}")
            if out[name]["adc_bits"] is not None and out[name]["input_range"] is None:
                raise ConfigError("adc_bits needs input_range (the ADC's full scale)",
                                  key=f"channels.{name}.adc_bits")
        return out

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

    def prepare(self) -> None:
        # the model's kernels compile on their first call: one step of each is enough
        rates = {name: s["fs"] for name, s in self._settings.items()}
        Simulator(self.rig, rates=rates, dt=self.dt, transient=self.dt).advance(1 / self._base)

    def _open(self) -> None:
        rates = {name: s["fs"] for name, s in self._settings.items()}
        try:
            # The model runs and discards the start-up transient in bounded chunks itself.
            self._sim = Simulator(self.rig, defects=CASES[self.schedule[0][1]], rates=rates,
                                  seed=self.seed, dt=self.dt, transient=self.transient)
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
        switches = [(round(t * base), case) for t, case in self.schedule[1:]]
        total = None if self.duration is None else round(self.duration * base)
        emitted = dict.fromkeys(self._settings, 0)  # samples per channel since stream time 0
        tick, seq, wall0 = 0, 0, time.monotonic()
        while (total is None or tick < total) and self._sim is sim:
            end = tick + (self._ticks_per_block if total is None else
                          min(self._ticks_per_block, total - tick))
            pieces = {name: [] for name in self._settings}
            while tick < end:
                while switches and switches[0][0] <= tick:
                    sim.set_defects(CASES[switches.pop(0)[1]])
                stop = min(end, switches[0][0]) if switches else end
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
