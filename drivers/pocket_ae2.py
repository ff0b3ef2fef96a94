"""The Mistras Pocket AE-2 through AEwin's DTA data file (registry kind ``pocket_ae2``).

AEwin writes every hit, time-driven sample and waveform to its ``.DTA`` file as it acquires;
tailing that file is the practical live interface to the instrument. With ``follow=True``
the source polls the file for growth, parses each message once it is complete (a
half-written message waits for its remaining bytes) and ends at the test's stop message or
after ``idle_timeout`` seconds without new bytes.

Waveforms become Blocks in volts on channels ``ae<n>`` (each hit a new segment; streaming
records that continue each other in time are joined). Hit features are kept in `hits` and
passed to ``on_hit``.

Examples
--------
>>> with PocketAE2Source("C:/AEwin/run.DTA", follow=True) as src:   # doctest: +SKIP
...     for block in src:
...         ...
...     print(len(src.hits), "hits")
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

from drivers.formats.aewin import DTAReader, Hit, Setup, StartTime, file_pieces
from monitor.errors import ConfigError
from monitor.schema import Field, check

from .base import Block, ChannelSpec, Source, SourceConfigError

_OPTIONS = {
    "path": Field((str, Path), doc="the DTA file"),
    "follow": Field(bool),
    "poll": Field(float, minimum=0, exclusive=True, maximum=60.0, doc="s"),
    "idle_timeout": Field(float, minimum=0, exclusive=True, maximum=30 * 86400.0, doc="s"),
    "read_size": Field(int, minimum=1, maximum=1 << 30, doc="bytes"),
}


class PocketAE2Source(Source):
    """Waveforms and hits of an AEwin DTA file, optionally followed while it is written.

    Parameters
    ----------
    path : str or Path
        The DTA file.
    follow : bool
        Keep reading as the file grows, until a stop message or `idle_timeout`.
    poll : float
        Seconds between checks for new bytes in follow mode.
    idle_timeout : float
        Seconds without new bytes (or without the file appearing) after which a followed
        file is taken as finished.
    on_hit : callable, optional
        Called with each `Hit` as it is parsed.
    read_size : int
        Bytes read at a time.
    """

    kind = "pocket_ae2"

    def __init__(self, path: str | Path, follow: bool = False, poll: float = 0.2,
                 idle_timeout: float = 10.0, on_hit: Callable[[Hit], None] | None = None,
                 read_size: int = 1 << 20):
        super().__init__()
        try:
            check(dict(path=path, follow=follow, poll=poll, idle_timeout=idle_timeout,
                       read_size=read_size), _OPTIONS)
        except ConfigError as exc:
            raise SourceConfigError(f"option {exc.key}: {exc.message}",
                                    where=f"pocket_ae2 {path}") from None
        if on_hit is not None and not callable(on_hit):
            raise SourceConfigError(f"option on_hit: expected a function, got {on_hit!r:.80}",
                                    where=f"pocket_ae2 {path}")
        self.path = Path(path)
        self.follow, self.poll, self.idle_timeout = follow, float(poll), float(idle_timeout)
        self.realtime = follow  # a file AEwin is writing comes at the pace of the test
        self.on_hit, self.read_size = on_hit, int(read_size)
        #: every hit parsed so far
        self.hits: list[Hit] = []
        self._reader: DTAReader | None = None

    @property
    def channels(self) -> tuple[ChannelSpec, ...]:
        """AE channels with a waveform setup (known once open: the file's hardware setup)."""
        self.open()
        return tuple(ChannelSpec(c.name, "ae", c.fs, "V") for c in self._reader.columns)

    @property
    def setup(self) -> Setup:
        """The acquisition setup read from the file."""
        self.open()
        return self._reader.parser.setup

    @property
    def start_time(self) -> StartTime | None:
        """Date and time of the test start, when the file has one."""
        self.open()
        return self._reader.parser.start_time

    def _open(self) -> None:
        if not self.follow and not self.path.is_file():
            raise SourceConfigError("file not found", str(self.path))
        pieces = self._tail() if self.follow else file_pieces(self.path, self.read_size)
        self._reader = DTAReader(self.path, on_record=self._record, pieces=pieces)

    def _close(self) -> None:
        if self._reader is not None:
            self._reader.close()

    def _record(self, rec) -> None:
        if isinstance(rec, Hit):
            self.hits.append(rec)
            if self.on_hit is not None:
                self.on_hit(rec)

    def _tail(self) -> Iterator[bytes]:
        last = time.monotonic()
        fh = None
        try:
            while True:
                if fh is None and self.path.is_file():
                    fh = open(self.path, "rb")  # closed in finally
                data = fh.read(self.read_size) if fh is not None else b""
                if data:
                    last = time.monotonic()
                    yield data
                    continue
                if (self._reader is not None and self._reader.stopped) or \
                        time.monotonic() - last > self.idle_timeout:
                    return
                time.sleep(self.poll)
        finally:
            if fh is not None:
                fh.close()

    def _blocks(self) -> Iterator[Block]:
        names = [c.name for c in self._reader.columns]
        seq = dict.fromkeys(names, 0)
        for chunk in self._reader.chunks():
            name = names[chunk.column]
            yield Block(name, chunk.t0, self._reader.columns[chunk.column].fs, chunk.values,
                        seq[name], chunk.new_segment)
            seq[name] += 1
