"""The Metrix MTX 1054 oscilloscope as the VS acquisition (kind ``"mtx1054"``), over SCPI.

The source identifies the instrument (``*IDN?``), configures timebase, record length and the
vertical scale of each configured input from the options, then loops: arm a single
acquisition, wait for it, fetch every configured input as a DIF waveform, convert counts to
volts to m/s² with the sensor sensitivity and emit one `Block` per input, each frame a new
segment. The instrument's error queue is read after every configuration command and after
any reply that is not a waveform, so a rejected command is reported by name.

Every command string comes from a per-model command table (`load_commands`; the shipped
``mtx1054_commands.toml``); a user corrects it for their firmware without code changes.

The DIF reply (an assumption)
-----------------------------
Metrix documents ``FORM:DINT ON`` for its Scopix range as prefixing the trace with a DIF
header; the MTX 1054 is assumed to do the same::

    (DIF (VERsion 1999.1)
    (DIMension=X (SCALe <sample interval, s> SIZE <samples> UNITs "S"))
    (DIMension=Y (SCALe <volts per count> SIZE <counts> OFFSet <count at 0 V> UNITs "V"))
    DATA(CURVe (#<n><len><counts>)))<NL>

Everything before the ``#`` of the IEEE 488.2 block is the header. The sample interval,
sample count, volts per count and offset are read from it by the regular expressions of the
table's ``[dif]`` section; the block holds counts of the table's ``sample_format`` (numpy
dtype, default signed 16-bit little-endian) and ``volts = (count - offset) * volts_per_count``.

Stream time
-----------
The instrument reports no absolute trigger time, so ``t0`` of a frame is the host's stream
clock (seconds since `open`) when the acquisition completed, less the frame's duration, and
never before the end of the previous frame.
"""

from __future__ import annotations

import math
import re
import string
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

from monitor.errors import ConfigError
from monitor.schema import Field, check, load_toml

from .base import (
    Block,
    ChannelSpec,
    G,
    Source,
    SourceConfigError,
    SourceConnectionError,
    SourceError,
    SourceFormatError,
)
from .formats import MAX_FS
from .scpi import Transport, open_transport

#: AS-065 accelerometer: 100 mV/g, in V per m/s².
AS065_SENSITIVITY = 0.1 / G

#: Most errors drained from the instrument's queue at once (a queue that never empties is broken).
MAX_QUEUED_ERRORS = 32

#: Largest DIF volts per count: no scope input spans more than ±1000 V per count.
MAX_VOLTS_PER_COUNT = 1e3

#: Largest DIF offset, counts (a 32-bit count).
MAX_OFFSET_COUNTS = 2.0**32

#: A waveform block may hold at most this many times the configured record length.
_BLOCK_SLACK = 4

_ERROR_REPLY = re.compile(r'^\s*([+-]?\d+)\s*,\s*"?(.*?)"?\s*$')


class InstrumentError(SourceError):
    """The instrument reported an error in its SCPI error queue."""


_MODEL = {
    "name": Field(str, doc="instrument model"),
    "idn_pattern": Field(str, default="", doc="regular expression the *IDN? reply must match"),
    "inputs": Field(int, minimum=1, maximum=64, doc="analogue inputs"),
    "adc_bits": Field(int, minimum=1, maximum=32, doc="vertical resolution, bits"),
    "horizontal_divisions": Field(float, minimum=0, exclusive=True, doc="timebase divisions"),
    "vertical_divisions": Field(float, minimum=0, exclusive=True, doc="vertical divisions"),
}

#: command -> placeholders it may use
_PLACEHOLDERS = {
    "identify": (), "clear_status": (), "error_query": (), "setup": (), "arm": (), "wait": (),
    "channel_on": ("channel",), "vertical_scale": ("channel", "volts_per_div"),
    "timebase": ("seconds_per_div",), "record_length": ("points",), "fetch": ("channel",),
}
_REQUIRED_COMMANDS = ("identify", "error_query", "arm", "wait", "fetch")



