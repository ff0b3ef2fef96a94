"""Recorded files as a stream of Blocks (registry kind ``replay``).

Formats, by suffix: ``.wav`` (PCM 16/24/32, float), text (``.csv``, ``.txt``, ``.tsv``,
``.dat``; also gzipped, ``.csv.gz``), ``.npy``/``.npz``, ``.tdms``,
``.uff``/``.unv`` (type 58) and AEwin ``.dta`` (each waveform a segment); see
`drivers.formats`. Files are read a second of stream at a time (`READ_SECONDS`), so one
larger than memory replays in bounded memory; the blocks of a read are views of one array.
A sidecar ``<file>.toml`` or a manifest ``.toml`` listing several files gives what a file
lacks (sampling rate, channel names, kinds, units, sensitivity) and the labels of what it
shows (`drivers.manifest`).

Stream time: the first recording starts at its own file time (0 s for most formats); each
further recording, and each pass when looping, starts where the previous one ended. Every
recording starts a new segment; so does a gap inside one (CSV time column, AE hits).
`timeline` maps stream time back to recordings and their labels: with it an alarm at stream
time t is a detection when ``span_at(t).defect_at(t)`` (delay ``t - span.onset``) and a
false alarm when that is False; ``healthy_time`` sums to the hours false alarms are per.

Examples
--------
>>> with ReplaySource("runs/manifest.toml", speed=1.0) as src:   # doctest: +SKIP
...     for block in src:
...         span = src.span_at(block.t0)
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from monitor.errors import ConfigError
from monitor.schema import Field, check

from . import manifest
from .base import Block, ChannelSpec, Source, SourceConfigError, SourceFormatError
from .formats import MAX_FS, MIN_FS, Reader, open_reader
from .manifest import ChannelMap, Labels, Recording

_OPTIONS = {
    "path": Field((str, Path), doc="a recording or a manifest"),
    "block_size": Field(int, minimum=1, maximum=1 << 24, doc="samples per Block"),
    "speed": Field((float, type(None)), minimum=0, exclusive=True,
                   doc="× real time; None as fast as possible"),
    "loop": Field(bool),
    "channels": Field((list, tuple, type(None)), doc="names of the channels to replay"),
    "fs": Field((float, type(None)), minimum=MIN_FS, maximum=MAX_FS, doc="Hz"),
    "channel_map": Field((list, tuple, type(None)),
                         doc="what the file's channels are, as a sidecar's [[channels]]"),
}


@dataclass
class Span:
    """Where one pass over a recording lies in stream time.

    Attributes
    ----------
    recording : Recording
    t_start : float
        Stream time of the recording's file time 0, s.
    t_end : float or None
        Stream time just after its last sample, s; None while it is being replayed.
    """

    recording: Recording
    t_start: float
    t_end: float | None = None

    @property
    def labels(self) -> Labels | None:
        return self.recording.labels

    @property
    def onset(self) -> float | None:
        """Stream time from which the labelled defect is present, s (None if healthy)."""
        lab = self.labels
        if lab is None or lab.condition != "defect":
            return None
        return self.t_start + lab.onset

    @property
    def healthy_time(self) -> float | None:
        """Stream time of this span labelled healthy, s (for false alarms per hour).

        None while the span is being replayed or when it has no labels.
        """
        if self.labels is None or self.t_end is None:
            return None
        onset = self.onset
        return (self.t_end if onset is None else min(onset, self.t_end)) - self.t_start

    def defect_at(self, t: float) -> bool | None:
        """Whether the labelled defect is present at stream time ``t`` (None: unlabelled)."""
        return None if self.labels is None else self.labels.defect_at(t - self.t_start)


@dataclass(frozen=True)
class _Route:
    column: int
    spec: ChannelSpec
    gain: float  # file value -> units


def _routes(rec: Recording, reader: Reader) -> list[_Route]:
    """Map the reader's columns through the recording's channel table to stream channels."""
    cols = reader.columns
    where = str(rec.path)
    names = [c.name for c in cols]
    maps = rec.channels if rec.channels is not None else tuple(
        ChannelMap(column=k) for k in range(len(cols)))
    out = []
    for i, m in enumerate(maps):
        key = m.column if m.column is not None else i
        if isinstance(key, int):
            if not 0 <= key < len(cols):
                raise SourceConfigError(f"channel {i}: column {key} out of range; the file has "
                                        f"{len(cols)} channels ({', '.join(names)}); see "
                                        f"{manifest.README}", where)
            k = key
        elif key in names:
            k = names.index(key)
        else:
            raise SourceConfigError(f"channel {i}: no column {key!r}; the file has "
                                    f"{', '.join(names)}; see {manifest.README}", where)
        col = cols[k]
        kind = m.kind or col.kind or "vs"
        if m.sensitivity is not None:
            units = m.units or ("m/s^2" if kind == "vs" else None)
            if units is None:
                raise SourceConfigError(f"channel {i}: give the units the sensitivity "
                                        "converts to", where)
        else:
            units = m.units or col.units or "V"
        spec = ChannelSpec(m.name or col.name, kind, col.fs, units, m.sensitivity,
                           m.input_range, m.adc_bits, m.pulses_per_rev)
        out.append(_Route(k, spec, float(col.scale * m.scale / (m.sensitivity or 1.0))))
    return out


#: The file dtypes `_scaled` takes as they are; others are converted to float64 first.
_SCALED = tuple(np.dtype(t) for t in ("float32", "float64", "int16", "int32"))


#: Stream time a replay reads and scales at once, s, and at most this many samples of a
#: channel (16 MiB as float64): its blocks are views of the one array, so a consumer that
#: joins consecutive blocks again (the monitor's runs) needs no copy.
READ_SECONDS = 1.0
READ_SAMPLES = 1 << 21


@nb.njit(cache=True, nogil=True)  # once a read, not once a block: letting go of the GIL
def _scaled(values, gain, block_size):  # and waiting for it again is paid once a second
    """``values`` as float64 samples times ``gain``, and how many of them are not finite in
    each block of ``block_size`` (`drivers.Block.n_nonfinite`): the cast, the scaling and
    the counts in one pass."""
    out = np.empty(values.size)
    bad = np.zeros(max(1, -(-values.size // block_size)), np.int64)  # 0 samples: 1 block
    for b in range(bad.size):
        finite = 0
        stop = min(values.size, (b + 1) * block_size)
        for i in range(b * block_size, stop):
            out[i] = np.float64(values[i]) * gain
            finite += abs(out[i]) < np.inf
        bad[b] = stop - b * block_size - finite
    return out, bad


def _samples(values: np.ndarray, gain: float, block_size: int) -> tuple[np.ndarray, np.ndarray]:
    """`_scaled` of a chunk's values, whatever their dtype and layout."""
    if values.dtype not in _SCALED:
        values = values.astype(np.float64)
    return _scaled(np.ascontiguousarray(values), gain, block_size)


