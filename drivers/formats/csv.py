"""Text recordings (CSV and its kin): one column per channel, optional header row and time column.

::

    # fs = 10000
    t,vs,ae
    0.0000,0.013,-0.002
    0.0001,0.011,0.004

The columns are separated by commas, semicolons or tabs (the first of these the first row
holds), else by runs of blanks, as ``numpy.savetxt`` writes them and as public data sets
ship (the SpectraQuest gearbox set's ``.txt`` files: four columns of numbers). A name ending
in ``.gz`` (``run.csv.gz``) is read through gzip as it is, never unpacked to disk.

Lines starting with ``#`` are comments; a comment ``fs = <Hz>`` (or ``sample_rate``) gives
the sampling rate. A first row that is not numeric names the columns (else ``ch0``, ``ch1``
…). A column named ``t``, ``time`` or ``time_s`` (or the one given as ``time_column``) holds
the time of each row in s: it sets the file time and, where rows are missing, starts a new
segment; without another source of fs the rate is taken from its first steps.
"""

from __future__ import annotations

import gzip
import itertools
import re
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import numpy as np

from drivers.base import SourceFormatError

from . import MAX_TIME, Chunk, Column, Reader, check_channels, check_time, resolve_fs

TIME_NAMES = ("t", "time", "time_s")

#: Longest line read, characters: a row of `MAX_CHANNELS` numbers fits many times over.
MAX_LINE = 1 << 20
#: Column separators, tried in this order on the first row; none there: runs of blanks.
DELIMITERS = (",", ";", "\t")
_FS_COMMENT = re.compile(r"#\s*(fs|sample_rate|sampling_rate)\s*[=:]\s*(\S+)", re.IGNORECASE)


def _open(path: Path) -> TextIO:
    """``path`` as text, through gzip where its name ends in ``.gz``."""
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _lines(fh: TextIO, where: str, first: int = 1) -> Iterator[str]:
    """The lines of ``fh``, numbered from ``first``; a line over `MAX_LINE` is an error, and
    so is a damaged compressed file."""
    for n in itertools.count(first):
        try:
            line = fh.readline(MAX_LINE + 1)
        except (gzip.BadGzipFile, EOFError, zlib.error) as exc:
            raise SourceFormatError(f"damaged gzip file ({exc})", f"{where}, line {n}") from None
        if not line:
            return
        if len(line) > MAX_LINE:
            raise SourceFormatError(f"line longer than {MAX_LINE} characters",
                                    f"{where}, line {n}")
        yield line


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


