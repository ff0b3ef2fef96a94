"""The order domain: shaft angle, angular resampling, the time-synchronous average (TSA) of a
shaft and the classic gear indicators on it.

Shaft angle
    From a tachometer (`tacho_angle`): the rising edges of its pulses (`RisingEdges`, the
    trigger `TachoSpeed` counts with) mark whole fractions of a turn; between two edges the
    angle grows linearly, so it is exact at constant speed and off by a·T²/8 under an angular
    acceleration a over a pulse period T (2 mrad for 100 rpm/s at 1500 rpm, one pulse per
    turn). Without one (`mesh_angle`), from the phase of the mesh line: the vibration is
    demodulated at the mesh frequency (teeth × shaft speed, known or tracked by `MeshSpeed`),
    low-passed well inside the first sidebands, and its unwrapped phase over 2π·teeth is the
    shaft angle. The mesh phase knows the angle only modulo one tooth (2π/teeth), so the phase
    reference of such a TSA is arbitrary, but it holds within a run of the tracker; the
    indicators below do not depend on it.
Angular resampling
    ``samples_per_rev`` (a power of two; `revolution_samples`) samples per turn, each taken
    from the time signal with a 16-tap Kaiser-windowed sinc (β = 8): the error is below
    2·10⁻⁴ of a sinusoid's amplitude up to 0.3 fs and 6 % at 0.4 fs.
TSA
    The mean of N whole revolutions at uniform angle (`tsa`): what turns with the shaft stays,
    the rest (other shafts, noise) falls as 1/√N.
Indicators
    On the order spectrum of a TSA bin k is shaft order k, so every component below is
    removed or kept exactly (no leakage): `regular_signal`, `residual_signal`,
    `difference_signal`, `mesh_envelope`, and from them `fm0`, `fm4`, `na4`, `nb4`,
    `energy_ratio`, `mesh_amplitudes` and `sideband_energy`. The definitions follow
    Lebold et al. (2000) and Decker (2002), as MATLAB's Predictive Maintenance Toolbox does
    (``tsaregular``, ``tsaresidual``, ``tsadifference``, ``gearConditionMetrics``); the
    onebone library's ``na4`` normalises by the mean variance of the records so far, as
    `na4` does.
Streaming
    `OrderTracker` takes a vibration channel (and a tachometer channel if there is one) in
    blocks of any size, carries its state between pushes as `monitor.dsp.features` does,
    keeps the last N revolutions and every few revolutions emits a row of indicators
    (`OrderBatch`). The indicator work is per TSA, not per sample.

References
----------
Lebold, M., McClintic, K., Campbell, R., Byington, C., Maynard, K. (2000). Review of
vibration analysis methods for gearbox diagnostics and prognostics. Proc. 54th Meeting of the
Society for Machinery Failure Prevention Technology, Virginia Beach, pp. 623–634.

Decker, H. J. (2002). Crack detection for aerospace quality spur gears. NASA
TM-2002-211492, ARL-TR-2682 (NA4* and NB4 against a healthy baseline).

Zakrajsek, J. J., Townsend, D. P., Decker, H. J. (1993). An analysis of gear fault detection
methods as applied to pitting fatigue failure data. NASA TM-105950 (NA4, NB4).

Stewart, R. M. (1977). Some useful data analysis techniques for gearbox diagnostics.
University of Southampton, ISVR report MHM/R/10/77 (FM0, FM4).

Examples
--------
>>> import numpy as np
>>> n = 512                                  # samples per revolution
>>> theta = 2 * np.pi * np.arange(n) / n
>>> x = np.sin(32 * theta) + 0.25 * np.sin(64 * theta)   # a 32-tooth mesh, 2 harmonics
>>> np.round(mesh_amplitudes(x, [32], harmonics=2), 6).tolist()
[[1.0, 0.25]]
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np
from scipy import signal

from monitor.dsp.speed import MeshSpeed, RisingEdges

# Interpolation kernel: a Kaiser-windowed sinc over 2·_HALF samples around each point.
_HALF, _BETA = 8, 8.0
_TAPS = np.arange(-_HALF + 1, _HALF + 1)
# Samples between two knots of the angle taken from the mesh phase.
_KNOT = 8
#: Stream time a push queues before the tracker takes it in, s: its fixed cost (a speed
#: estimate, the demodulation, the resampling) is paid once per this much of any block size,
#: and a TSA row (ten revolutions, 0.4 s at 1500 rpm) waits no more than it for its samples.
CHUNK_SECONDS = 0.25
#: TSAs whose median coherence is the typical one a TSA's smear is judged against
#: (`OrderTracker`'s ``max_smear``); a quarter of them must be in before any is.
SMEAR_SPAN = 64


# ---------------------------------------------------------------------------------------
# Gear train


@dataclass(frozen=True)
class GearTrain:
    """A serial train of spur-gear stages: shaft 0 is the input, shaft ``s + 1`` the output
    of stage ``s``.

    Shaft ``s`` carries the driven gear of stage ``s − 1`` (if ``s > 0``) and the driving gear
    of stage ``s`` (if there is a stage ``s``).

    Parameters
    ----------
    stages : tuple of (int, int)
        (driving teeth, driven teeth) of each stage, from the input on.

    Raises
    ------
    ValueError
        If there is no stage or a tooth count is not a whole number ≥ 1, naming the entry.

    Examples
    --------
    >>> train = GearTrain(((32, 80), (48, 64)))    # the SpectraQuest gearbox
    >>> round(train.ratio(2), 12)                  # output speed / input speed
    0.3
    >>> train.gears_on(1)                          # teeth of the gears on the middle shaft
    (80, 48)
    """

    stages: tuple[tuple[int, int], ...]

    def __post_init__(self):
        object.__setattr__(self, "stages", _stages(self.stages, "stages"))

    @classmethod
    def from_table(cls, stages, where: str = "stages") -> GearTrain:
        """A gear train from a config table's ``stages``: a list whose entries are either
        ``[driving, driven]`` or ``{driving = …, driven = …}``.

        ``where`` names the list in error messages (e.g. ``"rig.gears.stages"``).
        """
        return cls(_stages(stages, where))

    @property
    def shafts(self) -> int:
        """Number of shafts."""
        return len(self.stages) + 1

    def _shaft(self, shaft) -> int:
        if isinstance(shaft, bool) or not isinstance(shaft, (int, np.integer)) \
                or not 0 <= shaft < self.shafts:
            raise ValueError(f"shaft must be a whole number from 0 (input) to "
                             f"{self.shafts - 1} (output), got {shaft!r}")
        return int(shaft)

    def ratio(self, shaft: int) -> float:
        """Speed of ``shaft`` over the input shaft's speed."""
        r = 1.0
        for driving, driven in self.stages[: self._shaft(shaft)]:
            r *= driving / driven
        return r

    def gears_on(self, shaft: int) -> tuple[int, ...]:
        """Teeth of the gears ``shaft`` carries (stage order): the orders of the meshes that
        turn synchronously with it."""
        s = self._shaft(shaft)
        teeth = []
        if s > 0:
            teeth.append(self.stages[s - 1][1])
        if s < len(self.stages):
            teeth.append(self.stages[s][0])
        return tuple(teeth)

    def mesh_order(self, stage: int, shaft: int) -> float:
        """Mesh frequency of ``stage`` in orders of ``shaft`` (whole for a gear on it)."""
        if isinstance(stage, bool) or not isinstance(stage, (int, np.integer)) \
                or not 0 <= stage < len(self.stages):
            raise ValueError(f"stage must be a whole number from 0 to {len(self.stages) - 1}, "
                             f"got {stage!r}")
        s = self._shaft(shaft)
        if s == stage:
            return float(self.stages[stage][0])
        if s == stage + 1:
            return float(self.stages[stage][1])
        return self.stages[stage][0] * self.ratio(stage) / self.ratio(s)


