"""Shaft speed, streamed: from a tachometer's pulses, or from the mesh line of a vibration.

Both estimators carry their state between pushes (as ``scipy.signal.lfilter(..., zi=)``
does), so blocks of any size give the same estimates, and both report one estimate per *hop*
of stream time, at the same hop grid as the band features.

`TachoSpeed`
    A Schmitt trigger around the middle of the signal's recent range (`RisingEdges`, which
    `monitor.dsp.order` also takes the shaft angle from) turns the pulse train into
    rising-edge times (interpolated between samples); the speed is the pulse rate over
    the last ``span`` seconds. With no pulse for a while the estimate falls as the elapsed
    time allows (a stopping shaft), to 0 after ``timeout``. Until the first period is in,
    hops get no estimate.
`MeshSpeed`
    A gear of ``z`` teeth on a shaft at f Hz excites the mesh frequency z·f and its
    harmonics. Every hop the last ``span`` seconds are Hann-windowed and transformed; the
    shaft frequency is the candidate, within ``search`` × the nominal speed, whose first
    harmonics of z·f carry the largest mean log-magnitude (a harmonic product spectrum), refined
    by a parabola through the best three candidates. The search range spans less than an
    octave, so a harmonic of one candidate cannot be taken for another; a line that stands
    out of the search range's median by less than ``min_prominence`` (natural log units) is
    no line, and the estimate is NaN (a stopped rig, a disconnected sensor); until a whole
    span is in, hops get no estimate. A fast channel is
    first averaged down to about four times the highest harmonic searched, so the cost does
    not grow with its rate.

Examples
--------
>>> import numpy as np
>>> fs, f = 10_000.0, 24.0                       # 1440 rpm, 30 teeth: mesh at 720 Hz
>>> t = np.arange(int(2 * fs)) / fs
>>> x = np.sin(2 * np.pi * 30 * f * t) + 0.3 * np.sin(2 * np.pi * 60 * f * t)
>>> est = MeshSpeed(fs, teeth=30, nominal_rpm=1487.0).push(x)
>>> abs(float(est.rpm[-1]) - 1440.0) < 2.0     # within 0.15 %
True
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np
from scipy import fft, ndimage, signal


class SpeedEstimate(NamedTuple):
    """Speeds of the hops a push completed.

    Attributes
    ----------
    t : ndarray
        Stream time each estimate stands for, s.
    rpm : ndarray
        Shaft speed, rpm; NaN where none can be told.
    level : ndarray, optional
        Amplitude of the mesh line at that speed (the root sum square of its harmonics'
        amplitudes), in the signal's units; NaN where no line was found. None from an
        estimator that sees no mesh line (a tachometer). A gear's mesh force, and so this
        level, grows with the load it carries: it stands in for the load where nothing
        measures it.
    lines : ndarray, shape (n, harmonics), optional
        The amplitude of each mesh harmonic summed into `level` (the first, the second, …),
        in the signal's units.
    line_ratio : ndarray, optional
        Of a `SpectrumSpeed`: how far its lines stand above the spectrum's floor against
        how far the reference's did, the median ratio over the reference's strongest
        lines; NaN where it cannot be told.
    """

    t: np.ndarray
    rpm: np.ndarray
    level: np.ndarray | None = None
    lines: np.ndarray | None = None
    line_ratio: np.ndarray | None = None


def _check(fs: float, hop: float, span: float) -> int:
    for name, v in (("fs", fs), ("hop", hop), ("span", span)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    n_hop = round(hop * fs)
    if n_hop < 1:
        raise ValueError(f"hop {hop:g} s is shorter than one sample at {fs:g} Hz")
    return n_hop


class _Hops:
    """The hop grid of a stream: which hop ends a block of samples crosses."""

    def __init__(self, fs: float, hop: float):
        self.fs, self.n_hop = fs, round(hop * fs)
        self.t0: float | None = None  # stream time of the first sample
        self.n = 0  # samples seen

    def push(self, n: int, t0: float | None) -> tuple[int, np.ndarray]:
        """Samples before this block, and the indices (from the stream start) of the last
        sample of each hop the block completes."""
        if self.t0 is None:
            self.t0 = 0.0 if t0 is None else float(t0)
        elif t0 is not None and abs(t0 - (self.t0 + self.n / self.fs)) > 0.5 / self.fs:
            self.t0 = float(t0) - self.n / self.fs  # after a gap the hops follow stream time
        before = self.n
        self.n += n
        first = (before // self.n_hop + 1) * self.n_hop
        return before, np.arange(first, self.n + 1, self.n_hop) - 1

    def time(self, index) -> np.ndarray:
        return self.t0 + (np.asarray(index, dtype=np.float64) + 1) / self.fs


class _Recent:
    """The last ``n`` samples of a stream."""

    def __init__(self, n: int):
        self.samples = np.zeros(n)
        self._filled = 0

    @property
    def full(self) -> bool:
        return self._filled >= self.samples.size

    def push(self, x: np.ndarray) -> None:
        n, k = self.samples.size, x.size
        if k == 0:
            return
        if k >= n:
            self.samples[:] = x[-n:]
        else:
            self.samples[:-k] = self.samples[k:]
            self.samples[-k:] = x
        self._filled = min(n, self._filled + k)


class RisingEdges:
    """Rising-edge times of a pulse train, streamed: a Schmitt trigger around the middle of
    the signal's recent range, each edge interpolated between the samples around it.

    Parameters
    ----------
    fs : float
        Sampling rate, Hz.
    timeout : float
        The trigger level follows the signal's range over this much stream time, s.
    min_swing : float
        Least peak-to-peak of a pulse, in the signal's units: a smaller range is noise.
    """

    def __init__(self, fs: float, timeout: float, min_swing: float):
        self.fs, self.timeout, self.min_swing = fs, timeout, min_swing
        self._ranges: list[tuple[float, float, float]] = []  # (t end, min, max) per block
        self.restart()

    def restart(self) -> None:
        """A gap: no edge spans from before it (the recent range still sets the level)."""
        self._state = -1  # trigger state after the last sample: 1 high, 0 low, -1 unknown
        self._last = math.nan  # last sample, for interpolating an edge across blocks

    def push(self, x: np.ndarray, t_first: float) -> np.ndarray:
        """Stream times (s) of the rising edges in ``x``, whose first sample is at
        ``t_first`` s."""
        t_last = t_first + (x.size - 1) / self.fs
        finite = x[np.isfinite(x)]
        if finite.size:
            # the trigger level follows the signal's range over the last timeout, which
            # spans many pulses: a block shorter than a pulse does not move it
            self._ranges.append((t_last, float(finite.min()), float(finite.max())))
            self._ranges = [r for r in self._ranges if r[0] >= t_last - self.timeout]
        if not self._ranges:
            return np.empty(0)
        lo = min(r[1] for r in self._ranges)
        hi = max(r[2] for r in self._ranges)
        if not hi - lo >= self.min_swing:
            return np.empty(0)
        mid, band = 0.5 * (hi + lo), 0.1 * (hi - lo)
        state = np.full(x.size, np.nan)
        state[x > mid + band] = 1.0
        state[x < mid - band] = 0.0
        # carry the trigger state through the samples inside the hysteresis band
        known = np.flatnonzero(~np.isnan(state))
        filled = np.full(x.size, float(self._state) if self._state >= 0 else np.nan)
        if known.size:
            idx = np.maximum.accumulate(np.where(~np.isnan(state), np.arange(x.size), -1))
            has = idx >= 0
            filled[has] = state[idx[has]]
        prev = np.concatenate([[float(self._state) if self._state >= 0 else np.nan],
                               filled[:-1]])
        rise = np.flatnonzero((prev == 0.0) & (filled == 1.0))
        if filled.size and not np.isnan(filled[-1]):
            self._state = int(filled[-1])
        # the crossing of the middle level, interpolated between the two samples around it
        before = np.concatenate([[self._last], x])[rise]  # sample before each rise
        after = x[rise]
        frac = np.where(after != before, (mid - before) / (after - before), 0.0)
        frac = np.clip(np.nan_to_num(frac, nan=1.0), 0.0, 1.0)
        self._last = float(x[-1])
        return t_first + (rise - 1 + frac) / self.fs


class TachoSpeed:
    """Shaft speed from a tachometer pulse train (one or more pulses per revolution).

    Parameters
    ----------
    fs : float
        Sampling rate of the tachometer channel, Hz.
    pulses_per_rev : int
        Pulses per revolution of the measured shaft.
    hop : float
        Reporting interval, s.
    span : float
        The speed is the pulse rate over this much stream time before each hop end, s.
    timeout : float
        With no pulse for this long the shaft counts as stopped (0 rpm), s.
    min_swing : float
        Least peak-to-peak of a pulse, in the signal's units: a smaller range is noise.
    """

    def __init__(self, fs: float, pulses_per_rev: int = 1, hop: float = 0.1, span: float = 0.5,
                 timeout: float = 2.0, min_swing: float = 0.5):
        _check(fs, hop, span)
        if isinstance(pulses_per_rev, bool) or not isinstance(pulses_per_rev, int) \
                or pulses_per_rev < 1:
            raise ValueError(f"pulses_per_rev must be a whole number >= 1, got "
                             f"{pulses_per_rev!r}")
        for name, v in (("timeout", timeout), ("min_swing", min_swing)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.fs, self.pulses_per_rev, self.span, self.timeout = fs, pulses_per_rev, span, timeout
        self.min_swing, self.hop = min_swing, hop
        self.reset()

    def reset(self) -> None:
        """Forget the pulses: the next push starts a new stream (a gap, a new recording)."""
        self._hops = _Hops(self.fs, self.hop)
        self._edges = np.empty(0)  # stream times of the recent rising edges
        self._trigger = RisingEdges(self.fs, self.timeout, self.min_swing)
        self._period = math.nan  # last pulse period, s
        self._start = math.nan  # stream time the current segment began, s

    def push(self, x, t0: float | None = None, new_segment: bool = False) -> SpeedEstimate:
        """Add samples (any units: volts of the pulse train); return the hops' speeds.

        ``new_segment``: the block follows a gap, so no period spans from before it.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 1:
            raise ValueError(f"samples must be 1-D, got shape {x.shape}")
        before, ends = self._hops.push(x.size, t0)
        if x.size == 0:
            return SpeedEstimate(np.empty(0), np.empty(0))
        t_first = self._hops.t0 + before / self.fs
        if new_segment or math.isnan(self._start):
            self._edges = np.empty(0)
            self._trigger.restart()
            self._period, self._start = math.nan, t_first
        t_last = t_first + (x.size - 1) / self.fs
        edges = self._trigger.push(x, t_first)
        self._edges = np.concatenate([self._edges, edges])
        if self._edges.size >= 2:
            self._period = float(self._edges[-1] - self._edges[-2])
        t_end = self._hops.time(ends)
        rpm = np.array([self._speed_at(t) for t in t_end])
        known = ~np.isnan(rpm)  # nothing to tell yet: the first period is not in
        if self._edges.size > 2:
            keep = self._edges >= t_last - max(self.timeout, self.span)
            keep[-2:] = True  # the last period, for a shaft that stopped
            self._edges = self._edges[keep]
        return SpeedEstimate(t_end[known], rpm[known])

    def _speed_at(self, t: float) -> float:
        """rpm at hop end ``t``; NaN while there is nothing to tell yet."""
        edges = self._edges[self._edges <= t]
        last = edges[-1] if edges.size else self._start
        if t - last > self.timeout:
            return 0.0  # no pulse for that long: stopped
        if edges.size == 0 or (edges.size == 1 and math.isnan(self._period)):
            return math.nan
        since = t - last
        recent = edges[edges > t - self.span]
        if recent.size >= 2:
            period = (recent[-1] - recent[0]) / (recent.size - 1)
        elif edges.size >= 2:
            period = edges[-1] - edges[-2]
        else:
            return math.nan
        # a pulse well overdue: the shaft is at most as fast as the time since the last allows
        if since > 1.5 * period:
            period = since
        return 60.0 / (period * self.pulses_per_rev)