def _command_field(name: str) -> Field:
    doc = "SCPI command" + "".join(f" {{{p}}}" for p in _PLACEHOLDERS[name])
    if name == "setup":
        return Field(list, default=[], doc="list of SCPI commands")
    if name in _REQUIRED_COMMANDS:
        return Field(str, doc=doc)
    return Field(str, default="", doc=doc + "; empty if the instrument has none")


_COMMANDS = {name: _command_field(name) for name in _PLACEHOLDERS}

_DIF = {
    "max_header_bytes": Field(int, default=4096, minimum=16, maximum=1 << 20,
                              doc="longest DIF header before the block, bytes"),
    "sample_interval": Field(str, doc="regex with group 'value': sample interval, s"),
    "sample_count": Field(str, default="", doc="regex with group 'value': samples in the block"),
    "volts_per_count": Field(str, doc="regex with group 'value': V per count"),
    "offset_counts": Field(str, default="", doc="regex with group 'value': count at 0 V"),
    "sample_format": Field(str, doc="numpy dtype of one count, e.g. '<i2'"),
}

_TABLE = {
    "model": Field(dict, spec=_MODEL),
    "commands": Field(dict, spec=_COMMANDS),
    "dif": Field(dict, spec=_DIF),
}


@dataclass(frozen=True)
class CommandTable:
    """A validated per-model command table (see ``mtx1054_commands.toml``).

    Attributes
    ----------
    path : str
        File it was read from.
    model, commands : dict
        The ``[model]`` and ``[commands]`` sections.
    dif : dict of str to re.Pattern
        Compiled header expressions (absent optional ones omitted).
    dtype : numpy.dtype
        Type of one count in the waveform block.
    max_header_bytes : int
    """

    path: str
    model: dict
    commands: dict
    dif: dict
    dtype: np.dtype
    max_header_bytes: int

    def format(self, name: str, **values) -> str:
        """The command ``name`` with its placeholders filled (empty: not supported)."""
        return self.commands[name].format(**values)


def default_commands_path() -> Path:
    """The shipped command table of the MTX 1054."""
    return Path(str(files("drivers") / "mtx1054_commands.toml"))


def load_commands(path: str | Path | None = None) -> CommandTable:
    """Read and validate a command table; None is the shipped MTX 1054 table.

    Raises
    ------
    ConfigError
        Naming the file and key of an unknown key, a missing command, a placeholder the
        command does not take, a regular expression that does not compile or lacks its
        ``value`` group, or an unknown sample format.
    """
    path = Path(path) if path is not None else default_commands_path()
    file = str(path)
    table = check(load_toml(path), _TABLE, file)
    commands = table["commands"]
    for name, allowed in _PLACEHOLDERS.items():
        templates = commands[name] if name == "setup" else [commands[name]]
        for i, tmpl in enumerate(templates):
            key = f"commands.{name}" + (f"[{i}]" if name == "setup" else "")
            if not isinstance(tmpl, str):
                raise ConfigError(f"expected a string, got {tmpl!r}", file, key)
            try:
                fields = [f for _, f, _, _ in string.Formatter().parse(tmpl) if f is not None]
            except ValueError as exc:
                raise ConfigError(f"bad placeholder syntax ({exc})", file, key) from None
            for f in fields:
                if f not in allowed:
                    raise ConfigError(
                        f"unknown placeholder {{{f}}}; this command takes "
                        + (", ".join(f"{{{a}}}" for a in allowed) or "none"), file, key)
    dif = {}
    for name in ("sample_interval", "sample_count", "volts_per_count", "offset_counts"):
        text = table["dif"][name]
        if not text:
            continue
        try:
            dif[name] = re.compile(text)
        except re.error as exc:
            raise ConfigError(f"not a regular expression ({exc})", file, f"dif.{name}") from None
        if "value" not in dif[name].groupindex:
            raise ConfigError("the regular expression needs a group named 'value', "
                              "as in (?P<value>...)", file, f"dif.{name}")
    try:
        dtype = np.dtype(table["dif"]["sample_format"])
    except TypeError:
        dtype = None
    if dtype is None or dtype.kind not in "iu":
        raise ConfigError(f"expected a numpy integer dtype such as '<i2' or 'u1', got "
                          f"{table['dif']['sample_format']!r}", file, "dif.sample_format")
    if table["model"]["idn_pattern"]:
        try:
            re.compile(table["model"]["idn_pattern"])
        except re.error as exc:
            raise ConfigError(f"not a regular expression ({exc})", file,
                              "model.idn_pattern") from None
    return CommandTable(file, table["model"], commands, dif, dtype,
                        table["dif"]["max_header_bytes"])


