"""TDMS reader: files written with npTDMS's TdmsWriter."""

from __future__ import annotations

import numpy as np
import pytest
from nptdms import ChannelObject, TdmsWriter

from drivers.base import SourceFormatError
from drivers.formats import open_reader


def test_channels_rate_units_and_start_time_come_from_the_file(tmp_path):
    vs = np.sin(np.arange(3000.0))
    ae = np.arange(3000, dtype=np.int32)
    props = {"wf_increment": 1e-4, "wf_start_offset": 2.0, "unit_string": "m/s^2"}
    path = tmp_path / "rig.tdms"
    with TdmsWriter(path) as w:  # two segments, as LabVIEW writes while acquiring
        for part in (slice(0, 1700), slice(1700, None)):
            w.write_segment([ChannelObject("rig", "vs", vs[part], properties=props),
                             ChannelObject("rig", "ae", ae[part],
                                           properties={"wf_increment": 1e-5})])
    with open_reader(path) as r:
        assert [(c.name, c.fs, c.units) for c in r.columns] == [
            ("vs", 10000.0, "m/s^2"), ("ae", 100000.0, None)]
        chunks = list(r.chunks(1000))
    got = [c for c in chunks if c.column == 0]
    assert [c.t0 for c in got] == [2.0, 2.1, 2.2]
    np.testing.assert_array_equal(np.concatenate([c.values for c in got]), vs)
    np.testing.assert_array_equal(np.concatenate([c.values for c in chunks if c.column]), ae)


def test_same_channel_in_two_groups_is_named_by_group(tmp_path):
    path = tmp_path / "two.tdms"
    with TdmsWriter(path) as w:
        w.write_segment([ChannelObject(g, "x", np.zeros(4), properties={"wf_increment": 0.5})
                         for g in ("a", "b")])
    with open_reader(path) as r:
        assert [c.name for c in r.columns] == ["a/x", "b/x"]


def test_missing_rate_and_corrupt_file_are_errors(tmp_path):
    path = tmp_path / "norate.tdms"
    with TdmsWriter(path) as w:
        w.write_segment([ChannelObject("g", "x", np.zeros(4))])
    with pytest.raises(SourceFormatError, match="no sample rate") as err:
        open_reader(path)
    assert "norate.tdms[x]" in str(err.value)
    bad = tmp_path / "bad.tdms"
    bad.write_bytes(b"TDSm" + bytes(40))
    with pytest.raises(SourceFormatError, match="not a valid TDMS file"):
        open_reader(bad, fs=1.0)


@pytest.mark.parametrize("props, words", [
    ({"wf_increment": 1e-300}, "sample rate 1e\\+300 Hz is not a rate"),
    ({"wf_increment": float("nan")}, "sample rate nan Hz is not a rate"),
    ({"wf_increment": 1e-4, "wf_start_offset": float("nan")}, "time nan s is not a time"),
    ({"wf_increment": "fast"}, "property wf_increment = 'fast' is not a number"),
])
def test_absurd_waveform_properties_are_errors(tmp_path, props, words):
    path = tmp_path / "bad.tdms"
    with TdmsWriter(path) as w:
        w.write_segment([ChannelObject("g", "x", np.zeros(4), properties=props)])
    with pytest.raises(SourceFormatError, match=words) as err:
        open_reader(path)
    assert "bad.tdms[x]" in str(err.value)