def _stages(stages, where: str) -> tuple[tuple[int, int], ...]:
    """Validated (driving, driven) pairs; ``where`` names the list in errors."""
    if not _is_sequence(stages) or len(stages) == 0:
        raise ValueError(f"{where}: expected a non-empty list of stages "
                         f"([driving, driven] teeth), got {stages!r}")
    pairs = []
    for i, entry in enumerate(stages):
        at = f"{where}[{i}]"
        if isinstance(entry, Mapping):
            unknown = sorted(set(entry) - {"driving", "driven"})
            if unknown:
                raise ValueError(f"{at}: unknown key {unknown[0]!r} (a stage has 'driving' "
                                 f"and 'driven')")
            missing = [k for k in ("driving", "driven") if k not in entry]
            if missing:
                raise ValueError(f"{at}: missing {missing[0]!r} (teeth of the {missing[0]} "
                                 f"gear)")
            pair = (entry["driving"], entry["driven"])
        elif _is_sequence(entry) and len(entry) == 2:
            pair = tuple(entry)
        else:
            raise ValueError(f"{at}: a stage is [driving, driven] teeth or a table with "
                             f"'driving' and 'driven', got {entry!r}")
        for name, teeth in zip(("driving", "driven"), pair, strict=True):
            if isinstance(teeth, bool) or not isinstance(teeth, (int, np.integer)) \
                    or teeth < 1:
                raise ValueError(f"{at}.{name}: teeth must be a whole number >= 1, got "
                                 f"{teeth!r}")
        pairs.append((int(pair[0]), int(pair[1])))
    return tuple(pairs)


def _is_sequence(v) -> bool:
    return isinstance(v, Sequence) and not isinstance(v, (str, bytes))


# ---------------------------------------------------------------------------------------
# Shaft angle and angular resampling


def tacho_angle(tacho, fs: float, pulses_per_rev: int = 1, min_swing: float = 0.5,
                timeout: float = 2.0) -> np.ndarray:
    """Shaft angle at every sample from a tachometer pulse train.

    Parameters
    ----------
    tacho : array_like, 1-D
        The pulse train, any units (volts).
    fs : float
        Sampling rate, Hz.
    pulses_per_rev : int
        Pulses per revolution of the shaft.
    min_swing, timeout : float
        As for `monitor.dsp.speed.RisingEdges`.

    Returns
    -------
    ndarray
        Angle in revolutions, 0 at the first rising edge; NaN before the first edge and after
        the last (nothing tells the angle there).

    Notes
    -----
    An edge is where the pulse crosses the middle of its range, interpolated between the
    samples before and at the one that passes the trigger's upper level (10 % of the swing
    above the middle). A pulse that takes longer than a sample to pass that band puts the
    edges late by a constant fraction of its rise: a constant angle offset, which a TSA does
    not mind.
    """
    if isinstance(pulses_per_rev, bool) or not isinstance(pulses_per_rev, (int, np.integer)) \
            or pulses_per_rev < 1:
        raise ValueError(f"pulses_per_rev must be a whole number >= 1, got {pulses_per_rev!r}")
    x = np.asarray(tacho, dtype=np.float64)
    edges = RisingEdges(fs, timeout, min_swing).push(x, 0.0) * fs  # in samples
    angle = np.full(x.size, np.nan)
    if edges.size >= 2:
        n = np.arange(x.size)
        inside = (n >= edges[0]) & (n <= edges[-1])
        angle[inside] = np.interp(n[inside], edges, np.arange(edges.size) / pulses_per_rev)
    return angle


