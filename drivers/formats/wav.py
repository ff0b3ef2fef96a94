"""WAV (RIFF) recordings: PCM 16/24/32-bit and IEEE float 32/64-bit, any channel count.

The header is parsed here so a wrong one is reported with its byte offset; samples are read
in blocks straight from the file (bounded memory). PCM values are scaled to full scale
±1.0; a manifest's ``scale`` then gives volts (or units) per full scale.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from drivers.base import SourceFormatError

from . import Chunk, Column, Reader, check_channels, resolve_fs

_PCM, _FLOAT, _EXTENSIBLE = 1, 3, 0xFFFE
_DTYPES = {(_PCM, 16): "<i2", (_PCM, 32): "<i4", (_FLOAT, 32): "<f4", (_FLOAT, 64): "<f8"}


class WavReader(Reader):
    """A WAV file; columns ``ch0``, ``ch1`` … one per channel."""

    def __init__(self, path: str | Path, fs: float | None = None):
        super().__init__(path)
        where = str(self.path)
        size = self.path.stat().st_size
        with open(self.path, "rb") as fh:
            head = fh.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
                raise SourceFormatError("not a WAV file (no RIFF/WAVE header)", where, 0)
            fmt = None
            pos = 12
            while True:
                fh.seek(pos)
                ck = fh.read(8)
                if len(ck) < 8:
                    raise SourceFormatError("no data chunk", where, pos)
                cid, n = ck[:4], struct.unpack("<I", ck[4:])[0]
                if cid != b"data" and pos + 8 + n > size:
                    raise SourceFormatError(f"truncated: chunk {cid!r} claims {n} bytes, the "
                                            f"file ends {size - pos - 8} bytes after its "
                                            "header", where, pos)
                if cid == b"fmt ":
                    fmt, fmt_at = self._fmt(fh.read(n), pos + 8, where), pos + 8
                elif cid == b"data":
                    if fmt is None:
                        raise SourceFormatError("data chunk before the fmt chunk", where, pos)
                    break
                pos += 8 + n + (n & 1)  # chunks are padded to even size
        tag, channels, rate, align, bits = fmt
        self._data, self._align, self._bits = pos + 8, align, bits
        if self._data + n > size:
            raise SourceFormatError(f"truncated: the data chunk holds {n} bytes but the file "
                                    f"ends {size - self._data} bytes after it", where, pos)
        if n % align:
            raise SourceFormatError(f"data chunk of {n} bytes is not a whole number of "
                                    f"{align}-byte frames", where, pos)
        self._frames = n // align
        if self._frames == 0:
            raise SourceFormatError("no samples: the data chunk is empty", where, pos)
        self._dtype = _DTYPES.get((tag, bits))
        rate = resolve_fs(float(rate), fs, where, fmt_at + 4)
        scale = 1.0 if tag == _FLOAT else 2.0 ** -(bits - 1)
        self.columns = tuple(Column(f"ch{k}", rate, scale=scale) for k in range(channels))

    @staticmethod
    def _fmt(body: bytes, offset: int, where: str) -> tuple[int, int, int, int, int]:
        if len(body) < 16:
            raise SourceFormatError(f"fmt chunk of {len(body)} bytes, expected >= 16", where,
                                    offset)
        tag, channels, rate, _byte_rate, align, bits = struct.unpack("<HHIIHH", body[:16])
        if tag == _EXTENSIBLE and len(body) >= 26:
            tag = struct.unpack("<H", body[24:26])[0]  # first two bytes of the sub-format GUID
        if (tag, bits) not in _DTYPES and (tag, bits) != (_PCM, 24):
            raise SourceFormatError(f"unsupported sample format (format tag {tag}, {bits} "
                                    "bits); supported: PCM 16/24/32, float 32/64", where,
                                    offset)
        if channels == 0 or rate == 0 or align != channels * bits // 8:
            raise SourceFormatError(f"inconsistent fmt chunk: {channels} channels, {rate} Hz, "
                                    f"{align}-byte frames of {bits}-bit samples", where,
                                    offset)
        check_channels(channels, where, offset + 2)
        return tag, channels, rate, align, bits

    def chunks(self, block_size: int) -> Iterator[Chunk]:
        nch, fs = len(self.columns), self.columns[0].fs
        with open(self.path, "rb") as fh:
            fh.seek(self._data)
            done = 0
            while done < self._frames:
                n = min(block_size, self._frames - done)
                if self._dtype is None:  # 24-bit: widen to int32 by hand
                    raw = np.frombuffer(fh.read(n * self._align), np.uint8)
                    wide = np.zeros((raw.size // 3, 4), np.uint8)
                    wide[:, 1:] = raw.reshape(-1, 3)
                    values = wide.view("<i4").reshape(-1) >> 8
                else:
                    values = np.fromfile(fh, self._dtype, n * nch)
                if values.size != n * nch:
                    raise SourceFormatError("file shrank while being read", str(self.path),
                                            self._data + done * self._align)
                frame = values.reshape(n, nch)
                for k in range(nch):
                    yield Chunk(k, done / fs, frame[:, k], done == 0)
                done += n


READER = WavReader
