"""Every window's band features of a replay and the limits each channel was judged by, kept
in bounded memory while `monitor.runtime.validation.replay` runs, for the replay report
(`monitor.runtime.report.write_report`) to draw."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from monitor.detection.thresholds import Thresholds
from monitor.dsp.features import FeatureBatch
from monitor.events import FEATURES, OperatingPoint

from .rig import RigMonitor


class FeatureLog:
    """Band features of the windows of a replay and the limits in force, per channel.

    Parameters
    ----------
    max_windows : int
        Windows kept per channel. Past it every other one is dropped and from then on one in
        two is kept (one in four past it again, …), so a long replay still fits.
    """

    def __init__(self, max_windows: int = 100_000):
        self.max_windows = max_windows
        self._t: dict[str, list[np.ndarray]] = {}
        self._values: dict[str, list[np.ndarray]] = {}  # (n, n_bands, 3) per batch
        self._kept: dict[str, int] = {}
        self._stride: dict[str, int] = {}
        self._seen: dict[str, int] = {}
        self.bands: dict[str, tuple[str, ...]] = {}
        #: channel -> [(stream time, limits in force from then, None: none)], in order
        self.limits: dict[str, list[tuple[float, Thresholds | None]]] = {}
        #: channel -> the units of its band features (its signal's)
        self.units: dict[str, str] = {}

    def add(self, channel: str, batch: FeatureBatch) -> None:
        """The windows one block completed."""
        n = len(batch.t)
        if not n:
            return
        self.bands[channel] = tuple(b.name for b in batch.bands)
        stride = self._stride.setdefault(channel, 1)
        seen = self._seen.get(channel, 0)
        keep = (seen + np.arange(n)) % stride == 0
        self._seen[channel] = seen + n
        values = np.stack([np.asarray(getattr(batch, f), dtype=np.float64) for f in FEATURES],
                          axis=-1)
        self._t.setdefault(channel, []).append(np.asarray(batch.t, dtype=np.float64)[keep])
        self._values.setdefault(channel, []).append(values[keep])
        self._kept[channel] = self._kept.get(channel, 0) + int(keep.sum())
        if self._kept[channel] > self.max_windows:
            t, v = self.series(channel)
            self._t[channel], self._values[channel] = [t[::2]], [v[::2]]
            self._kept[channel] = len(t[::2])
            self._stride[channel] = stride * 2

    def finish(self, rig: RigMonitor, points: Sequence[OperatingPoint]) -> None:
        """Note the limits each channel judged by, over the replay's operating ``points``: a
        steady point's bin has its limits once its baseline is learned (the model's at once),
        a moving one none."""
        for name, mon in rig.monitors.items():
            self.units[name] = mon.spec.units
            bins, steps, key = mon.operating.bins, [], None
            keys = {b.label: k for k, b in mon.baselines.baselines.items()}
            for p in points if not mon.operating.fixed else [OperatingPoint(-math.inf)]:
                # the bin the rig placed the point in; the model's levels hold in any
                key = (keys.get(p.bin) or bins.key(p.speed_rpm, p.load, key)) if p.steady \
                    else None
                th = None if key is None else mon.thresholds_for(bins.bin(key))
                baseline = mon.baselines.get(key) if key is not None else None
                if baseline is not None and p.t < baseline.t_end:
                    th = None  # armed once learned
                steps.append((p.t, th))
            self.limits[name] = [s for i, s in enumerate(steps)
                                 if i == 0 or s[1] is not steps[i - 1][1]]

    def series(self, channel: str) -> tuple[np.ndarray, np.ndarray]:
        """Window end times (s) and features ``(n, n_bands, 3)`` of ``channel``."""
        return (np.concatenate(self._t.get(channel, [np.empty(0)])),
                np.concatenate(self._values.get(channel, [np.empty((0, 0, 3))])))

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(self._t)

    def armed(self, channel: str) -> list[tuple[int, int]]:
        """``(band index, feature index)`` of every band feature some limit watched."""
        watched = np.zeros((len(self.bands.get(channel, ())), len(FEATURES)), dtype=bool)
        for _, th in self.limits.get(channel, []):
            if th is None:
                continue
            for limit in (th.alert, th.danger, th.alert_low, th.danger_low):
                watched[: len(limit)] |= np.isfinite(limit)
        return [tuple(int(x) for x in ij) for ij in np.argwhere(watched)]
