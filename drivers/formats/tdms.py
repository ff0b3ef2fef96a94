"""NI TDMS recordings (LabVIEW rigs), read in blocks with npTDMS in streaming mode.

Every channel holding numeric data is a column, named by the channel (``group/channel``
where two groups share a channel name). The waveform properties ``wf_increment`` (s) and
``wf_start_offset`` (s) give the sampling rate and start time, ``unit_string`` the units;
npTDMS applies any scaling the file defines.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from nptdms import TdmsFile

from drivers.base import SourceFormatError

from . import Chunk, Column, Reader, check_channels, check_time, rate_from_interval, resolve_fs


def _number(channel, key: str, default, where: str):
    """Numeric property ``key`` of a channel (``default`` when absent)."""
    value = channel.properties.get(key, default)
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        raise SourceFormatError(f"property {key} = {value!r:.40} is not a number",
                                where) from None


class TdmsReader(Reader):
    """A TDMS file; only the metadata is read on opening."""

    def __init__(self, path: str | Path, fs: float | None = None):
        super().__init__(path)
        where = str(self.path)
        try:
            self._file = TdmsFile.open(self.path)
        except Exception as exc:  # npTDMS raises ValueError, struct.error, KeyError …
            raise SourceFormatError(f"not a valid TDMS file: {exc}", where) from None
        chans = [c for g in self._file.groups() for c in g.channels()
                 if len(c) and np.dtype(c.dtype).kind in "biuf"]
        if not chans:
            self._file.close()
            raise SourceFormatError("no numeric channels in the file", where)
        check_channels(len(chans), where)
        counts = Counter(c.name for c in chans)
        self._chans, self._t0, columns = chans, [], []
        for c in chans:
            name = c.name if counts[c.name] == 1 else f"{c.group_name}/{c.name}"
            at = f"{where}[{name}]"
            inc = _number(c, "wf_increment", None, at)
            file_fs = rate_from_interval(inc) if inc else None
            rate = resolve_fs(file_fs, fs, at)
            columns.append(Column(name, rate, c.properties.get("unit_string") or None))
            self._t0.append(check_time(_number(c, "wf_start_offset", 0.0, at), at))
        self.columns = tuple(columns)

    def chunks(self, block_size: int) -> Iterator[Chunk]:
        longest = max(len(c) for c in self._chans)
        for start in range(0, longest, block_size):
            for k, c in enumerate(self._chans):
                if start < len(c):
                    try:
                        values = c.read_data(start, min(block_size, len(c) - start))
                    except Exception as exc:  # npTDMS: truncated or corrupt segment data
                        raise SourceFormatError(f"unreadable data of channel {c.name!r} from "
                                                f"sample {start}: {exc}", str(self.path)
                                                ) from None
                    yield Chunk(k, self._t0[k] + start / self.columns[k].fs, values,
                                start == 0)

    def close(self) -> None:
        self._file.close()


READER = TdmsReader
