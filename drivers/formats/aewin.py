"""Mistras AEwin ``.DTA`` files: an incremental parser of the message stream and a reader.

A DTA file is a stream of messages: a 2-byte little-endian length (of what follows), a 1-byte
id, the body. Ids 40–49 carry a second id byte. The messages used here:

====  ==========================================================================
id    meaning
====  ==========================================================================
7     test label / user comment (ASCII)
99    date and time of the test start (ASCII, ``"Thu May 27 10:53:54 2021\\n"``)
42    hardware setup: sub-messages 5 (hit feature list), 6 (time-driven feature list),
      23 (gain, dB), 173/42 (waveform setup: sample rate in kHz, trigger delay, max input)
23    gain change during the test
1     hit: time of test, channel, the hit features of sub-message 5
2, 3  time-driven / user-forced sample data
173   sub-id 1: waveform, int16 samples, V = s·max_input/(10^(gain_dB/20)·32768)
128   resume (start), 129 stop, 130 pause, 15 abort
====  ==========================================================================

Times of test are 6-byte unsigned counts of 0.25 µs. Feed bytes in any pieces to
`DTAParser.feed`; a message is parsed once it is complete, so a file still being written can
be followed.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from types import MappingProxyType

import numpy as np

from drivers.base import SourceConfigError, SourceFormatError

from . import Chunk, Column, Reader

TICK = 0.25e-6  # s per count of the time of test

#: hit feature id -> (name, struct code, scale to the unit, unit)
HIT_FEATURES: dict[int, tuple[str, str, float, str]] = {
    1: ("rise_time", "H", 1e-6, "s"),
    2: ("counts_to_peak", "H", 1.0, "1"),
    3: ("counts", "H", 1.0, "1"),
    4: ("energy", "H", 1.0, "energy counts"),
    5: ("duration", "I", 1e-6, "s"),
    6: ("amplitude", "B", 1.0, "dB_AE"),
    8: ("asl", "B", 1.0, "dB_AE"),
    9: ("gain", "B", 1.0, "dB"),
    10: ("threshold", "B", 1.0, "dB_AE"),
    12: ("lost_hits", "I", 1.0, "1"),
    13: ("average_frequency", "H", 1e3, "Hz"),
    17: ("rms", "H", 2e-4, "V"),
    18: ("reverberation_frequency", "H", 1e3, "Hz"),
    19: ("initiation_frequency", "H", 1e3, "Hz"),
    20: ("signal_strength", "I", 3.05e-12, "V·s"),
    21: ("abs_energy", "f", 9.31e-22, "J"),
    23: ("frequency_centroid", "H", 1e3, "Hz"),
    24: ("peak_frequency", "H", 1e3, "Hz"),
}

_NO_FEATURES: Mapping[str, float] = MappingProxyType({})
_CONTROL = {128: "resume", 129: "stop", 130: "pause", 15: "abort"}
_U16 = struct.Struct("<H")
_WFM_SETUP = struct.Struct("<HBHHBHHHHHhHH")  # 173/42 body after its sub-id: 24 bytes


@dataclass(frozen=True, slots=True)
class WaveformSetup:
    """How one channel records waveforms (sub-message 173/42).

    Attributes
    ----------
    channel : int
    fs : float
        Sampling rate, Hz.
    delay : int
        Trigger delay in samples; negative is pre-trigger.
    length : int
        Samples per waveform.
    max_input : float
        Full-scale input, V.
    """

    channel: int
    fs: float
    delay: int
    length: int
    max_input: float


@dataclass(frozen=True)
class Setup:
    """The acquisition setup as far as the stream has defined it."""

    offset: int
    hit_features: tuple[int, ...] = ()
    demand_features: tuple[int, ...] = ()
    demand_parametrics: tuple[int, ...] = ()
    gains: dict[int, float] = field(default_factory=dict)
    waveforms: dict[int, WaveformSetup] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class StartTime:
    """Date and time of the test start (message 99); `time` is local, naive."""

    offset: int
    time: datetime | None
    text: str


@dataclass(frozen=True, slots=True)
class Label:
    """Test label or user comment (message 7)."""

    offset: int
    text: str


@dataclass(frozen=True, slots=True)
class Hit:
    """An AE hit: time of test (s), channel, features in the units of `HIT_FEATURES`."""

    offset: int
    t: float
    channel: int
    features: dict[str, float]


@dataclass(frozen=True, slots=True)
class TimeDriven:
    """Time-driven or user-forced sample data: parametrics (raw) and per-channel features."""

    offset: int
    t: float
    parametrics: dict[int, int]
    channels: dict[int, Mapping[str, float]]


@dataclass(frozen=True, slots=True)
class Waveform:
    """A recorded waveform.

    Attributes
    ----------
    offset : int
        Byte offset of its message.
    t : float
        Time of test of the trigger (the hit time), s.
    channel : int
    fs : float
        Sampling rate, Hz.
    t0 : float
        Time of the first sample, s (``t + delay / fs``).
    samples : ndarray of float64
        Volts at the sensor.
    """

    offset: int
    t: float
    channel: int
    fs: float
    t0: float
    samples: np.ndarray


@dataclass(frozen=True, slots=True)
class Control:
    """Resume (start), stop, pause or abort of the test at time of test `t` (s)."""

    offset: int
    t: float
    action: str


def _tot(buf, i: int) -> float:
    return int.from_bytes(buf[i:i + 6], "little") * TICK


class DTAParser:
    """Incremental parser of an AEwin DTA message stream.

    Parameters
    ----------
    where : str
        Name of the stream (the file path) used in error messages.

    Examples
    --------
    >>> p = DTAParser("run.DTA")
    >>> records = p.feed(first_bytes) + p.feed(more_bytes)   # doctest: +SKIP
    >>> p.close()                                            # doctest: +SKIP
    """

    def __init__(self, where: str = "<stream>"):
        self.where = where
        self.offset = 0  # absolute offset of the first unparsed byte
        self._buf = b""
        self.setup = Setup(offset=-1)
        self.start_time: StartTime | None = None
        self._hit_struct: struct.Struct | None = None
        self._hit_names: tuple[str, ...] = ()
        self._hit_scales: tuple[float, ...] = ()
        self._demand: tuple = ((), [], struct.Struct("<B"))

    @property
    def pending(self) -> int:
        """Bytes received but not yet forming a complete message."""
        return len(self._buf)

    def feed(self, data: bytes) -> list:
        """Add ``data`` to the stream; return the records of every message it completed."""
        buf = self._buf + data if self._buf else data
        out: list = []
        i, n = 0, len(buf)
        while n - i >= 2:
            length = _U16.unpack_from(buf, i)[0]
            if n - i - 2 < length:
                break
            self._message(buf, i + 2, length, self.offset + i, out)
            i += 2 + length
        self.offset += i
        self._buf = bytes(buf[i:])
        return out

    def close(self) -> None:
        """End of stream; a partial message left over means the file was truncated."""
        if self._buf:
            need = (f"{_U16.unpack_from(self._buf, 0)[0] + 2}" if len(self._buf) >= 2
                    else "at least 2")
            raise SourceFormatError(f"truncated message: {len(self._buf)} of {need} bytes",
                                    self.where, self.offset)

    def _fail(self, message: str, offset: int):
        raise SourceFormatError(message, self.where, offset)

    def _message(self, buf, i: int, length: int, offset: int, out: list) -> None:
        if length == 0:
            self._fail("impossible message length 0 (no id)", offset)
        mid = buf[i]
        if mid == 0:
            self._fail("illegal message id 0", offset)
        end = i + length
        i += 1
        if 40 <= mid <= 49:
            if length < 2:
                self._fail(f"impossible length {length} for message id {mid}", offset)
            i += 1
        if mid == 173:
            if length < 2:
                self._fail("impossible length 1 for message id 173", offset)
            if buf[i] == 1:
                out.append(self._waveform(buf, i + 1, end, offset))
        elif mid == 1:
            out.append(self._hit(buf, i, end, offset))
        elif mid in (2, 3):
            out.append(self._time_driven(buf, i, end, offset))
        elif mid in _CONTROL:
            if end - i < 6:
                self._fail(f"impossible length {length} for message id {mid}", offset)
            out.append(Control(offset, _tot(buf, i), _CONTROL[mid]))
        elif mid == 42:
            out.append(self._setup(buf, i + 2, end, offset))
        elif mid == 23:
            out.append(self._set_gain(buf, i, end, offset))
        elif mid == 99:
            text = bytes(buf[i:end]).decode("ascii", "replace").strip("\x00")
            try:
                when = datetime.strptime(text.strip(), "%a %b %d %H:%M:%S %Y")
            except ValueError:
                when = None
            self.start_time = StartTime(offset, when, text)
            out.append(self.start_time)
        elif mid == 7:
            out.append(Label(offset, bytes(buf[i:end]).decode("ascii", "replace").strip("\x00")))

    def _hit(self, buf, i: int, end: int, offset: int) -> Hit:
        st = self._hit_struct
        if st is None:
            self._fail("hit before the hardware setup defined its features", offset)
        if end - i < 7 + st.size:
            self._fail(f"impossible length {end - i + 1} for a hit of {st.size} feature bytes",
                       offset)
        raw = st.unpack_from(buf, i + 7)
        features = {k: v * s for k, v, s in zip(self._hit_names, raw, self._hit_scales,
                                                strict=True)}
        return Hit(offset, _tot(buf, i), buf[i + 6], features)

    def _time_driven(self, buf, i: int, end: int, offset: int) -> TimeDriven:
        if end - i < 6:
            self._fail(f"impossible length {end - i + 1} for time-driven data", offset)
        t = _tot(buf, i)
        i += 6
        pids, feats, st = self._demand
        parametrics, channels = {}, {}
        # A parametric entry is 3 bytes, or 4 with a cycle-counter byte: take the one that
        # leaves whole channel entries.
        for width in (3, 4):
            rest = end - i - width * len(pids)
            if rest >= 0 and rest % st.size == 0:
                for k in range(len(pids)):
                    j = i + width * k
                    parametrics[buf[j]] = int.from_bytes(buf[j + 1:j + width], "little")
                first = i + width * len(pids)
                if not feats:  # channel ids only (the common AEwin default)
                    channels = dict.fromkeys(buf[first:end], _NO_FEATURES)
                    break
                for j in range(first, end, st.size):
                    cid, *raw = st.unpack_from(buf, j)
                    channels[cid] = {f[0]: v * f[2] for f, v in zip(feats, raw, strict=True)}
                break
        return TimeDriven(offset, t, parametrics, channels)

    def _waveform(self, buf, i: int, end: int, offset: int) -> Waveform:
        if end - i < 8 or (end - i - 8) % 2:
            self._fail(f"impossible length {end - i + 2} for a waveform message", offset)
        t, cid = _tot(buf, i), buf[i + 6]
        setup = self.setup.waveforms.get(cid) or self.setup.waveforms.get(0)
        if setup is None:
            self._fail(f"waveform on channel {cid} without a waveform setup", offset)
        gain = self.setup.gains.get(cid)
        if gain is None:
            self._fail(f"waveform on channel {cid} without a gain setting", offset)
        scale = setup.max_input / (10 ** (gain / 20) * 32768.0)
        counts = np.frombuffer(buf, "<i2", (end - i - 8) // 2, i + 8)
        samples = scale * counts.astype(np.float64)
        return Waveform(offset, t, cid, setup.fs, t + setup.delay / setup.fs, samples)

    def _set_gain(self, buf, i: int, end: int, offset: int) -> Setup:
        if end - i < 2:
            self._fail(f"impossible length {end - i + 1} for a gain setting", offset)
        self.setup = replace(self.setup, offset=offset,
                             gains={**self.setup.gains, buf[i]: float(buf[i + 1])})
        return self.setup

    def _setup(self, buf, i: int, end: int, offset: int) -> Setup:
        s = Setup(offset, self.setup.hit_features, self.setup.demand_features,
                  self.setup.demand_parametrics, dict(self.setup.gains),
                  dict(self.setup.waveforms))
        hit, demand, pids = s.hit_features, s.demand_features, s.demand_parametrics
        while i < end:
            if end - i < 3:
                self._fail("hardware setup ends inside a sub-message header", offset)
            lsub = _U16.unpack_from(buf, i)[0]
            j, sub_end = i + 3, i + 2 + lsub
            if lsub == 0 or sub_end > end:
                self._fail(f"impossible length {lsub} of the hardware sub-message at byte "
                           f"{self.offset + i}", offset)
            sid = buf[i + 2]
            need = {5: 1, 6: 1, 23: 2, 173: 1}.get(sid, 0)  # body bytes the sub-id reads
            if sub_end - j < need:
                self._fail(f"hardware sub-message {sid} of {lsub - 1} body bytes at byte "
                           f"{self.offset + i}, expected at least {need}", offset)
            if sid in (5, 6) and j + 1 + buf[j] > sub_end:
                self._fail(f"feature list of {buf[j]} ids overruns its sub-message at byte "
                           f"{self.offset + i}", offset)
            if sid == 5:
                n = buf[j]
                hit = tuple(buf[j + 1:j + 1 + n])
            elif sid == 6:
                n = buf[j]
                demand = tuple(buf[j + 1:j + 1 + n])
                m = buf[j + 1 + n] if j + 1 + n < sub_end else 0
                pids = tuple(buf[j + 2 + n:j + 2 + n + m])
            elif sid == 23:
                s.gains[buf[j]] = float(buf[j + 1])
            elif sid == 173 and buf[j] == 42 and sub_end - j >= 1 + _WFM_SETUP.size:
                (_mvern, _adt, _sets, _slen, cid, hlk, _hits, srate, _tmode, _tsrc, tdly,
                 mxin, _thr) = _WFM_SETUP.unpack_from(buf, j + 1)
                if srate == 0:
                    self._fail(f"waveform setup of channel {cid} has sample rate 0", offset)
                s.waveforms[cid] = WaveformSetup(cid, 1e3 * srate, tdly, 1024 * hlk,
                                                 float(mxin))
            i = sub_end
        for c in hit + demand:
            if c not in HIT_FEATURES:
                self._fail(f"unknown hit feature id {c} in the hardware setup", offset)
        s = Setup(offset, hit, demand, pids, s.gains, s.waveforms)
        self.setup = s
        feats = [HIT_FEATURES[c] for c in hit]
        self._hit_struct = struct.Struct("<" + "".join(f[1] for f in feats))
        self._hit_names = tuple(f[0] for f in feats)
        self._hit_scales = tuple(f[2] for f in feats)
        demand_feats = [HIT_FEATURES[c] for c in demand]
        self._demand = (pids, demand_feats,
                        struct.Struct("<B" + "".join(f[1] for f in demand_feats)))
        return s


class SegmentTracker:
    """Tells whether a waveform continues the previous one of its channel.

    Streaming acquisitions record back-to-back waveforms; those join into one segment when
    the next one starts within half a sample of where the last ended.
    """

    def __init__(self) -> None:
        self._end: dict[int, float] = {}

    def new_segment(self, wf: Waveform) -> bool:
        end = self._end.get(wf.channel)
        self._end[wf.channel] = wf.t0 + wf.samples.size / wf.fs
        return end is None or abs(wf.t0 - end) > 0.5 / wf.fs

    def reset(self) -> None:
        """After a pause or resume nothing continues."""
        self._end.clear()


def channel_name(cid: int) -> str:
    """Name of AE channel ``cid`` in Blocks: ``"ae<cid>"``."""
    return f"ae{cid}"


def file_pieces(path: str | Path, size: int = 1 << 20) -> Iterator[bytes]:
    """The bytes of a file in pieces of ``size``."""
    with open(path, "rb") as fh:
        while data := fh.read(size):
            yield data


class DTAReader(Reader):
    """AEwin DTA file as a `Reader`: each waveform is a chunk of volts.

    The columns are the channels with a waveform setup in the file's hardware setup, which is
    read on opening. Every record is passed to ``on_record`` as it is parsed.

    Parameters
    ----------
    path : str or Path
    fs : float, optional
        Expected sampling rate, Hz; an error if the file records another.
    on_record : callable, optional
        Called with each record (`Hit`, `Waveform`, `Control` …) in stream order.
    pieces : iterator of bytes, optional
        Where the bytes come from; default: the file read in 1 MiB pieces.
    """

    whole = True

    def __init__(self, path: str | Path, fs: float | None = None, on_record=None,
                 pieces: Iterator[bytes] | None = None):
        super().__init__(path)
        self.parser = DTAParser(str(self.path))
        self.on_record = on_record
        self.stopped = False
        self._pieces = iter(pieces) if pieces is not None else file_pieces(self.path)
        self._pending: list = []
        while self.parser.setup.offset < 0:
            data = next(self._pieces, None)
            if data is None:
                self.parser.close()
                raise SourceFormatError("no hardware setup (message 42) before the end of "
                                        "the data", str(self.path), self.parser.offset)
            self._pending += self.parser.feed(data)
        wf = self.parser.setup.waveforms
        if fs is not None and any(abs(w.fs - fs) > 1e-9 * w.fs for w in wf.values()):
            raise SourceConfigError(f"the file records at {sorted({w.fs for w in wf.values()})}"
                                    f" Hz, but {fs:g} Hz was given (--fs, or the source's "
                                    "fs option)", str(self.path))
        self._cids = sorted(wf)
        self.columns = tuple(Column(channel_name(c), wf[c].fs, "V", "ae") for c in self._cids)

    def records(self) -> Iterator:
        """Every record of the stream in order, the ones read on opening first."""
        pending, self._pending = self._pending, []
        for rec in pending:
            yield self._seen(rec)
        for data in self._pieces:
            for rec in self.parser.feed(data):
                yield self._seen(rec)
        self.parser.close()

    def _seen(self, rec):
        if isinstance(rec, Control) and rec.action in ("stop", "abort"):
            self.stopped = True
        if self.on_record is not None:
            self.on_record(rec)
        return rec

    def chunks(self, block_size: int = 0) -> Iterator[Chunk]:
        """One chunk per waveform (``block_size`` is not used: a waveform is never split)."""
        track = SegmentTracker()
        index = {c: k for k, c in enumerate(self._cids)}
        for rec in self.records():
            if isinstance(rec, Waveform):
                if rec.channel not in index:
                    raise SourceFormatError(f"waveform on channel {rec.channel}, which has no "
                                            "waveform setup", str(self.path), rec.offset)
                yield Chunk(index[rec.channel], rec.t0, rec.samples, track.new_segment(rec))
            elif isinstance(rec, Control):
                track.reset()

    def close(self) -> None:
        close = getattr(self._pieces, "close", None)
        if close is not None:
            close()


READER = DTAReader
