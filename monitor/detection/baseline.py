"""The healthy baseline of every band feature of a channel: learned on the rig, or loaded.

A `BaselineLearner` collects the feature windows of the first ``seconds`` of stream time of a
healthy channel and reduces them to robust statistics per band and feature: the median and the
spread (1.4826 × median absolute deviation, the standard deviation for Gaussian data). The
result, a `Baseline`, is stored as JSON (schema ``"gearwatch.baseline/1"``) and written
atomically — temporary file, fsync, rename, fsync of the folder — so that a restart, even after
a SIGKILL, finds either the old file or the new one, never half of one.

A baseline only applies to the configuration it was learned with (sampling rate, levels,
band-signal mode, window length): `Baseline.require` refuses any other with a `ConfigError`.

Examples
--------
>>> import numpy as np
>>> from monitor.dsp.features import FeatureBatch
>>> from monitor.dsp.bands import band_table
>>> learner = BaselineLearner("vs", fs=1000.0, levels=1, mode="reconstructed",
...                           window=0.2, seconds=1.0)
>>> ones = np.ones((11, 2))
>>> learner.push(FeatureBatch(np.arange(11) * 0.1, ones, 2 * ones, ones, band_table(1000.0, 1)))
True
>>> learner.result().median["p2p"].tolist()
[2.0, 2.0]
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from monitor import atomic
from monitor.dsp.bands import band_names, band_table
from monitor.errors import ConfigError
from monitor.events import FEATURES
from monitor.schema import Field, check, load_json

SCHEMA = "gearwatch.baseline/1"

#: MAD → standard deviation for normally distributed data.
_MAD_TO_STD = 1.482602218505602

_STAT = {"median": Field(float, minimum=0, doc="median over the learning windows"),
         "spread": Field(float, minimum=0, doc="1.4826 × median absolute deviation")}
_BAND = {"band": Field(str, doc="band name, d1 … aL"),
         "f_lo": Field(float, minimum=0, doc="lower band limit, Hz"),
         "f_hi": Field(float, minimum=0, doc="upper band limit, Hz"),
         **{f: Field(dict, spec=_STAT) for f in FEATURES}}
_FILE = {
    "schema": Field(str, choices=(SCHEMA,), doc="baseline file schema"),
    "channel": Field(str, doc="channel name"),
    "fs": Field(float, minimum=0, exclusive=True, doc="sampling rate, Hz"),
    "levels": Field(int, minimum=1, maximum=30, doc="decomposition levels"),
    "mode": Field(str, choices=("reconstructed", "coefficients"), doc="band-signal mode"),
    "window": Field(float, minimum=0, exclusive=True, doc="feature window, s"),
    "seconds": Field(float, minimum=0, doc="stream time learned over, s"),
    "n_windows": Field(int, minimum=1, doc="feature windows learned from"),
    "t_start": Field(float, doc="stream time of the first window's end, s"),
    "t_end": Field(float, doc="stream time of the last window's end, s"),
    "bands": Field(list, spec=_BAND, doc="one entry per band, d1 … dL, aL"),
}


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Baseline:
    """Robust healthy levels of one channel's band features.

    Attributes
    ----------
    channel : str
    fs : float
        Sampling rate, Hz.
    levels : int
    mode : {"reconstructed", "coefficients"}
        Band-signal mode of the pipeline the features came from.
    window : float
        Feature window, s.
    seconds : float
        Stream time spanned by the learning windows, s.
    n_windows : int
    t_start, t_end : float
        Stream time of the first and last learning window's end, s.
    median, spread : dict of str to ndarray, shape (n_bands,)
        Per feature (`monitor.events.FEATURES`), in band order, in the band signal's units.
    """

    channel: str
    fs: float
    levels: int
    mode: str
    window: float
    seconds: float
    n_windows: int
    t_start: float
    t_end: float
    median: dict[str, np.ndarray] = field(repr=False)
    spread: dict[str, np.ndarray] = field(repr=False)

    @property
    def bands(self):
        """The `monitor.dsp.bands.Band` s of this configuration, in order."""
        return band_table(self.fs, self.levels)

    def require(self, channel: str, fs: float, levels: int, mode: str, window: float,
                file: str | None = None) -> None:
        """Raise `ConfigError` unless this baseline was learned with this configuration."""
        wanted = {"channel": channel, "fs": float(fs), "levels": int(levels), "mode": mode,
                  "window": float(window)}
        for key, value in wanted.items():
            mine = getattr(self, key)
            same = np.isclose(mine, value, rtol=1e-9) if isinstance(value, float) else mine == value
            if not same:
                raise ConfigError(f"baseline was learned with {key} = {mine!r}, but the channel "
                                  f"is configured with {value!r}; learn it again", file, key)

    def to_dict(self) -> dict:
        bands = []
        for i, band in enumerate(self.bands):
            entry = {"band": band.name, "f_lo": band.f_lo, "f_hi": band.f_hi}
            for f in FEATURES:
                entry[f] = {"median": float(self.median[f][i]), "spread": float(self.spread[f][i])}
            bands.append(entry)
        return {"schema": SCHEMA, "channel": self.channel, "fs": self.fs, "levels": self.levels,
                "mode": self.mode, "window": self.window, "seconds": self.seconds,
                "n_windows": self.n_windows, "t_start": self.t_start, "t_end": self.t_end,
                "bands": bands}

    @classmethod
    def from_dict(cls, d: dict, file: str | None = None) -> Baseline:
        """Validate and build; errors name ``file`` and the key."""
        if isinstance(d, dict) and "schema" in d and d["schema"] != SCHEMA:
            raise ConfigError(f"baseline schema {d['schema']!r} is not supported; "
                              f"expected {SCHEMA!r}", file, "schema")
        d = check(d, _FILE, file)
        names = band_names(d["levels"])
        got = tuple(b["band"] if isinstance(b, dict) else repr(b) for b in d["bands"])
        if got != names or not all(isinstance(b, dict) for b in d["bands"]):
            raise ConfigError(f"expected bands {', '.join(names)} for {d['levels']} levels, "
                              f"got {', '.join(map(str, got))}", file, "bands")
        stats = {s: {f: np.array([b[f][s] for b in d["bands"]]) for f in FEATURES}
                 for s in ("median", "spread")}
        return cls(d["channel"], d["fs"], d["levels"], d["mode"], d["window"], d["seconds"],
                   d["n_windows"], d["t_start"], d["t_end"], **stats)

    def save(self, path: str | Path) -> None:
        """Write atomically: a crash at any point leaves the previous file or this one."""
        atomic.write_text(path, json.dumps(self.to_dict(), indent=1, allow_nan=False))


def load_baseline(path: str | Path) -> Baseline:
    """Read a baseline file; a missing, unreadable or invalid file is a `ConfigError`."""
    return Baseline.from_dict(load_json(path), str(path))


class BaselineLearner:
    """Learns a `Baseline` from the feature windows of ``seconds`` of healthy stream time.

    Parameters
    ----------
    channel : str
    fs : float
        Sampling rate, Hz.
    levels : int
    mode : {"reconstructed", "coefficients"}
    window : float
        Feature window of the pipeline, s.
    seconds : float
        Stream time to learn over, s: learning ends with the first window whose end lies
        ``seconds`` or more after the first window's end.

    Feed it only windows of a healthy channel (the caller holds back sensor faults). Memory is
    one row per window: 3 × n_bands floats per hop.
    """

    def __init__(self, channel: str, fs: float, levels: int, mode: str, window: float,
                 seconds: float):
        if not seconds > 0:
            raise ConfigError(f"baseline learning time must be > 0 s, got {seconds!r}")
        self.channel, self.fs, self.levels = channel, float(fs), int(levels)
        self.mode, self.window, self.seconds = mode, float(window), float(seconds)
        self.names = band_names(self.levels)
        self._rows: list[np.ndarray] = []  # (3, k, n_bands) per push
        self._t: list[np.ndarray] = []
        self.done = False

    def push(self, batch) -> bool:
        """Add a `monitor.dsp.features.FeatureBatch`; return True once learning is complete.

        Windows after the one that completes learning are ignored.
        """
        if self.done or len(batch.t) == 0:
            return self.done
        got = tuple(b.name for b in batch.bands)
        if got != self.names:
            raise ConfigError(f"feature bands {', '.join(got)} do not match the baseline's "
                              f"{', '.join(self.names)}", key=f"channels.{self.channel}")
        t = np.asarray(batch.t, dtype=np.float64)
        t_first = self._t[0][0] if self._t else t[0]
        over = np.flatnonzero(t - t_first >= self.seconds)
        k = over[0] + 1 if over.size else t.size
        self._t.append(t[:k])
        self._rows.append(np.stack([np.asarray(getattr(batch, f))[:k] for f in FEATURES]))
        self.done = bool(over.size)
        return self.done

    @property
    def progress(self) -> float:
        """Fraction of the learning time covered, 0 … 1."""
        if not self._t:
            return 0.0
        return min(1.0, (self._t[-1][-1] - self._t[0][0]) / self.seconds)

    def result(self) -> Baseline:
        """The learned baseline (call once `done`; earlier gives the windows seen so far)."""
        if not self._t:
            raise ConfigError(f"no feature windows of channel {self.channel!r} to learn a "
                              "baseline from")
        x = np.concatenate(self._rows, axis=1)  # (3, n_windows, n_bands)
        t = np.concatenate(self._t)
        # A window holding a non-finite sample gives NaN features; it is left out.
        ok = np.isfinite(x).any(axis=1)
        if not ok.all():
            f, b = np.argwhere(~ok)[0]
            raise ConfigError(f"no finite {FEATURES[f]} window in band {self.names[b]} of "
                              f"channel {self.channel!r} to learn a baseline from")
        med = np.nanmedian(x, axis=1)
        spread = _MAD_TO_STD * np.nanmedian(np.abs(x - med[:, None, :]), axis=1)
        return Baseline(self.channel, self.fs, self.levels, self.mode, self.window,
                        float(t[-1] - t[0]), int(t.size), float(t[0]), float(t[-1]),
                        median=dict(zip(FEATURES, med, strict=True)),
                        spread=dict(zip(FEATURES, spread, strict=True)))
