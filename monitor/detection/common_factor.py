"""The factor common to a window's features, and what it allows each feature: how a channel is
judged where the load is estimated, not measured (a load change lifts or lowers every band
at once; a defect moves some and not others)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LoadResponse:
    """How a channel's features follow a load change whose common factor is ``exp(c)``.

    Attributes
    ----------
    powers : ndarray, shape (n_features,)
        Each feature follows the load as ``exp(powers * c)``: 1 for an amplitude (a band, a
        mesh harmonic), 2 for a variance, 4 for a fourth moment over a fixed variance (NA4*),
        0 for a ratio of amplitudes (FM0, FM4, the energy ratio).
    carriers : ndarray of bool, shape (n_features,)
        The features whose median log ratio is ``c``: those a local defect moves least.
    """

    powers: np.ndarray
    carriers: np.ndarray


def allowed(v: np.ndarray, reference: np.ndarray, common: float,
            response: LoadResponse | None = None, moving: float = 0.0) -> np.ndarray:
    """``v`` with the share of its log ratios to ``reference`` that a load change of common
    factor ``exp(common)`` can explain taken out: each is moved toward the reference by up
    to ``max(power, 1) * |common|`` from ``power * common``, and by no more than puts it
    there (``response`` None: every power 1, the bands of a channel). ``moving``: a log step
    the factor may take beyond ``common`` (a load still moving); every factor between the
    two is allowed.

    A load change does not scale every band alike (a shaft's unbalance line does not follow
    the torque, a resonance rung by the mesh follows it more than the median): over a change
    of ``c`` in log, a healthy band moves by anything from 0 to about ``2c``, so that much of
    its ratio is allowed it; a ratio of two mesh harmonics, which grow with the load as
    powers of their own, moves by up to ``±c``. At a steady load the allowance is nil and the
    features are judged as they are; a defect moves some features further than any load
    change would."""
    k = 1.0 if response is None else response.powers[:, None]
    m = np.maximum(k, 1.0)
    # the allowed log ratios over c from common to common + moving: each c's range holds 0
    # (m >= k >= 0), so their union spans the two ends'
    ends = common, common + moving
    lo = np.minimum(*(k * c - m * abs(c) for c in ends))
    hi = np.maximum(*(k * c + m * abs(c) for c in ends))
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.log(v / reference)
        out = reference * np.exp(d - np.clip(d, lo, hi))
    return np.where(np.isfinite(out) & (v > 0), out, v)


def common_factor(v: np.ndarray, reference: np.ndarray,
                  response: LoadResponse | None = None) -> float:
    """Log of the common factor of a window's features over their reference: the median of
    the carriers' log ratios (every feature's where ``response`` is None; 0 when none is
    measured). A load change lifts or lowers the mesh and everything it excites together; a
    tooth defect moves some bands and not others, which the median of all of them does not
    follow."""
    if response is not None:
        v, reference = v[response.carriers], reference[response.carriers]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.log(v / reference)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else 0.0
