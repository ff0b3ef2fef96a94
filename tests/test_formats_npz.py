"""NPY/NPZ reader: files written with numpy.save, savez and savez_compressed."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.base import SourceFormatError
from drivers.formats import open_reader


def columns_of(reader, block_size=300):
    parts = [[] for _ in reader.columns]
    for c in reader.chunks(block_size):
        parts[c.column].append(c)
    return [np.concatenate([c.values for c in p]) for p in parts], parts


def test_npy_2d_is_one_channel_per_column(tmp_path):
    x = np.arange(2000, dtype=np.float32).reshape(1000, 2)
    path = tmp_path / "run.npy"
    np.save(path, x)
    with open_reader(path, fs=100.0) as r:
        assert [c.name for c in r.columns] == ["ch0", "ch1"]
        values, parts = columns_of(r)
    np.testing.assert_array_equal(values[1], x[:, 1])
    assert [c.t0 for c in parts[0]] == [0.0, 3.0, 6.0, 9.0]
    assert [c.new_segment for c in parts[0]] == [True, False, False, False]


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed])
def test_npz_entries_are_channels_and_fs_is_read(tmp_path, save):
    vs = np.sin(np.arange(1000.0))
    pair = np.arange(2000, dtype=np.int16).reshape(1000, 2)
    path = tmp_path / "run.npz"
    save(path, fs=np.float64(5000.0), vs=vs, pair=pair)
    with open_reader(path) as r:
        assert [c.name for c in r.columns] == ["vs", "pair[0]", "pair[1]"]
        assert {c.fs for c in r.columns} == {5000.0}
        values, _ = columns_of(r)
        again, _ = columns_of(r)  # a reader can be read twice
    np.testing.assert_array_equal(values[0], vs)
    np.testing.assert_array_equal(values[2], pair[:, 1])
    np.testing.assert_array_equal(again[0], vs)


def test_truncated_npy_is_reported_on_opening(tmp_path):
    path = tmp_path / "cut.npy"
    np.save(path, np.zeros(1000))
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(SourceFormatError, match="truncated: shape .* claims 8000 data bytes"):
        open_reader(path, fs=1.0)


def test_a_shape_the_file_cannot_hold_fails_before_allocating(tmp_path):
    path = tmp_path / "huge.npy"
    np.save(path, np.zeros((2, 100)))  # then claim (2, 10**8): 1.6 GB in a 1.7 kB file
    path.write_bytes(path.read_bytes().replace(b"(2, 100)", b"(2, 100000000)", 1))
    with pytest.raises(SourceFormatError, match=r"huge.npy at byte .*claims 1600000000"):
        open_reader(path, fs=1.0)


@pytest.mark.parametrize("shape", [(0,), (5, 0)])
def test_an_array_of_no_samples_is_an_error(tmp_path, shape):
    np.save(tmp_path / "empty.npy", np.zeros(shape))
    with pytest.raises(SourceFormatError, match="no samples"):
        open_reader(tmp_path / "empty.npy", fs=1.0)


def test_a_corrupt_npz_member_names_the_member(tmp_path):
    path = tmp_path / "rig.npz"
    np.savez(path, vs=np.arange(1000.0), fs=np.float64(1e4))
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10  # inside vs.npy's data: its CRC no longer matches
    path.write_bytes(bytes(data))
    with open_reader(path) as r, pytest.raises(SourceFormatError, match=r"rig.npz\[vs.npy\]"):
        list(r.chunks(4096))


def test_missing_sample_rate_and_bad_arrays_are_errors(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros(10))
    with pytest.raises(SourceFormatError, match="no sample rate"):
        open_reader(tmp_path / "a.npy")
    np.save(tmp_path / "b.npy", np.zeros((2, 2, 2)))
    with pytest.raises(SourceFormatError, match=r"shape \(2, 2, 2\)"):
        open_reader(tmp_path / "b.npy", fs=1.0)
    (tmp_path / "c.npz").write_bytes(b"PK not a zip")
    with pytest.raises(SourceFormatError, match="not a valid .npz"):
        open_reader(tmp_path / "c.npz", fs=1.0)
