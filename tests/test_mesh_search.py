"""find_mesh: the gear mesh of a signal, against gearboxes whose teeth and speeds are known."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gearsignal as gs
import numpy as np
import pytest
from scipy import signal
from scipy.io import wavfile

from monitor.dsp.mesh_search import find_mesh

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "spectraquest-gfd"


@pytest.mark.parametrize("stages, rpm, fs", [
    (((30, 47),), 1487.0, 10_000.0),  # the paper rig's speed, the generator's default gear
    (((23, 61),), 1800.0, 25_600.0),
    (((17, 29),), 3000.0, 12_800.0),
])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_input_gear_of_a_one_stage_gearbox(stages, rpm, fs, seed):
    params = dataclasses.replace(gs.GearboxParams(), stages=stages, nominal_rpm=rpm, fs=fs)
    mesh = find_mesh(gs.generate(params, 4.0, seed=seed).vs, fs)
    shaft = rpm / 60.0
    assert mesh.teeth == stages[0][0]
    assert mesh.shaft_hz == pytest.approx(shaft, rel=2e-3)
    assert mesh.mesh_hz == pytest.approx(stages[0][0] * shaft, rel=2e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_of_the_meshes_of_a_two_stage_gearbox_with_its_own_shaft(seed):
    stages, rpm, fs = ((41, 67), (19, 53)), 900.0, 20_000.0
    params = dataclasses.replace(gs.GearboxParams(), stages=stages, nominal_rpm=rpm, fs=fs)
    mesh = find_mesh(gs.generate(params, 4.0, seed=seed).vs, fs)
    shafts = [rpm / 60.0, rpm / 60.0 * 41 / 67, rpm / 60.0 * 41 / 67 * 19 / 53]
    meshes = {(41, shafts[0]), (67, shafts[1]), (19, shafts[1]), (53, shafts[2])}
    assert any(mesh.teeth == z and mesh.shaft_hz == pytest.approx(f, rel=2e-3)
               for z, f in meshes), mesh


def test_a_mesh_whose_second_harmonic_is_stronger_is_found_at_its_fundamental():
    fs, shaft, teeth = 10_000.0, 24.8, 30
    t = np.arange(int(4 * fs)) / fs
    am = 1 + 0.3 * np.cos(2 * np.pi * shaft * t)
    x = am * (np.sin(2 * np.pi * teeth * shaft * t) + 2 * np.sin(4 * np.pi * teeth * shaft * t))
    x += 0.2 * np.random.default_rng(0).standard_normal(t.size)
    mesh = find_mesh(x, fs)
    assert (mesh.teeth, round(mesh.mesh_hz, 1)) == (30, 744.0)


def once_a_revolution(seed, fs, shaft, teeth, seconds=4.0):
    """Three mesh harmonics modulated 5 % once a revolution (sidebands at ±1 shaft order
    alone), the shaft's speed wandering some 0.05 % as a random walk, and white noise."""
    rng = np.random.default_rng(seed)
    n = int(seconds * fs)
    theta = 2 * np.pi * np.cumsum(shaft * (1 + 2e-6 * np.cumsum(rng.standard_normal(n)))) / fs
    x = sum(a * np.cos(h * teeth * theta) for h, a in ((1, 1.0), (2, 0.4), (3, 0.2)))
    return (1 + 0.05 * np.cos(theta)) * x + 0.05 * rng.standard_normal(n)


def test_a_mesh_modulated_once_a_revolution_is_found_or_not_guessed_a_tooth_off():
    found = []
    for fs, shaft, teeth in ((20_000.0, 25.0, 41), (10_000.0, 20.0, 23), (51_200.0, 30.0, 32)):
        for seed in range(6):
            mesh = find_mesh(once_a_revolution(seed, fs, shaft, teeth), fs)
            if mesh is not None:  # the wander can smear a line past telling its count
                assert mesh.teeth == teeth, (fs, seed, mesh)
                assert mesh.shaft_hz == pytest.approx(shaft, rel=2e-3)
                found.append(mesh)
    assert len(found) >= 15


