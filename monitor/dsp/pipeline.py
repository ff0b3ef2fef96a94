"""One channel's streaming DSP: samples in, windowed band features out.

``samples → StreamingDWT → band signals → BandFeatures → FeatureBatch``

Two band-signal modes:

``"reconstructed"`` (default, the paper's)
    Each band is synthesised back to the input rate on its own (`monitor.dsp.dwt.BandSynthesis`,
    as MATLAB's ``wrcoef``), so features are in the input's units and comparable with the
    raw signal's.
``"coefficients"``
    The level-j detail coefficients themselves, scaled by ``2^(−j/2)`` (``2^(−L/2)`` for
    ``aL``). The wavelets are orthonormal, so level-j coefficients carry the band's energy in
    ``2^j`` times fewer samples; the scaling gives them the band signal's RMS, and about its
    peak, at a fraction of the cost (no synthesis). Meant for MHz acoustic-emission rates.

Time: each band sample is placed at the input time it describes (its delay compensated), so
all bands of one window cover the same stretch of signal. In coefficients mode a level-j
coefficient is placed at the energy centroid of its equivalent analysis filter.

Segments: the first push, `reset`, ``new_segment=True`` and a block whose ``t0`` does not
follow on from the previous block start a new segment: transform and windows restart, the
windows open at the break are dropped, and the first windows of the new segment wait for the
filters' warm-up (the longest band filter's support) so the zero-padded start does not show.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pywt

from monitor.dsp.bands import Band, band_table
from monitor.dsp.dwt import BandSynthesis, StreamingDWT
from monitor.dsp.features import BandFeatures, FeatureBatch

MODES = ("reconstructed", "coefficients")

#: Fewest level-L coefficients a window may hold.
MIN_COEFFICIENTS = 4


class BandSignal(NamedTuple):
    """The new samples of one band from the last push, placed in stream time.

    Attributes
    ----------
    band : Band
    t0 : float
        Stream time of ``samples[0]``, s (band delay compensated).
    fs : float
        Sample rate of the band stream, Hz.
    samples : ndarray
        Band signal (reconstructed mode) or scaled coefficients, input units.
    """

    band: Band
    t0: float
    fs: float
    samples: np.ndarray


class BandSignals(Sequence):
    """The new samples of every band from the last push, back to back.

    Band ``b``'s signal is ``samples[bounds[b]:bounds[b + 1]] * scales[b]`` (input units),
    starting at stream time ``t0[b]`` s at ``fs[b]`` Hz; ``self[b]`` is it as a `BandSignal`.
    An output that takes every band at once reads the arrays, not the bands one by one.

    Attributes
    ----------
    bands : tuple of Band
    t0, fs, scales : ndarray, shape (n_bands,)
    samples : ndarray
        Every band's samples, unscaled.
    bounds : ndarray of int, shape (n_bands + 1,)
    """

    __slots__ = ("bands", "t0", "fs", "samples", "bounds", "scales")

    def __init__(self, bands: Sequence[Band], t0: np.ndarray, fs: np.ndarray,
                 samples: np.ndarray, bounds: np.ndarray, scales: np.ndarray):
        self.bands, self.t0, self.fs = tuple(bands), t0, fs
        self.samples, self.bounds, self.scales = samples, bounds, scales

    def __len__(self) -> int:
        return len(self.bands)

    def __getitem__(self, b: int) -> BandSignal:
        if not -len(self) <= b < len(self):
            raise IndexError(f"band {b} of {len(self)}")
        b %= len(self)
        s = self.samples[self.bounds[b] : self.bounds[b + 1]]
        return BandSignal(self.bands[b], float(self.t0[b]), float(self.fs[b]),
                          s * self.scales[b] if self.scales[b] != 1.0 else s)


class ChannelPipeline:
    """Streaming DWT and windowed band features of one channel.

    Parameters
    ----------
    fs : float
        Sampling rate, Hz.
    levels : int
        Decomposition levels L; bands ``d1 … dL, aL``.
    wavelet : str
        An orthogonal pywt wavelet, default ``"db5"``.
    mode : {"reconstructed", "coefficients"}
        Band signals at the input rate, or scaled coefficients (module docstring).
    window, hop : float
        Feature window and reporting interval, s. The hop is rounded to whole samples; the
        window must be a whole multiple of it and hold at least `MIN_COEFFICIENTS`
        coefficients of level L.

    Examples
    --------
    >>> p = ChannelPipeline(10_000.0, levels=6)
    >>> x = np.sin(2 * np.pi * 743.5 * np.arange(20_000) / 10_000.0)
    >>> batch = p.push(x)
    >>> batch.t[:2], [b.name for b in batch.bands][:3]
    (array([0.4, 0.5]), ['d1', 'd2', 'd3'])
    """

    def __init__(
        self,
        fs: float,
        levels: int = 6,
        wavelet: str = "db5",
        mode: str = "reconstructed",
        window: float = 0.2,
        hop: float = 0.1,
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.bands = band_table(fs, levels)  # checks fs and levels
        self.fs, self.levels, self.wavelet, self.mode = float(fs), int(levels), wavelet, mode
        deepest = 2**self.levels
        min_window = MIN_COEFFICIENTS * deepest / self.fs
        if not window >= min_window * (1 - 1e-12):
            raise ValueError(
                f"window {window!r} s is too short for {self.levels} levels at fs = {fs:g} Hz: "
                f"it must hold at least {MIN_COEFFICIENTS} level-{self.levels} coefficients, "
                f"i.e. window >= {min_window:.6g} s"
            )
        self._dwt = StreamingDWT(wavelet, self.levels)
        taps = pywt.Wavelet(wavelet).dec_len
        steps = np.array([2**j for j in range(1, self.levels + 1)] + [deepest])
        if mode == "reconstructed":
            self._synth = BandSynthesis(wavelet, self.levels)
            delays = np.asarray(self._synth.delays)
            kw = {"delays": delays}
            # A band sample sees the zero-padded start until analysis and synthesis filters
            # (each (2^L − 1)(taps − 1) + 1 long at level L) have passed it.
            settle = 2 * (deepest - 1) * (taps - 1)
        else:
            self._synth = None
            delays = np.array([_centroid(wavelet, b) for b in self.bands])
            kw = {"steps": steps, "delays": delays, "scales": 2.0 ** (-np.log2(steps) / 2)}
            support = (steps - 1) * (taps - 1) + 1  # equivalent analysis filter lengths
            settle = int(max(0, (support - steps - delays).max()))
        self._features = BandFeatures(self.fs, self.bands, window, hop, settle=settle, **kw)
        self._steps = steps if mode == "coefficients" else np.ones_like(steps)
        self._delays = delays
        self._rows = np.arange(self.levels + 2, dtype=np.int64)
        self._t, self._n = 0.0, 0  # segment start (s), input samples pushed in the segment
        self._started = False
        self._last: tuple[np.ndarray, np.ndarray] | tuple[()] = ()  # (samples, bounds)

    @property
    def window(self) -> float:
        """Window used, s."""
        return self._features.window

    @property
    def hop(self) -> float:
        """Hop used, s."""
        return self._features.hop

    @property
    def delays(self) -> np.ndarray:
        """Delay of each band stream, input samples (band sample i ↔ input i·step − delay)."""
        return self._delays.copy()

    @property
    def lags(self) -> np.ndarray:
        """Input samples past a window's end that each band needs before its window is
        finished, fewest and most over the windows, shape (n_bands, 2).

        Band sample i is out once input sample (i + 1)·step − 1 is in, so the lag is the
        delay rounded up to the next band sample: 17.5 ms for the a6 band of db5 at
        25.6 kHz in coefficients mode, 0.3 ms for d2.
        """
        ends = self._window_ends()
        lag = self._finished(ends) - ends[:, None]
        return np.column_stack([lag.min(axis=0), lag.max(axis=0)])

    @property
    def trailing(self) -> np.ndarray:
        """Windows by which each band may trail another, shape (n_bands, n_bands) of int.

        When band a finishes a window, band c has surely finished the one
        ``trailing[a, c]`` windows before it (0: the same window), whatever the block
        sizes; a judgment made the moment band a is in can rely on those.
        """
        ends, hop = self._window_ends(), round(self.hop * self.fs)
        at = self._finished(ends)
        n = len(self.bands)
        out = np.zeros((n, n), np.int64)
        for a in range(n):
            for c in range(n):
                while np.any(self._finished(ends - out[a, c] * hop)[:, c] > at[:, a]):
                    out[a, c] += 1
        return out

    @property
    def next_row_at(self) -> float:
        """Stream time, s, before which a block hands out no feature row
        (`BandFeatures.next_row_at`); −inf before the first block."""
        return self._features.next_row_at if self._started else -math.inf

    def _window_ends(self) -> np.ndarray:
        """Window ends (input samples from a segment's start) over one period of the band
        sample grids: every residue the ends take."""
        hop, step = round(self.hop * self.fs), int(self._steps.max())
        return hop * np.arange(1, step // math.gcd(hop, step) + 1, dtype=np.int64)

    def _finished(self, ends: np.ndarray) -> np.ndarray:
        """Input samples in when each band has finished the windows ending at ``ends``,
        shape (len(ends), n_bands)."""
        steps, delays = self._steps, self._delays
        return -(-(ends[:, None] + delays) // steps) * steps

    def reset(self) -> None:
        """Start a new segment at the current stream time (the next sample follows on)."""
        self._restart(self._t + self._n / self.fs)

    def _restart(self, t0: float) -> None:
        self._dwt.reset()
        if self._synth is not None:
            self._synth.reset()
        self._features.reset(t0)
        self._t, self._n, self._started = float(t0), 0, True

    def push(self, x, t0: float | None = None, new_segment: bool = False) -> FeatureBatch:
        """Add the next block of samples; return the windows it completes.

        Parameters
        ----------
        x : array_like, 1-D
            Samples, in the channel's units (float32 or float64). A block with a
            non-finite sample is refused with a ValueError (`monitor.dsp.dwt`) and changes
            nothing but a segment start it asked for; a next block pushed with its
            ``t0`` then lies past a gap and starts a new segment.
        t0 : float, optional
            Stream time of ``x[0]``, s. Default: following on from the previous block (0 for
            the first). A ``t0`` more than half a sample away from that is a gap and starts
            a new segment.
        new_segment : bool
            Start a new segment at this block (a gap in acquisition).
        """
        self._last = ()  # a refused block leaves no stale band signals behind
        expected = self._t + self._n / self.fs
        if t0 is None:
            t0 = expected
        if new_segment or not self._started or abs(t0 - expected) > 0.5 / self.fs:
            self._restart(t0)
        # The transform validates x; the features take its C-contiguous float64 output
        # unchecked: the coefficients back to back in the transform's reused buffer, or the
        # rows of a fresh band-signal array.
        if self._synth is None:
            flat, bounds = self._dwt.push_flat(x)
        else:
            sig = self._synth.push_samples(self._dwt, x)[1]
            flat, bounds = sig.reshape(-1), self._rows * sig.shape[1]
        self._last = (flat, bounds)
        self._n += len(x)
        return self._features.push_flat(flat, bounds)

    @property
    def band_signals(self) -> BandSignals:
        """The last push's band signals (or scaled coefficients), placed in stream time;
        no bands before the first push and after a refused block."""
        f = self._features
        if len(self._last) == 0:
            none = np.empty(0)
            return BandSignals((), none, none, none, np.zeros(1, np.int64), none)
        flat, bounds = self._last
        coefficients = self.mode == "coefficients"
        first = f.counts - np.diff(bounds)
        t0 = f.t0 + (first * self._steps - self._delays) / self.fs
        # coefficients and bounds sit in the transform's buffers, which the next push
        # overwrites
        return BandSignals(self.bands, t0, self.fs / self._steps,
                           flat.copy() if coefficients else flat, bounds.copy(),
                           f.scales if coefficients else np.ones(len(self.bands)))


def _centroid(wavelet: str, band: Band) -> int:
    """Energy centroid of a band's equivalent analysis filter, input samples, as a delay.

    Level-j coefficient k of pywt's causal convolution ends at input sample 2^j (k+1) − 1;
    the returned delay d places it at input sample 2^j k − d.
    """
    w = pywt.Wavelet(wavelet)
    h = np.array([1.0])
    for j in range(1, band.level + 1):
        taps = w.dec_lo if (band.is_approx or j < band.level) else w.dec_hi
        up = np.zeros((len(taps) - 1) * 2 ** (j - 1) + 1)
        up[:: 2 ** (j - 1)] = taps
        h = np.convolve(h, up)
    # h[i] weighs input sample (last − i); the centroid lies sum(i h²)/sum(h²) before the end.
    lag = float(np.sum(np.arange(len(h)) * h**2) / np.sum(h**2))
    return round(lag - (2**band.level - 1))
