"""Readers of recorded files, chosen by file suffix: `open_reader(path, fs=None)`.

A `Reader` lists the file's channels as `Column` s and yields `Chunk` s of raw file values,
one column at a time, in file order and in bounded memory (a file larger than memory is
read in pieces). Converting values to physical units is the job of `drivers.replay`.

A reader checks what it reads: a size its header claims is compared with the file's size
before anything is allocated, a sampling rate must lie in [`MIN_FS`, `MAX_FS`], a start time
be finite, and a file of no samples or of more than `MAX_CHANNELS` channels is refused. Every
failure is a `SourceFormatError` naming the file (and the byte offset or line).
"""

from __future__ import annotations

import abc
import importlib
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.base import SourceConfigError, SourceFormatError

#: Sampling rates a recording may have, Hz: below one sample in 1000 s or above 1 GS/s a
#: header field is corrupt, not a rate (the AEwin recording samples at 10 MHz).
MIN_FS, MAX_FS = 1e-3, 1e9

#: Most channels one file may hold: more is a corrupt header, not a rig.
MAX_CHANNELS = 1024

#: Largest magnitude of a file time, s (about 300 years).
MAX_TIME = 1e10

#: file suffix (lower case) -> module of this package holding its `Reader`
SUFFIXES: dict[str, str] = {
    ".wav": "wav",
    ".csv": "csv",
    ".txt": "csv",
    ".tsv": "csv",
    ".dat": "csv",
    ".npy": "npz",
    ".npz": "npz",
    ".tdms": "tdms",
    ".uff": "uff",
    ".unv": "uff",
    ".dta": "aewin",
}


@dataclass(frozen=True)
class Column:
    """One channel as the file describes it.

    Attributes
    ----------
    name : str
        Channel name in the file (column header, TDMS ``group/channel`` …).
    fs : float
        Sampling rate, Hz.
    units : str or None
        Units of the values when the file says so.
    kind : {"vs", "ae"} or None
        Channel kind when the format implies it (AEwin files are AE).
    scale : float
        Factor from a stored value to the file's unit (a PCM WAV's full scale is 1.0).
    """

    name: str
    fs: float
    units: str | None = None
    kind: str | None = None
    scale: float = 1.0


@dataclass(frozen=True, slots=True)
class Chunk:
    """A contiguous run of raw values of one column.

    Attributes
    ----------
    column : int
        Index into `Reader.columns`.
    t0 : float
        File time of the first value, s.
    values : ndarray, shape (n,)
        Values as stored (any numeric dtype), not yet scaled.
    new_segment : bool
        True when the run does not continue the previous run of this column.
    """

    column: int
    t0: float
    values: np.ndarray
    new_segment: bool


class Reader(abc.ABC):
    """A recorded file opened for reading in chunks; use as a context manager."""

    #: The file's channels, in the order `Chunk.column` indexes them.
    columns: tuple[Column, ...] = ()
    #: Whether each chunk is a whole record, whatever ``block_size`` (an AE hit's waveform).
    whole = False

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @abc.abstractmethod
    def chunks(self, block_size: int) -> Iterator[Chunk]:
        """Yield chunks of at most ``block_size`` values per column, in file order."""

    def close(self) -> None:  # noqa: B027 - readers without open handles need nothing
        """Release the file."""

    def __enter__(self) -> Reader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def rate_from_interval(dt: float) -> float:
    """Sampling rate, Hz, from a sample interval in s, without the rounding error of 1/dt.

    Files that store the interval (TDMS, UFF) hold 1e-5 for 100 kHz, whose reciprocal is
    99999.99999999999; 12 significant digits give the rate the instrument was set to.
    """
    return float(f"{1.0 / dt:.12g}")


def resolve_fs(file_fs: float | None, given: float | None, where: str,
               offset: int | None = None) -> float:
    """The sampling rate from the file or, where the file lacks it, from ``given``.

    Raises
    ------
    SourceFormatError
        Neither the file nor ``given`` has one.
    SourceConfigError
        Both have one and they differ.
    """
    if file_fs is None:
        if given is None:
            raise SourceFormatError(
                "no sample rate in the file; give it with --fs HZ (the replay driver's fs "
                "option), or fs in a sidecar <file>.toml: see 'Sidecars and manifests' in the "
                "README", where, offset)
        return float(given)
    if not MIN_FS <= file_fs <= MAX_FS:  # also NaN
        raise SourceFormatError(f"sample rate {file_fs:g} Hz is not a rate (expected "
                                f"{MIN_FS:g} to {MAX_FS:g} Hz)", where, offset)
    if given is not None and abs(given - file_fs) > 1e-9 * file_fs:
        raise SourceConfigError(f"the file says fs = {file_fs:g} Hz but {given:g} Hz was given "
                                "(--fs, or the replay source's fs option)", where)
    return float(file_fs)


def check_time(t: float, where: str, offset: int | None = None) -> float:
    """``t`` (a file time, s) as a float; non-finite or beyond ±`MAX_TIME` is an error."""
    t = float(t)
    if not abs(t) <= MAX_TIME:
        raise SourceFormatError(f"time {t:g} s is not a time (expected at most {MAX_TIME:g} s "
                                "in magnitude)", where, offset)
    return t


def check_channels(n: int, where: str, offset: int | None = None) -> int:
    """``n`` channels, between 1 and `MAX_CHANNELS`; else an error."""
    if not 1 <= n <= MAX_CHANNELS:
        raise SourceFormatError(f"{n} channels; expected 1 to {MAX_CHANNELS}", where, offset)
    return n


def open_reader(path: str | Path, fs: float | None = None, **options) -> Reader:
    """Open ``path`` with the reader its suffix names.

    Parameters
    ----------
    path : str or Path
    fs : float, optional
        Sampling rate, Hz, for files that do not record one.
    **options
        Format-specific options (e.g. ``time_column`` for CSV).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    packed = suffix == ".gz"
    if packed:  # a text recording read through gzip (`drivers.formats.csv`)
        suffix = Path(path.stem).suffix.lower()
    module = SUFFIXES.get(suffix)
    if module is None or (packed and module != "csv"):
        text = sorted(s for s, m in SUFFIXES.items() if m == "csv")
        raise SourceConfigError(
            f"a gzip file is read as a text recording ({', '.join(t + '.gz' for t in text)}), "
            f"not as {suffix or 'a file with no suffix'}" if packed else
            f"unknown recording format {suffix!r}; known: {', '.join(sorted(SUFFIXES))} "
            "(text ones also gzipped, as .csv.gz)", str(path))
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise SourceConfigError("file not found", str(path)) from None
    except OSError as exc:
        raise SourceConfigError(f"cannot open: {exc.strerror}", str(path)) from None
    if not stat.S_ISREG(mode):
        raise SourceConfigError("is a folder, not a file" if stat.S_ISDIR(mode) else
                                "is not a regular file", str(path))
    reader_cls = importlib.import_module(f"{__name__}.{module}").READER
    return reader_cls(path, fs=fs, **options)
