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

#: The power of the mesh's scale each indicator follows (`OrderFeatures.load_powers`), by
#: name or by the start of it: the mesh harmonics (``mesh{z}_{h}x``) follow it as amplitudes,
#: their sidebands' energies (``sideband{z}_{h}x``, units²) as squares.
_LOAD_POWERS = {"fm0": 0.0, "fm4": 0.0, "er": 0.0, "na4": 4.0, "nb4": 4.0,
                "residual_var": 2.0, "envelope_var": 2.0, "mesh": 1.0, "sideband": 2.0}
#: Largest share of its highest mesh harmonic a channel's TSA may have lost to the angle's
#: wander (`OrderTracker`'s ``max_smear``): a TSA smeared further measures nothing (NaN).
MAX_SMEAR = 0.1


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
        More options of `OrderTracker` (``average``, ``revolutions``, ``harmonics`` …);
        ``max_smear`` is `MAX_SMEAR` unless given.

    Attributes
    ----------
    bands : tuple of Band
        The indicators, in `OrderTracker.names` order.
    window, hop : float
        Revolutions of a TSA, and between two rows, at nominal speed, s.
    trailing : ndarray
        Zeros: every indicator of a row is finished with it.
    load_powers : ndarray
        How each indicator follows a load change that scales the mesh by a factor ``a``: as
        ``a ** power`` (`monitor.detection.common_factor.LoadResponse`): the mesh harmonics
        as amplitudes (1), their sidebands' energies and the variances as squares (2), NA4*
        and NB4* as fourth moments over fixed variances (4), FM0, FM4 and the energy ratio
        as ratios (0).
    load_carriers : ndarray of bool
        The mesh harmonics: a load change moves them all, a local defect little of them.
    """

    def __init__(self, fs: float, gears: GearTrain, shaft: int, nominal_rpm: float,
                 **tracker):
        self.tracker = OrderTracker(fs, gears, shaft, nominal_rpm,
                                    **{"max_smear": MAX_SMEAR, **tracker})
        self.fs = float(fs)
        self.bands = indicator_bands(self.tracker.names)
        shaft_hz = nominal_rpm / 60.0
        self.window = self.tracker.average / shaft_hz
        self.hop = self.tracker.revolutions / shaft_hz
        self.trailing = np.zeros((len(self.bands),) * 2, np.int64)
        names = self.tracker.names
        self.load_powers = np.array([_LOAD_POWERS[n] if n in _LOAD_POWERS else next(
            p for k, p in _LOAD_POWERS.items() if n.startswith(k)) for n in names])
        self.load_carriers = np.array([n.startswith("mesh") for n in names])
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
