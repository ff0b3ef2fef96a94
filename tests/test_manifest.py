"""Sidecars and manifests: channel tables and labels, validated with monitor.schema."""

from __future__ import annotations

import pytest

from drivers.manifest import ChannelMap, Labels, load, load_manifest, load_sidecar, sidecar_path
from monitor.errors import ConfigError

SIDECAR = """
fs = 10000.0
[labels]
condition = "defect"
defect = "tip"
size = 1.0e-3
onset = 10.0
[[channels]]
column = "ch0"
name = "vs"
sensitivity = 0.0102
scale = 10.0
input_range = 490.0
adc_bits = 10
"""


def test_sidecar_gives_channels_and_labels(tmp_path):
    rec_path = tmp_path / "run.csv"
    rec_path.write_text("1\n")
    sidecar_path(rec_path).write_text(SIDECAR)
    assert sidecar_path(rec_path).name == "run.csv.toml"
    rec = load_sidecar(rec_path)
    assert rec.path == rec_path and rec.fs == 10000.0
    assert rec.labels == Labels("defect", "tip", 1e-3, 10.0)
    assert rec.channels == (ChannelMap("ch0", "vs", None, None, 10.0, 0.0102, 490.0, 10),)
    assert not rec.labels.defect_at(9.99) and rec.labels.defect_at(10.0)
    assert load(rec_path) == (rec,)


def test_recording_without_sidecar_has_nothing_to_add(tmp_path):
    rec = load_sidecar(tmp_path / "bare.wav")
    assert (rec.fs, rec.labels, rec.channels) == (None, None, None)


def test_manifest_defaults_and_overrides(tmp_path):
    for name in ("healthy.csv", "tip.csv"):
        (tmp_path / name).write_text("1\n")
    path = tmp_path / "set.toml"
    path.write_text("""
fs = 100.0
[[channels]]
column = 0
name = "vs"
[[recordings]]
file = "healthy.csv"
labels = { condition = "healthy" }
[[recordings]]
file = "tip.csv"
fs = 200.0
labels = { condition = "defect", defect = "tip", onset = 5.0 }
""")
    healthy, tip = load_manifest(path)
    assert healthy.path == tmp_path / "healthy.csv" and healthy.fs == 100.0
    assert tip.fs == 200.0 and tip.channels == healthy.channels == (ChannelMap(0, "vs"),)
    assert healthy.labels == Labels("healthy") and not healthy.labels.defect_at(1e9)
    assert tip.labels == Labels("defect", "tip", None, 5.0)


def test_defect_without_onset_is_present_from_the_start(tmp_path):
    (tmp_path / "a.csv").write_text("1\n")
    sidecar_path(tmp_path / "a.csv").write_text(
        '[labels]\ncondition = "defect"\ndefect = "crack"\n')
    assert load_sidecar(tmp_path / "a.csv").labels.defect_at(0.0)


@pytest.mark.parametrize("defect, name", [("broken tooth", "broken tooth"),
                                          (" spall ", "spall"), (None, None)])
def test_a_defect_takes_any_name_or_none(tmp_path, defect, name):
    (tmp_path / "a.wav").write_bytes(b"")
    given = "" if defect is None else f'defect = "{defect}"\n'
    sidecar_path(tmp_path / "a.wav").write_text(
        f'[labels]\ncondition = "defect"\n{given}size = 2.0e-3\nonset = 1.5\n')
    assert load_sidecar(tmp_path / "a.wav").labels == Labels("defect", name, 2e-3, 1.5)


def test_a_defect_named_needs_no_condition(tmp_path):
    (tmp_path / "a.wav").write_bytes(b"")
    sidecar_path(tmp_path / "a.wav").write_text('[labels]\ndefect = "broken tooth"\n')
    assert load_sidecar(tmp_path / "a.wav").labels == Labels("defect", "broken tooth", None, 0.0)


@pytest.mark.parametrize("text, key, what", [
    ("[labels]\n", "labels.condition", "missing; expected one of 'healthy', 'defect'"),
    ('[labels]\ncondition = "healthy"\nonset = 3.0\n', "labels.onset", "healthy"),
    ('[labels]\ncondition = "defect"\ndefect = " "\n', "labels.defect", "the defect's name"),
    ('[labels]\ncondition = "defect"\ndefect = "a\\nb"\n', "labels.defect", "on one line"),
    ('[labels]\ncondition = "broken"\n', "labels.condition", "one of"),
    ("fs = -1.0\n", "fs", r"in \[0.001, 1e\+09\]"),
    ("fs = inf\n", "fs", "expected a finite number"),
    ("[[channels]]\nscale = 1e300\n", "channels[0].scale", "magnitude at most 1e\\+15"),
    ("colour = 3\n", "colour", "unknown key"),
    ('[[channels]]\nname = "vs"\nkind = "xx"\n', "channels[0].kind", "one of"),
    ('[[channels]]\nname = "vs"\n[[channels]]\nname = "vs"\n', "channels", "listed twice"),
    ("[[channels]]\nscale = 0.0\n", "channels[0].scale", "non-zero"),
    ('[[channels]]\nname = "vs"\nkind = "vs"\npulses_per_rev = 1\n',
     "channels[0].pulses_per_rev", "only a tacho channel"),
    ('[[channels]]\nname = "t"\nkind = "tacho"\npulses_per_rev = 0\n',
     "channels[0].pulses_per_rev", ">= 1"),
])
def test_bad_sidecar_names_file_and_key(tmp_path, text, key, what):
    (tmp_path / "r.wav").write_bytes(b"")
    side = sidecar_path(tmp_path / "r.wav")
    side.write_text(text)
    with pytest.raises(ConfigError, match=what) as err:
        load_sidecar(tmp_path / "r.wav")
    assert err.value.file == str(side) and err.value.key == key


def test_manifest_with_a_missing_recording_names_it(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text('[[recordings]]\nfile = "gone.wav"\n')
    with pytest.raises(ConfigError, match="gone.wav") as err:
        load(path)
    assert err.value.key == "recordings[0].file"


def test_tacho_and_load_channels(tmp_path):
    (tmp_path / "op.npz").write_bytes(b"")
    sidecar_path(tmp_path / "op.npz").write_text(
        'fs = 10000.0\n'
        '[[channels]]\ncolumn = "tacho"\nname = "tacho"\nkind = "tacho"\nunits = "V"\n'
        'pulses_per_rev = 60\n'
        '[[channels]]\ncolumn = "torque"\nname = "torque"\nkind = "load"\nunits = "N.m"\n')
    tacho, torque = load_sidecar(tmp_path / "op.npz").channels
    assert (tacho.kind, tacho.pulses_per_rev) == ("tacho", 60)
    assert (torque.kind, torque.units, torque.pulses_per_rev) == ("load", "N.m", None)
