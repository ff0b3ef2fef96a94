"""A gear mesh found in a vibration signal, for a rig whose gear data nobody gave.

A spur gear pair shows in the spectrum of its housing's vibration as a line at the mesh
frequency ``teeth × shaft rate`` with harmonics, and sidebands spaced by the shaft rate on
either side (the modulation of the mesh by each revolution). A vibration specialist finds the
gear by eye that way; `find_mesh` does it on a stretch of healthy signal:

1. the amplitude spectrum (Hann window, the whole stretch) over its running median (a band of
   `FLOOR_HZ`): how far each bin stands above the broadband floor;
2. candidate meshes: the `CANDIDATES` most prominent lines from ``teeth[0] × shaft_hz[0]``
   to 0.45 × the sampling rate, but a peak beside one `OVERSHADOWED` times as prominent
   (within half the slowest shaft rate: the speed's wander splits a tall line in a long
   stretch);
3. for each line and each tooth count, the shaft rate it implies, and how far the sidebands
   at ±1, 2, 3 × that rate stand above the floor (their geometric mean): the best tooth
   count of each line, where it scores `COUNT_OVER_NEIGHBOURS` times a tooth more or fewer
   (where the speed's wander smears the lines, their sidebands cannot tell those apart),
   and where a tooth more or fewer would move the first sidebands by two bins or more;
4. a mesh must stand above its sidebands (`MESH_OVER_SIDEBANDS`, and `MESH_OVER_NEAREST`
   above each of the two nearest): the harmonics of a shaft also form lines spaced by the
   shaft rate, but as a comb of like lines, none of which stands out from its neighbours;
   its sidebands must stand above the floor (`MIN_SIDEBANDS`, and so must one of the two
   nearest), the nearest not far below the line (`SIDEBANDS_OF_LINE`: a shaft's once-per-
   revolution modulation makes those two above all), none `OVERSHADOWED` times above it (it
   would be that one's sideband), and be lines of their own,
   above the spectrum halfway between them (`MIN_CONTRAST`), not the skirt of a broad line;
   of the whole fractions of the best shaft rate that explain them about as well
   (`SUBHARMONIC`), the slowest: the sidebands of every shaft harmonic are also spaced by a
   multiple of its rate;
5. a mesh found at its second (third, fourth) harmonic is taken at its fundamental where
   that is a line of its own (`FUNDAMENTAL`), at a whole fraction of the tooth count; where
   the count has no such fraction it is wrong, and the line is no mesh found;
6. of a line's family (itself and its sidebands out to ±3), the one whose second and third
   harmonics stand out most (`HARMONICS_OVER` times further than the line's): a resonance of
   the housing near a sideband can lift it above the mesh line, at a sensor position that
   hears the gear through it, but the mesh's harmonics are the mesh's;
7. of the lines that pass, the one whose sidebands stand out most (level times contrast).

Tooth counts below ``teeth[0]`` are not searched: such a "mesh" is a low harmonic of a
shaft. The shaft rate is exact to the line's frequency resolution over the tooth count
(0.25 Hz / 32 for 4 s at 32 teeth), enough for `monitor.dsp.order.OrderTracker`, which tracks
the speed from the mesh line itself from there on.

Examples
--------
>>> import numpy as np
>>> fs, shaft = 10_000.0, 24.8
>>> t = np.arange(int(4 * fs)) / fs
>>> x = (1 + 0.3 * np.cos(2 * np.pi * shaft * t)) * np.sin(2 * np.pi * 30 * shaft * t)
>>> x += 0.2 * np.random.default_rng(0).standard_normal(t.size)
>>> m = find_mesh(x, fs)
>>> m.teeth, round(m.shaft_hz, 2)
(30, 24.8)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import ndimage, signal

#: Width of the running median the spectrum's floor is taken over, Hz.
FLOOR_HZ = 40.0
#: Prominent lines tried as the mesh.
CANDIDATES = 24
#: A line tried as a mesh stands at least this far above the floor.
MIN_LINE = 8.0
#: Its sidebands (geometric mean of the six nearest) stand at least this far above the floor.
MIN_SIDEBANDS = 3.0
#: A mesh's fundamental stands at least this share as far above the floor as the harmonic
#: found first.
FUNDAMENTAL = 0.4
#: Of the whole fractions of the best shaft rate whose sidebands score at least this share
#: of its score, the slowest.
SUBHARMONIC = 0.5
#: Each stands this far above the spectrum halfway to its neighbours (geometric mean).
MIN_CONTRAST = 1.5
#: And the mesh stands at least this far above them,
MESH_OVER_SIDEBANDS = 2.0
#: and this far above each of the two nearest.
MESH_OVER_NEAREST = 1.5
#: Sidebands fainter than this share of the line (−40 dB) cannot be told from the skirt of a
#: line that stands far above the floor, nor its tooth count from its neighbours'.
SIDEBANDS_OF_LINE = 0.01
#: The best tooth count of a line scores this many times a tooth more or fewer: where the
#: speed's wander smears the lines, their sidebands cannot tell them apart.
COUNT_OVER_NEIGHBOURS = 1.5
#: A line is part of one that stands this many times further above the floor within half the
#: slowest shaft rate (a line the speed's wander split), or a sideband of one at a sideband's
#: place: no mesh of its own.
OVERSHADOWED = 4.0
#: A sideband is the mesh instead where its harmonics stand out this many times further
#: than the line's (`_family_centre`).
HARMONICS_OVER = 2.0
#: Sidebands measured, orders of the shaft rate either side of a line.
_ORDERS = np.array([-3.0, -2.0, -1.0, 1.0, 2.0, 3.0])
#: The shortest stretch searched, s: a line must be resolved from sidebands of a slow shaft.
MIN_SECONDS = 1.0


class Mesh(NamedTuple):
    """A gear mesh found in a signal.

    Attributes
    ----------
    teeth : int
        Teeth of the gear on the shaft whose rate spaces the sidebands.
    shaft_hz : float
        That shaft's rate, Hz.
    mesh_hz : float
        The mesh frequency, Hz.
    line, sidebands : float
        How far the mesh line and its sidebands stand above the spectrum's floor (ratios).
    contrast : float
        How far the sidebands stand above the spectrum halfway between them (a ratio).
    """

    teeth: int
    shaft_hz: float
    mesh_hz: float
    line: float
    sidebands: float
    contrast: float


def find_mesh(x, fs: float, teeth: tuple[int, int] = (15, 200),
              shaft_hz: tuple[float, float] = (5.0, 100.0)) -> Mesh | None:
    """The most evident gear mesh in ``x`` (module docstring), or None where none stands out.

    Parameters
    ----------
    x : array_like, 1-D
        A stretch of vibration at a steady speed, at least `MIN_SECONDS` long; non-finite
        samples are taken as zero.
    fs : float
        Sampling rate, Hz.
    teeth : (int, int)
        Tooth counts searched, smallest and largest.
    shaft_hz : (float, float)
        Shaft rates searched, Hz.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"samples must be 1-D, got shape {x.shape}")
    if not (math.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive number, got {fs!r}")
    if x.size < MIN_SECONDS * fs:
        return None
    x = np.where(np.isfinite(x), x, 0.0)
    amplitude = np.abs(np.fft.rfft((x - x.mean()) * signal.windows.hann(x.size)))
    df = fs / x.size
    floor = ndimage.median_filter(amplitude, size=max(3, int(FLOOR_HZ / df)) | 1,
                                  mode="nearest")
    if not floor.max() > 0:
        return None
    prominence = amplitude / np.maximum(floor, floor.max() * 1e-12)
    lo, hi = int(teeth[0] * shaft_hz[0] / df), int(0.45 * fs / df)
    lines, _ = signal.find_peaks(prominence[lo:hi], height=MIN_LINE)
    lines = lines[np.argsort(prominence[lo + lines])[::-1][:CANDIDATES]] + lo

    def near(f: np.ndarray) -> np.ndarray:
        """The largest prominence within a bin of each frequency (0 beyond the spectrum)."""
        i = np.rint(f / df).astype(np.int64)
        ok = (i >= 1) & (i < prominence.size - 1)
        out = np.zeros(f.shape)
        j = i[ok]
        out[ok] = np.maximum.reduce([prominence[j - 1], prominence[j], prominence[j + 1]])
        return out

    def at(f: np.ndarray) -> np.ndarray:
        """The prominence at each frequency (its nearest bin; 0 beyond the spectrum)."""
        i = np.rint(f / df).astype(np.int64)
        ok = (i >= 0) & (i < prominence.size)
        return np.where(ok, prominence[np.clip(i, 0, prominence.size - 1)], 0.0)

    best: Mesh | None = None
    z = np.arange(teeth[0], teeth[1] + 1)
    split = int(0.5 * shaft_hz[0] / df)  # bins: a mesh's nearest lines lie a shaft rate away
    for i in lines:
        if prominence[max(i - split, 0): i + split + 1].max() > OVERSHADOWED * prominence[i]:
            continue
        f_mesh = _refined(amplitude, int(i)) * df
        rate = f_mesh / z
        ok = (rate >= shaft_hz[0]) & (rate <= shaft_hz[1])
        if not ok.any():
            continue
        rate = rate[ok, None]
        side, level, contrast = _sidebands(f_mesh, rate, near, at)  # per tooth count
        # the nearest sidebands above all: those further out may be another shaft's lines
        good = ((level >= MIN_SIDEBANDS) & (contrast >= MIN_CONTRAST)
                & (side[:, 2:4].max(axis=1) >= MIN_SIDEBANDS))
        if not good.any():
            continue
        score = np.where(good, level * contrast, 0.0)
        j = int(np.argmax(score))
        # sidebands at every shaft harmonic also space those of a faster "shaft" (a multiple
        # of the rate): of its whole fractions that explain them about as well, the slowest
        counts = list(z[ok])
        for m in (4, 3, 2):
            if m * counts[j] in counts:
                jm = counts.index(m * counts[j])
                if score[jm] >= SUBHARMONIC * score[j]:
                    j = jm
                    break
        teeth_j = int(counts[j])
        # a tooth more or fewer moves the k-th sidebands by k·f_mesh / z²: by less than two
        # bins out to the furthest that stands above the floor, or fitting about as well
        # (passing or not), the count is not known
        fit = level * contrast
        furthest = np.abs(_ORDERS)[side[j] >= MIN_SIDEBANDS].max(initial=1.0)
        if (furthest * f_mesh / (teeth_j * (teeth_j + 1)) < 2 * df or COUNT_OVER_NEIGHBOURS
                * max((fit[k] for k in (j - 1, j + 1) if 0 <= k < fit.size), default=0.0)
                > score[j]):
            continue
        line = float(prominence[i])
        if line < MESH_OVER_SIDEBANDS * level[j] or line < MESH_OVER_NEAREST * side[j, 2:4].max():
            continue
        if side[j].max() > OVERSHADOWED * line:
            continue  # a sideband of a taller line
        if side[j, 2:4].max() < SIDEBANDS_OF_LINE * line:
            continue  # too faint beside the line to be told from its own skirt
        # a mesh whose second (third …) harmonic is its strongest line: the fundamental
        # is a line that stands above its own sidebands and not far below the harmonic (not
        # one of the shaft's many harmonics), at a whole fraction of the teeth; where the
        # teeth do not divide, they are wrong, and so is the shaft rate
        harmonic = None
        for h in (4, 3, 2):
            sub = float(near(np.array([f_mesh / h]))[0])
            around = float(_geometric_mean(near(f_mesh / h + rate[j] * _ORDERS)))
            if sub >= max(MIN_LINE, MESH_OVER_SIDEBANDS * around, FUNDAMENTAL * line):
                harmonic = h
                break
        if harmonic is not None:
            if teeth_j % harmonic or teeth_j // harmonic < teeth[0]:
                continue
            f_mesh, teeth_j, line = f_mesh / harmonic, teeth_j // harmonic, sub
        found = _family_centre(Mesh(teeth_j, float(rate[j, 0]), float(f_mesh), line,
                                    float(level[j]), float(contrast[j])), near, at,
                               teeth[0])
        if best is None or (found.sidebands * found.contrast
                            > best.sidebands * best.contrast):
            best = found
    return best


def _sidebands(f_mesh: float, rate, near, at):
    """The sidebands at ±1, 2, 3 × ``rate`` (Hz; an array of rates along its first axis) of
    a line at ``f_mesh``: their prominences, geometric mean and contrast. A sideband is a
    line of its own: it stands above the spectrum halfway to its neighbours (the skirt of a
    broad mesh line falls steadily instead). ``near``, ``at``: `find_mesh`'s look-ups of the
    spectrum's prominence."""
    side = near(f_mesh + rate * _ORDERS)
    halfway = np.maximum(at(f_mesh + rate * (_ORDERS - 0.5)),
                         at(f_mesh + rate * (_ORDERS + 0.5)))
    return side, _geometric_mean(side), _geometric_mean(side / np.maximum(halfway, 1e-3))


def _family_centre(mesh: Mesh, near, at, least: int) -> Mesh:
    """The line of ``mesh``'s family (itself and its sidebands out to ±3, of ``least`` teeth
    or more) whose second and third harmonics stand out most (their geometric mean): a
    resonance of the housing near a sideband can lift it above the mesh line, but the
    mesh's harmonics are the mesh's, not the sideband's. ``mesh`` itself unless another's
    harmonics stand out `HARMONICS_OVER` times further. ``near``, ``at``: `find_mesh`'s
    look-ups of the spectrum's prominence."""
    r, offsets = mesh.shaft_hz, np.arange(-3, 4)
    members = mesh.mesh_hz + r * offsets
    # both harmonics: a sideband's double or triple may meet a sideband of the mesh's
    # harmonic that the shaft's second order lifts, seldom both
    support = np.sqrt(near(2 * members) * near(3 * members))
    # a family member that is no line of its own, or has too few teeth, is no mesh
    support[(near(members) < MIN_LINE) | (mesh.teeth + offsets < least)] = 0.0
    m = int(np.argmax(support))
    if m == 3 or support[m] < max(MIN_LINE, HARMONICS_OVER * support[3]):
        return mesh
    teeth = mesh.teeth + int(offsets[m])
    f = float(members[m])
    _, level, contrast = _sidebands(f, r, near, at)
    return Mesh(teeth, r, f, float(near(np.array([f]))[0]), float(level), float(contrast))


def _geometric_mean(ratios: np.ndarray) -> np.ndarray:
    """Geometric mean along the last axis of ratios (each taken as at least 1e-3)."""
    return np.exp(np.log(np.maximum(ratios, 1e-3)).mean(axis=-1))


def _refined(amplitude: np.ndarray, i: int) -> float:
    """A peak's position between bins, from the parabola through the log amplitudes of its
    bin and its neighbours (bins)."""
    if not 0 < i < amplitude.size - 1:
        return float(i)
    a, b, c = np.log(np.maximum(amplitude[i - 1: i + 2], 1e-300))
    d = a - 2 * b + c
    return float(i + (0.5 * (a - c) / d if d < 0 else 0.0))
