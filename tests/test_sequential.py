"""The two-sided CUSUM: small lasting shifts add up, one outlier does not."""

from __future__ import annotations

import numpy as np
import pytest

from monitor.detection.limits import CLIP
from monitor.detection.sequential import Cusum


def run(c: Cusum, z):
    return [tuple(bool(s[0]) for s in c.update(np.array([v]), np.array([v]))) for v in z]


def test_a_lasting_shift_signals_and_clears_once_the_evidence_is_used_up():
    c = Cusum(k=np.full(1, 0.5), h=np.full(1, 5.0))
    signals = run(c, [1.5] * 10 + [0.0] * 30)
    rises = [up for up, _ in signals]
    assert rises.index(True) == 5  # (1.5 − 0.5) per sample passes 5 at the sixth
    assert c.sum[0][0] == 0.0 and not rises[-1]
    # held from the sixth shifted sample until the sum, capped at 2 h = 10, is used up at
    # 0.5 a sample: 20 samples later
    assert rises.count(True) == 5 + 19


def test_one_outlier_cannot_raise_it():
    c = Cusum(k=np.full(1, 0.5), h=np.full(1, 5.0))
    assert not any(up for up, _ in run(c, [0.0, 1e6, 0.0, 0.0]))  # clipped to 4 spreads


def test_falls_signal_on_their_own_side_and_runs_are_measured():
    c = Cusum(k=np.full(2, 0.5), h=np.full(2, 3.0))
    for t in range(8):
        up, down = c.update(np.array([1.5, -1.5]), np.array([1.5, -1.5]), t=float(t))
    assert up.tolist() == [True, False] and down.tolist() == [False, True]
    assert c.run_mean(0)[0] == pytest.approx(1.5) and c.run_mean(1)[1] == pytest.approx(-1.5)
    assert c.since[0][0] == 0.0


def test_masked_and_disabled_features_keep_their_evidence():
    c = Cusum(k=np.full(2, 0.5), h=np.array([3.0, np.nan]))
    c.update(np.array([2.0, 9.0]), np.array([2.0, 9.0]))
    c.update(np.array([9.0, 9.0]), np.array([9.0, 9.0]), mask=np.array([False, True]))
    assert c.sum[0].tolist() == [1.5, 0.0]


def test_held_signals_and_saved_evidence_carry_on():
    c = Cusum(k=np.full(1, 0.5), h=np.full(1, 4.0))
    c.hold(np.array([True]), np.array([False]))
    assert run(c, [0.0] * 7) == [(True, False)] * 7 and run(c, [0.0]) == [(False, False)]
    run(c, [2.0, 2.0])
    again = Cusum(k=np.full(1, 0.5), h=np.full(1, 4.0))
    again.load_state(c.state_dict())
    assert again.sum[0].tolist() == c.sum[0].tolist()
    again.load_state({"sum": [[-1.0], [0.0]], "signal": [[False], [False]]})  # refused
    assert again.sum[0].tolist() == c.sum[0].tolist()


def _numpy_update(c: Cusum, z_up, z_down, mask, t):
    """The CUSUM's update written out in numpy, array by array: the reference."""
    for side, z in ((0, np.clip(z_up, -CLIP, CLIP)), (1, -np.clip(z_down, -CLIP, CLIP))):
        s, sig, since = c.sum[side], c.signal[side], c.since[side]
        k, h = c.k[side], c.h[side]
        use = np.isfinite(z) & np.isfinite(h) & mask
        new = np.maximum(0.0, s + np.where(use, z - k, 0.0))
        new = np.where(use, np.minimum(new, 2.0 * h), s)
        started = use & (s == 0.0) & (new > 0.0)
        since[started] = t
        c._run[side][started], c._count[side][started] = 0.0, 0.0
        going = use & (new > 0.0)
        c._run[side][going] += z[going]
        c._count[side][going] += 1
        since[use & (new == 0.0)] = np.nan
        sig[use & (new > h)] = True
        sig[use & (new == 0.0)] = False
        s[...] = new


def test_the_update_is_the_numpy_formulation_to_the_bit():
    rng = np.random.default_rng(5)
    shape = (6, 3)
    k, h = np.full(shape, 0.5), rng.uniform(2.0, 5.0, shape)
    k[0, 0], h[1, 1] = np.nan, np.nan  # disabled features
    fast, slow = Cusum(k, (h, 2 * h)), Cusum(k, (h, 2 * h))
    for t in range(300):
        z = rng.normal(0.8 if t % 100 < 60 else -1.2, 1.0, (2, *shape))
        z[rng.random(z.shape) < 0.05] = np.nan
        z[0, 2, 2], z[1, 3, 0] = np.inf, -np.inf
        mask = rng.random(shape) < 0.9
        up, down = fast.update(z[0], z[1], mask, float(t))
        _numpy_update(slow, z[0], z[1], mask, float(t))
        assert np.array_equal(up, slow.signal[0]) and np.array_equal(down, slow.signal[1])
        for a, b in ((fast.sum, slow.sum), (fast.since, slow.since), (fast._run, slow._run),
                     (fast._count, slow._count)):
            assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b, strict=True))
    assert fast.signal[0].any() and fast.signal[1].any()
