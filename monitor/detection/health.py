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
        x = _samples(samples)
        stats = _run_stats(x, np.array([0, x.size]), self._clip_level())
        return self._judge(*(v[0].item() for v in stats), x.size, t0, new_segment)

    def update_run(self, samples: np.ndarray, bounds: np.ndarray, starts: np.ndarray,
                   new_segment: bool = False) -> list[str]:
        """Judge a run of blocks that follow on, each on its own, as `update` would one after
        the other; returns each block's health state.

        Parameters
        ----------
        samples : ndarray, shape (n,)
            The blocks' samples, one after the other.
        bounds : ndarray of int, shape (k + 1,)
            Block ``i`` is ``samples[bounds[i]:bounds[i + 1]]``.
        starts : ndarray, shape (k,)
            Stream time of each block's first sample, s.
        new_segment : bool
            The first block does not continue the previous one (the others do).
        """
        x = _samples(samples)
        bounds = np.asarray(bounds, dtype=np.int64)
        s = self.settings
        stats = _run_stats(x, bounds, self._clip_level())
        k = len(bounds) - 1
        # The common case, a live clean signal and no fault still clearing: every block is ok.
        if (not new_segment and self.state == "ok" and not self._flat
                and _clean(*stats, s.clip_fraction, self._floor(1.0), self.lsb is None)
                and max(self._until.values()) <= starts[0] + (bounds[1] - bounds[0]) / self.fs):
            self.t, self.detail = float(starts[k - 1] + (bounds[k] - bounds[k - 1]) / self.fs), ""
            self._end_flat(float(starts[k - 1]))
            return ["ok"] * k
        n_bad, n_clip, n, mean, m2 = stats
        return [self._judge(int(n_bad[i]), int(n_clip[i]), int(n[i]), float(mean[i]),
                            float(m2[i]), int(bounds[i + 1] - bounds[i]), float(starts[i]),
                            new_segment and i == 0) for i in range(k)]

    def _clip_level(self) -> float:
        """|x| from which a sample counts as clipped, in its units."""
        s = self.settings
        # One ADC step more: a two's-complement converter tops out at +range − 1 LSB.
        return (np.inf if self.input_range is None
                else self.input_range * (1.0 - s.clip_tolerance) - (self.lsb or 0.0))

    def _judge(self, n_bad: int, n_clip: int, n: int, mean: float, m2: float, size: int,
               t0: float, new_segment: bool) -> str:
        """The health state after a block of ``size`` samples from stream time ``t0``, of
        which ``n_bad`` not finite and ``n_clip`` clipped; ``n`` finite ones, their mean and
        sum of squared deviations ``m2``."""
        s = self.settings
        t_end = t0 + size / self.fs
        details = self._details
        seen = set()

        if new_segment and self.t is not None and s.detect_gaps:
            jump = t0 - self.t
            if abs(jump) > s.max_gap + 1.0 / self.fs:
                self._until["gap"] = t_end + s.recover_seconds
                seen.add("gap")
                details["gap"] = f"{jump:+.6g} s jump in stream time at t = {t0:.6g} s"
        self.t = t_end

        if n_bad:
            self._until["nonfinite"] = t_end + s.recover_seconds
            seen.add("nonfinite")
            details["nonfinite"] = f"{n_bad} of {size} samples not finite"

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
        return np.sqrt(variance) > self._floor(mean)

    def _floor(self, mean: float) -> float:
        """The standard deviation a signal of this ``mean`` must exceed to be live."""
        # Without a known resolution only a constant signal (to rounding) counts as flat.
        return (self.settings.flatline_lsb * self.lsb if self.lsb is not None
                else 1e-12 * abs(mean))

    def _end_flat(self, t_live: float) -> None:
        """The signal is live from stream time ``t_live`` on."""
        if self._flat:
            self._until["flatline"] = t_live + self.settings.recover_seconds
        self._flat, self._flat_run = False, 0.0
        self._pool, self._pool_t = (0, 0.0, 0.0), 0.0


def _samples(samples) -> np.ndarray:
    """Samples as the kernel takes them: contiguous 1-D float32 or float64 as they come (a
    float32 source's blocks are not copied to float64 first), anything else as float64."""
    x = np.asarray(samples)
    if x.dtype not in (np.float32, np.float64):
        x = x.astype(np.float64)
    return np.ascontiguousarray(x).ravel()


def _stats_signature(dtype):
    """`_run_stats`' argument types for samples of ``dtype``, taken read-only: so the kernel
    takes a read-only block (a memory-mapped recording) as it takes any other, without a
    compilation of its own in the middle of a run."""
    def vector(t):
        return nb.types.Array(t, 1, "C", readonly=True)
    return vector(dtype), vector(nb.types.int64), nb.types.float64


@nb.njit([_stats_signature(nb.types.float64), _stats_signature(nb.types.float32)],
         cache=True, nogil=True, fastmath={"reassoc"})
def _run_stats(x: np.ndarray, bounds: np.ndarray, level: float):
    """Of each block ``x[bounds[i]:bounds[i + 1]]``: its non-finite samples, its finite ones
    with ``|x| >= level``, its finite ones, their mean and sum of squared deviations (two
    passes over the block), as arrays. x: float32 or float64, summed in float64.

    Branch-free, and the sums free to be reassociated: the loops vectorise (a scalar loop
    here cost as much as the whole wavelet transform of the block).
    """
    k = bounds.size - 1
    n_bad, n_clip, n = np.zeros(k, np.int64), np.zeros(k, np.int64), np.zeros(k, np.int64)
    mean, m2 = np.zeros(k), np.zeros(k)
    for i in range(k):
        xb = x[bounds[i]:bounds[i + 1]]
        clip = count = 0
        total = 0.0
        for j in range(xb.size):
            v = np.float64(xb[j])
            finite = np.isfinite(v)
            count += finite
            clip += finite & (abs(v) >= level)
            total += v if finite else 0.0
        mu = total / count if count else 0.0
        dev = 0.0
        for j in range(xb.size):
            v = np.float64(xb[j])
            d = v - mu
            dev += d * d if np.isfinite(v) else 0.0
        n_bad[i], n_clip[i], n[i], mean[i], m2[i] = xb.size - count, clip, count, mu, dev
    return n_bad, n_clip, n, mean, m2


@nb.njit(cache=True)  # a few µs: releasing the GIL would cost more
def _clean(n_bad, n_clip, n, mean, m2, clip_fraction, floor, relative) -> bool:
    """Whether every block of `_run_stats` is clean and live: no sample not finite, none
    clipped past ``clip_fraction``, and a standard deviation above ``floor`` (times the
    block's mean where ``relative``: `ChannelHealth._floor`)."""
    for i in range(n.size):
        if n_bad[i] or n[i] == 0 or n_clip[i] > clip_fraction * n[i]:
            return False
        if not np.sqrt(m2[i] / n[i]) > (floor * abs(mean[i]) if relative else floor):
            return False
    return True
