"""WAV reader: files written by the stdlib wave module and scipy.io.wavfile."""

from __future__ import annotations

import wave

import numpy as np
import pytest
import scipy.io.wavfile

from drivers.base import SourceConfigError, SourceFormatError
from drivers.formats import open_reader


def write_pcm(path, counts: np.ndarray, width: int, fs: int = 8000) -> None:
    """Write integer ``counts`` of shape (n, channels) as PCM of ``width`` bytes."""
    if width == 3:
        data = (counts.astype("<i4") & 0xFFFFFF).astype("<u4").view(np.uint8)
        data = data.reshape(-1, 4)[:, :3].tobytes()
    else:
        data = counts.astype(f"<i{width}").tobytes()
    with wave.open(str(path), "wb") as w:
        w.setnchannels(counts.shape[1])
        w.setsampwidth(width)
        w.setframerate(fs)
        w.writeframes(data)


def read_all(reader, block_size=1000):
    parts = [[] for _ in reader.columns]
    for c in reader.chunks(block_size):
        parts[c.column].append(c)
    return parts


@pytest.mark.parametrize("width", [2, 3, 4])
def test_pcm_is_scaled_to_full_scale(tmp_path, width):
    rng = np.random.default_rng(width)
    bits = 8 * width
    counts = rng.integers(-2 ** (bits - 1), 2 ** (bits - 1), size=(2500, 2))
    path = tmp_path / f"pcm{bits}.wav"
    write_pcm(path, counts, width)
    with open_reader(path) as r:
        assert [c.name for c in r.columns] == ["ch0", "ch1"]
        assert r.columns[0].fs == 8000.0 and r.columns[0].scale == 2.0 ** -(bits - 1)
        parts = read_all(r)
    for k in range(2):
        assert [c.t0 for c in parts[k]] == [0.0, 0.125, 0.25]
        assert [c.new_segment for c in parts[k]] == [True, False, False]
        values = np.concatenate([c.values for c in parts[k]])
        np.testing.assert_array_equal(values, counts[:, k])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float_wav_keeps_values_and_non_finite(tmp_path, dtype):
    x = np.linspace(-2, 2, 3001).astype(dtype)
    x[10], x[20] = np.nan, np.inf
    path = tmp_path / "float.wav"
    scipy.io.wavfile.write(path, 10000, x)
    with open_reader(path) as r:
        assert r.columns[0].scale == 1.0 and r.columns[0].fs == 10000.0
        values = np.concatenate([c.values for c in r.chunks(512)])
    np.testing.assert_array_equal(values, x)


def test_not_a_wav_file_names_offset_0(tmp_path):
    path = tmp_path / "bad.wav"
    path.write_bytes(b"RIFX\x00\x00\x00\x00WAVEjunk")
    with pytest.raises(SourceFormatError, match="not a WAV file") as err:
        open_reader(path)
    assert err.value.offset == 0 and str(path) in str(err.value)


def test_unsupported_sample_format_names_the_fmt_chunk(tmp_path):
    path = tmp_path / "pcm8.wav"
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(1)
        w.setframerate(8000)
        w.writeframes(bytes(100))
    with pytest.raises(SourceFormatError, match="unsupported sample format") as err:
        open_reader(path)
    assert err.value.offset == 20  # the fmt chunk body


def test_truncated_data_chunk_is_reported(tmp_path):
    path = tmp_path / "cut.wav"
    scipy.io.wavfile.write(path, 10000, np.zeros(1000, np.float32))
    data = path.read_bytes()
    path.write_bytes(data[:-100])
    with pytest.raises(SourceFormatError, match="truncated") as err:
        open_reader(path)
    assert err.value.offset == data.index(b"data")  # the data chunk header


def test_conflicting_sample_rate_is_an_error(tmp_path):
    path = tmp_path / "a.wav"
    scipy.io.wavfile.write(path, 10000, np.zeros(10, np.float32))
    with pytest.raises(SourceConfigError, match="10000 Hz"):
        open_reader(path, fs=20000.0)


def test_a_chunk_claiming_more_than_the_file_fails_before_reading(tmp_path):
    path = tmp_path / "big.wav"
    scipy.io.wavfile.write(path, 8000, np.zeros(100, np.int16))
    data = bytearray(path.read_bytes())
    data[16:20] = (0xFFFFFFF0).to_bytes(4, "little")  # fmt chunk of 4 GiB
    path.write_bytes(bytes(data))
    with pytest.raises(SourceFormatError, match=r"big.wav at byte 12: truncated: chunk b'fmt '"):
        open_reader(path)


def test_no_frames_and_absurd_rates_are_errors(tmp_path):
    scipy.io.wavfile.write(tmp_path / "empty.wav", 8000, np.zeros(0, np.int16))
    with pytest.raises(SourceFormatError, match="no samples"):
        open_reader(tmp_path / "empty.wav")
    path = tmp_path / "fast.wav"
    scipy.io.wavfile.write(path, 8000, np.zeros(10, np.int16))
    data = bytearray(path.read_bytes())
    data[24:28] = (0xFFFFFFFF).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(SourceFormatError, match=r"fast.wav at byte 24: sample rate 4.29497e\+09"):
        open_reader(path)
