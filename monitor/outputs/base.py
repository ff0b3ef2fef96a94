"""The output abstraction: every sink of alarms, features and signals is an `Output`.

An output is built from its table of the daemon configuration (``[outputs.<name>]``) by
`create_output`, like ``can.Bus(interface=...)``: the table's ``kind`` (default: the name)
picks the class from `BUILTIN`, the rest is checked against the class's `Output.SPEC`.

Examples
--------
>>> ctx = OutputContext(rig="paper", channels=("vs", "ae"))
>>> out = create_output("can", {"interface": "virtual", "channel": "gw"}, ctx)  # doctest: +SKIP
>>> with out:                                                                   # doctest: +SKIP
...     out.publish_alarm(alarm)
True
"""

from __future__ import annotations

import abc
import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from monitor.errors import ConfigError, GearwatchError
from monitor.events import Alarm, ChannelState, OperatingPoint
from monitor.schema import Field, check

#: kind -> "module:Class", imported on first use so an unused peer library costs nothing.
BUILTIN: dict[str, str] = {
    "zenoh": "monitor.outputs.zenoh:ZenohOutput",
    "can": "monitor.outputs.can:CanOutput",
    "rerun": "monitor.outputs.rerun:RerunOutput",
    "trends": "monitor.outputs.trends:TrendOutput",
}


class OutputError(GearwatchError):
    """An output cannot be opened (unreachable interface, invalid endpoint, unwritable file)."""


@dataclass(frozen=True)
class OutputContext:
    """What the daemon tells every output about the running monitor.

    Attributes
    ----------
    rig : str
        Rig name; the first part of every Zenoh key and of the alarm ids.
    channels : tuple of str
        Channel names in configuration order; a channel's index (CAN frames) is its position.
    status : callable, optional
        ``status() -> dict`` of daemon-wide figures (uptime, dropped samples, source errors)
        merged into the Zenoh status reply.
    history : callable, optional
        ``history(channel=None, limit=None, since=None) -> list[Alarm]``, oldest first (see
        `monitor.outputs.Journal.history`).
    on_ack : callable, optional
        ``on_ack(request)`` with a validated acknowledge request (the fields of `ACK_SPEC`)
        and ``"by"``, the identity of the operator as the output established it.
    on_learn : callable, optional
        ``on_learn(request) -> list[str]`` with a validated learn request (`LEARN_SPEC`) and
        ``"by"``; returns what was done, one line each.
    last_seq : callable, optional
        ``last_seq(channel) -> int``: seq of the channel's latest alarm, -1 when none.
    state_dir : Path, optional
        The monitor's state folder (journal, baselines): where an output keeps its files.
    trend : callable, optional
        ``trend(parameters) -> dict``: one series of the trend history for the selector
        parameters of ``gearwatch/<rig>/trend`` (`monitor.outputs.trends.TrendOutput.query`);
        raises ValueError for a bad request.
    """

    rig: str
    channels: tuple[str, ...]
    status: Callable[[], dict] | None = None
    history: Callable[..., list[Alarm]] | None = None
    on_ack: Callable[[dict], None] | None = None
    on_learn: Callable[[dict], list[str]] | None = None
    last_seq: Callable[[str], int] | None = None
    state_dir: Path | None = None
    trend: Callable[[dict], dict] | None = None

    def channel_index(self, channel: str) -> int:
        """Position of ``channel`` in `channels`."""
        try:
            return self.channels.index(channel)
        except ValueError:
            raise OutputError(
                f"unknown channel {channel!r}; channels are {', '.join(self.channels)}"
            ) from None


#: An acknowledge request: every field narrows what is acknowledged; none means everything.
#: Who acknowledged is not among them: the output that received it tells (`OutputContext.on_ack`).
ACK_SPEC = {
    "id": Field((str, type(None)), default=None, doc="one alarm id"),
    "channel": Field((str, type(None)), default=None, doc="channel name"),
    "band": Field((str, type(None)), default=None, doc="band name, e.g. 'd3'"),
    "feature": Field(
        (str, type(None)), default=None, choices=("peak", "p2p", "rms", None), doc="band feature"
    ),
    "ref": Field((str, type(None)), default=None,
                 doc="the sender's reference, echoed in the command's outcome"),
}


#: A learn request: learn an operating bin's baseline from its next windows (the bin the rig is
#: in now unless ``bin`` names one), or with ``forget`` drop learned baselines (every bin unless
#: ``bin`` names one) so they are learned again.
LEARN_SPEC = {
    "channel": Field((str, type(None)), default=None, doc="channel name (None: every one)"),
    "bin": Field((str, type(None)), default=None, doc="bin label, e.g. '1115 rpm'"),
    "forget": Field(bool, default=False, doc="drop the baselines instead of learning"),
    "ref": Field((str, type(None)), default=None,
                 doc="the sender's reference, echoed in the command's outcome"),
}


