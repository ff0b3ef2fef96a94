"""Channel health judged from the signal itself: non-finite samples, flatline, clipping, gaps.

One `ChannelHealth` per channel is fed every acquired block (plain arrays and the numbers the
daemon takes from the channel's `ChannelSpec`) before the block enters the DSP pipeline; its
state is one of `monitor.events.HEALTH` (``"source_error"`` and ``"overload"`` are the daemon's
to set: a source that fails or falls silent, and processing that lags more than ``max_lag``
behind real time). Every test is O(n) numpy per block.

- ``nonfinite``: any NaN or ±inf sample.
- ``flatline``: the standard deviation stays below ``flatline_lsb`` ADC steps (exactly constant
  when the resolution is unknown) for ``flatline_seconds`` — a disconnected sensor.
- ``clipping``: more than ``clip_fraction`` of a block's samples lie within ``clip_tolerance`` ×
  range (plus one ADC step) of ±``input_range`` — the signal overdrives the digitiser (the
  paper's 10-bit problem).
- ``gap``: a block marked as a new segment starts more than ``max_gap`` seconds (plus one sample
  period) away from where the previous block ended (off with ``detect_gaps=False``).

A fault clears once its condition has been absent for ``recover_seconds`` of stream time, so a
marginal signal does not chatter between ok and fault. When several faults are present the
state names the first in `HEALTH` order.

Examples
--------
>>> import numpy as np
>>> h = ChannelHealth(fs=1000.0, input_range=1.0, lsb=2.0 / 1024)
>>> h.update(np.array([0.1, np.nan, 0.2]), t0=0.0)
'nonfinite'
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from monitor.events import HEALTH
from monitor.schema import Field, check


@dataclass(frozen=True)
class HealthSettings:
    """Thresholds of the health tests; see the module docstring and `SETTINGS_SPEC`."""

    flatline_seconds: float = 2.0
    flatline_lsb: float = 0.5
    clip_tolerance: float = 0.005
    clip_fraction: float = 0.001
    detect_gaps: bool = True
    max_gap: float = 0.0
    recover_seconds: float = 0.5
    max_lag: float = 5.0

    @classmethod
    def from_table(cls, table: dict, file: str | None = None, prefix: str = "") -> HealthSettings:
        """Validate a config table against `SETTINGS_SPEC` (errors name file and key)."""
        return cls(**check(table, SETTINGS_SPEC, file, prefix))


_D = HealthSettings()

#: Keys of a ``[health]`` config table, for `HealthSettings.from_table`.
SETTINGS_SPEC = {
    "flatline_seconds": Field(float, default=_D.flatline_seconds, minimum=0, exclusive=True,
                              doc="how long the signal must stay flat to be a flatline, s"),
    "flatline_lsb": Field(float, default=_D.flatline_lsb, minimum=0,
                          doc="flatline when the std is below this many ADC steps"),
    "clip_tolerance": Field(float, default=_D.clip_tolerance, minimum=0, maximum=1,
                            doc="fraction of the range from ±range that counts as clipped"),
    "clip_fraction": Field(float, default=_D.clip_fraction, minimum=0, maximum=1,
                           doc="clipping when more than this fraction of a block is clipped"),
    "detect_gaps": Field(bool, default=_D.detect_gaps,
                         doc="fault on jumps in stream time; false for hit-driven AE"),
    "max_gap": Field(float, default=_D.max_gap, minimum=0,
                     doc="longest tolerated jump in stream time at a new segment, s"),
    "recover_seconds": Field(float, default=_D.recover_seconds, minimum=0,
                             doc="fault-free stream time before a fault clears, s"),
    "max_lag": Field(float, default=_D.max_lag, minimum=0, exclusive=True,
                     doc="overload when processing lags more than this behind real time, s"),
}


class ChannelHealth:
    """Health state machine of one channel.

    Parameters
    ----------
    fs : float
        Sampling rate, Hz.
    input_range : float, optional
        Full scale of the digitiser, ± in the samples' units; None disables clipping tests.
    lsb : float, optional
        One ADC step in the samples' units; None makes the flatline test demand an exactly
        constant signal.
    settings : HealthSettings
    """

    def __init__(self, fs: float, input_range: float | None = None, lsb: float | None = None,
                 settings: HealthSettings = HealthSettings()):
        if not fs > 0:
            raise ValueError(f"sampling rate fs must be > 0 Hz, got {fs!r}")
        self.fs = float(fs)
        self.input_range = None if input_range is None else float(input_range)
        self.lsb = None if lsb is None else float(lsb)
        self.settings = settings
        # Flatness is judged on chunks of a quarter of the flatline time, pooled across blocks,
        # so that tiny blocks do not look flat just because they hold few samples.
        self._chunk = settings.flatline_seconds / 4.0
        self.reset()

    def reset(self) -> None:
        """Forget all history (a restarted channel)."""
        self.state = "ok"
        self.detail = ""
        self.t: float | None = None
        self._until = dict.fromkeys(HEALTH[1:], -np.inf)
        self._details = {"ok": ""}
        self._flat = False
        self._flat_run = 0.0
        self._pool = (0, 0.0, 0.0)  # samples, mean, sum of squared deviations
        self._pool_t = 0.0

    def update(self, samples: np.ndarray, t0: float, new_segment: bool = False) -> str:
        """Judge one block and return the channel's health state.

        Parameters
        ----------
        samples : ndarray, shape (n,)
            The block's samples in physical units, non-finite values as recorded.
        t0 : float
            Stream time of the first sample, s.
        new_segment : bool
            The block does not continue the previous one.
        """
        x = np.asarray(samples, dtype=np.float64).ravel()
        s = self.settings
        t_end = t0 + x.size / self.fs
        details = self._details
        seen = set()

        if new_segment and self.t is not None and s.detect_gaps:
            jump = t0 - self.t
            if abs(jump) > s.max_gap + 1.0 / self.fs:
                self._until["gap"] = t_end + s.recover_seconds
                seen.add("gap")
                details["gap"] = f"{jump:+.6g} s jump in stream time at t = {t0:.6g} s"
        self.t = t_end

        # One ADC step more: a two's-complement converter tops out at +range − 1 LSB.
        level = (np.inf if self.input_range is None
                 else self.input_range * (1.0 - s.clip_tolerance) - (self.lsb or 0.0))
        n_bad, n_clip, n, mean, m2 = _block_stats(x, level)
        if n_bad:
            self._until["nonfinite"] = t_end + s.recover_seconds
            seen.add("nonfinite")
            details["nonfinite"] = f"{n_bad} of {x.size} samples not finite"

        if n and n_clip > s.clip_fraction * n:
            self._until["clipping"] = t_end + s.recover_seconds
            seen.add("clipping")
            details["clipping"] = (f"{n_clip} of {n} samples at the ±{self.input_range:g} "
                                   "input range")

        self._judge_flatness(n, mean, m2, t0, t_end)
        if self._flat:
            details["flatline"] = f"signal flat for {self._flat_run:.3g} s"

        active = [r for r in HEALTH[1:]
                  if r in seen or self._until[r] > t_end or (r == "flatline" and self._flat)]
        self.state = active[0] if active else "ok"
        self.detail = details.get(self.state, "")
        return self.state

    def _judge_flatness(self, nb: int, xb: float, m2b: float, t0: float,
                        t_end: float) -> None:
        """Pool one block's finite samples: ``nb`` of them, mean ``xb``, sum of squared
        deviations ``m2b``."""
        n, mean, m2 = self._pool
        if nb:
            if self._lively(m2b / nb, xb):
                # One lively block is proof enough that the sensor is connected.
                self._end_flat(t0)
                return
            # Chan et al. pairwise combination: exact pooled variance without a sample buffer.
            nt = n + nb
            delta = xb - mean
            mean += delta * nb / nt
            m2 += m2b + delta * delta * n * nb / nt
            n = nt
        self._pool = (n, mean, m2)
        self._pool_t += t_end - t0
        if self._pool_t < self._chunk or n < 2:
            return
        # A tiny block looks flat by chance, so flatness is only credited per pooled chunk.
        if self._lively(m2 / n, mean):
            self._end_flat(t0)
            return
        self._flat_run += self._pool_t
        self._flat = self._flat_run >= self.settings.flatline_seconds
        self._pool, self._pool_t = (0, 0.0, 0.0), 0.0

    def _lively(self, variance: float, mean: float) -> bool:
        # Without a known resolution only a constant signal (to rounding) counts as flat.
        floor = (self.settings.flatline_lsb * self.lsb if self.lsb is not None
                 else 1e-12 * abs(mean))
        return np.sqrt(variance) > floor

    def _end_flat(self, t_live: float) -> None:
        """The signal is live from stream time ``t_live`` on."""
        if self._flat:
            self._until["flatline"] = t_live + self.settings.recover_seconds
        self._flat, self._flat_run = False, 0.0
        self._pool, self._pool_t = (0, 0.0, 0.0), 0.0


@nb.njit(cache=True, nogil=True)
def _block_stats(x: np.ndarray, level: float) -> tuple[int, int, int, float, float]:
    """Non-finite samples, finite ones with ``|x| >= level``, finite ones, their mean and
    sum of squared deviations, in two passes over the block."""
    n_bad = n_clip = n = 0
    total = 0.0
    for v in x:
        if not np.isfinite(v):
            n_bad += 1
            continue
        n += 1
        total += v
        if abs(v) >= level:
            n_clip += 1
    mean = total / n if n else 0.0
    m2 = 0.0
    for v in x:
        if np.isfinite(v):
            m2 += (v - mean) * (v - mean)
    return n_bad, n_clip, n, mean, m2
