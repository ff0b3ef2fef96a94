"""The spectrum a speed is measured against, kept in the state folder across restarts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from monitor.dsp.speed import SpectrumSpeed
from monitor.errors import GearwatchError
from monitor.runtime.speed_reference import NAME, SpeedReference

FS = 10_000.0


def lines(rpm: float, seconds: float = 2.5, seed: int = 0) -> np.ndarray:
    """Shaft harmonics and a 30-tooth mesh at ``rpm``, in noise."""
    t = np.arange(int(seconds * FS)) / FS
    f = rpm / 60.0
    rng = np.random.default_rng(seed)
    return (sum(np.sin(2 * np.pi * k * f * t) / k for k in (1, 2, 3, 30, 60, 90))
            + 0.2 * rng.standard_normal(t.size))


def test_a_reference_is_written_once_taken_and_read_at_the_next_start(tmp_path):
    path = tmp_path / NAME
    first = SpeedReference(path, SpectrumSpeed(FS, 1500.0), "vs")
    first.keep()
    assert not path.exists()  # nothing taken yet
    first.tracker.push(lines(1500.0))
    first.keep()
    assert json.loads(path.read_text())["channel"] == "vs"
    # the monitor starts again with the rig at 0.8 × speed: measured as such
    again = SpeedReference(path, SpectrumSpeed(FS, 1500.0), "vs")
    assert np.array_equal(again.tracker.reference, first.tracker.reference)
    est = again.tracker.push(lines(1200.0, seed=1))
    assert np.abs(est.rpm - 1200.0).max() < 4.0


@pytest.mark.parametrize(("tracker", "channel", "message"), [
    (lambda: SpectrumSpeed(FS, 1500.0), "ae", "taken on channel 'vs'"),
    (lambda: SpectrumSpeed(2 * FS, 1500.0), "vs", "at 10000 Hz"),
    (lambda: SpectrumSpeed(FS, 1800.0), "vs", "for 1500 rpm"),
])
def test_a_reference_of_another_setup_is_refused_with_its_file(tmp_path, tracker, channel,
                                                               message):
    path = tmp_path / NAME
    kept = SpeedReference(path, SpectrumSpeed(FS, 1500.0), "vs")
    kept.tracker.push(lines(1500.0))
    kept.keep()
    with pytest.raises(GearwatchError, match=message) as err:
        SpeedReference(path, tracker(), channel)
    assert str(path) in str(err.value) and "remove it" in str(err.value)


def test_a_damaged_reference_is_named(tmp_path):
    path = tmp_path / NAME
    path.write_text('{"channel": "vs", "fs": 10000')
    with pytest.raises(GearwatchError, match="not a speed reference") as err:
        SpeedReference(path, SpectrumSpeed(FS, 1500.0), "vs")
    assert str(path) in str(err.value)


def test_a_disk_that_refuses_is_tried_again(tmp_path):
    folder = tmp_path / "gone"
    ref = SpeedReference(folder / NAME, SpectrumSpeed(FS, 1500.0), "vs")
    ref.tracker.push(lines(1500.0))
    ref.keep()  # the folder is not there: kept in memory, a warning
    assert not ref.saved
    folder.mkdir()
    ref.keep()
    assert ref.saved and (folder / NAME).exists()
