"""What a thresholds profile says of one acquisition channel (`ChannelProfile`).

Per channel a profile holds the octave bands, the model's healthy feature levels, the ratio
of each feature to healthy under each simulated defect, the sensitive-band ranking, the alert
and danger thresholds, and one `Signature` per defect that `ChannelProfile.classify` tells
defect types apart by. An `OperatingGrid` holds the same tables at other speeds and loads,
which the arrays and the classifier interpolate (bilinear over speed and load, linear over a
grid of one of them, clamped at its edges).

Arrays returned by a `ChannelProfile` are ``(n_bands, n_features)`` in band order
(``d1 … dL, aL``) and the profile's feature order (``peak, p2p, rms``). The profile around
the channels, and its file, are `monitor.detection.profile`'s.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from monitor.dsp.bands import Band, band_names, band_table

THRESHOLD_KEYS = ("alert_ratio", "danger_ratio", "alert", "danger")
#: the model's error in one log ratio: its VS ratios lie a mean |ln| of 0.2 from the paper's
#: measurements, which for normal errors is a standard deviation of 0.25
SIGNATURE_ERROR = 0.25
#: the nearest signature must be this many times likelier than the next to be named
CLEAR_ODDS = 3.0
UNKNOWN = "unknown"


@dataclass(frozen=True)
class Threshold:
    """Alert and danger limits of one band feature.

    Attributes
    ----------
    band, feature : str
    alert_ratio, danger_ratio : float
        Limits as multiples of the baseline the monitor learns on the running rig.
    alert, danger : float
        Limits in the band signal's units from the model's healthy level.
    """

    band: str
    feature: str
    alert_ratio: float
    danger_ratio: float
    alert: float
    danger: float


@dataclass(frozen=True)
class Sensitivity:
    """One entry of the sensitive-band ranking; larger `score` reacts more to defects."""

    band: str
    feature: str
    score: float


@dataclass(frozen=True)
class Signature:
    """The model's response to one defect case.

    Attributes
    ----------
    case : str
        Defect case name (``"tip_1mm"``).
    type : str
        Defect type (``"tip_removal"``, ``"crack"``, ``"pitting"``).
    size : float
        Size of its largest defect in `unit`.
    unit : str
        ``"m"`` for a tip removal or crack depth, ``""`` for a fraction (severity).
    vector : tuple of float
        Natural log of the ratio to healthy over the channel's ``signature_keys``.
    """

    case: str
    type: str
    size: float
    unit: str
    vector: tuple[float, ...]


class Diagnosis(NamedTuple):
    """The nearest defect signature to an observed set of ratios (size in its `Signature`'s
    unit; distance in log-ratio space).

    ``confidence`` is the nearest signature's probability among all of them, each scored by
    a normal likelihood of its distance with the profile's `ChannelProfile.signature_error`
    per log ratio. When the nearest is not `CLEAR_ODDS` times likelier than the next, the
    case is `UNKNOWN` (and its size 0); the type is then that of every signature about as
    near, if they share one (``tip_removal``, of unknown size), else `UNKNOWN` too.
    """

    case: str
    type: str
    size: float
    distance: float
    confidence: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        return self._asdict()


@dataclass(frozen=True)
class RatioEnvelope:
    """The range of a channel's ratios over the rig's plausible parameters.

    Attributes
    ----------
    samples : int
        Rigs drawn from the ranges (the nominal one besides).
    low, high : dict
        ``{case: {band: {feature: ratio}}}``: the smallest and largest ratio met.
    """

    samples: int
    low: dict[str, dict[str, dict[str, float]]]
    high: dict[str, dict[str, dict[str, float]]]

    def to_dict(self) -> dict[str, Any]:
        return {"samples": self.samples, "low": self.low, "high": self.high}


@dataclass(frozen=True)
class OperatingPoint:
    """The model's response at one operating point of a grid.

    Attributes
    ----------
    speed_rpm : float
        Speed of the driving gear, rpm.
    load_torque : float
        Load torque on the driven shaft, N·m.
    healthy : dict
        ``{band: {feature: level}}`` of the healthy gear there.
    ratios : dict
        ``{case: {band: {feature: defective / healthy}}}`` there.
    thresholds : tuple of Threshold
        The band features monitored there, with their limits.
    """

    speed_rpm: float
    load_torque: float
    healthy: dict[str, dict[str, float]]
    ratios: dict[str, dict[str, dict[str, float]]]
    thresholds: tuple[Threshold, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"speed_rpm": self.speed_rpm, "load_torque_Nm": self.load_torque,
                "healthy": self.healthy, "ratios": self.ratios,
                "thresholds": [vars(t) for t in self.thresholds]}


def _bracket(axis: tuple[float, ...], x: float) -> list[tuple[int, float]]:
    """Indices of the axis values around ``x`` with their linear weights, clamped at the
    ends; an empty or one-value axis is one weight of 1."""
    if len(axis) <= 1 or x <= axis[0]:
        return [(0, 1.0)]
    if x >= axis[-1]:
        return [(len(axis) - 1, 1.0)]
    i = bisect.bisect_right(axis, x) - 1
    t = (x - axis[i]) / (axis[i + 1] - axis[i])
    return [(i, 1.0 - t), (i + 1, t)]


@dataclass(frozen=True)
class OperatingGrid:
    """A channel's operating points on a rectangular grid of speed and load.

    Attributes
    ----------
    speed_rpm : tuple of float
        Speeds of the driving gear, rpm, increasing; () when only the load varies.
    load_torque : tuple of float
        Load torques, N·m, increasing; () when only the speed varies.
    points : tuple of OperatingPoint
        One per (speed, load), speed-major: every load at the first speed, then the next.
    nominal : tuple of float
        The profile's nominal (speed rpm, load N·m) (`Profile.operation`), where a
        coordinate that is not given is taken.
    """

    speed_rpm: tuple[float, ...]
    load_torque: tuple[float, ...]
    points: tuple[OperatingPoint, ...]
    nominal: tuple[float, float]

    def weights(self, speed_rpm: float | None = None,
                load: float | None = None) -> list[tuple[float, OperatingPoint]]:
        """The points around (``speed_rpm``, ``load`` N·m) with their bilinear weights,
        clamped at the grid's edges (points of zero weight left out)."""
        speed = self.nominal[0] if speed_rpm is None else float(speed_rpm)
        torque = self.nominal[1] if load is None else float(load)
        if not (math.isfinite(speed) and math.isfinite(torque)):
            raise ValueError(f"operating point must be finite, got {speed_rpm!r} rpm, "
                             f"{load!r} N·m")
        width = max(len(self.load_torque), 1)
        return [(wi * wj, self.points[i * width + j])
                for i, wi in _bracket(self.speed_rpm, speed)
                for j, wj in _bracket(self.load_torque, torque) if wi * wj > 0]

    def to_dict(self) -> dict[str, Any]:
        return {"speed_rpm": list(self.speed_rpm), "load_torque_Nm": list(self.load_torque),
                "points": [pt.to_dict() for pt in self.points]}