class MeshSpeed:
    """Shaft speed from the mesh line of a vibration signal.

    Parameters
    ----------
    fs : float
        Sampling rate of the vibration channel, Hz.
    teeth : int
        Teeth of the gear on the shaft whose speed is wanted.
    nominal_rpm : float
        Nominal shaft speed, rpm; the search range is relative to it.
    search : (float, float)
        Speeds searched, as fractions of the nominal; less than an octave apart.
    hop : float
        Reporting interval, s.
    span : float
        Stream time analysed per estimate, s; the estimate stands for its middle.
    harmonics : int
        Mesh harmonics summed (those below 0.45 fs are used).
    min_prominence : float
        Least mean log-magnitude of the line above the search range's median.
    """

    def __init__(self, fs: float, teeth: int, nominal_rpm: float,
                 search: tuple[float, float] = (0.6, 1.15), hop: float = 0.1,
                 span: float = 0.5, harmonics: int = 3, min_prominence: float = 1.5):
        _check(fs, hop, span)
        if isinstance(teeth, bool) or not isinstance(teeth, int) or teeth < 1:
            raise ValueError(f"teeth must be a whole number >= 1, got {teeth!r}")
        if not (math.isfinite(nominal_rpm) and nominal_rpm > 0):
            raise ValueError(f"nominal_rpm must be a positive number, got {nominal_rpm!r}")
        lo, hi = (float(s) for s in search)
        if not (0 < lo < hi < 2 * lo):
            raise ValueError(f"search must be (lo, hi) with 0 < lo < hi < 2 lo, got {search!r}")
        f_mesh_hi = teeth * nominal_rpm / 60.0 * hi
        if f_mesh_hi >= 0.45 * fs:
            raise ValueError(f"the mesh line up to {f_mesh_hi:.0f} Hz lies above 0.45 of the "
                             f"sampling rate {fs:g} Hz")
        self.fs, self.teeth, self.nominal_rpm = fs, teeth, nominal_rpm
        self.search, self.min_prominence = (lo, hi), min_prominence
        self.harmonics = max(1, min(harmonics, int(0.45 * fs // f_mesh_hi)))
        # samples averaged into one: the analysis rate stays ≥ 4× the top harmonic
        self.step = max(1, int(fs // (4.0 * self.harmonics * f_mesh_hi)))
        rate = fs / self.step
        self.n = max(16, round(span * rate))
        self.nfft = 1 << (self.n - 1).bit_length()
        self.hop = hop
        self._window = np.hanning(self.n)
        self.reset()
        # candidate shaft frequencies: half an FFT bin of the first harmonic apart
        f0 = nominal_rpm / 60.0
        spacing = 0.5 * rate / self.nfft / teeth
        self._candidates = np.arange(lo * f0, hi * f0 + spacing, spacing)
        self._freqs = fft.rfftfreq(self.nfft, 1.0 / rate)

    def reset(self) -> None:
        """Forget the signal: the next push starts a new stream (a gap, a new recording)."""
        self._hops = _Hops(self.fs, self.hop)
        self._recent = _Recent(self.n)
        self._partial = np.empty(0)  # samples not yet averaged into one

    def push(self, x, t0: float | None = None, new_segment: bool = False) -> SpeedEstimate:
        """Add samples; return the speed of every hop the block completes.

        A gap (``new_segment``) is let through: over a short one the spectrum of the span
        around it still shows the mesh line, and the estimates after a jump are not steady.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 1:
            raise ValueError(f"samples must be 1-D, got shape {x.shape}")
        before, ends = self._hops.push(x.size, t0)
        rpm, lines = np.empty(ends.size), np.empty((ends.size, self.harmonics))
        start = before
        for i, end in enumerate(ends):
            self._append(x[start - before: end + 1 - before])
            start = end + 1
            rpm[i], lines[i] = self._estimate() if self._recent.full else (np.inf, np.nan)
        self._append(x[start - before:])
        t = self._hops.time(ends) - 0.5 * self.n * self.step / self.fs
        full = rpm != np.inf  # no estimate at all until a whole span is in
        level = np.sqrt(np.sum(np.square(lines), axis=1))
        return SpeedEstimate(t[full], rpm[full], level[full], lines[full])

    def _append(self, x: np.ndarray) -> None:
        if self.step > 1:
            x = np.concatenate([self._partial, x])
            whole = x.size // self.step * self.step
            self._partial = x[whole:]
            x = x[:whole].reshape(-1, self.step).mean(axis=1)
        self._recent.push(x)

    def _estimate(self) -> tuple[float, np.ndarray | float]:
        """Shaft speed (rpm) and mesh harmonics' amplitudes of the span in the buffer; NaN
        where no line."""
        seg = self._recent.samples
        if not np.all(np.isfinite(seg)):
            return math.nan, math.nan
        spec = np.abs(fft.rfft((seg - seg.mean()) * self._window, self.nfft))
        level = np.log(spec + 1e-12 * (spec.max() + 1e-300))
        score = np.zeros(self._candidates.size)
        for h in range(1, self.harmonics + 1):
            score += np.interp(h * self.teeth * self._candidates, self._freqs, level)
        score /= self.harmonics
        best = int(np.argmax(score))
        if score[best] - np.median(score) < self.min_prominence:
            return math.nan, math.nan
        f = self._candidates[best]
        if 0 < best < score.size - 1:
            a, b, c = score[best - 1], score[best], score[best + 1]
            denom = a - 2 * b + c
            if denom < 0:
                f += 0.5 * (a - c) / denom * (self._candidates[1] - self._candidates[0])
        return 60.0 * f, self._lines(spec, f)

    def _lines(self, spec: np.ndarray, f: float) -> np.ndarray:
        """The amplitudes of the mesh harmonics of shaft frequency ``f``: each the largest
        magnitude within a bin of the harmonic (the Hann window spreads a line over about
        two bins), over the window's coherent gain."""
        df = self._freqs[1]
        amps = np.empty(self.harmonics)
        for h in range(1, self.harmonics + 1):
            k = h * self.teeth * f / df
            lo, hi = max(int(math.floor(k - 1.0)), 0), min(int(math.ceil(k + 1.0)), spec.size - 1)
            amps[h - 1] = spec[lo:hi + 1].max()
        return 2.0 * amps / self._window.sum()


class SpectrumSpeed:
    """Shaft speed relative to a reference spectrum: where no tooth count is known.

    Every line a rotating machine makes — shaft harmonics, mesh harmonics, their sidebands,
    bearing tones — moves in proportion to its speed, so at ``r`` × the speed the spectrum's
    lines are the reference's stretched by ``r`` along the frequency axis: shifted by
    ``ln r`` on a log-frequency axis. Every hop the last ``span`` seconds are averaged into a
    Welch spectrum (the Hann periodograms of the ``segment``-long segments that end at each
    hop end within it: the noise's scatter falls, the lines stay), its log-magnitude
    resampled on a log-frequency grid (each cell the largest bin in it), and its lines kept:
    what stands more than ``floor`` above the running median over a third of an octave (a
    structural resonance's hump, which does not move with the speed, is taken out with the
    floor). The speed ratio is the shift, within ``search``, that best correlates these lines
    with the reference's (normalised over the overlap, refined by a parabola), times the
    nominal speed. Where one line is lost (a broken tooth spreads the mesh into its
    sidebands) the others still hold the pattern.

    The reference is the first whole span the estimator sees, taken for the nominal speed,
    unless one is given (`reference`, kept with the baselines learned against it). Once a
    reference is known, a stream that starts again (a new recording, a gap, a restart)
    has its speed from ``least`` seconds on, over the segments it has until the span is
    whole: the lines of a machine stand out of one second's spectrum, and a monitor that
    waits for the whole span judges nothing for that long after every break.

    Parameters
    ----------
    fs : float
        Sampling rate of the vibration channel, Hz.
    nominal_rpm : float
        The speed of the reference, rpm.
    search : (float, float)
        Speed ratios searched, fractions of the nominal.
    hop : float
        Reporting interval, s.
    span : float
        Stream time analysed per estimate, s; the estimate stands for its middle.
    segment : float
        Length of a Welch segment, s: its inverse is the frequency resolution, Hz.
    f_lo : float, optional
        Lowest frequency of the lines compared, Hz (default 100 Hz, or ``fs`` / 40 for a
        slower channel); the highest is 0.4 ``fs``.
    floor : float
        How far a line must stand above the running median, natural log units.
    least : float
        Stream time after which a speed is estimated once a reference is known, s (at most
        ``span``).
    reference : ndarray, optional
        The lines of a reference spectrum on this estimator's grid (`reference` of one
        built with the same parameters).
    """

    #: Log-frequency grid step (0.2 %) and the running median's width, octaves.
    STEP, MEDIAN_OCTAVES = 0.002, 1.0 / 3.0
    #: The reference's lines `SpeedEstimate.line_ratio` is taken over: its peaks this far
    #: or more above the floor (log units), the strongest `RATIO_LINES`, no fewer than
    #: `LEAST_LINES`.
    RATIO_HEIGHT, RATIO_LINES, LEAST_LINES = 1.0, 24, 3

    def __init__(self, fs: float, nominal_rpm: float, search: tuple[float, float] = (0.6, 1.15),
                 hop: float = 0.1, span: float = 2.0, segment: float = 0.5,
                 f_lo: float | None = None, floor: float = 0.2, least: float = 1.0,
                 reference: np.ndarray | None = None):
        _check(fs, hop, span)
        if not (math.isfinite(nominal_rpm) and nominal_rpm > 0):
            raise ValueError(f"nominal_rpm must be a positive number, got {nominal_rpm!r}")
        lo, hi = (float(s) for s in search)
        if not 0 < lo < 1 < hi:
            raise ValueError(f"search must be (lo, hi) with 0 < lo < 1 < hi, got {search!r}")
        if not 0 < segment <= span:
            raise ValueError(f"segment must be in (0, span], got {segment!r}")
        if not segment <= least <= span:
            raise ValueError(f"least must be in [segment, span], got {least!r}")
        f_lo = min(100.0, fs / 40.0) if f_lo is None else f_lo
        if not 0.4 * fs > 4.0 * f_lo > 0:
            raise ValueError(f"lines from {f_lo:g} Hz to 0.4 of the sampling rate {fs:g} Hz "
                             "span less than two octaves")
        self.fs, self.nominal_rpm, self.search, self.hop = fs, nominal_rpm, (lo, hi), hop
        self.floor = floor
        self.n, self.nseg = round(span * fs), round(segment * fs)
        n_hop = round(hop * fs)
        # periodograms of segments ending at each hop end, as many as the span holds
        self._per_span = max(1, (self.n - self.nseg) // n_hop + 1)
        self._least = min(self._per_span, max(1, (round(least * fs) - self.nseg) // n_hop + 1))
        self._n_hop = n_hop
        self._window = signal.get_window("hann", self.nseg)
        freqs = fft.rfftfreq(self.nseg, 1.0 / fs)
        self._u = np.arange(math.log(f_lo), math.log(0.4 * fs), self.STEP)
        edges = np.searchsorted(freqs, np.exp(np.append(self._u - 0.5 * self.STEP,
                                                        self._u[-1] + 0.5 * self.STEP)))
        # cells wider than a bin take their largest bin; narrower ones, the interpolation
        self._starts, self._end = edges[:-1], edges[-1]
        self._wide = np.flatnonzero(np.diff(edges) > 1)
        self._log_f = np.log(np.maximum(freqs, freqs[1] * 1e-3))
        self._median = int(round(self.MEDIAN_OCTAVES * math.log(2) / self.STEP)) | 1
        self._lags = np.arange(math.floor(math.log(lo) / self.STEP),
                               math.ceil(math.log(hi) / self.STEP) + 1)
        self._nfft = fft.next_fast_len(2 * self._u.size)
        #: cells of the log-frequency grid: the length of a reference
        self.cells = self._u.size
        #: how well the last estimate's lines matched the reference's, 0 to 1 (1: the same)
        self.match = math.nan
        self.reference = None
        if reference is not None:
            self.set_reference(reference)
        self.reset()

    def set_reference(self, lines: np.ndarray) -> None:
        """Take ``lines`` (another estimator's `reference`, same parameters) as the nominal."""
        lines = np.asarray(lines, dtype=np.float64)
        if lines.shape != self._u.shape or not np.all(np.isfinite(lines)):
            raise ValueError(f"a reference must be {self._u.size} finite values on this grid, "
                             f"got shape {lines.shape}")
        self.reference = lines
        self._ref_fft = np.conj(fft.rfft(lines, self._nfft))
        self._ref_energy = np.concatenate([[0.0], np.cumsum(lines * lines)])
        inner = lines[1:-1]
        peaks = 1 + np.flatnonzero((inner >= self.RATIO_HEIGHT) & (inner >= lines[:-2])
                                   & (inner > lines[2:]))
        self._peaks = peaks[np.argsort(lines[peaks])[::-1][: self.RATIO_LINES]]

    def reset(self) -> None:
        """Forget the signal (a gap, a new recording); the reference stays: it is the rig's."""
        self._hops = _Hops(self.fs, self.hop)
        self._recent = _Recent(self.nseg)
        self._segments: deque[np.ndarray] = deque(maxlen=self._per_span)

    def push(self, x, t0: float | None = None, new_segment: bool = False) -> SpeedEstimate:
        """Add samples; return the speed of every hop the block completes (as `MeshSpeed`).

        Each hop end closes a segment (the last ``segment`` seconds), whose periodogram is
        kept; the span's Welch spectrum is the mean of the last periodograms it holds, so
        each hop costs one segment's transform.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 1:
            raise ValueError(f"samples must be 1-D, got shape {x.shape}")
        before, ends = self._hops.push(x.size, t0)
        rpm, covered = np.empty(ends.size), np.zeros(ends.size)
        ratio = np.full(ends.size, np.nan)
        start = before
        for i, end in enumerate(ends):
            self._recent.push(x[start - before: end + 1 - before])
            start = end + 1
            if self._recent.full:
                # a Hann periodogram, its scale left out (the lines are levels over their
                # running median): scipy.signal.periodogram costs a Python sum over the
                # window per call, several times this transform
                seg = self._recent.samples
                psd = np.abs(fft.rfft((seg - seg.mean()) * self._window)) ** 2
                self._segments.append(psd)
            have = len(self._segments)
            enough = have == self._per_span or (self.reference is not None
                                                and have >= self._least)
            if enough:
                rpm[i], ratio[i] = self._estimate(np.mean(self._segments, axis=0))
            else:
                rpm[i] = np.inf
            covered[i] = self.nseg + (have - 1) * self._n_hop  # samples the segments span
        self._recent.push(x[start - before:])
        t = self._hops.time(ends) - 0.5 * covered / self.fs
        full = rpm != np.inf
        return SpeedEstimate(t[full], rpm[full], line_ratio=ratio[full])

    def _lines(self, psd: np.ndarray) -> np.ndarray:
        """The lines of a power spectrum on the log-frequency grid (what is compared), log
        units."""
        level = 0.5 * np.log(psd + 1e-30 * (psd.max() + 1e-300))
        cells = np.interp(self._u, self._log_f, level)
        if self._wide.size:
            cells[self._wide] = np.maximum.reduceat(level[: self._end],
                                                    self._starts)[self._wide]
        hump = ndimage.median_filter(cells, self._median, mode="nearest")
        return np.maximum(cells - hump - self.floor, 0.0)

    def _estimate(self, psd: np.ndarray) -> tuple[float, float]:
        """The speed, rpm, and the `SpeedEstimate.line_ratio` of a span's spectrum."""
        if not np.all(np.isfinite(psd)) or not psd.any():
            return math.nan, math.nan  # a lost sample in the span, or silence
        lines = self._lines(psd)
        if self.reference is None:
            self.set_reference(lines)
        n, k = lines.size, self._lags
        # Σ_u ref[u] · lines[u + k], over the cells both cover
        corr = fft.irfft(fft.rfft(lines, self._nfft) * self._ref_fft, self._nfft)[k % self._nfft]
        energy = np.concatenate([[0.0], np.cumsum(lines * lines)])
        a, b = np.maximum(0, -k), np.minimum(n, n - k)
        norm = np.sqrt((self._ref_energy[b] - self._ref_energy[a])
                       * (energy[b + k] - energy[a + k]))
        score = np.divide(corr, norm, out=np.zeros_like(corr), where=norm > 0)
        best = int(np.argmax(score))
        self.match = float(score[best])
        if score[best] <= 0:
            return math.nan, math.nan  # no line to follow: a stopped rig, a lost sensor
        shift = float(k[best])
        if 0 < best < score.size - 1:
            lo, mid, hi = score[best - 1], score[best], score[best + 1]
            denom = lo - 2 * mid + hi
            if denom < 0:
                shift += 0.5 * (lo - hi) / denom
        return self.nominal_rpm * math.exp(shift * self.STEP), self._ratio(lines, int(k[best]))

    def _ratio(self, lines: np.ndarray, lag: int) -> float:
        """The median ratio, over the reference's strongest lines moved by ``lag`` cells
        (the speed), of how far each stands above the floor in ``lines`` (the largest of
        its cell's and its two neighbours') to how far it stood in the reference. A load change
        lifts or lowers the lines of a gear's mesh, not the floor between them; a band that
        grows as a whole lifts both."""
        at = self._peaks + lag
        at = at[(at >= 1) & (at < lines.size - 1)]
        if at.size < self.LEAST_LINES:
            return math.nan
        now = np.maximum(np.maximum(lines[at - 1], lines[at]), lines[at + 1])
        return math.exp(float(np.median(now - self.reference[at - lag])))


def lines_hold(x: np.ndarray, fs: float, span: float = 2.0, least: float = 0.5) -> bool:
    """Whether ``x`` (at least two spans, at a steady speed) has lines a `SpectrumSpeed`
    can follow: the lines of its second span match those of its first, at the same speed,
    by ``least`` or better (pure noise matches by 0.1–0.25; a machine's lines by 0.8–1)."""
    n = round(span * fs)
    if x.size < 2 * n:
        return False
    est = SpectrumSpeed(fs, 1.0, span=span)
    est.push(x[:n])
    ratio = est.push(x[n: 2 * n]).rpm
    return bool(ratio.size and abs(ratio[-1] - 1.0) < 0.01 and est.match >= least)
