"""The trend clock: a stream anchored once on the wall clock, anew when it starts over, and
never stamped before what came earlier."""

from __future__ import annotations

import numpy as np

from monitor.trends.clock import StreamClock


def test_a_stream_keeps_its_own_spacing_from_its_first_arrival():
    clock = StreamClock()
    first = clock.stamp(np.array([0.1, 0.2]), arrival=1000.25)
    np.testing.assert_allclose(first, [1000.15, 1000.25])
    # a recording replayed fast arrives early, a live one late: the spacing is the stream's
    np.testing.assert_allclose(clock.stamp(np.array([0.3, 5.0]), arrival=1000.3),
                               [1000.35, 1005.05])
    np.testing.assert_allclose(clock.stamp(np.array([5.1]), arrival=2000.0), [1005.15])
    assert clock.at(2.0, arrival=3000.0) == 1002.05  # an alarm of the stream
    assert StreamClock().at(2.0, arrival=3000.0) == 3000.0  # of one not yet seen


def test_a_stream_that_starts_over_is_anchored_anew():
    clock = StreamClock()
    clock.stamp(np.array([10.0]), arrival=1000.0)
    np.testing.assert_allclose(clock.stamp(np.array([0.1]), arrival=1500.0), [1500.0])


def test_no_stamp_comes_before_the_last_one():
    clock = StreamClock(after=2000.0)  # the store holds windows up to then
    t = clock.stamp(np.array([0.1, 0.2]), arrival=1000.0)  # a clock set back
    assert t[0] > 2000.0 and np.isclose(t[1] - t[0], 0.1)
    restarted = clock.stamp(np.array([0.1]), arrival=1000.0)
    assert restarted[0] > t[1]


def test_a_stamp_after_the_stores_latest_never_rounds_onto_its_microsecond():
    # the stores keep whole microseconds, and a double near 1.8e9 s carries 0.24 µs: a stamp
    # on the latest stored microsecond would be taken for that window and dropped
    rng = np.random.default_rng(0)
    for latest in 1.797e9 + rng.uniform(0.0, 1e4, 2000):
        clock = StreamClock(after=latest)  # the stream comes back early: stamped after it
        (stamp,) = clock.stamp(np.array([2.1]), arrival=latest - 5.0)
        assert round(stamp * 1e6) > round(latest * 1e6)
