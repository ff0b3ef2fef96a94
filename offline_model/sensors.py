"""The rig's sensors as transfer functions applied to the model's high-rate response.

`Accelerometer` is the AS-065 (100 mV/g, 1–15 000 Hz at ±3 dB): an AC-coupling first-order
high-pass and a second-order Butterworth roll-off, calibrated so the output reads m/s² in its
pass band. `AESensor` is the R15a resonant AE sensor: below its resonance (~75 kHz) a
piezoelectric disc on a seismic backing is an accelerometer, at resonance its velocity
sensitivity peaks (R15a datasheet: 69 dB ref 1 V/(m/s)), above it falls off; its output is
volts. `TorqueFlange` measures the output shaft's torque, N·m, through its bandwidth. All are
discretised at the integrator's rate by the bilinear transform, pre-warped at the
characteristic frequency, and run as stateful `SosStream` filters so a stream of chunks equals
one long run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class Accelerometer:
    """A calibrated accelerometer; output in m/s².

    Parameters
    ----------
    f_lo, f_hi : float
        −3 dB corners, Hz.
    noise_rms : float
        White noise added at the output rate, m/s² RMS.
    """

    f_lo: float = 1.0
    f_hi: float = 15_000.0
    noise_rms: float = 0.0

    def sos(self, fs: float) -> np.ndarray:
        """Second-order sections of the sensor at sampling rate ``fs`` (Hz)."""
        hp = signal.butter(1, self.f_lo, "highpass", fs=fs, output="sos")
        lp = signal.butter(2, self.f_hi, "lowpass", fs=fs, output="sos")
        return np.vstack([hp, lp])

    def response(self, f) -> np.ndarray:
        """Analog frequency response at ``f`` (Hz), output per m/s²."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        wl, wh = 2 * math.pi * self.f_lo, 2 * math.pi * self.f_hi
        return s / (s + wl) * wh**2 / (s**2 + math.sqrt(2) * wh * s + wh**2)


@dataclass(frozen=True)
class AESensor:
    """A resonant AE sensor driven by surface acceleration; output in V.

    H(s) = S_v (ω_r/Q) / (s² + (ω_r/Q) s + ω_r²) · s/(s + ω_hp), so that at ω_r the output
    per unit surface velocity is the peak sensitivity S_v.

    Parameters
    ----------
    resonance : float
        Resonance frequency, Hz.
    q : float
        Quality factor of the resonance.
    peak_sensitivity : float
        Velocity sensitivity at resonance, V/(m/s).
    f_hp : float
        AC-coupling corner of the preamplifier input, Hz.
    noise_rms : float
        White noise added at the output rate, V RMS.
    """

    resonance: float = 75_000.0
    q: float = 4.0
    peak_sensitivity: float = 10 ** (69 / 20)
    f_hp: float = 10.0
    noise_rms: float = 0.0

    def _analog(self, wr: float):
        b = [self.peak_sensitivity * wr / self.q]
        a = [1.0, wr / self.q, wr**2]
        return b, a

    def sos(self, fs: float) -> np.ndarray:
        """Second-order sections at sampling rate ``fs`` (Hz); fs must exceed 2× resonance."""
        if not fs > 2.0 * self.resonance:
            raise ValueError(f"sampling rate {fs:g} Hz cannot carry a {self.resonance:g} Hz "
                             "resonance")
        wr = 2 * math.pi * self.resonance
        warped = 2 * fs * math.tan(wr / (2 * fs))  # keep the resonance where it belongs
        b, a = self._analog(warped)
        b = np.asarray(b) * (warped / wr)  # and the peak velocity sensitivity with it
        bz, az = signal.bilinear(b, a, fs)
        hp = signal.butter(1, self.f_hp, "highpass", fs=fs, output="sos")
        return np.vstack([signal.tf2sos(bz, az), hp])

    def response(self, f) -> np.ndarray:
        """Analog frequency response at ``f`` (Hz), V per m/s²."""
        s = 2j * math.pi * np.asarray(f, dtype=float)
        wr = 2 * math.pi * self.resonance
        b, a = self._analog(wr)
        whp = 2 * math.pi * self.f_hp
        return b[0] / (s**2 + a[1] * s + a[2]) * s / (s + whp)


@dataclass(frozen=True)
class TorqueFlange:
    """A strain-gauge torque flange in the output shaft; output in N·m.

    Its signal conditioning is a second-order Butterworth low-pass at the rated bandwidth
    (the torsional vibration at the mesh frequency is partly seen, as on a real flange).

    Parameters
    ----------
    f_hi : float
        −3 dB bandwidth, Hz.
    noise_rms : float
        White noise added at the output rate, N·m RMS.
    """

    f_hi: float = 1000.0
    noise_rms: float = 0.0

    def sos(self, fs: float) -> np.ndarray:
        """Second-order sections of the flange at sampling rate ``fs`` (Hz)."""
        return signal.butter(2, self.f_hi, "lowpass", fs=fs, output="sos")


class SosStream:
    """A cascade of second-order sections whose state carries across calls.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
    """

    def __init__(self, sos: np.ndarray):
        self.sos = np.asarray(sos, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Start from rest."""
        self._zi = np.zeros((self.sos.shape[0], 2))

    def push(self, x: np.ndarray) -> np.ndarray:
        """Filter the next chunk ``x``."""
        y, self._zi = signal.sosfilt(self.sos, x, zi=self._zi)
        return y