@dataclass(frozen=True)
class ChannelProfile:
    """Everything the profile says of one acquisition channel.

    The array and classifier methods take an optional operating point (``speed_rpm`` of the
    driving gear, ``load`` torque on the driven shaft in N·m): with a `grid` they interpolate
    its points there (a coordinate not given is the nominal one); with neither coordinate, or
    without a grid, they give the nominal tables.

    Attributes
    ----------
    name, kind : str
        Channel name (``"vs"``) and kind (``"vs"`` or ``"ae"``).
    fs : float
        Sampling rate, Hz.
    levels : int
        Decomposition levels.
    units : str
        Units of the signal and of every absolute level (``"m/s^2"``, ``"V"``).
    features : tuple of str
    healthy : dict
        ``{band: {feature: level}}`` of the healthy gear, in `units`.
    ratios : dict
        ``{case: {band: {feature: defective / healthy}}}``.
    thresholds : tuple of Threshold
        The monitored band features; the others raise no alarm.
    ranking : tuple of Sensitivity
        Every band feature, most sensitive first.
    signature_keys : tuple of str
        ``"<band>.<feature>"`` order of every signature vector.
    signatures : tuple of Signature
    grid : OperatingGrid or None
        The same tables at other operating points.
    predicted : bool
        Whether the model predicts this channel's ratios; when not, its thresholds arm
        band features from the learned baseline alone (alert at the noise margin, danger at
        a generic multiple) and it has no signatures.
    envelope : RatioEnvelope or None
        The ratios' range over the rig's uncertainty, at the nominal point.
    detectable : dict
        ``{case: ("band.feature", …)}``: where the case's (lower-envelope) ratio reaches the
        alert ratio; a case absent or empty is not detectable on this channel.
    signature_error : float
        The model's standard error in a log ratio, for the classifier's confidence.
    """

    name: str
    kind: str
    fs: float
    levels: int
    units: str
    features: tuple[str, ...]
    healthy: dict[str, dict[str, float]]
    ratios: dict[str, dict[str, dict[str, float]]]
    thresholds: tuple[Threshold, ...]
    ranking: tuple[Sensitivity, ...]
    signature_keys: tuple[str, ...]
    signatures: tuple[Signature, ...]
    grid: OperatingGrid | None = None
    predicted: bool = True
    envelope: RatioEnvelope | None = None
    detectable: dict[str, tuple[str, ...]] = field(default_factory=dict)
    signature_error: float = SIGNATURE_ERROR

    @property
    def bands(self) -> tuple[Band, ...]:
        return band_table(self.fs, self.levels)

    def _grid(self, value) -> np.ndarray:
        names = band_names(self.levels)
        return np.array([[value(b, f) for f in self.features] for b in names], dtype=float)

    def _keys(self) -> list[str]:
        """``"band.feature"`` of every array element, in row-major order."""
        return [f"{b}.{f}" for b in band_names(self.levels) for f in self.features]

    def _mix(self, array_of, speed_rpm: float | None, load: float | None) -> np.ndarray:
        """``array_of(tables)`` of the nominal tables, or interpolated over the grid."""
        if self.grid is None or (speed_rpm is None and load is None):
            return array_of(self)
        return sum(w * array_of(pt) for w, pt in self.grid.weights(speed_rpm, load))

    def healthy_array(self, speed_rpm: float | None = None,
                      load: float | None = None) -> np.ndarray:
        """Healthy levels, ``(n_bands, n_features)``, in `units`."""
        return self._mix(lambda t: self._grid(lambda b, f: t.healthy[b][f]), speed_rpm, load)

    def ratio_array(self, case: str, speed_rpm: float | None = None,
                    load: float | None = None) -> np.ndarray:
        """Ratios to healthy of ``case``, ``(n_bands, n_features)``."""
        if case not in self.ratios:
            raise KeyError(f"no defect case {case!r}; the profile has {', '.join(self.ratios)}")
        return self._mix(lambda t: self._grid(lambda b, f: t.ratios[case][b][f]), speed_rpm,
                         load)

    def threshold_array(self, which: str, speed_rpm: float | None = None,
                        load: float | None = None) -> np.ndarray:
        """One of `THRESHOLD_KEYS` as ``(n_bands, n_features)``; NaN where not monitored
        (at an operating point: where a grid point it is interpolated from does not monitor
        it)."""
        if which not in THRESHOLD_KEYS:
            raise KeyError(f"threshold kind must be one of {THRESHOLD_KEYS}, got {which!r}")

        def array(t) -> np.ndarray:
            by_key = {(th.band, th.feature): getattr(th, which) for th in t.thresholds}
            return self._grid(lambda b, f: by_key.get((b, f), math.nan))

        return self._mix(array, speed_rpm, load)

    def _vector(self, ratios: Mapping[str, float] | np.ndarray, keys) -> np.ndarray:
        return np.log(np.maximum(self._pick(ratios, keys), 1e-12))

    def _pick(self, ratios: Mapping[str, float] | np.ndarray, keys) -> np.ndarray:
        """The values of band features ``keys`` from a mapping or an ``(n_bands, n_features)``
        array."""
        if isinstance(ratios, Mapping):
            missing = [k for k in keys if k not in ratios]
            if missing:
                raise KeyError(f"ratios lack {', '.join(missing)}")
            r = np.array([ratios[k] for k in keys], dtype=float)
        else:
            grid = np.asarray(ratios, dtype=float)
            shape = (self.levels + 1, len(self.features))
            if grid.shape != shape:
                raise ValueError(f"ratios must have shape {shape}, got {grid.shape}")
            at = {k: i for i, k in enumerate(self._keys())}
            r = grid.ravel()[[at[k] for k in keys]]
        return r

    def signature_vector(self, ratios: Mapping[str, float] | np.ndarray) -> np.ndarray:
        """Log-ratios over `signature_keys` from ``{"band.feature": ratio}`` or an array.

        Non-positive ratios are floored at 1e-12 so a dead band still gives a finite distance.
        """
        return self._vector(ratios, self.signature_keys)

    def classify(self, ratios: Mapping[str, float] | np.ndarray, speed_rpm: float | None = None,
                 load: float | None = None,
                 scatter: np.ndarray | None = None) -> Diagnosis | None:
        """Nearest defect signature (in log-ratio space) to the observed ratios.

        Each log ratio is weighed by the inverse of its variance: the model's error
        (`signature_error`) and, where given, the scatter of one window of the feature, so a
        feature that strays widely by itself decides little.

        At an operating point of the grid the signatures are those of that point: each
        case's log-ratios (`ratio_array` there) over the band features monitored there.

        Parameters
        ----------
        ratios : mapping or ndarray
            Current feature values divided by the learned baseline, either
            ``{"band.feature": ratio}`` covering the signature's band features or
            ``(n_bands, n_features)``.
        speed_rpm, load : float, optional
            Operating point: speed of the driving gear, rpm; load torque, N·m.
        scatter : ndarray, optional
            Log spread of one window of each feature, ``(n_bands, n_features)`` (NaN: none).

        Returns
        -------
        Diagnosis or None
            None when the profile holds no signatures (or, at an operating point, monitors
            nothing there); the case is `UNKNOWN` when the nearest signature is not clearly
            nearer than the next (see `Diagnosis`).
        """
        if not self.signatures:
            return None
        if self.grid is None or (speed_rpm is None and load is None):
            keys, vectors = self.signature_keys, [np.asarray(s.vector) for s in self.signatures]
        else:
            seen = ~np.isnan(self.threshold_array("alert_ratio", speed_rpm, load)).ravel()
            keys = [k for k, m in zip(self._keys(), seen, strict=True) if m]
            if not keys:
                return None
            vectors = [self._vector(self.ratio_array(s.case, speed_rpm, load), keys)
                       for s in self.signatures]
        v = self._vector(ratios, keys)
        var = np.full(v.shape, self.signature_error**2)
        if scatter is not None:
            var += np.nan_to_num(self._pick(scatter, keys)) ** 2
        d2 = np.array([float(np.sum((v - sv) ** 2 / var)) for sv in vectors])
        best = int(np.argmin(d2))
        rel = -(d2 - d2[best]) / 2.0  # log likelihood of each relative to the likeliest's
        confidence = float(1.0 / np.exp(rel).sum())
        s = self.signatures[best]
        dist = float(np.linalg.norm(v - vectors[best]))
        near = [self.signatures[i] for i in np.flatnonzero(rel > -math.log(CLEAR_ODDS))]
        if len(near) == 1:
            return Diagnosis(s.case, s.type, s.size, dist, confidence)
        kind = s.type if all(n.type == s.type for n in near) else UNKNOWN
        return Diagnosis(UNKNOWN, kind, 0.0, dist, confidence)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "kind": self.kind, "fs": self.fs, "levels": self.levels, "units": self.units,
            "bands": [{"band": b.name, "f_lo": b.f_lo, "f_hi": b.f_hi} for b in self.bands],
            "features": list(self.features),
            "healthy": self.healthy,
            "ratios": self.ratios,
            "thresholds": [vars(t) for t in self.thresholds],
            "ranking": [vars(s) for s in self.ranking],
            "signature_keys": list(self.signature_keys),
            "signatures": [{**vars(s), "vector": list(s.vector)} for s in self.signatures],
            "predicted": self.predicted,
            "detectable": {c: list(k) for c, k in self.detectable.items()},
            "signature_error": self.signature_error,
        }
        if self.grid is not None:
            d["grid"] = self.grid.to_dict()
        if self.envelope is not None:
            d["envelope"] = self.envelope.to_dict()
        return d
