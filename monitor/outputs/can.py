"""CAN output: alarm frames, the operating point, a cyclic state frame per channel and a
heartbeat (python-can).

The frames are described by ``gearwatch.dbc`` shipped in this package (`dbc_text`,
`database`; ``gearwatch dbc`` prints it). An alarm goes out as ``GW_Alarm`` (value) followed
by ``GW_AlarmThreshold`` (limit, its source, the way the feature moved and the test that
judged it) with the same Channel and Seq. ``GW_Operating`` (speed, load, steady, speed source,
bin) goes out with every operating point. ``GW_State`` of every channel (level, health, mode,
and whether the state disk is full or the trend history degraded),
the latest ``GW_Operating`` and ``GW_Heartbeat`` are sent every cycle by a background thread,
so a receiver that missed a frame still sees the channel's current level and its last alarm
seq.

Any python-can interface works (socketcan, pcan, kvaser, vector, virtual …). A bus error
never stops the monitor: the bus is shut down and reopened with exponential backoff, and
`CanOutput.publish_alarm` returns False meanwhile, so the alarm journal sends it again.

Configuration (``[outputs.can]``): see `CanOutput.SPEC`.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections.abc import Sequence
from functools import cache
from importlib import resources
from pathlib import Path

import can
import cantools
from can.io.logger import MESSAGE_WRITERS

from monitor.errors import ConfigError
from monitor.events import HEALTH, MODES, Alarm, ChannelState, Level, OperatingPoint
from monitor.schema import Field

from .base import Output, OutputContext, OutputError

log = logging.getLogger(__name__)

_FEATURE = {"peak": 0, "p2p": 1, "rms": 2, None: 3}
_SOURCE = {"model": 0, "learned": 1, "baseline": 2, None: 3}
_DIRECTION = {"rise": 0, "fall": 1, None: 3}
_TEST = {"window": 0, "cusum": 1, "learning": 2, None: 3}
_SPEED_SOURCE = {"none": 0, "config": 1, "tacho": 2, "mesh": 3, "spectrum": 4}
CHANNEL_WIDE = 15
"""``Band`` of an alarm that concerns the whole channel (a sensor fault)."""
NOT_BINNED = 255
"""``Bin`` of an operating point outside any bin (a rig without bins)."""

# what python-can raises for a bus that is absent, down or closed
_BUS_ERRORS = (can.CanError, OSError)


def dbc_text() -> str:
    """The shipped DBC file describing every gearwatch CAN frame."""
    return resources.files(__package__).joinpath("gearwatch.dbc").read_text(encoding="utf-8")


@cache
def database() -> cantools.database.can.Database:
    """The shipped DBC loaded with cantools."""
    return cantools.database.load_string(dbc_text(), database_format="dbc")


#: Band indices of an order channel's indicators (`monitor.dsp.indicators`); the mesh
#: harmonics h = 1 … 3 of any gear on the shaft are 4 + h, their sidebands 7 + h, a higher
#: harmonic or its sidebands 13.
INDICATOR_INDEX = {"fm0": 0, "fm4": 1, "na4": 2, "nb4": 3, "er": 4, "residual_var": 11,
                   "envelope_var": 12}
_HARMONIC = re.compile(r"(mesh|sideband)\d+_(\d+)x")


def band_index(band: str | None) -> int:
    """Position of ``band`` in the order ``d1 … dL, aL`` (``"d1"`` → 0, ``"a6"`` → 6), or an
    order channel's indicator's `INDICATOR_INDEX`.

    None (a channel-wide alarm) gives `CHANNEL_WIDE`.
    """
    if band is None:
        return CHANNEL_WIDE
    if band in INDICATOR_INDEX:
        return INDICATOR_INDEX[band]
    harmonic = _HARMONIC.fullmatch(band)
    if harmonic is not None:
        h = int(harmonic[2])
        return (4 if harmonic[1] == "mesh" else 7) + h if h <= 3 else 13
    level = int(band[1:])
    return level - 1 if band[0] == "d" else level


def _float(x: float | None) -> float:
    return math.nan if x is None else float(x)


class CanOutput(Output):
    """Alarms and channel states on a CAN bus.

    Parameters
    ----------
    name : str
    context : OutputContext
        Channel indices in the frames are positions in ``context.channels`` (at most 16).
    **options
        See `SPEC`.
    """

    kind = "can"
    SPEC = {
        "interface": Field(
            str,
            default="virtual",
            doc="python-can interface: socketcan, pcan, kvaser, virtual, ...",
        ),
        "channel": Field(str, default="gearwatch", doc="interface channel, e.g. 'can0'"),
        "bitrate": Field((int, type(None)), default=None, minimum=1, doc="bit/s"),
        "fd": Field(bool, default=False, doc="open the bus in CAN FD mode"),
        "options": Field(dict, default={}, doc="further keyword arguments of can.Bus"),
        "cycle": Field(
            (float, type(None)),
            default=None,
            minimum=0,
            exclusive=True,
            doc="period of state and heartbeat frames, s; default from the DBC",
        ),
        "send_timeout": Field(float, default=0.1, minimum=0, doc="s to wait for a free slot"),
        "retry_initial": Field(
            float,
            default=0.1,
            minimum=0,
            exclusive=True,
            doc="first wait before reopening a failed bus, s",
        ),
        "retry_max": Field(
            float,
            default=10.0,
            minimum=0,
            exclusive=True,
            doc="longest wait before reopening a failed bus, s",
        ),
        "log": Field(
            (str, type(None)),
            default=None,
            doc="also write every sent frame to this can.Logger file (.asc, .blf, ...)",
        ),
    }

    def __init__(self, name: str, context: OutputContext, **options):
        super().__init__(name, context, **options)
        options = self.options
        if len(context.channels) > CHANNEL_WIDE + 1:
            raise ConfigError(
                f"CAN frames carry at most 16 channels, the rig has {len(context.channels)}",
                self.file,
                self.key,
            )
        if options["interface"] not in can.VALID_INTERFACES:
            raise ConfigError(
                f"expected a python-can interface, one of {', '.join(sorted(can.VALID_INTERFACES))}"
                f", got {options['interface']!r}", self.file, f"{self.key}.interface")
        if options["log"] is not None:
            suffixes = [x.lower() for x in Path(options["log"]).suffixes]
            suffix = suffixes[-2] if suffixes[-1:] == [".gz"] else "".join(suffixes[-1:])
            if suffix not in MESSAGE_WRITERS:
                raise ConfigError(
                    f"expected a file python-can writes ({', '.join(MESSAGE_WRITERS)}, "
                    f"optionally .gz), got {options['log']!r}", self.file, f"{self.key}.log")
        db = database()
        self._alarm = db.get_message_by_name("GW_Alarm")
        self._limit = db.get_message_by_name("GW_AlarmThreshold")
        self._state = db.get_message_by_name("GW_State")
        self._operating = db.get_message_by_name("GW_Operating")
        self._heartbeat = db.get_message_by_name("GW_Heartbeat")
        self.cycle = options["cycle"] or self._state.cycle_time / 1000.0
        self.bus: can.BusABC | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._logger = None
        self._states: dict[str, tuple[int, can.Message]] = {}  # channel -> (level, frame)
        self._operating_frame: can.Message | None = None
        self._bins: dict[str, int] = {}  # bin label -> index, in the order met
        self._wait = options["retry_initial"]
        self._reopen_at = 0.0
        self._started = 0.0
        self._counter = 0
        self.send_failures = 0

    # -- bus handling ---------------------------------------------------------------------

    def _open_bus(self) -> None:
        o = self.options
        kwargs = dict(o["options"])
        if o["bitrate"] is not None:
            kwargs["bitrate"] = o["bitrate"]
        if o["fd"]:
            kwargs["fd"] = True
        self.bus = can.Bus(interface=o["interface"], channel=o["channel"], **kwargs)
        log.info("CAN output %s: bus %s/%s open", self.name, o["interface"], o["channel"])

    def _fail(self, exc: Exception) -> None:
        self.send_failures += 1
        if self.bus is not None:
            log.warning(
                "CAN output %s: bus error (%s); reopening in %.2f s", self.name, exc, self._wait
            )
            try:
                self.bus.shutdown()
            except Exception:  # a broken bus may fail to close too; it is dropped either way
                log.debug(
                    "CAN output %s: shutdown of the failed bus raised", self.name, exc_info=True
                )
            self.bus = None
        self._reopen_at = time.monotonic() + self._wait
        self._wait = min(self.options["retry_max"], self._wait * 2)

    def _send(self, frames: Sequence[can.Message]) -> bool:
        with self._lock:
            if self.bus is None:
                if time.monotonic() < self._reopen_at:
                    return False
                try:
                    self._open_bus()
                except _BUS_ERRORS as exc:
                    self._fail(exc)
                    return False
            try:
                for msg in frames:
                    self.bus.send(msg, timeout=self.options["send_timeout"])
                    if self._logger is not None:
                        msg.timestamp = time.time()
                        self._logger.on_message_received(msg)
            except _BUS_ERRORS as exc:
                self._fail(exc)
                return False
            self._wait = self.options["retry_initial"]  # only a working bus resets the backoff
            return True

    def _frame(self, message, values: dict) -> can.Message:
        return can.Message(
            arbitration_id=message.frame_id,
            is_extended_id=False,
            data=message.encode(values),
            is_fd=self.options["fd"],
        )

    # -- Output ---------------------------------------------------------------------------

    def open(self) -> CanOutput:
        """Open the bus and start the cyclic frames.

        An unknown interface is an `OutputError`; a bus that is absent or down is retried in
        the background.
        """
        if self._thread is not None:
            return self
        try:
            with self._lock:
                self._open_bus()
        except can.CanInterfaceNotImplementedError as exc:
            raise OutputError(
                f"CAN interface {self.options['interface']!r} is not available: {exc}"
            ) from None
        except _BUS_ERRORS as exc:
            self._fail(exc)
            log.warning(
                "CAN output %s: cannot open %s/%s yet (%s); retrying",
                self.name,
                self.options["interface"],
                self.options["channel"],
                exc,
            )
        if self.options["log"] is not None:
            try:
                self._logger = can.Logger(self.options["log"])
            except (OSError, ValueError) as exc:
                self.close()
                raise OutputError(f"cannot write CAN log {self.options['log']!r}: {exc}") from None
        self._started = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._cyclic, name=f"gearwatch-can-{self.name}", daemon=True
        )
        self._thread.start()
        return self

    def publish_alarm(self, alarm: Alarm) -> bool:
        ch = self.context.channel_index(alarm.channel)
        seq = alarm.seq & 0xFFFF
        return self._send(
            [
                self._frame(
                    self._alarm,
                    {
                        "Channel": ch,
                        "Band": band_index(alarm.band),
                        "Feature": _FEATURE[alarm.feature],
                        "Level": int(Level.parse(alarm.level)),
                        "Previous": int(Level.parse(alarm.previous)),
                        "Latched": int(alarm.latched),
                        "Seq": seq,
                        "Value": _float(alarm.value),
                    },
                ),
                self._frame(
                    self._limit,
                    {
                        "Channel": ch,
                        "Source": _SOURCE[alarm.source],
                        "Direction": _DIRECTION[alarm.direction],
                        "Test": _TEST[alarm.test],
                        "Seq": seq,
                        "Threshold": _float(alarm.threshold),
                    },
                ),
            ]
        )

    def publish_state(self, states: Sequence[ChannelState]) -> None:
        # encoded here, so a bad state raises to the caller, not in the cyclic thread
        frames = {s.channel: (int(Level.parse(s.level)), self._state_frame(s)) for s in states}
        with self._lock:
            self._states.update(frames)

    def _state_frame(self, state: ChannelState) -> can.Message:
        last = self.context.last_seq(state.channel) if self.context.last_seq else -1
        return self._frame(
            self._state,
            {
                "Channel": self.context.channel_index(state.channel),
                "Level": int(Level.parse(state.level)),
                "Mode": MODES.index(state.mode),
                "Health": HEALTH.index(state.health),
                "ActiveCount": min(15, len(state.active)),
                "HasAlarm": int(last >= 0),
                "LastSeq": max(last, 0) & 0xFFFF,
                "DroppedSamples": min(state.dropped_samples, 0x3FFFFFFF),
                "DiskFull": int("disk full" in state.storage),
                "HistoryDegraded": int("history degraded" in state.storage),
            },
        )

    def bin_index(self, label: str) -> int:
        """Index of the operating bin ``label`` in the order met (`NOT_BINNED` for ``""``)."""
        if not label:
            return NOT_BINNED
        if label not in self._bins:
            if len(self._bins) == NOT_BINNED:
                raise OutputError(f"CAN frames number at most {NOT_BINNED} operating bins")
            self._bins[label] = len(self._bins)
        return self._bins[label]

    def publish_operating(self, point: OperatingPoint) -> None:
        speed = _float(point.speed_rpm)
        known = math.isfinite(speed)
        top = self._operating.get_signal_by_name("SpeedRpm").maximum
        frame = self._frame(
            self._operating,
            {
                "SpeedRpm": min(max(speed, 0.0), top) if known else 0.0,  # saturates
                "Load": _float(point.load),
                "SpeedKnown": int(known),
                "Steady": int(point.steady),
                "SpeedSource": _SPEED_SOURCE[point.speed_source],
                "Bin": self.bin_index(point.bin),
            },
        )
        with self._lock:
            self._operating_frame = frame
        self._send([frame])

    def _cyclic_frames(self) -> list[can.Message]:
        with self._lock:
            states = list(self._states.values())
            operating = [self._operating_frame] if self._operating_frame is not None else []
        frames = [
            self._frame(
                self._heartbeat,
                {
                    "Counter": self._counter & 0xFF,
                    "Channels": len(self.context.channels),
                    "WorstLevel": max((level for level, _ in states), default=0),
                    "Uptime": int(time.monotonic() - self._started),
                },
            )
        ]
        self._counter += 1
        return frames + operating + [frame for _, frame in states]

    def _cyclic(self) -> None:
        while not self._stop.wait(self.cycle):
            self._send(self._cyclic_frames())

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.cycle + 5.0)
            self._thread = None
            self._send(self._cyclic_frames())  # the final state of every channel
        with self._lock:
            if self.bus is not None:
                self.bus.shutdown()
                self.bus = None
            if self._logger is not None:
                self._logger.stop()
                self._logger = None
