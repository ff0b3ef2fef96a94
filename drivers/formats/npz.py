"""NumPy recordings: ``.npy`` (one array) and ``.npz`` (several), read in blocks of rows.

A 1-D array is one channel; a 2-D array of shape (n, k) is k channels. In an ``.npy`` the
channels are ``ch0``, ``ch1`` …; in an ``.npz`` a 1-D entry is named by its key and the
columns of a 2-D entry ``key[0]``, ``key[1]`` …. A 0-d entry ``fs`` in an ``.npz`` gives the
sampling rate in Hz. Compressed (``savez_compressed``) and plain archives both stream.
"""

from __future__ import annotations

import io
import math
import tokenize
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np

from drivers.base import SourceFormatError

from . import Chunk, Column, Reader, check_channels, resolve_fs

#: What reading a corrupt member of a zip archive raises (CRC, deflate stream, truncation).
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError)


#: Longest .npy header read, bytes (numpy's own limit on a header it parses safely).
_MAX_HEADER = 10_000
#: Bytes read from a file at once: a system call (and a turn of the interpreter's lock) per
#: read, not per block of a fast channel.
READ_BYTES = 1 << 20

_HEADER_ERRORS = (ValueError, SyntaxError, TypeError, RecursionError, tokenize.TokenError)


def _header(fh: IO[bytes], size: int, where: str) -> tuple[tuple[int, ...], np.dtype]:
    """Read and check an .npy header of an array of ``size`` bytes in all.

    Leaves ``fh`` at the first data byte. The header's length is checked before it is read,
    and the data size its shape and dtype claim against ``size``, so no claim allocates.
    """
    magic = fh.read(8)
    if len(magic) < 8 or magic[:6] != b"\x93NUMPY":
        raise SourceFormatError("not a .npy array (no \\x93NUMPY magic)", where, 0)
    version = (magic[6], magic[7])
    width = 2 if version == (1, 0) else 4
    if version not in ((1, 0), (2, 0), (3, 0)):
        raise SourceFormatError(f".npy format version {version[0]}.{version[1]} is not "
                                "1.0, 2.0 or 3.0", where, 6)
    raw = fh.read(width)
    length = int.from_bytes(raw, "little")
    start = 8 + width + length  # first data byte
    if len(raw) < width or length > _MAX_HEADER or start > size:
        raise SourceFormatError(f"header of {length} bytes in an array of {size} bytes "
                                f"(at most {_MAX_HEADER})", where, 8)
    # numpy parses the header; version 3.0 differs from 2.0 only in allowing UTF-8 names
    read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
            else np.lib.format.read_array_header_2_0)
    try:
        shape, fortran, dtype = read(io.BytesIO(raw + fh.read(length)),
                                     max_header_size=_MAX_HEADER)
    except _HEADER_ERRORS as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise SourceFormatError(f"not a valid .npy header: {first[:200]}", where, 8) from None
    if dtype.hasobject or dtype.kind not in "biuf" or dtype.fields is not None:
        raise SourceFormatError(f"array of dtype {dtype} is not numeric samples", where, 8)
    if len(shape) > 2 or (fortran and len(shape) == 2 and shape[1] > 1):
        raise SourceFormatError(f"array of shape {shape}{' in Fortran order' * fortran}; "
                                "expected (n,) or C-ordered (n, channels)", where, 8)
    if any(n < 0 for n in shape):
        raise SourceFormatError(f"array of negative shape {shape}", where, 8)
    claimed = math.prod(shape) * dtype.itemsize
    if claimed != size - start:
        what = "truncated" if claimed > size - start else "corrupt"
        raise SourceFormatError(f"{what}: shape {shape} of {dtype} claims {claimed} data "
                                f"bytes, the array holds {size - start}", where, start)
    return shape, dtype


