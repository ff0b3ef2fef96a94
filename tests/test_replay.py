"""ReplaySource: every format as Blocks, sidecars and manifests, pacing, looping."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
import pyuff
import scipy.io.wavfile
from nptdms import ChannelObject, TdmsWriter

from drivers import G, open_source
from drivers.base import SourceConfigError, SourceFormatError
from drivers.manifest import sidecar_path
from drivers.replay import ReplaySource, _samples

FS = 1000.0
SIGNAL = np.sin(2 * np.pi * 37.0 * np.arange(2500) / FS) * 3.0


def write_every_format(folder):
    """The same signal as WAV, CSV, NPY, NPZ, TDMS and UFF, each with its own library."""
    paths = {}
    paths["wav"] = folder / "s.wav"
    scipy.io.wavfile.write(paths["wav"], int(FS), SIGNAL)
    paths["csv"] = folder / "s.csv"
    paths["csv"].write_text(f"# fs = {FS}\nvs\n" + "".join(f"{v!r}\n" for v in SIGNAL.tolist()))
    paths["npy"] = folder / "s.npy"
    np.save(paths["npy"], SIGNAL)
    paths["npz"] = folder / "s.npz"
    np.savez(paths["npz"], fs=FS, vs=SIGNAL)
    paths["tdms"] = folder / "s.tdms"
    with TdmsWriter(paths["tdms"]) as w:
        w.write_segment([ChannelObject("g", "vs", SIGNAL,
                                       properties={"wf_increment": 1 / FS})])
    paths["uff"] = folder / "s.uff"
    pyuff.UFF(str(paths["uff"])).write_sets([pyuff.prepare_58(
        binary=0, id1="vs", func_type=1, rsp_node=1, rsp_dir=3, ref_node=0, ref_dir=0,
        ord_data_type=4, num_pts=SIGNAL.size, abscissa_spacing=1, abscissa_min=0.0,
        abscissa_inc=1 / FS, data=SIGNAL, x=np.arange(SIGNAL.size) / FS, abscissa_spec_data_type=17,
        ordinate_spec_data_type=12, orddenom_spec_data_type=0, z_axis_spec_data_type=0)],
        mode="overwrite")
    for fmt, path in paths.items():
        fs_line = "fs = 1000.0\n" if fmt == "npy" else ""
        sidecar_path(path).write_text(fs_line + '[[channels]]\ncolumn = 0\nname = "vs"\n')
    return paths


@pytest.mark.parametrize("fmt", ["wav", "csv", "npy", "npz", "tdms", "uff"])
def test_every_format_replays_the_same_stream(tmp_path, fmt):
    path = write_every_format(tmp_path)[fmt]
    with open_source("replay", path=path, block_size=1000) as src:
        assert [(c.name, c.kind, c.fs, c.units) for c in src.channels] == [
            ("vs", "vs", FS, "V")]
        blocks = list(src)
    assert [(b.channel, b.t0, b.seq, b.new_segment) for b in blocks] == [
        ("vs", 0.0, 0, True), ("vs", 1.0, 1, False), ("vs", 2.0, 2, False)]
    samples = np.concatenate([b.samples for b in blocks])
    assert samples.dtype == np.float64
    # UFF is ASCII with a few significant digits; the others store the values exactly
    np.testing.assert_allclose(samples, SIGNAL, rtol=1e-4 if fmt == "uff" else 0, atol=0)


def test_sidecar_converts_volts_to_acceleration(tmp_path):
    path = tmp_path / "vs.wav"
    counts = np.array([0, 16384, -32768, 32767], np.int16)  # PCM16
    scipy.io.wavfile.write(path, 10000, counts)
    sidecar_path(path).write_text(
        '[[channels]]\nname = "vs"\nscale = 10.0\nsensitivity = 0.0101972\n'
        "input_range = 980.665\nadc_bits = 16\n")  # ±10 V full scale, AS-065 100 mV/g
    with ReplaySource(path) as src:
        (spec,) = src.channels
        (block,) = list(src)
    assert (spec.units, spec.sensitivity, spec.adc_bits) == ("m/s^2", 0.0101972, 16)
    np.testing.assert_allclose(block.samples[:3] / G, [0, 50.0, -100.0], rtol=1e-5)  # 5 V = 50 g


def test_manifest_plays_recordings_end_to_end_with_labels(tmp_path):
    for name, n in (("healthy.csv", 300), ("tip.csv", 200)):
        (tmp_path / name).write_text("".join(f"{k}\n" for k in range(n)))
    path = tmp_path / "set.toml"
    path.write_text("""
