"""Universal File Format (UFF/UNV) type 58 function records, read with pyuff.

Each type-58 dataset is one channel (a time record with even abscissa spacing): named by its
``id1`` line (``ch<k>`` where that is empty or repeated), sampled at 1/``abscissa_inc``,
starting at ``abscissa_min`` s, in ``ordinate_axis_units_lab``. Channels are replayed one
after another. Unlike the other formats, UFF is not read in bounded memory: pyuff reads the
whole file once to index its datasets, and each dataset whole to decode it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyuff

from drivers.base import SourceFormatError

from . import Chunk, Column, Reader, check_channels, check_time, rate_from_interval, resolve_fs

_NO_NAME = ("", "NONE")


class UffReader(Reader):
    """A UFF file's type-58 datasets; other dataset types are skipped."""

    def __init__(self, path: str | Path, fs: float | None = None):
        super().__init__(path)
        where = str(self.path)
        try:
            self._uff = pyuff.UFF(str(self.path))
            types = list(self._uff.get_set_types())
        except Exception as exc:  # pyuff raises bare Exception on malformed files
            raise SourceFormatError(f"not a valid UFF file: {exc}", where) from None
        self._sets = [i for i, t in enumerate(types) if int(t) == 58]
        if not self._sets:
            raise SourceFormatError("no type-58 (function) datasets in the file", where)
        check_channels(len(self._sets), where)
        meta = []
        for i in self._sets:  # one dataset in memory at a time
            d = self._read(i)
            if d.get("abscissa_spacing", 1) != 1:
                raise SourceFormatError("uneven abscissa spacing is not a sampled signal",
                                        f"{where}[dataset {i}]")
            if np.iscomplexobj(d["data"]):
                raise SourceFormatError("complex ordinate data is not a time signal",
                                        f"{where}[dataset {i}]")
            at = f"{where}[dataset {i}]"
            inc = float(d.get("abscissa_inc") or 0)
            if inc and not 0 < inc < math.inf:
                raise SourceFormatError(f"abscissa_inc {inc:g} s is not a sample interval", at)
            meta.append((str(d.get("id1", "")).strip(), inc,
                         check_time(d.get("abscissa_min", 0.0), at),
                         str(d.get("ordinate_axis_units_lab", "")).strip()))
        counts = Counter(m[0] for m in meta)
        columns = []
        for k, (name, inc, _t0, units) in enumerate(meta):
            if name in _NO_NAME or counts[name] > 1:
                name = f"ch{k}"
            rate = resolve_fs(rate_from_interval(inc) if inc > 0 else None, fs, f"{where}[{name}]")
            columns.append(Column(name, rate, None if units in _NO_NAME else units))
        self.columns = tuple(columns)
        self._t0 = [m[2] for m in meta]

    def _read(self, i: int) -> dict:
        try:
            return self._uff.read_sets(i)
        except Exception as exc:  # pyuff raises bare Exception on malformed datasets
            raise SourceFormatError(f"unreadable dataset {i}: {exc}", str(self.path)) from None

    def chunks(self, block_size: int) -> Iterator[Chunk]:
        for k, i in enumerate(self._sets):
            data = np.asarray(self._read(i)["data"])
            fs = self.columns[k].fs
            for start in range(0, data.size, block_size):
                yield Chunk(k, self._t0[k] + start / fs, data[start:start + block_size],
                            start == 0)


READER = UffReader