class _Array:
    """One array streamed in rows from an open handle positioned at its data, read ahead
    `READ_BYTES` at a time."""

    def __init__(self, fh: IO[bytes], shape: tuple[int, ...], dtype: np.dtype, where: str):
        self.fh, self.dtype, self.where = fh, dtype, where
        self.rows = shape[0] if shape else 0
        self.ndim = len(shape)
        self.width = shape[1] if self.ndim == 2 else 1
        self.done = 0  # rows read from the file
        self._ahead = np.empty((0, self.width), dtype)  # read, not yet handed out

    def read(self, rows: int) -> np.ndarray | None:
        if len(self._ahead) < rows and self.done < self.rows:
            # whole multiples of ``rows``, so that blocks stay whole across reads
            per = max(1, READ_BYTES // max(1, rows * self.width * self.dtype.itemsize))
            more = self._read(rows * per)
            self._ahead = more if not len(self._ahead) else np.concatenate([self._ahead, more])
        if not len(self._ahead):
            return None
        out, self._ahead = self._ahead[:rows], self._ahead[rows:]
        return out

    def _read(self, rows: int) -> np.ndarray:
        n = min(rows, self.rows - self.done)
        count = n * self.width
        try:
            data = self.fh.read(count * self.dtype.itemsize)
        except _ZIP_ERRORS as exc:
            raise SourceFormatError(f"corrupt data after {self.done} rows: {exc}",
                                    self.where) from None
        if len(data) != count * self.dtype.itemsize:
            raise SourceFormatError(f"truncated: array ends after {self.done} of {self.rows} "
                                    "rows", self.where)
        self.done += n
        return np.frombuffer(data, self.dtype).reshape(n, self.width)


class NpzReader(Reader):
    """An ``.npy`` or ``.npz`` file."""

    def __init__(self, path: str | Path, fs: float | None = None):
        super().__init__(path)
        self._fs_given = fs
        self._zip: zipfile.ZipFile | None = None
        self._open_arrays()  # validate now, so a bad file fails on open

    def _open_arrays(self) -> None:
        self.close()
        try:
            self._read_headers()
        except BaseException:
            self.close()
            raise

    def _read_headers(self) -> None:
        where = str(self.path)
        arrays: list[tuple[str, _Array]] = []
        self._arrays = arrays  # closed in close(), also when a later header is bad
        file_fs = None
        if self.path.suffix.lower() == ".npy":
            fh = open(self.path, "rb")
            try:
                shape, dtype = _header(fh, self.path.stat().st_size, where)
            except BaseException:
                fh.close()
                raise
            arrays.append(("", _Array(fh, shape, dtype, where)))
        else:
            try:
                self._zip = zipfile.ZipFile(self.path)
                members = [m for m in self._zip.infolist() if m.filename.endswith(".npy")]
                for m in members:
                    name = f"{where}[{m.filename}]"
                    fh = self._zip.open(m)
                    shape, dtype = _header(fh, m.file_size, name)
                    if m.filename == "fs.npy" and shape == ():
                        file_fs = float(np.frombuffer(fh.read(dtype.itemsize), dtype)[0])
                        fh.close()
                    elif shape != ():
                        arrays.append((m.filename[:-4], _Array(fh, shape, dtype, name)))
            except (*_ZIP_ERRORS, zipfile.LargeZipFile, NotImplementedError,
                    RuntimeError) as exc:  # unsupported compression, encrypted member
                raise SourceFormatError(f"not a valid .npz archive: {exc}", where) from None
        if not arrays:
            raise SourceFormatError("no sample arrays in the file", where)
        for _, a in arrays:
            if a.rows == 0 or a.width == 0:
                raise SourceFormatError("no samples (an array of 0 rows or columns)", a.where)
        check_channels(sum(a.width for _, a in arrays), where)
        rate = resolve_fs(file_fs, self._fs_given, where)
        names = []
        for key, a in arrays:
            if not key:
                names += [f"ch{j}" for j in range(a.width)]
            elif a.ndim == 1:
                names.append(key)
            else:
                names += [f"{key}[{j}]" for j in range(a.width)]
        self.columns = tuple(Column(n, rate) for n in names)

    def chunks(self, block_size: int) -> Iterator[Chunk]:
        if any(a.done for _, a in self._arrays):
            self._open_arrays()
        fs = self.columns[0].fs
        first, row = True, 0
        while True:
            blocks = [a.read(block_size) for _, a in self._arrays]
            if all(b is None for b in blocks):
                return
            col = 0
            for (_, a), b in zip(self._arrays, blocks, strict=True):
                for j in range(a.width):
                    if b is not None:
                        yield Chunk(col, row / fs, b[:, j], first)
                    col += 1
            row += max(b.shape[0] for b in blocks if b is not None)
            first = False

    def close(self) -> None:
        for _, a in getattr(self, "_arrays", ()):
            a.fh.close()
        self._arrays = []
        if self._zip is not None:
            self._zip.close()
            self._zip = None


READER = NpzReader
