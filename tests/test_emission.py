"""The contact's acoustic emission: friction power along the line of action, its density,
and a stream that does not depend on its chunks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offline_model.defects import TipRemoval
from offline_model.emission import EmissionSource, EmissionStream
from offline_model.geometry import GearPair
from offline_model.stiffness import mesh_stiffness

PAIR = GearPair(30, 30, 2.5e-3, 10e-3)
HEALTHY = mesh_stiffness(PAIR)


def test_the_flanks_slide_in_proportion_to_the_distance_from_the_pitch_point():
    # single contact of one pair: slide is its distance from the pitch point
    s0, s1, pb = PAIR.s_start, PAIR.s_end, PAIR.base_pitch
    for s in (s1 - pb + 1e-4, PAIR.pitch_point, s0 + pb - 1e-4):
        roll = s - s0  # pair 0 at s = s_start + roll
        at = HEALTHY.slide[int(round(roll / HEALTHY.step))]
        assert at == pytest.approx(abs(s - PAIR.pitch_point), abs=2e-6)
    assert HEALTHY.slide.max() <= max(PAIR.pitch_point - s0, s1 - PAIR.pitch_point) + 1e-9


def test_a_removed_tip_hands_its_load_to_a_pair_that_slides_as_fast():
    # the next pair is near the start of its path, as far from the pitch point: the mean
    # sliding distance under load, and so the friction power, hardly changes
    tip = mesh_stiffness(PAIR, (TipRemoval(2.0),))
    assert tip.slide.mean() == pytest.approx(HEALTHY.slide.mean(), rel=0.01)
    assert not np.array_equal(tip.slide, HEALTHY.slide)


def test_friction_power_and_density():
    src = EmissionSource(friction=0.3, radiated_fraction=1e-6, loss_factor=0.01,
                         housing_mass=2.0)
    assert src.density_per_watt == pytest.approx(2 * math.sqrt(2) * math.pi * 1e-6 / 0.02)
    stream = EmissionStream(src, HEALTHY, 1e6, np.random.default_rng(0))
    omega = 155.7
    angle = np.arange(1000) * omega * 1e-6 + 0.01
    power = stream.friction_power(np.full(1000, 36.0), angle)
    expected = 0.3 * 36.0 * omega * 2.0 * np.interp(HEALTHY.roll(angle) / HEALTHY.step,
                                                    np.arange(HEALTHY.slide.size),
                                                    HEALTHY.slide)
    assert power[1:] == pytest.approx(expected[1:], rel=1e-6)


def test_the_stream_in_chunks_equals_one_pass():
    def run(cuts):
        stream = EmissionStream(EmissionSource(), HEALTHY, 1e6, np.random.default_rng(3))
        angle = np.arange(5000) * 155.7e-6
        force = 36.0 + 10.0 * np.sin(np.arange(5000) * 0.005)
        return np.concatenate([stream.push(f, a) for f, a in
                               zip(np.split(force, cuts), np.split(angle, cuts), strict=True)])

    whole = run([])
    assert run([7, 1200, 3100]) == pytest.approx(whole, rel=1e-12, abs=1e-12)
    assert np.std(whole) > 0