class _Pacer:
    """Sleeps so stream time advances at ``speed`` × wall time (None: no waiting)."""

    def __init__(self, speed: float | None):
        self.speed = speed
        self._origin: tuple[float, float] | None = None

    def wait(self, t: float) -> None:
        if self.speed is None:
            return
        now = time.monotonic()
        if self._origin is None:
            self._origin = (now, t)
        delay = self._origin[0] + (t - self._origin[1]) / self.speed - now
        if delay > 0:
            time.sleep(delay)


class ReplaySource(Source):
    """Replay recorded files as Blocks.

    Parameters
    ----------
    path : str or Path
        A recording (with its optional sidecar ``<file>.toml``) or a manifest ``.toml``.
    block_size : int
        Samples per Block (a DTA waveform is one Block whatever its length).
    speed : float, optional
        None replays as fast as possible; 1.0 in real time; k at k × real time.
    loop : bool
        Start over after the last recording (stream time keeps increasing).
    channels : sequence of str, optional
        Replay only these channels (names after the manifest's mapping).
    fs : float, optional
        Sampling rate, Hz, for files that record none and have no sidecar saying it.
    channel_map : sequence of dict, optional
        What the files' channels are (tables of a sidecar's ``[[channels]]``: ``column``,
        ``name``, ``kind``, ``units``, …), in place of their sidecars' or manifest's.
    """

    kind = "replay"

    def __init__(self, path: str | Path, block_size: int = 16384, speed: float | None = None,
                 loop: bool = False, channels: Sequence[str] | None = None,
                 fs: float | None = None, channel_map: Sequence[dict] | None = None):
        super().__init__()
        try:
            check(dict(path=path, block_size=block_size, speed=speed, loop=loop,
                       channels=channels, fs=fs, channel_map=channel_map), _OPTIONS)
        except ConfigError as exc:
            raise SourceConfigError(f"option {exc.key}: {exc.message}", where=f"replay {path}"
                                    ) from None
        if not str(path):
            raise SourceConfigError("option path: expected a file, got ''", where="replay")
        if channels is not None and not all(isinstance(c, str) for c in channels):
            raise SourceConfigError(f"option channels: expected a list of names, got "
                                    f"{channels!r:.80}", where=f"replay {path}")
        self.path = Path(path)
        self.block_size, self.loop = block_size, loop
        self.speed = None if speed is None else float(speed)
        self.fs = None if fs is None else float(fs)
        self.realtime = speed is not None
        self._wanted = tuple(channels) if channels is not None else None
        try:
            self.recordings: tuple[Recording, ...] = manifest.load(self.path)
        except ConfigError as exc:
            raise SourceConfigError(str(exc)) from None
        if channel_map is not None:
            try:
                maps = manifest.channel_maps(
                    [check(m, manifest.CHANNEL_SPEC, prefix=f"channel_map[{i}]")
                     if isinstance(m, dict) else m for i, m in enumerate(channel_map)],
                    None, "channel_map")
            except ConfigError as exc:
                raise SourceConfigError(f"option {exc.key}: {exc.message}",
                                        where=f"replay {path}") from None
            self.recordings = tuple(dataclasses.replace(r, channels=maps)
                                    for r in self.recordings)
        #: spans of stream time, one per recording replayed so far
        self.timeline: list[Span] = []
        self._routes: list[list[_Route]] = []
        self._reader: Reader | None = None

    @property
    def channels(self) -> tuple[ChannelSpec, ...]:
        """The replayed channels (read from the files' headers on first use)."""
        self.open()
        return tuple(r.spec for r in self._routes[0])

    def _open(self) -> None:
        self._routes = []
        for rec in self.recordings:
            with self._open_reader(rec) as reader:
                routes = _routes(rec, reader)
            if self._wanted is not None:
                known = [r.spec.name for r in routes]
                missing = [n for n in self._wanted if n not in known]
                if missing:
                    raise SourceConfigError(f"no channel {missing[0]!r}; channels: "
                                            f"{', '.join(known)}", str(rec.path))
                routes = [r for r in routes if r.spec.name in self._wanted]
            if self._routes and [r.spec for r in routes] != [r.spec for r in self._routes[0]]:
                raise SourceConfigError(
                    "channels differ from the first recording's: "
                    f"{[r.spec for r in routes]} vs {[r.spec for r in self._routes[0]]}",
                    str(rec.path))
            self._routes.append(routes)

    def prepare(self) -> None:
        for dtype in _SCALED:
            _scaled(np.zeros(1, dtype), 1.0, 1)

    def _open_reader(self, rec: Recording) -> Reader:
        fs = rec.fs if rec.fs is not None else self.fs
        return open_reader(rec.path, fs=fs)

    def _close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def span_at(self, t: float) -> Span | None:
        """The span of recording that stream time ``t`` falls in, if any."""
        for span in reversed(self.timeline):
            if span.t_start <= t and (span.t_end is None or t < span.t_end):
                return span
        return None

    def _blocks(self) -> Iterator[Block]:
        pacer = _Pacer(self.speed)
        seq = {r.spec.name: 0 for r in self._routes[0]}
        base = 0.0
        while True:
            produced = False
            for rec, routes in zip(self.recordings, self._routes, strict=True):
                by_column = {r.column: r for r in routes}
                started: set[int] = set()
                span = Span(rec, base)
                self.timeline.append(span)
                end, samples = base, 0
                self._reader = self._open_reader(rec)
                size, whole = self.block_size, self._reader.whole
                fs = max((r.spec.fs for r in routes), default=0.0)
                rows = size * max(1, int(min(READ_SECONDS * fs, READ_SAMPLES) // size))
                try:
                    for chunk in self._reader.chunks(rows):
                        route = by_column.get(chunk.column)
                        if route is None:
                            continue
                        step = max(chunk.values.size, 1) if whole else size
                        x, bad = _samples(chunk.values, route.gain, step)
                        name, rate = route.spec.name, route.spec.fs
                        fresh = chunk.new_segment or chunk.column not in started
                        started.add(chunk.column)
                        samples += x.size
                        for i in range(bad.size):
                            block = Block(name, base + chunk.t0 + i * step / rate, rate,
                                          x[i * step:(i + 1) * step], seq[name],
                                          fresh and i == 0, int(bad[i]))
                            seq[name] += 1
                            end = max(end, block.t_end)
                            pacer.wait(block.t_end)
                            yield block
                finally:
                    self._close()
                if samples == 0:
                    raise SourceFormatError("no samples in the replayed channels",
                                            str(rec.path))
                span.t_end = base = end
                produced = produced or bool(started)
            if not (self.loop and produced):
                return
