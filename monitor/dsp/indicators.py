"""A shaft's order-domain indicators as a channel's features.

`OrderFeatures` runs an `monitor.dsp.order.OrderTracker` over a vibration channel's blocks
and hands its rows out as `monitor.dsp.features.FeatureBatch` es, so that the detector, the
baselines, the limits, the CUSUM and every output take them as they take band features: each
indicator stands in a band's place (`monitor.dsp.bands.indicator_bands`), its value of each
TSA in the ``peak`` column, with ``p2p`` and ``rms`` not measured (NaN: an indicator is one
number per TSA, not a signal with a peak and an RMS).

A row is a "window" of ``average`` revolutions ending at the TSA's last angle sample, one
every ``revolutions`` turns: at nominal speed ``window = average / shaft_hz`` and ``hop =
revolutions / shaft_hz`` seconds, so two rows share no revolution when they are ``average /
revolutions`` hops apart, as two band windows share no sample.
"""

from __future__ import annotations

import math

import numpy as np

from .bands import indicator_bands
from .features import FeatureBatch
from .order import GearTrain, OrderTracker


class OrderFeatures:
    """The TSA indicators of one shaft of a channel, block by block.

    Parameters
    ----------
    fs : float
        Sampling rate of the vibration channel, Hz.
    gears : GearTrain
    shaft : int
        The shaft whose TSA is taken.
    nominal_rpm : float
        Nominal speed of that shaft, rpm.
    **tracker
        More options of `OrderTracker` (``average``, ``revolutions``, ``harmonics`` …).

    Attributes
    ----------
    bands : tuple of Band
        The indicators, in `OrderTracker.names` order.
    window, hop : float
        Revolutions of a TSA, and between two rows, at nominal speed, s.
    trailing : ndarray
        Zeros: every indicator of a row is finished with it.
    """

    def __init__(self, fs: float, gears: GearTrain, shaft: int, nominal_rpm: float,
                 **tracker):
        self.tracker = OrderTracker(fs, gears, shaft, nominal_rpm, **tracker)
        self.fs = float(fs)
        self.bands = indicator_bands(self.tracker.names)
        shaft_hz = nominal_rpm / 60.0
        self.window = self.tracker.average / shaft_hz
        self.hop = self.tracker.revolutions / shaft_hz
        self.trailing = np.zeros((len(self.bands),) * 2, np.int64)
        self._empty: FeatureBatch | None = None

    @property
    def state_bytes(self) -> int:
        return self.tracker.state_bytes

    @property
    def next_row_at(self) -> float:
        """inf: a TSA's row comes when its revolutions are in, which no stream time foretells;
        the blocks of its vibration channel come at the pace the bands' rows set."""
        return math.inf

    def set_baseline(self, residual_variance: float, envelope_variance: float) -> None:
        """Normalise NA4 and NB4 by a healthy baseline's variances from now on (NA4*)."""
        self.tracker.set_baseline(residual_variance, envelope_variance)

    def push(self, x, t0: float | None = None, new_segment: bool = False) -> FeatureBatch:
        """Add samples; return the rows of the TSAs they complete."""
        return self._batch(self.tracker.push(x, t0, new_segment))

    def flush(self) -> FeatureBatch:
        """The rows of the samples still queued (a stream ended)."""
        return self._batch(self.tracker.flush())

    def _batch(self, rows) -> FeatureBatch:
        if not len(rows.t) and self._empty is not None:
            return self._empty  # most pushes complete no TSA
        unmeasured = np.full(rows.values.shape, np.nan)
        batch = FeatureBatch(rows.t, rows.values, unmeasured, unmeasured.copy(), self.bands)
        if not len(rows.t):
            for a in batch[1:4]:
                a.flags.writeable = False
            self._empty = batch
        return batch