class Output(abc.ABC):
    """One destination of the monitor's results.

    Subclasses implement `open`, `publish_alarm` and `close`; the other methods default to
    doing nothing, for outputs they do not concern. Every method but `open` must not raise
    for a link problem: an output that cannot deliver an alarm now returns False, and the
    `monitor.outputs.Outputs` fan-out sends it again later from the journal; an alarm the
    output can never carry (say, an unknown channel) raises, and is skipped.

    Parameters
    ----------
    name : str
        Name of the output in the configuration; the journal keeps its delivery cursor.
    context : OutputContext
    file, key : str, optional
        Where the options came from (configuration file, dotted key of the table), for
        error messages about values only the peer library can judge.
    **options
        The output's configuration, validated against `SPEC`.
    """

    kind: ClassVar[str]
    SPEC: ClassVar[dict[str, Field]] = {}

    def __init__(
        self,
        name: str,
        context: OutputContext,
        *,
        file: str | None = None,
        key: str | None = None,
        **options: Any,
    ):
        self.name = name
        self.context = context
        self.file, self.key = file, key or name
        self.options = options

    @classmethod
    def from_config(
        cls,
        name: str,
        table: dict,
        context: OutputContext,
        file: str | None = None,
        prefix: str = "",
    ) -> Output:
        """Validate ``table`` against `SPEC` (errors name ``file`` and ``prefix.key``)."""
        return cls(
            name, context, file=file, key=prefix or name, **check(table, cls.SPEC, file, prefix)
        )

    @abc.abstractmethod
    def open(self) -> Output:
        """Connect; return self. Raises `OutputError` when the output cannot start at all."""

    @abc.abstractmethod
    def publish_alarm(self, alarm: Alarm) -> bool:
        """Send one alarm; True once it is delivered, False to have it sent again later."""

    def publish_features(self, channel: str, batch) -> None:  # noqa: B027 (no-op default)
        """Send the band features of one push (a ``monitor.dsp.features.FeatureBatch``)."""

    def publish_state(self, states: Sequence[ChannelState]) -> None:  # noqa: B027 (no-op default)
        """Send the current state of every channel."""

    def publish_operating(self, point: OperatingPoint) -> None:  # noqa: B027 (no-op default)
        """Send the rig's operating point (speed, load, bin), at most once per hop."""

    def set_thresholds(self, channel: str, alert: np.ndarray, danger: np.ndarray,  # noqa: B027 (no-op default)
                       reference: np.ndarray | None = None) -> None:
        """Record the limits now in force: ``(n_bands, 3)`` arrays, NaN where unmonitored,
        and the healthy level they stand on (the learned baseline or the model's level).

        Rows in band order, columns in `monitor.events.FEATURES` order, band-signal units.
        """

    def log_signal(self, channel: str, t0: float, fs: float, samples: np.ndarray) -> None:  # noqa: B027 (no-op default)
        """Record raw samples starting at stream time ``t0`` s, at ``fs`` Hz.

        Called, like `log_bands`, by the channel's worker without the rig's lock: other
        channels' calls may run at the same time.
        """

    #: Whether `log_bands` records anything: the band signals are put together for an
    #: output that takes them only.
    takes_bands = False

    def log_bands(self, channel: str, band_signals: Sequence) -> None:  # noqa: B027 (no-op default)
        """Record the new band samples of one push, ``d1 … dL, aL``.

        A ``monitor.dsp.pipeline.BandSignals``: each band a ``BandSignal`` (``band``, ``t0``,
        the stream time of its first sample, s; ``fs``, its rate, Hz; ``samples``,
        reconstructed band signal or scaled coefficients), and every band's samples back to
        back in its arrays.
        """

    def trouble(self) -> str | None:
        """What keeps this output from storing what it should (``"history degraded"``), for
        the channels' state; None (the default) when nothing."""
        return None

    def prepare(self) -> None:  # noqa: B027 (no-op default)
        """Compile or load what the output computes with (numba kernels) before the first
        block comes; default: nothing."""

    @abc.abstractmethod
    def close(self) -> None:
        """Flush everything and release the link; safe to call twice."""

    def __enter__(self) -> Output:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}>"


def output_class(kind: str) -> type[Output]:
    """The `Output` subclass registered under ``kind``."""
    if kind not in BUILTIN:
        raise ConfigError(f"unknown output kind {kind!r}; available: {', '.join(BUILTIN)}")
    module, _, cls = BUILTIN[kind].partition(":")
    return getattr(importlib.import_module(module), cls)


def create_output(
    name: str, table: dict, context: OutputContext, file: str | None = None, prefix: str = "outputs"
) -> Output:
    """Build (not open) the output ``[<prefix>.<name>]`` from its configuration table.

    The table's ``kind`` selects the class and defaults to ``name``, so ``[outputs.can]``
    needs no ``kind`` while ``[outputs.can_rig2]`` says ``kind = "can"``.
    """
    key = f"{prefix}.{name}" if prefix else name
    if not isinstance(table, dict):
        raise ConfigError(f"expected a table, got {table!r}", file, key)
    table = dict(table)
    kind = table.pop("kind", name)
    if kind not in BUILTIN:
        raise ConfigError(
            f"expected an output kind, one of {', '.join(map(repr, BUILTIN))}, got {kind!r}",
            file,
            f"{key}.kind",
        )
    return output_class(kind).from_config(name, table, context, file, key)
