"""UFF reader: type-58 datasets written with pyuff."""

from __future__ import annotations

import numpy as np
import pytest
import pyuff

from drivers.base import SourceFormatError
from drivers.formats import open_reader


def dataset(name: str, data: np.ndarray, dt: float, units: str = "m/s^2") -> dict:
    return pyuff.prepare_58(
        binary=0, id1=name, func_type=1, rsp_node=1, rsp_dir=3, ref_node=0, ref_dir=0,
        ord_data_type=4, num_pts=data.size, abscissa_spacing=1, abscissa_min=0.0,
        abscissa_inc=dt, data=data, x=np.arange(data.size) * dt, abscissa_spec_data_type=17,
        ordinate_spec_data_type=12, orddenom_spec_data_type=0, z_axis_spec_data_type=0,
        ordinate_axis_units_lab=units, abscissa_axis_units_lab="s")


def test_each_type_58_dataset_is_a_channel(tmp_path):
    vs, ae = np.sin(np.arange(500.0)), np.cos(np.arange(200.0))
    path = tmp_path / "rig.uff"
    pyuff.UFF(str(path)).write_sets([dataset("vs", vs, 1e-4), dataset("ae", ae, 1e-5, "V")],
                                    mode="overwrite")
    with open_reader(path) as r:
        assert [(c.name, c.fs, c.units) for c in r.columns] == [
            ("vs", 1e4, "m/s^2"), ("ae", 1e5, "V")]
        chunks = list(r.chunks(128))
    np.testing.assert_allclose(np.concatenate([c.values for c in chunks if c.column == 0]), vs)
    np.testing.assert_allclose(np.concatenate([c.values for c in chunks if c.column == 1]), ae)
    assert [c.t0 for c in chunks if c.column == 1] == pytest.approx([0, 128e-5])


def test_not_a_uff_file_is_an_error(tmp_path):
    path = tmp_path / "bad.uff"
    path.write_text("hello\n")
    with pytest.raises(SourceFormatError, match="bad.uff"):
        open_reader(path)