_OPTIONS = {
    "resource": Field(str, doc="tcp://host:port or a VISA resource name"),
    "commands": Field((str, Path, type(None)), doc="command table file"),
    "fs": Field(float, minimum=0, exclusive=True, maximum=MAX_FS, doc="sampling rate, Hz"),
    "record_length": Field(int, minimum=16, maximum=1 << 26, doc="samples per frame"),
    "input_range": Field(float, minimum=0, exclusive=True, doc="full scale, ± m/s²"),
    "frames": Field((int, type(None)), minimum=0, doc="frames to acquire, None = endless"),
    "timeout": Field(float, minimum=0, exclusive=True, maximum=3600.0, doc="reply timeout, s"),
    "transport": Field(str, choices=("auto", "socket", "visa")),
    "backend": Field(str, doc="pyvisa backend"),
    "retries": Field(int, minimum=0, maximum=1_000_000,
                     doc="reconnect attempts after a lost link"),
    "backoff": Field(float, minimum=0, maximum=3600.0,
                     doc="first reconnect delay, s (doubles each attempt)"),
    "backoff_max": Field(float, minimum=0, maximum=3600.0, doc="longest reconnect delay, s"),
    "tacho_range": Field(float, minimum=0, exclusive=True, maximum=1000.0,
                         doc="full scale of a tachometer input, ± V"),
    "pulses_per_rev": Field(int, minimum=1, maximum=10_000,
                            doc="tachometer pulses per revolution"),
}