class CsvReader(Reader):
    """A text recording read in blocks of rows.

    Parameters
    ----------
    path : str or Path
    fs : float, optional
        Sampling rate, Hz, when neither a comment nor a time column gives it.
    delimiter : str, optional
        Column separator (default: the first of `DELIMITERS` the first row holds, else runs
        of blanks).
    time_column : str, optional
        Header name of the time column (default: ``t``, ``time`` or ``time_s`` if present).
    """

    def __init__(self, path: str | Path, fs: float | None = None,
                 delimiter: str | None = None, time_column: str | None = None):
        super().__init__(path)
        where = str(self.path)
        file_fs, names, self._skip = None, None, 0
        with _open(self.path) as fh:
            lines = _lines(fh, where)
            for line in lines:
                text = line.strip()
                if text and not text.startswith("#"):
                    break
                self._skip += 1
                m = _FS_COMMENT.match(text)
                if m:
                    try:
                        file_fs = float(m.group(2))
                    except ValueError:
                        raise SourceFormatError(f"sample rate {m.group(2)!r} is not a number",
                                                f"{where}, line {self._skip}") from None
            else:
                raise SourceFormatError("no data rows", f"{where}, line {self._skip + 1}")
            if delimiter is None:
                delimiter = next((d for d in DELIMITERS if d in text), None)
            self.delimiter = delimiter
            cells = [c.strip() for c in text.split(delimiter)]
            check_channels(len(cells), f"{where}, line {self._skip + 1}")
            if all(_is_number(c) for c in cells):
                head = [line, *itertools.islice(lines, 999)]
            else:
                names, self._skip = cells, self._skip + 1
                head = list(itertools.islice(lines, 1000))
        if not any(h.strip() and not h.lstrip().startswith("#") for h in head):
            raise SourceFormatError("no samples: no data rows after the header",
                                    f"{where}, line {self._skip + 1}")
        names = names or [f"ch{k}" for k in range(len(cells))]
        self._ncols = len(names)
        wanted = [time_column.lower()] if time_column else list(TIME_NAMES)
        self._tcol = next((k for k, n in enumerate(names) if n.lower() in wanted), None)
        if time_column and self._tcol is None:
            raise SourceFormatError(f"no column named {time_column!r}; columns: "
                                    f"{', '.join(names)}", f"{where}, line {self._skip}")
        if file_fs is None and fs is None and self._tcol is not None:
            t = self._parse(head, self._skip + 1)[:, self._tcol]
            steps = np.diff(t)
            if steps.size == 0 or not np.median(steps) > 0:
                raise SourceFormatError("cannot tell the sample rate from the time column",
                                        f"{where}, line {self._skip + 1}")
            file_fs = 1.0 / float(np.median(steps))
        rate = resolve_fs(file_fs, fs, f"{where}, line 1")
        self.columns = tuple(Column(n, rate) for k, n in enumerate(names) if k != self._tcol)

    def _parse(self, lines: list[str], first: int) -> np.ndarray:
        try:
            values = np.loadtxt(lines, delimiter=self.delimiter, dtype=np.float64, ndmin=2,
                                comments="#")
            if values.shape[1] == self._ncols or values.size == 0:
                return values.reshape(-1, self._ncols)
        except ValueError:
            pass
        for n, line in enumerate(lines, first):  # find and name the bad cell
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            cells = line.rstrip("\r\n").split(self.delimiter)
            where = f"{self.path}, line {n}"
            if len(cells) != self._ncols:
                raise SourceFormatError(f"{len(cells)} values, expected {self._ncols}", where)
            for c, cell in enumerate(cells, 1):
                if not _is_number(cell):
                    raise SourceFormatError(f"non-numeric value {cell.strip()!r}",
                                            f"{where}, column {c}")
        raise SourceFormatError("unreadable rows", f"{self.path}, line {first}")

    def chunks(self, block_size: int) -> Iterator[Chunk]:
        fs = self.columns[0].fs
        cols = [k for k in range(self._ncols) if k != self._tcol]
        done, t_next, line_no = 0, None, self._skip + 1
        with _open(self.path) as fh:
            lines = itertools.islice(_lines(fh, str(self.path)), self._skip, None)
            while rows := list(itertools.islice(lines, block_size)):
                values = self._parse(rows, line_no)
                line_no += len(rows)
                n = values.shape[0]
                if n == 0:
                    continue
                gaps: set[int] = set()
                if self._tcol is None:
                    t = done / fs + np.arange(n) / fs
                else:
                    t = values[:, self._tcol]
                    bad = np.flatnonzero(~(np.abs(t) <= MAX_TIME))
                    if bad.size:
                        data = [i for i, r in enumerate(rows)
                                if r.strip() and not r.lstrip().startswith("#")]
                        check_time(t[bad[0]],
                                   f"{self.path}, line {line_no - len(rows) + data[bad[0]]}")
                    expected = np.concatenate(([t[0] if t_next is None else t_next],
                                               t[:-1] + 1 / fs))
                    gaps = set(np.flatnonzero(np.abs(t - expected) > 0.5 / fs).tolist())
                    t_next = t[-1] + 1 / fs
                for a, b in itertools.pairwise([*sorted({0} | gaps), n]):
                    new = (done == 0 and a == 0) or a in gaps
                    for j, k in enumerate(cols):
                        yield Chunk(j, float(t[a]), values[a:b, k], new)
                done += n


READER = CsvReader
