"""Safe learning: whether a new operating bin's baseline agrees with the bins learned before.

Learning on its own (``learn = "auto"``) takes what the rig does in a bin it has not met yet as
healthy, so a gear already damaged when the rig first reaches a speed or a load would become
that bin's baseline and never be reported. A new bin's baseline is therefore compared with
the nearest bin learned before it at the same speed or the next speed bin (a load step, or a
speed that moved by one bin):

- its medians are predicted from that bin's, scaled by the model's healthy levels at the two
  operating points where a profile gives them (`monitor.detection.channel_profile.ChannelProfile.
  healthy_array`);
- the common factor of every feature's ratio to its prediction is taken out: a load or speed
  change the model does not foresee lifts or lowers the mesh-driven features together, while
  a tooth defect changes their shape (some bands up, others down or unchanged);
- a feature disagrees when what is left of its ratio lies beyond ``tolerance ** √distance``
  (distance in bins: neighbours differ little, bins far apart more) or beyond three standard
  errors of the two medians, whichever is wider.

A bin learned across visits (the rig left it and came back before its learning time was up)
is compared with itself as well: the windows of its last visit with those before
(`between_visits`).

A bin with no learned bin that near in speed has nothing to compare with and is accepted: the
monitor must start somewhere, and an operator starts it on a gear known to be healthy. Bins
further apart in speed are not compared, since a speed change moves the mesh harmonics from
one octave band to another (at 0.8 × speed, a 750 Hz mesh line of a 10 kHz channel leaves
d3 for d4): how the features change then is the gear's own, not a defect's.

Examples
--------
>>> import numpy as np
>>> from monitor.detection.baseline import Baseline
>>> def bl(median, key):
...     return Baseline("vs", 1e3, 1, "reconstructed", 0.2, 0.1, 10.0, 100, 0.2, 10.0,
...                     np.array(median, float), np.full((2, 3), 0.05), np.zeros((2, 3)),
...                     np.zeros((2, 3)), key=key, label=str(key))
>>> healthy = bl([[1, 2, 0.5], [1, 2, 0.5]], (0, 0))
>>> disagreement(bl([[1.2, 2.4, 0.6], [1.2, 2.4, 0.6]], (0, 2)), [healthy]) is None
True
>>> print(disagreement(bl([[2.5, 5, 1.2], [0.5, 1, 0.25]], (0, 2)), [healthy]))
d1 peak ×2.28, d1 p2p ×2.28, d1 rms ×2.19 … of the prediction from bin (0, 0)
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from monitor.events import FEATURES

from .baseline import Baseline

#: A feature may stray this far (a ratio) from its prediction, beyond the common factor, in
#: a neighbouring bin.
TOLERANCE = 1.6
#: Features named in a refusal.
NAMED = 3


def _distance(a: tuple, b: tuple) -> float:
    return float(max(abs((x or 0) - (y or 0)) for x, y in zip(a, b, strict=True)))


def nearest(key: tuple, learned: Iterable[Baseline]) -> Baseline | None:
    """The learned baseline whose bin lies nearest to ``key`` (in bins, either axis) among
    those at most one speed bin away; None when there is none."""
    near = [b for b in learned if abs((b.key[0] or 0) - (key[0] or 0)) <= 1]
    return min(near, key=lambda b: _distance(key, b.key), default=None)


def disagreement(new: Baseline, learned: Iterable[Baseline], expected: np.ndarray | None = None,
                 tolerance: float = TOLERANCE, against: str | None = None) -> str | None:
    """Why ``new`` disagrees with the nearest of ``learned``, or None when it agrees.

    Parameters
    ----------
    new : Baseline
        The baseline a bin has just learned.
    learned : iterable of Baseline
        The channel's baselines accepted before.
    expected : ndarray, shape (n_bands, 3), optional
        The model's healthy ratio of the new bin's operating point to the nearest learned
        bin's, feature by feature; None: 1 (no model).
    tolerance : float
        Ratio a feature may stray beyond the common factor between neighbouring bins.
    against : str, optional
        What the ratios are of, in the text; default the prediction from the nearest bin.

    Returns
    -------
    str or None
        The features most off and by what ratio of their prediction, e.g.
        ``"d2 peak ×2.3, d3 rms ×0.41 of the prediction from bin 1487 rpm"``.
    """
    ref = nearest(new.key, learned)
    if ref is None:
        return None
    predicted = ref.median * (1.0 if expected is None else expected)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.log(new.median / predicted)
    ok = np.isfinite(d)
    if not ok.any():
        return None
    common = float(np.median(d[ok]))
    off = np.where(ok, d - common, 0.0)
    error = np.sqrt(np.square(new.spread) / max(new.n_independent, 1.0)
                    + np.square(ref.spread) / max(ref.n_independent, 1.0))
    allowed = np.maximum(math.log(tolerance) * math.sqrt(max(_distance(new.key, ref.key), 1.0)),
                         3.0 * 1.2533 * error)  # 1.2533: standard error of a median over a mean's
    beyond = ok & (np.abs(off) > allowed)
    if not beyond.any():
        return None
    order = np.argsort(-np.abs(np.where(beyond, off, 0.0)), axis=None)[:int(beyond.sum())]
    bands = new.bands
    named = [f"{bands[i].name} {FEATURES[j]} ×{math.exp(off[i, j]):.3g}"
             for i, j in (np.unravel_index(k, off.shape) for k in order[:NAMED])]
    more = " …" if beyond.sum() > NAMED else ""
    return f"{', '.join(named)}{more} of {against or f'the prediction from bin {ref.label}'}"


def between_visits(earlier: Baseline, last: Baseline, tolerance: float = TOLERANCE
                   ) -> str | None:
    """Why the windows of a bin's last visit disagree with those of its earlier visits, or
    None when they agree: a bin learned across visits (`BaselineLearner.visits`) takes what
    the gear does on each as healthy, and a tooth that breaks between two visits would
    otherwise become part of that bin's baseline. The same test as between neighbouring
    bins at distance one, the load's common factor taken out."""
    return disagreement(last, [earlier], tolerance=tolerance,
                        against=f"its windows up to {earlier.t_end:.1f} s")
