"""`StreamClock`: a stream's times (s since its source opened) on the Unix clock.

A stream is anchored once, by the wall clock at its first windows: a real-time source's
stream time runs with the wall clock, and a recording replayed as fast as possible keeps its
own spacing (it lies from the replay's start on, as if recorded then). A stream whose time
goes back (its source opened again) is anchored anew, and no time is ever stamped before the
last one, so every group's times only grow.
"""

from __future__ import annotations

import math

import numpy as np

#: The least step between two stamps of a stream, s: two of the microseconds the stores
#: keep, since a double near 1.8e9 s carries 0.24 µs and a stamp one microsecond after
#: the last could round onto it (and be dropped as that window, already stored).
TICK = 2e-6


class StreamClock:
    """Stamps of one stream.

    Parameters
    ----------
    after : float
        Unix s that every stamp comes after (the store's latest for this group).
    """

    def __init__(self, after: float = -math.inf):
        self.last = after
        self._anchor: float | None = None
        self._stream = -math.inf  # last stream time stamped

    def stamp(self, t: np.ndarray, arrival: float) -> np.ndarray:
        """Unix s of stream times ``t`` (ascending) that arrived at Unix time ``arrival``."""
        t = np.asarray(t, np.float64)
        if self._anchor is None or t[0] < self._stream:
            self._anchor = arrival - t[-1]
        self._anchor = max(self._anchor, self.last + TICK - t[0])
        self._stream = t[-1]
        out = t + self._anchor
        self.last = float(out[-1])
        return out

    def at(self, t: float | None, arrival: float) -> float:
        """Unix s of one event of the stream at stream time ``t`` (an alarm, a limit beside
        its windows); its ``arrival`` when ``t`` is None or no window has anchored it yet."""
        if t is None or self._anchor is None:
            return arrival
        return t + self._anchor
