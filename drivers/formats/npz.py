"""NumPy recordings: ``.npy`` (one array) and ``.npz`` (several), read in blocks of rows.

A 1-D array is one channel; a 2-D array of shape (n, k) is k channels. In an ``.npy`` the
channels are ``ch0``, ``ch1`` …; in an ``.npz`` a 1-D entry is named by its key and the
columns of a 2-D entry ``key[0]``, ``key[1]`` …. A 0-d entry ``fs`` in an ``.npz`` gives the
sampling rate in Hz. Compressed (``savez_compressed``) and plain archives both stream.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np

from drivers.base import SourceFormatError

from . import Chunk, Column, Reader, resolve_fs


def _header(fh: IO[bytes], where: str) -> tuple[tuple[int, ...], np.dtype]:
    """Read an .npy header; leave ``fh`` at the first data byte."""
    try:
        version = np.lib.format.read_magic(fh)
        read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                else np.lib.format.read_array_header_2_0)
        shape, fortran, dtype = read(fh)
    except (ValueError, OSError, EOFError) as exc:
        raise SourceFormatError(f"not a valid .npy array: {exc}", where, 0) from None
    if dtype.hasobject or dtype.kind not in "biuf":
        raise SourceFormatError(f"array of dtype {dtype} is not numeric samples", where, 0)
    if len(shape) > 2 or (fortran and len(shape) == 2 and shape[1] > 1):
        raise SourceFormatError(f"array of shape {shape}{' in Fortran order' * fortran}; "
                                "expected (n,) or C-ordered (n, channels)", where, 0)
    return shape, dtype


class _Array:
    """One array streamed in rows from an open handle positioned at its data."""

    def __init__(self, fh: IO[bytes], shape: tuple[int, ...], dtype: np.dtype, where: str):
        self.fh, self.dtype, self.where = fh, dtype, where
        self.rows = shape[0] if shape else 0
        self.ndim = len(shape)
        self.width = shape[1] if self.ndim == 2 else 1
        self.done = 0

    def read(self, rows: int) -> np.ndarray | None:
        n = min(rows, self.rows - self.done)
        if n <= 0:
            return None
        count = n * self.width
        data = self.fh.read(count * self.dtype.itemsize)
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
        where = str(self.path)
        self.close()
        arrays: list[tuple[str, _Array]] = []
        file_fs = None
        if self.path.suffix.lower() == ".npy":
            fh = open(self.path, "rb")  # closed in close()
            shape, dtype = _header(fh, where)
            arrays.append(("", _Array(fh, shape, dtype, where)))
        else:
            try:
                self._zip = zipfile.ZipFile(self.path)
                members = [m for m in self._zip.namelist() if m.endswith(".npy")]
            except (zipfile.BadZipFile, OSError) as exc:
                raise SourceFormatError(f"not a valid .npz archive: {exc}", where) from None
            for m in members:
                fh = self._zip.open(m)
                shape, dtype = _header(fh, f"{where}[{m}]")
                if m == "fs.npy" and shape == ():
                    file_fs = float(np.frombuffer(fh.read(dtype.itemsize), dtype)[0])
                    fh.close()
                elif shape != ():
                    arrays.append((m[:-4], _Array(fh, shape, dtype, f"{where}[{m}]")))
        if not arrays:
            raise SourceFormatError("no sample arrays in the file", where)
        rate = resolve_fs(file_fs, self._fs_given, where)
        self._arrays = arrays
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
