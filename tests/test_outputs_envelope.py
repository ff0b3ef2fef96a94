"""Signals reduced to their min/max envelopes, as the rerun output logs them."""

from __future__ import annotations

import numpy as np
import pytest

from monitor.outputs.envelope import envelopes, envelopes_held, minmax_decimate


def test_minmax_decimation_keeps_the_extremes():
    x = np.array([0.0, 5.0, -1.0, 2.0, 7.0, 3.0, -4.0])
    index, values = minmax_decimate(x, 3)
    assert values.tolist() == [-1.0, 5.0, 2.0, 7.0, -4.0, -4.0]
    assert index.tolist() == [0.0, 1.5, 3.0, 4.5, 6.0, 7.5]


@pytest.mark.parametrize("kernel", [envelopes, envelopes_held], ids=["nogil", "held"])
def test_signals_back_to_back_are_reduced_each_as_on_its_own(kernel):
    rng = np.random.default_rng(3)
    pieces = [rng.normal(size=n) for n in (1000, 250, 2, 0, 251)]
    scales, t0 = np.array([0.5, 2.0, 1.0, 1.0, 0.25]), np.array([1.0, 0.9, 0.8, 0.7, 0.6])
    fs, factors = np.array([1e3, 250.0, 250.0, 125.0, 125.0]), np.array([4, 3, 8, 2, 1])
    bounds = np.cumsum([0, *map(len, pieces)])
    times, values, ends = kernel(np.concatenate(pieces), bounds, scales, t0, fs, factors)
    assert ends.tolist() == [500, 668, 670, 670, 921]
    for k, (x, start, end) in enumerate(zip(pieces, [0, *ends[:-1]], ends, strict=True)):
        index, v = (minmax_decimate(x * scales[k], factors[k]) if factors[k] > 2
                    else (np.arange(len(x)) * 1.0, x * scales[k]))
        assert values[start:end].tolist() == v.tolist()  # to the bit
        assert times[start:end].tolist() == (t0[k] + index / fs[k]).tolist()
