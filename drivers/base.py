"""The acquisition abstraction every backend implements: Block, ChannelSpec, Source.

A `Source` yields `Block` s: contiguous runs of samples of one channel, in physical units,
stamped with their stream time. A block that follows a gap in acquisition (a new scope frame,
a new AE hit, a restarted file) has ``new_segment=True`` so the DSP resets cleanly.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from monitor.errors import GearwatchError

G = 9.80665  # standard gravity, m/s² per g
#: what a channel measures: vibration, acoustic emission, a tacho pulse train, the load
CHANNEL_KINDS = ("vs", "ae", "tacho", "load")


class SourceError(GearwatchError):
    """An acquisition source failed; the message says what and where.

    Parameters
    ----------
    message : str
        What went wrong.
    where : str, optional
        The file, resource or channel it concerns.
    offset : int, optional
        Byte offset in ``where`` (files), or None.
    """

    def __init__(self, message: str, where: str | None = None, offset: int | None = None):
        self.message = message
        self.where = where
        self.offset = offset
        super().__init__(str(self))

    def __str__(self) -> str:
        loc = ""
        if self.where is not None:
            loc = f"{self.where}"
            if self.offset is not None:
                loc += f" at byte {self.offset}"
            loc += ": "
        return f"{loc}{self.message}"


class SourceFormatError(SourceError):
    """A file or a reply does not follow its format (truncated, corrupt, impossible field)."""


class SourceConnectionError(SourceError):
    """An instrument or a link stopped answering, or refused the connection."""


class SourceConfigError(SourceError):
    """The options given to a source are missing, of the wrong type or out of range."""


@dataclass(frozen=True)
class ChannelSpec:
    """What a channel measures and how it was digitised.

    Attributes
    ----------
    name : str
        Channel name, unique within a source (e.g. ``"vs"``, ``"ae"``).
    kind : {"vs", "ae", "tacho", "load"}
        Vibro-acoustic (accelerometer), acoustic emission, a tachometer's pulse train or the
        load (a torque flange's torque).
    fs : float
        Sampling rate, Hz.
    units : str
        Units of `Block.samples` (``"m/s^2"`` for VS, ``"V"`` for AE and tacho, ``"N.m"``
        for a torque).
    sensitivity : float or None
        Sensor sensitivity in V per unit of the measurand (V/(m/s²) for an accelerometer;
        AS-065: 0.1 V/g = 0.0102 V/(m/s²)); None when samples are already in volts.
    input_range : float or None
        Full-scale input of the digitiser, ± in `units`; samples at ±range are clipped.
    adc_bits : int or None
        Resolution of the digitiser (the paper's 10-bit problem).
    pulses_per_rev : int or None
        Pulses per shaft revolution of a tacho channel (None: not a tacho, or not known).
    """

    name: str
    kind: Literal["vs", "ae", "tacho", "load"]
    fs: float
    units: str
    sensitivity: float | None = None
    input_range: float | None = None
    adc_bits: int | None = None
    pulses_per_rev: int | None = None

    def __post_init__(self):
        if self.kind not in CHANNEL_KINDS:
            raise SourceConfigError(f"channel kind must be one of "
                                    f"{', '.join(map(repr, CHANNEL_KINDS))}, got {self.kind!r}",
                                    where=f"channel {self.name!r}")
        if self.pulses_per_rev is not None:
            if self.kind != "tacho":
                raise SourceConfigError("pulses_per_rev belongs to a tacho channel, not to "
                                        f"kind {self.kind!r}", where=f"channel {self.name!r}")
            if isinstance(self.pulses_per_rev, bool) or not (
                    isinstance(self.pulses_per_rev, int) and self.pulses_per_rev >= 1):
                raise SourceConfigError(f"pulses_per_rev must be a whole number >= 1, got "
                                        f"{self.pulses_per_rev!r}",
                                        where=f"channel {self.name!r}")
        if not (np.isfinite(self.fs) and self.fs > 0):
            raise SourceConfigError(f"sampling rate must be > 0 Hz, got {self.fs!r}",
                                    where=f"channel {self.name!r}")

    @property
    def lsb(self) -> float | None:
        """One ADC step in `units`, or None when range or resolution is unknown."""
        if self.input_range is None or self.adc_bits is None:
            return None
        return 2.0 * self.input_range / 2**self.adc_bits


@dataclass(frozen=True)
class Block:
    """A contiguous run of samples of one channel.

    Attributes
    ----------
    channel : str
        Name of the `ChannelSpec` it belongs to.
    t0 : float
        Stream time of the first sample, s.
    fs : float
        Sampling rate, Hz.
    samples : ndarray of float64, shape (n,)
        Samples in the channel's physical units. Non-finite values are passed through as
        recorded, never replaced; `n_nonfinite` counts them.
    seq : int
        Sequence number of the block within its channel, from 0.
    new_segment : bool
        True when this block does not continue the previous one (first block, gap, new frame).
    """

    channel: str
    t0: float
    fs: float
    samples: np.ndarray
    seq: int
    new_segment: bool = False
    n_nonfinite: int = field(default=-1, compare=False)

    def __post_init__(self):
        if self.n_nonfinite < 0:
            object.__setattr__(self, "n_nonfinite",
                               int(self.samples.size - np.count_nonzero(np.isfinite(self.samples))))

    @property
    def t_end(self) -> float:
        """Stream time just after the last sample, s."""
        return self.t0 + self.samples.size / self.fs


class Source(abc.ABC):
    """An acquisition source: open, iterate Blocks, close.

    Subclasses implement `_open`, `_blocks` and `_close` and set `channels`. Use as a
    context manager::

        with open_source("replay", path="run.wav") as src:
            for block in src:
                ...
    """

    #: Registry name of the backend (``"replay"``, ``"mtx1054"`` …).
    kind: str = ""

    #: True when blocks come at the pace of acquisition, so a consumer that falls behind
    #: loses samples; False for sources read on demand (a file replayed, or a simulation
    #: run, as fast as possible), which the consumer may make wait.
    realtime: bool = True

    def __init__(self) -> None:
        self._is_open = False

    @property
    @abc.abstractmethod
    def channels(self) -> tuple[ChannelSpec, ...]:
        """The channels this source delivers."""

    def open(self) -> Source:
        if not self._is_open:
            self._open()
            self._is_open = True
        return self

    def close(self) -> None:
        if self._is_open:
            self._is_open = False
            self._close()

    def __enter__(self) -> Source:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self) -> Iterator[Block]:
        if not self._is_open:
            self.open()
        return self._blocks()

    def prepare(self) -> None:  # noqa: B027 - optional hook
        """Compile or load what the source computes with (numba kernels), touching no file
        or device; default: nothing. The daemon calls it before any of its clocks runs, so
        that a first run's compilation is not taken for a source that does not open."""

    def _open(self) -> None:  # noqa: B027 - optional hook
        """Acquire resources (files, sockets); default: nothing."""

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release resources; default: nothing."""

    @abc.abstractmethod
    def _blocks(self) -> Iterator[Block]:
        """Yield Blocks until the source is exhausted or closed."""