class MTX1054Source(Source):
    """Frames of a Metrix MTX 1054 oscilloscope as Blocks in m/s².

    Parameters
    ----------
    resource : str
        ``tcp://host:port`` (raw socket) or a VISA resource name
        (``TCPIP0::host::5025::SOCKET``, ``USB0::…::INSTR``, ``ASRL1::INSTR``).
    channels : mapping of str to int, or sequence of str
        Channel name -> instrument input (from 1); a sequence names inputs 1, 2, …
        Default ``{"vs": 1}``.
    tacho : mapping of str to int, optional
        Tachometer channels: name -> instrument input, delivered in volts (kind
        ``"tacho"``), for the rig's shaft speed (`monitor.detection.operating`).
    tacho_range : float
        Full scale of a tachometer input, ± V (a 0/5 V TTL pulse train fits ±10 V).
    pulses_per_rev : int
        Tachometer pulses per revolution of its shaft.
    sensitivity : float or mapping of str to float
        Sensor sensitivity, V per m/s² (default AS-065, 100 mV/g), one for all channels or
        one per channel name.
    fs : float
        Sampling rate, Hz; the timebase is set so a frame of `record_length` samples fills
        the screen.
    record_length : int
        Samples per frame.
    input_range : float
        Full scale of the input, ± m/s² (sets the vertical scale through the sensitivity).
    frames : int or None
        Frames to acquire before the iteration ends; None acquires until closed.
    timeout : float
        Reply timeout, s (an acquisition may take its frame duration on top).
    commands : str or Path, optional
        Command table file; default the shipped MTX 1054 table.
    transport : {"auto", "socket", "visa"}
        Link type (see `drivers.scpi.open_transport`).
    backend : str
        pyvisa backend for VISA resources, ``"@py"`` by default.
    retries : int
        Reconnect attempts after a lost link before giving up.
    backoff, backoff_max : float
        First reconnect delay and its cap, s; the delay doubles with each failed attempt.
    """

    kind = "mtx1054"

    def __init__(self, resource: str, channels: Mapping[str, int] | Sequence[str] | None = None,
                 sensitivity: float | Mapping[str, float] = AS065_SENSITIVITY,
                 fs: float = 10_000.0, record_length: int = 20_000, input_range: float = 50.0,
                 frames: int | None = None, timeout: float = 2.0,
                 commands: str | Path | None = None, transport: str = "auto",
                 backend: str = "@py", retries: int = 5, backoff: float = 0.5,
                 backoff_max: float = 8.0, tacho: Mapping[str, int] | None = None,
                 tacho_range: float = 10.0, pulses_per_rev: int = 1):
        super().__init__()
        where = f"mtx1054 {resource}"
        try:
            opts = check(dict(resource=resource, commands=commands, fs=fs,
                              record_length=record_length, input_range=input_range,
                              frames=frames, timeout=timeout, transport=transport,
                              backend=backend, retries=retries, backoff=backoff,
                              backoff_max=backoff_max, tacho_range=tacho_range,
                              pulses_per_rev=pulses_per_rev), _OPTIONS)
        except ConfigError as exc:
            raise SourceConfigError(f"option {exc.key}: {exc.message}", where=where) from None
        self.resource = resource
        self.fs, self.record_length = opts["fs"], opts["record_length"]
        self.input_range, self.frames = opts["input_range"], opts["frames"]
        self.timeout, self.transport = opts["timeout"], opts["transport"]
        self.backend = opts["backend"]
        self.retries, self.backoff = opts["retries"], opts["backoff"]
        self.backoff_max = opts["backoff_max"]
        try:
            self.table = load_commands(commands)
        except ConfigError as exc:
            raise SourceConfigError(f"option commands: {exc}", where=where) from None
        vibration = self._channel_map(channels, where)
        self._sens = self._sensitivities(sensitivity, vibration, where)
        tachos = {} if tacho is None else self._channel_map(tacho, where, "tacho")
        self._inputs = {**vibration, **tachos}
        if len(set(self._inputs.values())) != len(self._inputs) or \
                len(self._inputs) != len(vibration) + len(tachos):
            raise SourceConfigError(f"option tacho: {tacho!r} names an input or a channel of "
                                    f"option channels {vibration!r}", where=where)
        # volts per unit, and ± full scale in volts, of every input
        self._sens.update(dict.fromkeys(tachos, 1.0))
        self._volts = {**{n: self.input_range * self._sens[n] for n in vibration},
                       **dict.fromkeys(tachos, opts["tacho_range"])}
        bits = self.table.model["adc_bits"]
        self._specs = tuple(
            ChannelSpec(name, "vs", self.fs, "m/s^2", self._sens[name], self.input_range, bits)
            for name in vibration) + tuple(
            ChannelSpec(name, "tacho", self.fs, "V", None, opts["tacho_range"], bits,
                        pulses_per_rev=opts["pulses_per_rev"]) for name in tachos)
        self.idn = ""
        self._link: Transport | None = None
        self._t_open = 0.0
        self._t_last = 0.0
        self._seq = dict.fromkeys(self._inputs, 0)

    def _channel_map(self, channels, where: str, option: str = "channels") -> dict[str, int]:
        if channels is None:
            channels = {"vs": 1}
        elif isinstance(channels, str) or not isinstance(channels, (Mapping, Sequence)):
            raise SourceConfigError(f"option {option}: expected a mapping name -> input or a "
                                    f"list of names, got {channels!r}", where=where)
        elif not isinstance(channels, Mapping):
            channels = {name: i + 1 for i, name in enumerate(channels)}
        n = self.table.model["inputs"]
        if not channels:
            raise SourceConfigError(f"option {option}: no channel configured", where=where)
        for name, inp in channels.items():
            if not isinstance(name, str) or isinstance(inp, bool) or not isinstance(inp, int) \
                    or not 1 <= inp <= n:
                raise SourceConfigError(f"option {option}: {name!r} -> {inp!r}; expected a name "
                                        f"and an input 1..{n}", where=where)
        if len(set(channels.values())) != len(channels):
            raise SourceConfigError(f"option {option}: an input is used twice in {channels!r}",
                                    where=where)
        return dict(channels)

    @staticmethod
    def _sensitivities(sensitivity, names, where: str) -> dict[str, float]:
        per = sensitivity if isinstance(sensitivity, Mapping) else \
            dict.fromkeys(names, sensitivity)
        missing = set(names) - set(per)
        if missing or set(per) - set(names):
            raise SourceConfigError(f"option sensitivity: expected one value for each of "
                                    f"{sorted(names)}, got {sorted(per)}", where=where)
        out = {}
        for name, s in per.items():
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0 < s < math.inf:
                raise SourceConfigError(f"option sensitivity: {name!r} -> {s!r}; expected "
                                        f"V per m/s² > 0", where=where)
            out[name] = float(s)
        return out

    @property
    def channels(self) -> tuple[ChannelSpec, ...]:
        return self._specs

    # -- link ------------------------------------------------------------------------------

    def _open(self) -> None:
        self._t_open = time.monotonic()
        self._t_last = 0.0
        self._connect()

    def _close(self) -> None:
        self._drop_link()

    def _drop_link(self) -> None:
        if self._link is not None:
            link, self._link = self._link, None
            link.close()

    def _connect(self) -> None:
        """Open the link, identify and configure the instrument."""
        link = open_transport(self.resource, self.timeout, self.transport, self.backend)
        self._link = link
        try:
            self._configure(link)
        except BaseException:
            self._drop_link()
            raise

    def _configure(self, link: Transport) -> None:
        t, model = self.table, self.table.model
        self.idn = link.query(t.format("identify")).strip()
        if model["idn_pattern"] and not re.search(model["idn_pattern"], self.idn):
            raise SourceConfigError(
                f"{t.commands['identify']!r} answered {self.idn!r}, which does not match "
                f"idn_pattern {model['idn_pattern']!r} of {t.path}: not a {model['name']}?",
                where=self.resource)
        steps = [t.format("clear_status")] + list(t.commands["setup"])
        for name, inp in self._inputs.items():
            vpd = self._volts[name] / (model["vertical_divisions"] / 2)
            steps += [t.format("channel_on", channel=inp),
                      t.format("vertical_scale", channel=inp, volts_per_div=_num(vpd))]
        spd = self.record_length / self.fs / model["horizontal_divisions"]
        steps += [t.format("timebase", seconds_per_div=_num(spd)),
                  t.format("record_length", points=self.record_length)]
        for cmd in steps:
            if cmd:
                link.write(cmd)
                self._check_errors(link, cmd)

    def _check_errors(self, link: Transport, after: str) -> None:
        """Drain the error queue; raise `InstrumentError` naming ``after`` if it held any."""
        errors = self._drain(link)
        if errors:
            raise InstrumentError(f"instrument reported {'; '.join(errors)} after {after!r}",
                                  where=self.resource)

    def _drain(self, link: Transport) -> list[str]:
        query = self.table.commands["error_query"]
        errors = []
        for _ in range(MAX_QUEUED_ERRORS):
            reply = link.query(query)
            m = _ERROR_REPLY.match(reply)
            if m is None:
                raise SourceFormatError(f"reply {reply!r} to {query!r} is not '<code>,<text>'",
                                        where=self.resource)
            if int(m[1]) == 0:
                return errors
            errors.append(f"{int(m[1])} {m[2]!r}")
        return errors

    # -- frames ----------------------------------------------------------------------------

    def _blocks(self) -> Iterator[Block]:
        done, failures = 0, 0
        while self._is_open and (self.frames is None or done < self.frames):
            try:
                if self._link is None:
                    self._connect()
                blocks = self._frame(self._link)
            except SourceConnectionError as exc:
                self._drop_link()
                if not self._is_open:  # closed while waiting for the instrument
                    return
                failures += 1
                if failures > self.retries:
                    raise SourceConnectionError(
                        f"{exc.message} (gave up after {self.retries} reconnect attempts)",
                        where=exc.where) from None
                time.sleep(min(self.backoff * 2 ** (failures - 1), self.backoff_max))
                continue
            failures = 0
            done += 1
            yield from blocks

    def _frame(self, link: Transport) -> list[Block]:
        """Arm, wait and fetch every configured input of one frame."""
        t = self.table
        link.write(t.format("arm"))
        link.query(t.format("wait"), timeout=self.timeout + self.record_length / self.fs)
        t_done = time.monotonic() - self._t_open
        waves = {name: self._fetch(link, t.format("fetch", channel=inp), name)
                 for name, inp in self._inputs.items()}
        duration = max(w[1].size / w[0] for w in waves.values())
        t0 = max(t_done - duration, self._t_last)
        self._t_last = t0 + duration
        blocks = []
        for name, (fs, samples) in waves.items():
            blocks.append(Block(name, t0, fs, samples, self._seq[name], new_segment=True))
            self._seq[name] += 1
        return blocks

    def _fetch(self, link: Transport, cmd: str, name: str) -> tuple[float, np.ndarray]:
        """One DIF waveform: (sampling rate in Hz, samples in m/s²)."""
        t = self.table
        link.write(cmd)
        header = link.read_until(b"#", t.max_header_bytes).decode("ascii", errors="replace")
        # A frame far longer than the one configured is a corrupt length, not a waveform.
        data = link.read_block(limit=_BLOCK_SLACK * self.record_length * t.dtype.itemsize)
        link.read_line()  # the rest of the DIF reply after the block, up to its terminator
        # The whole reply is read before it is judged, so the error queue can be asked.
        values = {}
        for key, rx in t.dif.items():
            m = rx.search(header)
            if m is None:
                self._bad_reply(link, cmd, f"DIF header {header[:200]!r} lacks {key} "
                                           f"(dif.{key} of {t.path})")
            try:
                values[key] = float(m["value"])
            except ValueError:
                self._bad_reply(link, cmd, f"DIF {key} {m['value']!r} is not a number")
        if len(data) % t.dtype.itemsize:
            self._bad_reply(link, cmd, f"block of {len(data)} bytes is not a whole number of "
                                       f"{t.dtype.itemsize}-byte counts")
        counts = np.frombuffer(data, dtype=t.dtype)
        if counts.size == 0:
            self._bad_reply(link, cmd, "the block holds no counts")
        vpc, offset = values["volts_per_count"], values.get("offset_counts", 0.0)
        if not 0 < vpc <= MAX_VOLTS_PER_COUNT:
            self._bad_reply(link, cmd, f"DIF volts per count {vpc:g} is not in "
                                       f"(0, {MAX_VOLTS_PER_COUNT:g}] V")
        if not abs(offset) <= MAX_OFFSET_COUNTS:
            self._bad_reply(link, cmd, f"DIF offset {offset:g} counts is beyond "
                                       f"±{MAX_OFFSET_COUNTS:g}")
        if "sample_count" in values and values["sample_count"] != counts.size:
            self._bad_reply(link, cmd, f"DIF header announces {values['sample_count']:g} samples,"
                                       f" the block holds {counts.size}")
        dt = values["sample_interval"]
        if not dt > 0 or abs(1.0 / (dt * self.fs) - 1.0) > 1e-3:
            raise SourceConfigError(
                f"instrument samples at {1.0 / dt if dt > 0 else 0.0:g} Hz, not the configured "
                f"fs={self.fs:g} Hz (reply to {cmd!r}); choose an fs its timebase offers",
                where=self.resource)
        volts = (counts.astype(np.float64) - offset) * vpc
        return 1.0 / dt, volts / self._sens[name]

    def _bad_reply(self, link: Transport, cmd: str, what: str):
        """Raise for a reply that is not a waveform, with what the error queue says."""
        try:
            queue = "; ".join(self._drain(link)) or "empty"
        except SourceError as exc:
            queue = f"unreadable ({exc.message})"
        self._drop_link()
        raise SourceFormatError(f"reply to {cmd!r} is not a waveform: {what}; instrument "
                                f"error queue: {queue}", where=self.resource)


def _num(x: float) -> str:
    """A number as an instrument reads it: 6 significant digits, no float noise."""
    return f"{x:.6g}"
