"""The two-sided CUSUM: small lasting shifts add up, one outlier does not."""

from __future__ import annotations

import numpy as np
import pytest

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