@pytest.mark.parametrize("what", ["noise", "tone", "shaft harmonics"])
def test_no_mesh_where_nothing_is_modulated_by_a_shaft(what):
    fs = 10_000.0
    t = np.arange(int(4 * fs)) / fs
    rng = np.random.default_rng(1)
    x = rng.standard_normal(t.size)
    if what == "tone":  # a line without sidebands
        x = 0.1 * x + np.sin(2 * np.pi * 743.5 * t)
    elif what == "shaft harmonics":  # a comb of like lines, none standing above the others
        x = 0.1 * x + sum(np.sin(2 * np.pi * h * 24.8 * t + h) for h in range(1, 60))
    assert find_mesh(x, fs) is None


def test_sidebands_too_faint_beside_the_line_are_not_taken_for_a_mesh():
    fs, shaft = 10_000.0, 24.8
    t = np.arange(int(4 * fs)) / fs
    x = (1 + 0.002 * np.cos(2 * np.pi * shaft * t)) * np.sin(2 * np.pi * 30 * shaft * t)
    x += 1e-4 * np.random.default_rng(2).standard_normal(t.size)  # sidebands −60 dB
    assert find_mesh(x, fs) is None


def test_the_offline_models_gear_where_a_defect_modulates_it():
    # the paper rig's 30/30 pair at 1487 rpm: its ideal healthy gear barely modulates the mesh
    replay_data = Path(__file__).resolve().parents[1] / "replay_data"
    for name, expected in (("healthy.npz", None), ("tip_1mm.npz", 30), ("crack.npz", 30)):
        d = np.load(replay_data / name)
        mesh = find_mesh(d["vs"][:40_000].astype(np.float64), float(d["fs"]))
        assert (mesh and mesh.teeth) == expected, (name, mesh)
        if mesh:
            assert mesh.shaft_hz == pytest.approx(1487.0 / 60.0, rel=1e-3)


def test_too_short_a_stretch_finds_nothing():
    assert find_mesh(np.ones(999), 1000.0) is None
    with pytest.raises(ValueError, match="1-D"):
        find_mesh(np.ones((2, 2000)), 1000.0)


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared SpectraQuest recordings are absent")
@pytest.mark.parametrize("state", ["healthy", "broken"])
@pytest.mark.parametrize("seconds", [2.0, 4.0, 8.0])
def test_the_first_stage_of_the_measured_spectraquest_gearbox(state, seconds):
    # the data's README infers a 32-tooth input pinion at about 29.6 Hz, meshing at 947.5 Hz
    fs, x = wavfile.read(SHARED / f"gfd_{state}_30hz_load90_a1.wav")
    mesh = find_mesh(x[: int(seconds * fs)].astype(np.float64), float(fs))
    assert mesh.teeth == 32
    assert mesh.shaft_hz == pytest.approx(29.61, abs=0.03)


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared SpectraQuest recordings are absent")
@pytest.mark.parametrize("resonance_hz", [860.0, 874.0, 1010.0])
@pytest.mark.parametrize("direct", [0.1, 0.3])
def test_a_housing_resonance_that_lifts_a_sideband_above_the_line_leaves_the_mesh(
        resonance_hz, direct):
    # a sensor elsewhere on the housing hears the gear through a resonance: at 860 Hz it
    # lifts the third lower sideband (29 × 29.6 Hz) above the mesh line, which the mesh's
    # harmonics (2 and 3 × 947.8 Hz) still tell apart
    fs, x = wavfile.read(SHARED / "gfd_healthy_30hz_load90_a1.wav")
    x = x[: int(4 * fs)].astype(np.float64)
    b, a = signal.iirpeak(resonance_hz, 22.0, fs)
    mesh = find_mesh(direct * x + 0.6 * signal.lfilter(b, a, x), float(fs))
    assert (mesh.teeth, round(mesh.shaft_hz, 1)) == (32, 29.6)
