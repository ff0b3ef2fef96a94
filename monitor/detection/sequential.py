"""Sequential tests: a two-sided CUSUM per band feature, for small persistent shifts.

A window-by-window limit must sit far above a feature's scatter, or it would fire on the
scatter; a shift of a few spreads that lasts minutes never crosses it. Page's CUSUM adds the
evidence up instead: with ``z`` the standardised log deviation of each window from the
baseline (`monitor.detection.limits`),

    S⁺ ← max(0, S⁺ + z − k),    S⁻ ← max(0, S⁻ − z − k),

and a side signals once its sum passes ``h``. The side then holds (its sum capped at ``2 h``)
until the sum has come all the way back to 0: a shift that went away clears after about
``2 h / k`` windows, and a feature that hovers at the test's design point does not toggle
(it takes a random walk of ``2 h`` to clear, and one of ``h`` to rise again).

Only windows that share no sample feed the test (one every window length): overlapping
windows are correlated, and the run-length arithmetic wants independent samples.

Examples
--------
>>> import numpy as np
>>> c = Cusum(k=np.full(1, 0.5), h=np.full(1, 3.0))
>>> [bool(c.update(np.array([z]), np.array([z]))[0][0]) for z in (1.0, 2.0, 2.0, 0.0)]
[False, False, True, True]
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .limits import CLIP


class Cusum:
    """Two-sided CUSUM of an array of standardised features, with explicit state.

    Parameters
    ----------
    k, h : ndarray or (ndarray, ndarray)
        Reference and decision interval in spreads, one per feature; a pair gives the
        rising and falling side their own. NaN disables a feature.
    """

    def __init__(self, k, h):
        k_up, k_down = k if isinstance(k, tuple) else (k, k)
        h_up, h_down = h if isinstance(h, tuple) else (h, h)
        # each piece of state is one array, (2, *shape): the rising side, then the falling one
        self.k = np.array([k_up, k_down], dtype=float)
        self.h = np.array([h_up, h_down], dtype=float)
        self.reset()

    def reset(self) -> None:
        """Forget the evidence (a new baseline, a new operating bin)."""
        shape = self.k.shape
        self.sum = np.zeros(shape)
        self.signal = np.zeros(shape, bool)
        self.since = np.full(shape, np.nan)  # when a run left 0
        self._run = np.zeros(shape)  # Σ z of the current run
        self._count = np.zeros(shape)  # its samples

    def hold(self, up: np.ndarray, down: np.ndarray) -> None:
        """Start with the given sides signalling, their evidence at the decision interval."""
        for side, on in ((0, up), (1, down)):
            on = np.asarray(on, bool) & np.isfinite(self.h[side])
            self.signal[side][...] = on
            self.sum[side][...] = np.where(on, self.h[side], 0.0)

    def update(self, z_up: np.ndarray, z_down: np.ndarray, mask: np.ndarray | None = None,
               t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Add one sample per feature; return the (rising, falling) signals after it.

        Parameters
        ----------
        z_up, z_down : ndarray
            The sample standardised for each side (``(y − m) / scale``); NaN adds nothing.
        mask : ndarray of bool, optional
            Features that have a new sample (default all).
        t : float
            Stream time of the sample, s (remembered as the start of a run).
        """
        z = np.array([z_up, z_down], dtype=float)  # a copy: each call's types the same
        mask = np.ones(self.k.shape[1:], bool) if mask is None else np.array(mask, bool)
        _update(*(a.reshape(2, -1) for a in (z, self.k, self.h, self.sum, self.signal,
                                             self.since, self._run, self._count)),
                mask.reshape(-1), float(t))
        return self.signal[0].copy(), self.signal[1].copy()

    @property
    def arrays(self) -> tuple[np.ndarray, ...]:
        """``k``, ``h`` and the state, each ``(2, *shape)``, in `_update`'s order: for a kernel
        that steps the test itself (`monitor.detection.detector`)."""
        return self.k, self.h, self.sum, self.signal, self.since, self._run, self._count

    def run_mean(self, side: int) -> np.ndarray:
        """Mean standardised sample of each feature's current run (NaN where none): how far,
        on average, the feature has sat off its baseline while the evidence built up;
        ``side`` 0 for rises (positive), 1 for falls (negative)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self._run[side] / self._count[side]
        return np.where(self._count[side] > 0, mean if side == 0 else -mean, np.nan)

    def state_dict(self) -> dict:
        return {"sum": [s.tolist() for s in self.sum],
                "signal": [s.tolist() for s in self.signal]}

    def load_state(self, d: dict) -> None:
        """Resume from `state_dict` output (shapes must match, else nothing is taken)."""
        shape = self.k.shape[1:]
        try:
            sums = [np.array(v, dtype=float) for v in d["sum"]]
            sigs = [np.array(v, dtype=bool) for v in d["signal"]]
        except (KeyError, TypeError, ValueError):
            return
        if len(sums) != 2 or len(sigs) != 2 or any(a.shape != shape for a in sums + sigs) \
                or not all(np.all(np.isfinite(a)) and np.all(a >= 0) for a in sums):
            return
        self.sum = np.array(sums)
        self.signal = np.array(sigs)


@nb.njit(cache=True)  # a few µs: releasing the GIL would cost more
def _update(z, k, h, total, signal, since, run, count, mask, t):
    """`Cusum.update` in place on its state, each array (2, n): the rising side's row, then
    the falling side's (whose evidence is −z)."""
    for side in range(2):
        for i in range(z.shape[1]):
            x = z[side, i]
            if x > CLIP:  # a NaN stays NaN, as in numpy's clip
                x = CLIP
            elif x < -CLIP:
                x = -CLIP
            if side == 1:
                x = -x
            if not (np.isfinite(x) and np.isfinite(h[side, i]) and mask[i]):
                continue
            new = total[side, i] + (x - k[side, i])
            if new < 0.0:  # numpy's maximum and minimum: NaN propagates
                new = 0.0
            if new > 2.0 * h[side, i]:
                new = 2.0 * h[side, i]
            if total[side, i] == 0.0 and new > 0.0:  # a run starts
                since[side, i], run[side, i], count[side, i] = t, 0.0, 0.0
            if new > 0.0:
                run[side, i] += x
                count[side, i] += 1
            if new == 0.0:
                since[side, i] = np.nan
            if new > h[side, i]:
                signal[side, i] = True
            if new == 0.0:
                signal[side, i] = False
            total[side, i] = new

