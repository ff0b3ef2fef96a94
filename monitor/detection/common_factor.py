"""The factor common to a window's band features, and what it allows each band: how a
channel is judged where the load is estimated from its own mesh line, not measured (a load
change lifts or lowers every band at once; a defect moves some and not others)."""

from __future__ import annotations

import numpy as np


def allowed(v: np.ndarray, reference: np.ndarray, common: float) -> np.ndarray:
    """``v`` with the share of its log ratios to ``reference`` that a load change of common
    factor ``exp(common)`` can explain taken out: each is moved toward the reference by up
    to ``|common|``, and by no more than puts it there.

    A load change does not scale every band alike (a shaft's unbalance line does not follow
    the torque, a resonance rung by the mesh follows it more than the median): over a change
    of ``c`` in log, a healthy band moves by anything from 0 to about ``2c``, so that much of
    its ratio is allowed it. At a steady load the allowance is nil and the features are
    judged as they are; a defect moves some bands further than any load change would."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.log(v / reference) - common
        shrunk = np.sign(d) * np.maximum(np.abs(d) - abs(common), 0.0)
        out = reference * np.exp(shrunk)
    return np.where(np.isfinite(out) & (v > 0), out, v)


def common_factor(v: np.ndarray, reference: np.ndarray) -> float:
    """Log of the common factor of a window's features over their reference: the median of
    their log ratios (0 when none is measured). A load change lifts or lowers the mesh and
    everything it excites together; a tooth defect moves some bands and not others, which
    the median of all of them does not follow."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.log(v / reference)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else 0.0