fs = 100.0
[[channels]]
name = "vs"
[[recordings]]
file = "healthy.csv"
labels = { condition = "healthy" }
[[recordings]]
file = "tip.csv"
labels = { condition = "defect", defect = "tip", size = 1e-3, onset = 1.5 }
""")
    with ReplaySource(path, block_size=128) as src:
        blocks = list(src)
        spans = src.timeline
    assert [(b.t0, b.new_segment) for b in blocks] == [
        (0.0, True), (1.28, False), (2.56, False), (3.0, True), (4.28, False)]
    assert [b.seq for b in blocks] == [0, 1, 2, 3, 4]
    assert [(s.t_start, s.t_end) for s in spans] == [(0.0, 3.0), (3.0, 5.0)]
    assert spans[1].onset == 4.5 and spans[0].onset is None
    assert src.span_at(2.9) is spans[0] and src.span_at(3.0) is spans[1]
    assert [spans[1].defect_at(t) for t in (4.4, 4.5)] == [False, True]
    assert spans[0].defect_at(1.0) is False
    assert [s.healthy_time for s in spans] == [3.0, 1.5]


def test_loop_restarts_with_increasing_time(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, np.arange(10.0))
    with ReplaySource(path, fs=10.0, loop=True, block_size=4) as src:
        blocks = list(itertools.islice(src, 7))
    assert [b.t0 for b in blocks] == [0.0, 0.4, 0.8, 1.0, 1.4, 1.8, 2.0]
    assert [b.new_segment for b in blocks] == [True, False, False, True, False, False, True]


def test_the_blocks_of_one_read_are_views_of_one_array(tmp_path):
    # a second of stream is read and scaled at once: the monitor joins a run of its blocks
    # without a copy (`monitor.runtime.rig.merge`)
    path = tmp_path / "a.npy"
    np.save(path, np.arange(2500, dtype=np.float32))
    with ReplaySource(path, fs=1000.0, block_size=100) as src:
        blocks = list(src)
    assert [b.samples.size for b in blocks] == [100] * 25
    assert [b.t0 for b in blocks[9:12]] == pytest.approx([0.9, 1.0, 1.1])
    assert [b.new_segment for b in blocks].count(True) == 1
    reads = [blocks[0].samples.base, blocks[10].samples.base, blocks[20].samples.base]
    assert len({id(r) for r in reads}) == 3
    assert all(b.samples.base is reads[b.seq // 10] for b in blocks)
    np.testing.assert_array_equal(np.concatenate([b.samples for b in blocks]), np.arange(2500))


def test_channel_selection_and_non_finite_pass_through(tmp_path):
    path = tmp_path / "two.csv"
    path.write_text("# fs = 10\na,b\n1,nan\n2,inf\n3,4\n")
    with ReplaySource(path, channels=["b"]) as src:
        assert [c.name for c in src.channels] == ["b"]
        (block,) = list(src)
    assert block.channel == "b" and block.n_nonfinite == 2
    assert np.isnan(block.samples[0]) and block.samples[2] == 4.0
    with pytest.raises(SourceConfigError, match="no channel 'c'; channels: a, b"):
        ReplaySource(path, channels=["c"]).open()


def test_a_channel_map_describes_a_bare_file(tmp_path):
    path = tmp_path / "bare.csv"  # no rate, no sidecar: its channels are a and b
    path.write_text("a,b\n" + "".join(f"{k},{2 * k}\n" for k in range(100)))
    with ReplaySource(path, fs=50.0, channel_map=[
            {"column": 0, "name": "vs", "kind": "vs", "units": "m/s^2"},
            {"column": 1, "name": "speed", "kind": "tacho"}]) as src:
        assert [(c.name, c.kind, c.units, c.fs) for c in src.channels] == [
            ("vs", "vs", "m/s^2", 50.0), ("speed", "tacho", "V", 50.0)]
        blocks = list(src)
    assert {b.channel for b in blocks} == {"vs", "speed"}
    assert blocks[-1].t_end == pytest.approx(2.0)
    with pytest.raises(SourceConfigError, match=r"replay .*bare.csv: option "
                       r"channel_map\[0\].kind: expected one of"):
        ReplaySource(path, fs=50.0, channel_map=[{"column": 0, "kind": "accel"}])
    with pytest.raises(SourceConfigError, match="column 2 out of range; the file has 2 channels "
                       r"\(a, b\); see 'Sidecars and manifests' in the README"):
        ReplaySource(path, fs=50.0, channel_map=[{"column": 2, "name": "vs"}]).open()


def test_real_time_pacing_holds_blocks_back(tmp_path):
    path = tmp_path / "p.npy"
    np.save(path, np.zeros(50))
    t = time.monotonic()
    with ReplaySource(path, fs=100.0, speed=2.0, block_size=10) as src:
        n = sum(1 for _ in src)
    # 0.5 s of signal at twice real time: the last block is due 0.2 s after the first
    assert n == 5 and time.monotonic() - t >= 0.2


def test_aewin_file_replays_waveforms_as_segments(shared_data):
    path = shared_data / "mistras-dta" / "210527-CH1-15.DTA"
    with np.load(shared_data / "mistras-dta" / "210527-CH1-15.npz") as ref:
        wfm = ref["wfm"]
    with ReplaySource(path, channels=["ae5", "ae7"], block_size=100) as src:  # never split
        assert {c.kind for c in src.channels} == {"ae"}
        blocks = list(src)
    expect = [w for w in wfm if w["CH"] in (5, 7)]
    assert len(blocks) == len(expect) == 5 and all(b.new_segment for b in blocks)
    for b, w in zip(blocks, expect, strict=True):
        np.testing.assert_array_equal(b.samples, np.frombuffer(w["WAVEFORM"]))


def test_bad_options_and_unknown_format_are_clear(tmp_path):
    with pytest.raises(SourceConfigError, match="speed"):
        ReplaySource(tmp_path / "x.wav", speed=0)
    (tmp_path / "x.mp3").write_bytes(b"")
    with pytest.raises(SourceConfigError, match="unknown recording format '.mp3'"):
        ReplaySource(tmp_path / "x.mp3").open()
    bad = tmp_path / "m.toml"
    bad.write_text("recordings = 3\n")
    with pytest.raises(SourceConfigError, match="m.toml: key 'recordings'"):
        ReplaySource(bad)


@pytest.mark.parametrize("options, words", [
    (dict(loop="yes"), "option loop: expected true or false"),
    (dict(speed="fast"), "option speed: expected a number or none"),
    (dict(block_size=1.5), "option block_size: expected a whole number"),
    (dict(fs=float("inf")), "option fs: expected a finite number"),
    (dict(channels="vs"), "option channels: expected a list"),
])
def test_options_are_type_checked(tmp_path, options, words):
    np.save(tmp_path / "x.npy", np.zeros(10))
    with pytest.raises(SourceConfigError, match=words):
        ReplaySource(tmp_path / "x.npy", **options)


def test_a_recording_of_no_samples_is_an_error_not_an_empty_replay(tmp_path):
    (tmp_path / "e.csv").write_text("# fs = 1000\nvs\n")
    with pytest.raises(SourceFormatError, match=r"e.csv, line 3: no samples"):
        list(ReplaySource(tmp_path / "e.csv"))


@pytest.mark.parametrize("dtype", ["float32", "float64", "int16", "int32", "uint8", "float16"])
def test_a_chunk_becomes_float64_samples_scaled_with_the_non_finite_ones_of_each_block_counted(
        dtype):
    rng = np.random.default_rng(3)
    table = (100 * rng.standard_normal((50, 2))).astype(dtype)  # two columns: strided
    if np.dtype(dtype).kind == "f":
        table[[4, 9, 30], 1] = [np.nan, np.inf, -np.inf]
    for column in (0, 1):
        values = table[:, column]
        x, bad = _samples(values, 0.25, 20)  # blocks of 20, 20 and 10 samples
        assert x.dtype == np.float64
        np.testing.assert_array_equal(x, values.astype(np.float64) * 0.25)
        finite = np.isfinite(values.astype(np.float64))
        assert bad.tolist() == [np.count_nonzero(~finite[i:i + 20]) for i in (0, 20, 40)]
    assert _samples(table[:, 1], 1.0, 20)[1].tolist() == (
        [2, 1, 0] if np.dtype(dtype).kind == "f" else [0, 0, 0])
    assert _samples(table[:0, 1], 1.0, 20)[1].tolist() == [0]  # no samples: one empty block