class MeshPhase:
    """Phase of the mesh line, streamed: complex demodulation at a carrier near the mesh
    frequency, a 4th-order Butterworth low-pass, and the unwrapped phase of what is left
    plus the carrier's own phase.

    The low-pass delays the baseband by ``delay`` samples (its group delay at 0 Hz), so each
    output is the phase of the sample that many before: the baseband phase plus the carrier
    phase *of that sample*. A carrier a little off the mesh frequency, or one that steps
    from one speed estimate to the next, then shifts no phase (to first order); it only must
    stay within the low-pass band.

    Parameters
    ----------
    fs : float
        Sampling rate, Hz.
    cutoff : float
        Low-pass corner, Hz; below the shaft frequency, so the sidebands stay out.
    """

    def __init__(self, fs: float, cutoff: float):
        if not 0 < cutoff < 0.45 * fs:
            raise ValueError(f"cutoff must lie between 0 and 0.45 fs, got {cutoff!r} Hz")
        self.fs, self.cutoff = fs, cutoff
        self._sos = signal.butter(4, cutoff, fs=fs, output="sos")
        # a Butterworth low-pass of order n delays 0 Hz by 1 / (ω_c sin(π / 2n))
        self.delay = max(1, round(fs / (2 * np.pi * cutoff * math.sin(math.pi / 8))))
        self.settle = int(math.ceil(2.0 / cutoff * fs))  # samples before the phase holds
        self.reset()

    def reset(self) -> None:
        """Forget the signal: the next push starts a new stream."""
        self._z = np.zeros((2, self._sos.shape[0], 2))  # filter state, real and imaginary
        # carrier phase at the next sample (rad), last baseband phase wrapped and unwrapped,
        # whether there is one, the slot of the oldest carrier phase in the history, the
        # carrier's cosine and sine at the next sample, samples since they were computed
        self._state = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
        self._history = np.zeros(self.delay)  # carrier phases of the last `delay` samples

    def push(self, x, carrier_hz) -> np.ndarray:
        """Mesh phase (rad, unwrapped) of the samples ``delay`` before each pushed one;
        ``carrier_hz`` per sample or one for all."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        f = np.ascontiguousarray(np.broadcast_to(np.asarray(carrier_hz, dtype=np.float64),
                                                 x.shape))
        out = np.empty(x.size)
        _demodulate(x, f * (2 * np.pi / self.fs), self._sos, self._z, self._state,
                    self._history, out)
        return out


#: Samples the carrier is turned by its steps before its cosine and sine are taken anew.
_TURNS = 8


@nb.njit(cache=True, nogil=True, fastmath={"contract"})
def _demodulate(x, step, sos, z, state, history, out):
    """`MeshPhase.push`'s loop: mix down, low-pass (transposed direct form II sections, as
    ``scipy.signal.sosfilt``), unwrap, add the carrier phase of the sample ``delay`` before.

    The carrier's cosine and sine are taken every `_TURNS` samples of the stream and turned
    on by each sample's step between (the step's own cosine and sine by their Taylor series
    to the eleventh power, within 1e-12 for a carrier below a twelfth of the rate): the two
    calls per sample took a third of the loop's time. The phase is unwrapped at every
    sample: near a null of the mesh line it moves fast (unwrapped from every eighth sample
    only, NB4 of the real broken gear's TSAs moved by up to 75 %)."""
    psi, wrapped, unwrapped, known, slot = state[0], state[1], state[2], state[3], int(state[4])
    c, s_, turned = state[5], state[6], int(state[7])
    delay = history.shape[0]
    for n in range(x.shape[0]):
        if turned == 0:
            c, s_ = math.cos(psi), math.sin(psi)
        re, im = x[n] * c, -x[n] * s_
        for s in range(sos.shape[0]):
            b0, b1, b2, a1, a2 = sos[s, 0], sos[s, 1], sos[s, 2], sos[s, 4], sos[s, 5]
            yr = b0 * re + z[0, s, 0]
            z[0, s, 0] = b1 * re - a1 * yr + z[0, s, 1]
            z[0, s, 1] = b2 * re - a2 * yr
            yi = b0 * im + z[1, s, 0]
            z[1, s, 0] = b1 * im - a1 * yi + z[1, s, 1]
            z[1, s, 1] = b2 * im - a2 * yi
            re, im = yr, yi
        phase = math.atan2(im, re)
        if known:
            d = phase - wrapped
            d -= 2 * np.pi * np.floor((d + np.pi) / (2 * np.pi))
            unwrapped += d
        else:
            unwrapped, known = phase, 1.0
        wrapped = phase
        out[n] = unwrapped + history[slot]
        history[slot] = psi
        slot = (slot + 1) % delay
        d = step[n]
        if abs(d) <= 0.5:
            d2 = d * d
            cd = 1.0 - d2 * (1 / 2 - d2 * (1 / 24 - d2 * (1 / 720 - d2 * (1 / 40320 - d2
                                                                            / 3628800))))
            sd = d * (1.0 - d2 * (1 / 6 - d2 * (1 / 120 - d2 * (1 / 5040 - d2 * (
                1 / 362880 - d2 / 39916800)))))
        else:
            cd, sd = math.cos(d), math.sin(d)
        c, s_ = c * cd - s_ * sd, s_ * cd + c * sd
        psi += d
        turned = (turned + 1) % _TURNS
    state[0], state[1], state[2], state[3], state[4] = psi, wrapped, unwrapped, known, slot
    state[5], state[6], state[7] = c, s_, turned


def mesh_angle(x, fs: float, mesh_order: float, shaft_hz, cutoff: float | None = None
               ) -> np.ndarray:
    """Shaft angle at every sample from the phase of the mesh line (`MeshPhase`).

    Parameters
    ----------
    x : array_like, 1-D
        Vibration.
    fs : float
        Sampling rate, Hz.
    mesh_order : float
        Mesh frequency in orders of the shaft (the teeth of its gear).
    shaft_hz : float or array_like
        Shaft speed, Hz: one value, or one per sample (an estimate that follows a ramp).
    cutoff : float, optional
        Low-pass corner, Hz; default a quarter of the slowest shaft speed given.

    Returns
    -------
    ndarray
        Angle in revolutions up to an offset (a whole number of teeth plus a constant); NaN
        for the low-pass's settling time at the start and its delay at the end.
    """
    x = np.asarray(x, dtype=np.float64)
    f = np.broadcast_to(np.asarray(shaft_hz, dtype=np.float64), x.shape)
    if not mesh_order > 0 or not np.all(f > 0):
        raise ValueError(f"mesh_order and shaft_hz must be positive, got {mesh_order!r} and "
                         f"a least speed of {float(np.min(f)) if f.size else math.nan!r} Hz")
    cutoff = 0.25 * float(np.min(f)) if cutoff is None else cutoff
    mp = MeshPhase(fs, cutoff)
    angle = np.full(x.size, np.nan)
    if x.size > mp.delay:
        angle[: x.size - mp.delay] = mp.push(x, mesh_order * f)[mp.delay:] \
            / (2 * np.pi * mesh_order)
    angle[: mp.settle] = np.nan
    return angle


def revolution_samples(fs: float, shaft_hz: float, top_order: float) -> int:
    """Samples per revolution for a TSA: the smallest power of two that holds at least
    4 × ``top_order`` and at least the channel's own samples per revolution
    (``fs / shaft_hz``), so the resampling loses nothing at that speed.

    Raises
    ------
    ValueError
        If ``top_order`` lies above the channel's Nyquist order at that speed.
    """
    for name, v in (("fs", fs), ("shaft_hz", shaft_hz), ("top_order", top_order)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    if top_order * shaft_hz >= 0.45 * fs:
        raise ValueError(f"order {top_order:g} at {shaft_hz:g} Hz ({top_order * shaft_hz:.0f} "
                         f"Hz) lies above 0.45 of the sampling rate {fs:g} Hz")
    need = max(4.0 * top_order, fs / shaft_hz)
    return 1 << int(math.ceil(math.log2(need)))


def _kernel_table(phases: int) -> np.ndarray:
    """The kernel's 2·_HALF taps at ``phases + 1`` fractional positions 0 … 1."""
    d = (np.arange(phases + 1) / phases)[:, None] - _TAPS[None, :]
    window = np.i0(_BETA * np.sqrt(np.clip(1.0 - (d / _HALF) ** 2, 0.0, None))) / np.i0(_BETA)
    return np.sinc(d) * window


# Tabulated at 1024 fractional positions and interpolated linearly between them: the table
# adds an error below 2·10⁻⁶ of the signal, and spares evaluating the kernel per sample.
_PHASES = 1024
_TABLE = _kernel_table(_PHASES)
_SLOPE = np.diff(_TABLE, axis=0)


def interpolate(x: np.ndarray, position: np.ndarray) -> np.ndarray:
    """``x`` at fractional sample positions, by a 16-tap Kaiser-windowed sinc (β = 8).

    Every position needs 7 samples before it and 8 after it in ``x`` (they are not checked).
    """
    out = np.empty(position.size)
    _interpolate(np.ascontiguousarray(x, dtype=np.float64),
                 np.ascontiguousarray(position, dtype=np.float64), _TABLE, _SLOPE, out)
    return out


@nb.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _interpolate(x, position, table, slope, out):
    # reassociation lets the taps' sum vectorise, where a chain of 16 additions waits on
    # each one's latency; the zero-based views spare the loop its wraparound checks
    taps = table.shape[1]
    half = taps // 2
    phases = table.shape[0] - 1
    for k in range(position.shape[0]):
        i = int(np.floor(position[k]))
        q = (position[k] - i) * phases
        p = min(int(q), phases - 1)
        a = q - p
        xs = x[i - half + 1: i - half + 1 + taps]
        tp, sp = table[p], slope[p]
        acc = 0.0
        for m in range(taps):
            acc += xs[m] * (tp[m] + a * sp[m])
        out[k] = acc


def resample(x, angle, samples_per_rev: int) -> np.ndarray:
    """A signal at uniform shaft angle, whole revolutions only.

    Parameters
    ----------
    x : array_like, 1-D
        The signal.
    angle : array_like, 1-D
        Shaft angle at each sample, revolutions, increasing (NaN where unknown: those
        samples are not used).
    samples_per_rev : int
        Samples per revolution of the result.

    Returns
    -------
    ndarray, shape (revolutions, samples_per_rev)
        Row r holds angles ``k + r + j / samples_per_rev`` for the first whole revolution k
        that the known angle (and the interpolation kernel's reach) covers.
    """
    x = np.asarray(x, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    n = np.arange(x.size, dtype=np.float64)
    known = np.isfinite(angle)
    known[: _HALF] = False  # the kernel reaches _HALF samples either way
    known[x.size - _HALF:] = False
    if known.sum() < 2:
        return np.empty((0, samples_per_rev))
    a, p = angle[known], n[known]
    first, last = math.ceil(a[0]), math.floor(a[-1])
    if last <= first:
        return np.empty((0, samples_per_rev))
    grid = first + np.arange((last - first) * samples_per_rev) / samples_per_rev
    return interpolate(x, np.interp(grid, a, p)).reshape(-1, samples_per_rev)


def tsa(revolutions: np.ndarray) -> np.ndarray:
    """Time-synchronous average: the mean of the rows of ``revolutions`` (one revolution
    each at uniform angle, as `resample` gives)."""
    return np.asarray(revolutions, dtype=np.float64).mean(axis=0)


# ---------------------------------------------------------------------------------------
# Indicators on a TSA


def order_amplitudes(tsa_signal) -> np.ndarray:
    """Amplitude of each shaft order 0 … n/2 of a TSA of n samples (the amplitude of the
    sinusoid, in the signal's units; order 0 is the mean)."""
    x = np.asarray(tsa_signal, dtype=np.float64)
    return _amplitudes(np.fft.rfft(x), x.size)


def _amplitudes(spec: np.ndarray, n: int) -> np.ndarray:
    a = np.abs(spec) * (2.0 / n)
    a[0] /= 2.0
    if n % 2 == 0:
        a[-1] /= 2.0
    return a


def _harmonic_orders(n: int, mesh_orders, harmonics: int, reach: int) -> list[list[int]]:
    """Orders h·z (h = 1 … harmonics) of each mesh z whose ±``reach`` lies below n/2."""
    out = []
    for z in mesh_orders:
        if isinstance(z, bool) or int(z) != z or z < 1:
            raise ValueError(f"mesh orders must be whole numbers >= 1 (the teeth of a gear on "
                             f"the shaft), got {z!r}")
        z = int(z)
        if z + reach >= n // 2:
            raise ValueError(f"mesh order {z} (±{reach}) does not fit a TSA of {n} samples "
                             f"per revolution (orders below {n // 2})")
        out.append([h * z for h in range(1, harmonics + 1) if h * z + reach < n // 2])
    return out


def _mask(n: int, mesh_orders, harmonics: int, shaft_orders: int, sidebands: int
          ) -> np.ndarray:
    """Orders of the rfft of an n-sample TSA that belong to the shaft (1 … shaft_orders),
    the mesh harmonics and their first ``sidebands`` sidebands."""
    keep = np.zeros(n // 2 + 1, bool)
    keep[1: shaft_orders + 1] = True
    for orders in _harmonic_orders(n, mesh_orders, harmonics, sidebands):
        for o in orders:
            keep[o - sidebands: o + sidebands + 1] = True
    return keep


def _filtered(spec: np.ndarray, keep: np.ndarray, n: int) -> np.ndarray:
    """The n-sample signal of the orders of ``spec`` (an rfft) that ``keep`` marks."""
    return np.fft.irfft(np.where(keep, spec, 0.0), n)


def _residual_mask(n, mesh_orders, harmonics, shaft_orders, sidebands) -> np.ndarray:
    """What the residual (``sidebands`` 0) or the difference signal (1) keeps."""
    keep = ~_mask(n, mesh_orders, harmonics, shaft_orders, sidebands)
    keep[0] = False
    return keep


def regular_signal(tsa_signal, mesh_orders, harmonics: int = 3, shaft_orders: int = 3,
                   sidebands: int = 1) -> np.ndarray:
    """The regular signal of a TSA: only the shaft orders 1 … ``shaft_orders``, the mesh
    harmonics and their first-order sidebands (Lebold et al. 2000, §"Regular signal";
    MATLAB ``tsaregular``).

    Parameters
    ----------
    tsa_signal : array_like, 1-D
        One revolution at uniform angle.
    mesh_orders : sequence of int
        Teeth of the gears on the shaft (their meshes' orders).
    harmonics : int
        Mesh harmonics kept (those below the TSA's Nyquist order).
    shaft_orders : int
        Shaft orders kept.
    sidebands : int
        Sidebands kept on each side of each mesh harmonic (1: the first-order ones).
    """
    x = np.asarray(tsa_signal, dtype=np.float64)
    keep = _mask(x.size, mesh_orders, harmonics, shaft_orders, sidebands)
    return _filtered(np.fft.rfft(x), keep, x.size)


def residual_signal(tsa_signal, mesh_orders, harmonics: int = 3, shaft_orders: int = 3
                    ) -> np.ndarray:
    """The residual signal: the TSA without its mean, the shaft orders 1 … ``shaft_orders``
    and the mesh harmonics (Lebold et al. 2000; Decker 2002; MATLAB ``tsaresidual``).
    Parameters as for `regular_signal`."""
    x = np.asarray(tsa_signal, dtype=np.float64)
    keep = _residual_mask(x.size, mesh_orders, harmonics, shaft_orders, 0)
    return _filtered(np.fft.rfft(x), keep, x.size)


def difference_signal(tsa_signal, mesh_orders, harmonics: int = 3, shaft_orders: int = 3,
                      sidebands: int = 1) -> np.ndarray:
    """The difference signal: the residual signal without the mesh harmonics' first-order
    sidebands either, i.e. the TSA minus its mean and its `regular_signal` (Lebold et al.
    2000; MATLAB ``tsadifference``). Parameters as for `regular_signal`."""
    x = np.asarray(tsa_signal, dtype=np.float64)
    keep = _residual_mask(x.size, mesh_orders, harmonics, shaft_orders, sidebands)
    return _filtered(np.fft.rfft(x), keep, x.size)


def mesh_envelope(tsa_signal, mesh_order: int, half_width: int) -> np.ndarray:
    """Envelope of the TSA band-passed around the mesh: orders ``mesh_order ± half_width``
    kept, the analytic signal's magnitude (Lebold et al. 2000 and Decker 2002, for NB4).

    The band-pass and the Hilbert transform are taken on the order spectrum: the TSA is
    periodic, so both are exact.
    """
    x = np.asarray(tsa_signal, dtype=np.float64)
    _harmonic_orders(x.size, [mesh_order], 1, half_width)  # the band fits below n/2
    return _envelope(np.fft.rfft(x), x.size, int(mesh_order), half_width)


def _envelope(spec: np.ndarray, n: int, order: int, half_width: int) -> np.ndarray:
    analytic = np.zeros(n, np.complex128)
    lo, hi = max(order - half_width, 1), order + half_width
    analytic[lo: hi + 1] = 2.0 * spec[lo: hi + 1]  # one-sided: positive orders only
    return np.abs(np.fft.ifft(analytic))


def _moment_ratio(x: np.ndarray, mean_variance: float | None) -> float:
    d = x - x.mean()
    d2 = d * d  # squared, then the fourth power as its square: numpy's d ** 4 calls pow
    m2 = float(d2.mean()) if mean_variance is None else float(mean_variance)
    return float(np.dot(d2, d2)) / d.size / (m2 * m2) if m2 > 0 else math.nan


def fm0(tsa_signal, mesh_orders, harmonics: int = 3) -> float:
    """FM0: peak-to-peak of the TSA over the sum of the mesh harmonics' amplitudes
    (Stewart 1977; Lebold et al. 2000, eq. FM0 = PP_x / Σ_n P_n; MATLAB
    ``gearConditionMetrics``). Major faults (a broken tooth) raise the peak-to-peak, not
    the mesh lines."""
    x = np.asarray(tsa_signal, dtype=np.float64)
    return _fm0(x, order_amplitudes(x), _harmonic_orders(x.size, mesh_orders, harmonics, 0))


def _fm0(x: np.ndarray, amp: np.ndarray, harmonic_orders: list[list[int]]) -> float:
    total = sum(amp[o] for orders in harmonic_orders for o in orders)
    return float((x.max() - x.min()) / total) if total > 0 else math.nan


def fm4(difference) -> float:
    """FM4: the normalised kurtosis of the difference signal d,
    N·Σ(d − d̄)⁴ / (Σ(d − d̄)²)² (Stewart 1977; Lebold et al. 2000; MATLAB
    ``gearConditionMetrics``). About 3 for a healthy gear; a fault on one or a few teeth
    makes it peaked."""
    return _moment_ratio(np.asarray(difference, dtype=np.float64), None)


def na4(residual, mean_variance: float | None = None) -> float:
    """NA4: the fourth moment of the residual signal r over the square of the mean variance
    of the residual signals of the run so far, N·Σ(r − r̄)⁴ / ((1/M)·Σ_j Σ_i (r_ij − r̄_j)²)²
    (Zakrajsek et al. 1993; Lebold et al. 2000; Decker 2002).

    Parameters
    ----------
    residual : array_like, 1-D
        The residual signal of the current TSA (`residual_signal`).
    mean_variance : float, optional
        The variance of the residual averaged over the run's records up to this one, or
        that of a healthy baseline (NA4*, Decker 2002: the normaliser stops growing with
        the damage it should reveal). None: the residual's own variance, which makes NA4
        its kurtosis.
    """
    return _moment_ratio(np.asarray(residual, dtype=np.float64), mean_variance)


def nb4(envelope, mean_variance: float | None = None) -> float:
    """NB4: NA4's normalised fourth moment applied to the envelope of the signal band-passed
    around the mesh (`mesh_envelope`) (Zakrajsek et al. 1993; Lebold et al. 2000; Decker
    2002). ``mean_variance``: the envelope's variance over the run or a healthy baseline,
    as for `na4`."""
    return _moment_ratio(np.asarray(envelope, dtype=np.float64), mean_variance)


def energy_ratio(difference, regular) -> float:
    """Energy ratio: RMS of the difference signal over RMS of the regular signal (Swansson
    1980; Lebold et al. 2000; MATLAB ``gearConditionMetrics`` ER). It grows as energy moves
    from the mesh lines into the rest of the spectrum (heavy wear, several damaged teeth)."""
    d = np.asarray(difference, dtype=np.float64)
    r = np.asarray(regular, dtype=np.float64)
    rms_r = math.sqrt(float(np.mean(r * r)))
    return math.sqrt(float(np.mean(d * d))) / rms_r if rms_r > 0 else math.nan


def mesh_amplitudes(tsa_signal, mesh_orders, harmonics: int = 3) -> np.ndarray:
    """Amplitudes of the mesh harmonics h·z, h = 1 … ``harmonics``, from the order spectrum.

    Returns
    -------
    ndarray, shape (len(mesh_orders), harmonics)
        In the signal's units; NaN for a harmonic above the TSA's Nyquist order.
    """
    x = np.asarray(tsa_signal, dtype=np.float64)
    return _at_harmonics(order_amplitudes(x),
                         _harmonic_orders(x.size, mesh_orders, harmonics, 0), harmonics)


def _at_harmonics(amp: np.ndarray, harmonic_orders: list[list[int]], harmonics: int
                  ) -> np.ndarray:
    out = np.full((len(harmonic_orders), harmonics), np.nan)
    for i, orders in enumerate(harmonic_orders):
        out[i, : len(orders)] = amp[orders]
    return out


def sideband_energy(tsa_signal, mesh_orders, harmonics: int = 3, sidebands: int = 3
                    ) -> np.ndarray:
    """Energy of the sidebands around each mesh harmonic: Σ A²/2 over the orders
    h·z ± 1 … ± ``sidebands`` (the mean square those components add to the signal, in the
    signal's units squared). A tooth whose mesh differs once per turn (a crack, a broken
    tooth, eccentricity) modulates the mesh and feeds them.

    Returns
    -------
    ndarray, shape (len(mesh_orders), harmonics)
        NaN for a harmonic whose sidebands reach above the TSA's Nyquist order.
    """
    x = np.asarray(tsa_signal, dtype=np.float64)
    orders = _harmonic_orders(x.size, mesh_orders, harmonics, sidebands)
    return _sideband_energy(order_amplitudes(x), orders, harmonics, sidebands)


def _sideband_energy(amp: np.ndarray, harmonic_orders: list[list[int]], harmonics: int,
                     sidebands: int) -> np.ndarray:
    power = 0.5 * amp * amp
    out = np.full((len(harmonic_orders), harmonics), np.nan)
    for i, orders in enumerate(harmonic_orders):
        for h, o in enumerate(orders):
            out[i, h] = power[o - sidebands: o].sum() + power[o + 1: o + sidebands + 1].sum()
    return out


# ---------------------------------------------------------------------------------------
# Streaming


class OrderBatch(NamedTuple):
    """Indicator rows of the TSAs completed by one push (``len(batch.t)`` of them).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Stream time of the last angle sample of each TSA's last revolution, s.
    values : ndarray, shape (n, len(names))
        The indicators of each TSA, columns in `names` order.
    names : tuple of str
        ``fm0, fm4, na4, nb4, er``, then ``mesh{z}_{h}x`` (amplitude of harmonic h of the
        mesh of the z-tooth gear on the shaft, signal units) and ``sideband{z}_{h}x``
        (`sideband_energy` around it, units²) for every gear and harmonic, then
        ``residual_var`` and ``envelope_var`` (the variances NA4 and NB4 are normalised by,
        units²: what a baseline learns for NA4*).
    """

    t: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]


class OrderTracker:
    """Order-domain indicators of one shaft, streamed: shaft angle, angular resampling, a TSA
    over the last ``average`` revolutions and its indicators every ``revolutions`` turns.

    Parameters
    ----------
    fs : float
        Sampling rate of the vibration (and tachometer) channel, Hz.
    gears : GearTrain
        The gear train.
    shaft : int
        Shaft whose TSA is taken (0: input).
    nominal_rpm : float
        Nominal speed of that shaft, rpm: sets the samples per revolution and, without a
        tachometer, the search range of the mesh tracking.
    tacho_shaft : int, optional
        Shaft the tachometer counts; None: no tachometer, the angle comes from the mesh
        phase of ``stage``.
    pulses_per_rev : int
        Tachometer pulses per revolution of ``tacho_shaft``.
    stage : int, optional
        Stage whose mesh phase gives the angle without a tachometer; default the first stage
        with a gear on ``shaft``. Its speed is tracked by `MeshSpeed` (teeth of its driving
        gear, ``search`` × nominal, an estimate every 0.25 s standing for the middle of the
        0.5 s before), extrapolated along the last two estimates to the samples after them:
        the demodulation stays on the mesh through steady ramps (a TSA's mesh harmonics
        within 5 % of a tachometer's at 64 rpm/s, 30 teeth, 1487 rpm), while the TSAs
        around a sudden change of speed or ramp rate blur for about a second.
    average : int
        Revolutions in a TSA (N).
    revolutions : int
        A row every this many revolutions, once ``average`` are in.
    harmonics : int
        Mesh harmonics used (those below 0.45 fs at nominal speed).
    shaft_orders : int
        Shaft orders 1 … this removed from the residual and difference signals.
    sidebands : int
        Sidebands either side of each mesh harmonic summed by `sideband_energy`.
    envelope_orders : int, optional
        Half width of the band around the first gear's mesh that NB4's envelope keeps,
        orders; default half that gear's teeth, short of another gear's mesh harmonics on
        the shaft.
    samples_per_rev : int, optional
        Default `revolution_samples` at nominal speed for the highest order used.
    baseline : (float, float), optional
        Residual and envelope variances of a healthy baseline (NA4*, NB4 normalised as
        Decker 2002); None: their mean over this tracker's TSAs so far (NA4, NB4).
    search : (float, float)
        Mesh tracking's search range, fractions of the nominal speed.
    min_swing : float
        Least peak-to-peak of a tachometer pulse, its units.
    max_smear : float, optional
        Largest share of its highest mesh harmonic a TSA may have lost to the angle's
        wander beyond the run's typical TSA (Notes); a TSA that lost more gives a row of
        NaN (`smeared` counts them). None: every TSA gives its indicators.

    Attributes
    ----------
    names : tuple of str
        The indicators of a row (`OrderBatch`).
    samples_per_rev : int
        Samples per revolution of the TSA.
    teeth : tuple of int
        Teeth of the gears on the shaft (their meshes' orders), distinct.
    harmonics, envelope_orders : int
        The mesh harmonics and NB4's half band used.
    chunk : int
        Samples queued before a push takes them in.
    tsas, smeared : int
        TSAs whose row came, and of them those whose row is NaN for the angle's wander
        (``max_smear``), since the start.

    Notes
    -----
    A segment starts at the first push, at ``new_segment`` and where ``t0`` jumps by more
    than half a sample from where the stream stood: the angle, the partial revolution and the
    revolutions of the average start afresh (the mean variances behind NA4 and NB4 stay,
    as the gear has not changed). A revolution that holds a non-finite sample clears the
    average too: the angle may have slipped there. A tachometer silent for 2 s (or four
    nominal periods of a slow shaft), or a mesh line `MeshSpeed` does not find, starts the
    angle and the average afresh once the pulses or the line are back.

    The angle's wander over a TSA's revolutions shows in the first mesh harmonic: its
    coherence ``c = |Σ X_r| / Σ |X_r|`` over the revolutions' complex amplitudes ``X_r`` is
    1 where the angle holds, and about ``exp(−σ²/2)`` under a wander of spread ``σ``
    radians at that order, which leaves mesh harmonic ``h`` with ``c ** h²`` of its
    amplitude in the average. How far an angle wanders is the rig's own (a mesh phase
    carries the other gear's eccentricity; a real mesh varies from one revolution to the
    next), so each TSA is compared with the median coherence of the run's last
    `SMEAR_SPAN` TSAs: one whose highest harmonic kept less than ``1 − max_smear`` of what
    theirs keeps shows that its angle slipped for a moment, not the gear (the slip lowers
    that harmonic, lifts FM4 and lowers the residual together): its row is NaN, measured
    nothing, which a detector does not judge and a baseline leaves out.
    """

    def __init__(self, fs: float, gears: GearTrain, shaft: int, nominal_rpm: float, *,
                 tacho_shaft: int | None = None, pulses_per_rev: int = 1,
                 stage: int | None = None, average: int = 20, revolutions: int = 10,
                 harmonics: int = 3, shaft_orders: int = 3, sidebands: int = 3,
                 envelope_orders: int | None = None, samples_per_rev: int | None = None,
                 baseline: tuple[float, float] | None = None,
                 search: tuple[float, float] = (0.6, 1.15), min_swing: float = 0.5,
                 max_smear: float | None = None):
        if not (math.isfinite(fs) and fs > 0):
            raise ValueError(f"fs must be a positive number, got {fs!r}")
        if not isinstance(gears, GearTrain):
            raise ValueError(f"gears must be a GearTrain, got {type(gears).__name__}")
        if not (math.isfinite(nominal_rpm) and nominal_rpm > 0):
            raise ValueError(f"nominal_rpm must be a positive number, got {nominal_rpm!r}")
        for name, v, least in (("average", average, 1), ("revolutions", revolutions, 1),
                               ("harmonics", harmonics, 1), ("shaft_orders", shaft_orders, 0),
                               ("sidebands", sidebands, 1), ("pulses_per_rev", pulses_per_rev, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
                raise ValueError(f"{name} must be a whole number >= {least}, got {v!r}")
        self.fs, self.gears, self.shaft = float(fs), gears, gears._shaft(shaft)
        self.average, self.revolutions = int(average), int(revolutions)
        self.shaft_orders, self.sidebands = int(shaft_orders), int(sidebands)
        self.teeth = tuple(dict.fromkeys(gears.gears_on(self.shaft)))  # distinct orders
        shaft_hz = nominal_rpm / 60.0
        # the mesh harmonics kept are those whose sidebands stay below 0.45 fs at nominal
        top = max(self.teeth)
        self.harmonics = min(int(harmonics), int((0.45 * fs / shaft_hz - sidebands) // top))
        if self.harmonics < 1:
            raise ValueError(f"the mesh at {top * shaft_hz:.0f} Hz (the {top}-tooth gear at "
                             f"{nominal_rpm:g} rpm) lies above 0.45 of the sampling rate "
                             f"{fs:g} Hz")
        z0 = self.teeth[0]
        if envelope_orders is None:
            # half the gear's teeth, short of the other gear's mesh harmonics on the shaft
            others = [abs(h * z - z0) - 1 for z in self.teeth[1:]
                      for h in range(1, self.harmonics + 1)]
            envelope_orders = max(1, min([z0 // 2] + others))
        self.envelope_orders = int(envelope_orders)
        if not 1 <= self.envelope_orders < z0:
            raise ValueError(f"envelope_orders must be from 1 to {z0 - 1} (below the "
                             f"{z0}-tooth mesh), got {envelope_orders!r}")
        top_order = max(self.harmonics * top + sidebands, z0 + self.envelope_orders)
        if samples_per_rev is None:
            samples_per_rev = revolution_samples(fs, shaft_hz, top_order)
        elif isinstance(samples_per_rev, bool) or not isinstance(samples_per_rev, int) \
                or samples_per_rev < 2 * top_order + 2 \
                or samples_per_rev & (samples_per_rev - 1):
            raise ValueError(f"samples_per_rev must be a power of two >= {2 * top_order + 2} "
                             f"(twice the highest order used, {top_order}), got "
                             f"{samples_per_rev!r}")
        self.samples_per_rev = int(samples_per_rev)
        if max_smear is not None and not (isinstance(max_smear, (int, float))
                                          and 0.0 < max_smear < 1.0):
            raise ValueError(f"max_smear must be a share between 0 and 1, got {max_smear!r}")
        # the first mesh harmonic's share of the typical coherence that leaves the highest
        # harmonic 1 − max_smear of the typical TSA's
        self._least_coherence = (None if max_smear is None
                                 else (1.0 - max_smear) ** (1.0 / self.harmonics ** 2))
        self._probe = (None if max_smear is None
                       else np.exp(-2j * np.pi * z0 * np.arange(self.samples_per_rev)
                                   / self.samples_per_rev))
        self._coherences: deque[float] = deque(maxlen=SMEAR_SPAN)
        self.tsas = self.smeared = 0
        self.baseline = None
        if baseline is not None:
            self.set_baseline(*baseline)
        self.names = (("fm0", "fm4", "na4", "nb4", "er")
                      + tuple(f"mesh{z}_{h}x" for z in self.teeth
                              for h in range(1, self.harmonics + 1))
                      + tuple(f"sideband{z}_{h}x" for z in self.teeth
                              for h in range(1, self.harmonics + 1))
                      + ("residual_var", "envelope_var"))
        if tacho_shaft is not None:
            if stage is not None:
                raise ValueError("stage picks the mesh whose phase gives the angle: with a "
                                 "tachometer (tacho_shaft) there is none to pick")
            tacho_shaft = gears._shaft(tacho_shaft)
            self._min_swing = min_swing
            # revolutions of the shaft per tachometer pulse
            self._per_pulse = gears.ratio(self.shaft) / gears.ratio(tacho_shaft) \
                / pulses_per_rev
            # pulses further apart than this (samples) break the angle: 2 s, or four nominal
            # periods of a slow shaft
            self._stall = fs * max(2.0, 4.0 * self._per_pulse / shaft_hz)
            self._mesh = None
        else:
            if stage is None:
                stage = self.shaft if self.shaft < len(gears.stages) else self.shaft - 1
            self._order = gears.mesh_order(stage, self.shaft)
            driving = gears.stages[stage][0]
            rpm_driving = nominal_rpm * gears.ratio(stage) / gears.ratio(self.shaft)
            # a speed estimate every quarter second: the demodulation needs the carrier
            # within its low-pass band, not exact (see MeshPhase), and the estimates cost
            self._tracker = MeshSpeed(fs, driving, rpm_driving, search=search, hop=0.25)
            self._teeth_driving = driving
            # the low-pass keeps the sidebands of both shafts of the stage out down to the
            # slowest speed searched: at half the slower one's frequency there
            slower = min(gears.ratio(stage), gears.ratio(stage + 1)) / gears.ratio(self.shaft)
            self._mesh = MeshPhase(fs, 0.5 * search[0] * slower * shaft_hz)
            self._carrier0 = driving * rpm_driving / 60.0
            self._n_hop = round(self._tracker.hop * fs)
            self._half_span = 0.5 * self._tracker.n * self._tracker.step  # samples
        self.chunk = max(1, round(CHUNK_SECONDS * fs))
        self._empty: OrderBatch | None = None
        self._var_sum, self._var_n = np.zeros(2), 0
        n, z, h, so = self.samples_per_rev, self.teeth, self.harmonics, self.shaft_orders
        # what each signal keeps of a TSA's orders, and the orders of the mesh harmonics
        self._layout = (_residual_mask(n, z, h, so, 0), _residual_mask(n, z, h, so, 1),
                        _mask(n, z, h, so, 1), _harmonic_orders(n, z, h, 0),
                        _harmonic_orders(n, z, h, self.sidebands))
        self.reset_segment()

    # -- state --------------------------------------------------------------------------

    @property
    def state_bytes(self) -> int:
        """Bytes of signal state held: the average's revolutions and what the next angle
        samples need; bounded whatever the stream does."""
        held = (self._ring, self._x, self._kp, self._ka, self._pending)
        return sum(a.nbytes for a in held) + 16 * self._queued

    def set_baseline(self, residual_variance: float, envelope_variance: float) -> None:
        """Normalise NA4 and NB4 by a healthy baseline's variances (NA4*, NB4*) from now on."""
        for name, v in (("residual_variance", residual_variance),
                        ("envelope_variance", envelope_variance)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.baseline = (float(residual_variance), float(envelope_variance))

    def reset(self) -> None:
        """Forget everything but the settings and the baseline: a new run."""
        self._var_sum, self._var_n = np.zeros(2), 0
        self._coherences.clear()
        self.tsas = self.smeared = 0
        self.reset_segment()

    def reset_segment(self, t0: float | None = None) -> None:
        """Start a new segment whose first sample is at stream time ``t0`` s (None: where
        the next push says)."""
        self._t0 = t0  # stream time of the segment's first sample, s
        self._n = 0  # samples of the segment taken in
        self._x = np.empty(0)  # samples kept, from segment index self._base on
        self._base = 0
        self._ring = np.empty((self.average, self.samples_per_rev))
        self._slot = 0
        self._queue: list[tuple[np.ndarray, np.ndarray | None]] = []  # blocks not yet taken
        self._queued = 0  # their samples
        self._restart_angle()
        if self._mesh is None:
            # the trigger level is the new segment's own
            self._trigger = RisingEdges(self.fs, 2.0, self._min_swing)
            self._pulses = 0
        else:
            self._mesh.reset()
            self._tracker.reset()
            self._carrier = (self._carrier0, 0.0, 0.0)  # Hz, Hz/s, at this sample index
            self._locked: int | None = None  # segment index from which the phase holds

    def _restart_angle(self) -> None:
        """Forget the angle, the revolution being filled and the average."""
        self._kp, self._ka = np.empty(0), np.empty(0)  # angle knots: position (samples), revs
        self._next: int | None = None  # next angle sample, in 1/samples_per_rev revolutions
        self._pending = np.empty(0)  # angle samples of the revolution being filled
        self._count = self._since = 0  # revolutions in the average, since the last row

    def empty(self) -> OrderBatch:
        """A batch of no rows (the same one each time: most pushes complete no TSA)."""
        if self._empty is None:
            t, values = np.empty(0), np.empty((0, len(self.names)))
            t.flags.writeable = values.flags.writeable = False
            self._empty = OrderBatch(t, values, self.names)
        return self._empty

    # -- streaming ----------------------------------------------------------------------

    def push(self, x, t0: float | None = None, new_segment: bool = False, tacho=None
             ) -> OrderBatch:
        """Add samples of the vibration (and, with a tachometer, the same stretch of its
        channel); return the rows of the TSAs they complete.

        Blocks are taken in once ``chunk`` samples (`CHUNK_SECONDS`) have come: the rows of
        shorter blocks come with a later push (their times are the same), or with `flush`.

        Parameters
        ----------
        x : array_like, 1-D
            Vibration samples.
        t0 : float, optional
            Stream time of the first sample, s; None: right after the previous push.
        new_segment : bool
            The block follows a gap.
        tacho : array_like, 1-D, optional
            The tachometer's samples, as many as ``x``; required with ``tacho_shaft``.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 1:
            raise ValueError(f"samples must be 1-D, got shape {x.shape}")
        if self._mesh is None:
            if tacho is None:
                raise ValueError("this tracker takes its angle from a tachometer: push its "
                                 "samples as tacho=")
            tacho = np.asarray(tacho, dtype=np.float64)
            if tacho.shape != x.shape:
                raise ValueError(f"tacho must have the vibration's shape {x.shape}, got "
                                 f"{tacho.shape}")
        elif tacho is not None:
            raise ValueError("this tracker takes its angle from the mesh phase (no "
                             "tacho_shaft): no tacho samples expected")
        before = self.empty()
        seen = self._n + self._queued
        if self._t0 is not None and seen and (new_segment or (
                t0 is not None and abs(t0 - (self._t0 + seen / self.fs)) > 0.5 / self.fs)):
            before = self.flush()
            self.reset_segment(self._t0 + seen / self.fs if t0 is None else t0)
        if self._t0 is None:
            self._t0 = 0.0 if t0 is None else float(t0)
        if x.size:
            self._queue.append((x, tacho))
            self._queued += x.size
        if self._queued < self.chunk:
            return before
        rows = self.flush()
        if len(before.t) == 0:
            return rows
        return OrderBatch(np.concatenate([before.t, rows.t]),
                          np.concatenate([before.values, rows.values]), self.names)

    def flush(self) -> OrderBatch:
        """Process the samples `push` has queued (it takes blocks shorter than ``chunk`` in
        together, so that small blocks cost little); return the rows they complete. At the
        end of a recording, so its last TSA is not left waiting."""
        if not self._queue:
            return self.empty()
        x = np.concatenate([q[0] for q in self._queue])
        tacho = None if self._mesh is not None else np.concatenate([q[1] for q in self._queue])
        self._queue, self._queued = [], 0
        return self._process(x, tacho)

    def _process(self, x: np.ndarray, tacho: np.ndarray | None) -> OrderBatch:
        n0 = self._n
        self._n += x.size
        finite = np.isfinite(x)
        xf = x if finite.all() else np.where(finite, x, 0.0)
        self._x = np.concatenate([self._x, x])
        if self._mesh is None:
            kp, ka = self._tacho_knots(tacho, n0)
            # no pulse for that long: the shaft stopped or the pulses failed, and nothing
            # tells how it turned meanwhile
            if self._kp.size and (kp[0] if kp.size else self._n - 1) - self._kp[-1] > self._stall:
                self._restart_angle()
        else:
            kp, ka = self._mesh_knots(xf, n0)
        if kp.size:
            if self._ka.size:  # a slipping estimate never runs the angle backwards
                ka = np.maximum(ka, self._ka[-1])
            self._kp = np.concatenate([self._kp, kp])
            self._ka = np.concatenate([self._ka, np.maximum.accumulate(ka)])
        return self._resample()

    def _tacho_knots(self, tacho: np.ndarray, n0: int) -> tuple[np.ndarray, np.ndarray]:
        edges = self._trigger.push(tacho, n0 / self.fs) * self.fs  # segment sample positions
        angle = (self._pulses + np.arange(edges.size)) * self._per_pulse
        self._pulses += edges.size
        return edges, angle

    def _mesh_knots(self, x: np.ndarray, n0: int) -> tuple[np.ndarray, np.ndarray]:
        est = self._tracker.push(x)
        # the estimates are those of the last hop ends this block crosses
        ends = np.arange((n0 // self._n_hop + 1) * self._n_hop, self._n + 1, self._n_hop) - 1
        ends = ends[ends.size - est.rpm.size:]
        carrier = np.empty(x.size)
        start = 0
        for end, rpm in zip(ends, est.rpm, strict=True):
            stop = int(end) + 1 - n0
            carrier[start:stop] = self._carrier_at(np.arange(n0 + start, n0 + stop))
            start = stop
            if not math.isfinite(rpm):
                # no mesh line (a stopped rig, a lost sensor): the carrier goes on as it
                # was, but the phase tells no angle until the line is back and settled
                self._restart_angle()
                self._locked = None
                continue
            f, centre = self._teeth_driving * rpm / 60.0, end + 1 - self._half_span
            # an estimate stands for the middle of its span: the speed is extrapolated from
            # the last two to the samples after it, so a ramp does not leave the carrier behind
            slope = 0.0 if self._locked is None else \
                (f - self._carrier[0]) / ((centre - self._carrier[2]) / self.fs)
            self._carrier = (f, slope, centre)
            if self._locked is None:
                self._locked = int(end) + 1 + self._mesh.settle
        carrier[start:] = self._carrier_at(np.arange(n0 + start, self._n))
        angle = self._mesh.push(x, carrier) / (2 * np.pi * self._order)
        if self._locked is None:
            return np.empty(0), np.empty(0)
        pos = np.arange(n0, self._n, dtype=np.float64) - self._mesh.delay
        # the low-passed phase is smooth: a knot every _KNOT samples is as good as every one
        keep = (pos >= self._locked) & (pos % _KNOT == 0)
        return pos[keep], angle[keep]

    def _carrier_at(self, n: np.ndarray) -> np.ndarray:
        """Carrier frequency (Hz) at segment sample indices ``n``."""
        f, slope, centre = self._carrier
        return f + slope * (n - centre) / self.fs

    def _resample(self) -> OrderBatch:
        ns = self.samples_per_rev
        kp, ka = self._kp, self._ka
        if kp.size == 0:
            self._trim()
            return self.empty()
        if self._next is None:
            # the first whole revolution whose samples the kernel can reach
            if kp[-1] < _HALF - 1:
                self._trim()
                return self.empty()
            low = np.interp(_HALF - 1, kp, ka) if kp[0] < _HALF - 1 else ka[0]
            self._next = int(math.ceil(low)) * ns
        reach = self._n - 1 - _HALF  # last position with the kernel's samples in
        top = np.interp(reach, kp, ka) if kp[-1] >= reach else ka[-1]
        stop = int(math.floor(top * ns)) + 1
        rows_t, rows = [], []
        if stop > self._next:
            j = np.arange(self._next, stop)
            pos = np.interp(j / ns, ka, kp)
            values = interpolate(self._x, pos - self._base)
            self._next = stop
            done = (self._pending.size + values.size) // ns
            pending = np.concatenate([self._pending, values])
            for r in range(done):
                end = (r + 1) * ns - self._pending.size - 1  # last sample of this revolution
                row = self._revolution(pending[r * ns: (r + 1) * ns])
                if row is not None:
                    rows_t.append(self._t0 + pos[end] / self.fs)
                    rows.append(row)
            self._pending = pending[done * ns:]
        self._trim()
        if not rows:
            return self.empty()
        return OrderBatch(np.array(rows_t), np.array(rows), self.names)

    def _trim(self) -> None:
        """Drop the knots and samples no later angle sample needs."""
        if self._next is not None and self._ka.size > 1:
            first = max(int(np.searchsorted(self._ka, self._next / self.samples_per_rev,
                                            side="right")) - 1, 0)
            self._kp, self._ka = self._kp[first:], self._ka[first:]
        if self._kp.size:
            keep_from = int(self._kp[0]) - _HALF
        else:  # the next knot stands for the last sample or (mesh phase) its delay before
            lag = 1 if self._mesh is None else self._mesh.delay
            keep_from = self._n - lag - _HALF
        cut = min(max(keep_from - self._base, 0), self._x.size)
        self._x, self._base = self._x[cut:], self._base + cut

    def _revolution(self, values: np.ndarray) -> np.ndarray | None:
        """Add one revolution to the average; the indicator row when one is due."""
        if not np.all(np.isfinite(values)):
            self._count = self._since = 0
            return None
        self._ring[self._slot] = values
        self._slot = (self._slot + 1) % self.average
        self._count = min(self._count + 1, self.average)
        self._since += 1
        if self._count < self.average or self._since < self.revolutions:
            return None
        self._since = 0
        self.tsas += 1
        if self._probe is not None and self._smeared():
            self.smeared += 1
            return np.full(len(self.names), np.nan)
        return self.indicators(tsa(self._ring))

    def _smeared(self) -> bool:
        """The TSA in the ring lost more of its highest harmonic to the angle's wander than
        ``max_smear`` beyond the run's typical TSA (class Notes)."""
        # einsum, not matmul: BLAS's worker threads spin on after each call, which cost
        # the daemon a third of a core for one product per TSA
        x = np.einsum("rk,k->r", self._ring, self._probe)
        coherence = abs(x.sum()) / max(np.abs(x).sum(), 1e-300)
        known = self._coherences
        typical = float(np.median(known)) if len(known) >= SMEAR_SPAN // 4 else None
        self._coherences.append(coherence)
        return typical is not None and coherence < self._least_coherence * typical

    def indicators(self, tsa_signal: np.ndarray) -> np.ndarray:
        """The row of indicators (`names` order) of one TSA of this shaft; counts it into the
        run's mean variances unless a baseline is set.

        The same as the module's functions give, from one order spectrum.
        """
        x = np.asarray(tsa_signal, dtype=np.float64)
        n, h = x.size, self.harmonics
        if x.shape != (self.samples_per_rev,):
            raise ValueError(f"a TSA of this tracker has {self.samples_per_rev} samples, got "
                             f"shape {x.shape}")
        keep_res, keep_diff, keep_reg, mesh, side = self._layout
        spec = np.fft.rfft(x)
        amp = _amplitudes(spec, n)
        res = _filtered(spec, keep_res, n)
        diff = _filtered(spec, keep_diff, n)
        env = _envelope(spec, n, self.teeth[0], self.envelope_orders)
        var = np.array([np.var(res), np.var(env)])
        if self.baseline is None:
            self._var_sum += var
            self._var_n += 1
            norm = self._var_sum / self._var_n
        else:
            norm = np.array(self.baseline)
        return np.concatenate([
            [_fm0(x, amp, mesh), fm4(diff), na4(res, norm[0]), nb4(env, norm[1]),
             energy_ratio(diff, _filtered(spec, keep_reg, n))],
            _at_harmonics(amp, mesh, h).ravel(),
            _sideband_energy(amp, side, h, self.sidebands).ravel(),
            var,
        ])
