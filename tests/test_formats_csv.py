"""Text reader: files written with the csv module, numpy.savetxt and gzip."""

from __future__ import annotations

import csv
import gzip

import numpy as np
import pytest

from drivers.base import SourceConfigError, SourceFormatError
from drivers.formats import open_reader


def write_csv(path, rows, header=None, comments=()):
    with open(path, "w", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh)
        if header:
            w.writerow(header)
        w.writerows(rows)


def test_header_comment_row_and_time_column(tmp_path):
    n, fs = 2500, 1000.0
    t = 3.0 + np.arange(n) / fs
    vs, ae = np.sin(t), np.cos(t)
    path = tmp_path / "run.csv"
    write_csv(path, zip(t, vs, ae, strict=True), ["time", "vs", "ae"], ["fs = 1000"])
    with open_reader(path) as r:
        assert [c.name for c in r.columns] == ["vs", "ae"]
        assert r.columns[0].fs == fs
        chunks = list(r.chunks(1000))
    assert [(c.column, c.t0, c.new_segment) for c in chunks[:3]] == [
        (0, 3.0, True), (1, 3.0, True), (0, 4.0, False)]
    np.testing.assert_allclose(np.concatenate([c.values for c in chunks if c.column == 1]), ae)


def test_sample_rate_from_the_time_column_and_gap_starts_a_segment(tmp_path):
    t = np.r_[np.arange(100), np.arange(150, 200)] / 100.0
    path = tmp_path / "gap.csv"
    write_csv(path, ((f"{ti:.2f}", ti * 2) for ti in t), ["t", "x"])
    with open_reader(path) as r:
        assert r.columns[0].fs == pytest.approx(100.0)
        chunks = list(r.chunks(64))
    assert [(c.t0, c.values.size, c.new_segment) for c in chunks] == [
        (0.0, 64, True), (0.64, 36, False), (1.5, 28, True), (1.78, 22, False)]


def test_no_header_fs_from_option_and_non_finite_values(tmp_path):
    path = tmp_path / "plain.csv"
    write_csv(path, [[1.5, "nan"], [2.5, "inf"], [3.5, -1]])
    with open_reader(path, fs=10.0) as r:
        assert [c.name for c in r.columns] == ["ch0", "ch1"]
        chunks = list(r.chunks(10))
    assert np.isnan(chunks[1].values[0]) and np.isinf(chunks[1].values[1])
    assert chunks[0].values.tolist() == [1.5, 2.5, 3.5]


def test_non_numeric_cell_names_file_line_and_column(tmp_path):
    path = tmp_path / "bad.csv"
    write_csv(path, [[0, 1], [1, 2], [2, "x3"]], ["a", "b"], ["fs = 5"])
    with open_reader(path) as r, pytest.raises(SourceFormatError) as err:
        list(r.chunks(100))
    assert str(err.value) == f"{path}, line 5, column 2: non-numeric value 'x3'"


def test_row_of_the_wrong_width_names_its_line(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text("# fs = 5\n1,2\n3\n")
    with open_reader(path) as r, pytest.raises(SourceFormatError, match="line 3: 1 values"):
        list(r.chunks(100))


def test_missing_sample_rate_names_the_file(tmp_path):
    path = tmp_path / "nofs.csv"
    write_csv(path, [[1, 2]], ["a", "b"])
    with pytest.raises(SourceFormatError, match="no sample rate") as err:
        open_reader(path)
    assert str(path) in str(err.value) and "line 1" in str(err.value)


@pytest.mark.parametrize("text, words", [
    ("# fs = 10000\nt,vs\n", "line 3: no samples"),
    ("# fs = 1e300\nvs\n1\n", r"sample rate 1e\+300 Hz is not a rate"),
    ("t,vs\n0,1\n1e-300,1\n2e-300,1\n", "is not a rate"),
    ("# fs = 10\n" + "1," * 2000 + "1\n", "line 2: 2001 channels; expected 1 to 1024"),
    ("# fs = 10\nvs\n" + "1" * 1_100_000 + "\n", "line 3: line longer than 1048576"),
])
def test_hostile_files_are_refused_on_opening(tmp_path, text, words):
    path = tmp_path / "x.csv"
    path.write_text(text)
    with pytest.raises(SourceFormatError, match=words) as err:
        open_reader(path)
    assert str(path) in str(err.value)


def test_a_time_that_is_not_finite_names_its_line(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("t,vs\n" + "".join(f"{k / 10},1\n" for k in range(10)) + "inf,1\n")
    with open_reader(path) as r, pytest.raises(SourceFormatError, match="line 12: time inf"):
        list(r.chunks(100))


@pytest.mark.parametrize("name, write", [
    ("h30hz90.txt", lambda p, x: np.savetxt(p, x, fmt="%.9g")),  # blanks, no header
    ("run.tsv", lambda p, x: np.savetxt(p, x, fmt="%.9g", delimiter="\t", header="a\tb\tc",
                                        comments="")),
    ("run.csv", lambda p, x: np.savetxt(p, x, fmt="%.9g", delimiter=";", comments="",
                                        header="# fs = 12800\na;b;c")),
])
def test_columns_split_by_blanks_tabs_or_semicolons(tmp_path, name, write):
    x = np.random.default_rng(0).standard_normal((300, 3)).astype(np.float32)
    path = tmp_path / name
    write(path, x)
    with open_reader(path, fs=12800.0) as r:
        assert len(r.columns) == 3 and r.columns[0].fs == 12800.0
        chunks = list(r.chunks(128))
    got = np.stack([np.concatenate([c.values for c in chunks if c.column == k])
                    for k in range(3)], axis=1)
    np.testing.assert_array_equal(got.astype(np.float32), x)  # 9 digits hold a float32


def test_a_gzipped_text_recording_reads_as_the_plain_one(tmp_path):
    plain, packed = tmp_path / "b30hz90.csv", tmp_path / "b30hz90.csv.gz"
    write_csv(plain, [[k, k * 0.5] for k in range(5000)], ["a1", "a2"], ["fs = 12800"])
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    with open_reader(plain) as a, open_reader(packed) as b:
        assert a.columns == b.columns
        for ca, cb in zip(a.chunks(1000), b.chunks(1000), strict=True):
            assert (ca.column, ca.t0) == (cb.column, cb.t0)
            np.testing.assert_array_equal(ca.values, cb.values)


def test_a_damaged_gzip_file_names_the_file_and_line(tmp_path):
    rows = "".join(f"{k},{k}\n" for k in range(200_000))
    cut = tmp_path / "cut.csv.gz"
    cut.write_bytes(gzip.compress(("# fs = 100\n" + rows).encode())[:20_000])
    with open_reader(cut) as r, pytest.raises(SourceFormatError) as err:
        list(r.chunks(1000))
    assert str(err.value).startswith(f"{cut}, line ") and "damaged gzip file" in str(err.value)
    fake = tmp_path / "fake.txt.gz"
    fake.write_text("1 2\n3 4\n")
    with pytest.raises(SourceFormatError, match=r"fake.txt.gz, line 1: damaged gzip file"):
        open_reader(fake, fs=10.0)


def test_only_a_text_recording_is_read_through_gzip(tmp_path):
    path = tmp_path / "run.wav.gz"
    path.write_bytes(gzip.compress(b"RIFF"))
    with pytest.raises(SourceConfigError, match=r"read as a text recording \(.csv.gz, "
                                                r".dat.gz, .tsv.gz, .txt.gz\), not as .wav"):
        open_reader(path)
