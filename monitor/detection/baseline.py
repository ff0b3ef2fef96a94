"""The healthy baseline of every band feature of a channel, per operating bin: learned on the
rig, stored, loaded.

A `BaselineLearner` collects the feature windows a healthy channel spends in one operating bin
(`monitor.detection.operating`) until they add up to ``seconds`` of stream time, and reduces
them to robust statistics per band and feature, in log space where a defect's ratio is a
shift (`monitor.detection.limits`):

- ``median``: the median feature value (the reference every ratio is taken to);
- ``spread``: 1.4826 × the median absolute deviation of ``ln(value)`` (the relative scatter;
  the standard deviation of the log for log-normal data);
- ``tail_up`` / ``tail_down``: the median distance of ``ln(value)`` beyond its upper / lower
  quartile over ln 2, the scale of an exponential tail, which measures how heavy each tail is
  (a median, so that the few windows of a defect that began as learning ended do not inflate
  it).

A `BaselineSet` holds one `Baseline` per learned bin of a channel and is stored as one JSON
file (schema ``"gearwatch.baseline/2"``), written atomically — temporary file, fsync, rename,
fsync of the folder — so that a restart, even after a SIGKILL, finds either the old file or
the new one. A file of the single-bin schema ``"gearwatch.baseline/1"`` still loads, as the
nominal bin, with tails assumed normal.

A baseline only applies to the configuration it was learned with (sampling rate, levels,
band-signal mode, window, and the bins' grid): `BaselineSet.require` refuses any other with a
`ConfigError`.

Examples
--------
>>> import numpy as np
>>> from monitor.dsp.features import FeatureBatch
>>> from monitor.dsp.bands import band_table
>>> learner = BaselineLearner("vs", fs=1000.0, levels=1, mode="reconstructed",
...                           window=0.2, hop=0.1, seconds=1.0)
>>> ones = np.ones((11, 2))
>>> learner.push(FeatureBatch(np.arange(11) * 0.1, ones, 2 * ones, ones, band_table(1000.0, 1)))
True
>>> learner.result().median[:, 1].tolist()       # p2p of d1 and a1
[2.0, 2.0]
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from monitor import atomic
from monitor.dsp.bands import band_names, band_table, indicator_bands
from monitor.errors import ConfigError
from monitor.events import FEATURES
from monitor.schema import Field, check, load_json

from .limits import NORMAL_TAIL
from .operating import Key

SCHEMA = "gearwatch.baseline/2"
SCHEMA_V1 = "gearwatch.baseline/1"

#: MAD → standard deviation for normally distributed data.
_MAD_TO_STD = 1.482602218505602

_NUM = {"type": float, "minimum": 0, "maximum": 1e12}
_LOG = {"type": float, "minimum": 0, "maximum": 50.0}  # natural-log units: e^50 is no scatter
_STAT = {"median": Field(**_NUM, doc="median over the learning windows"),
         "spread": Field(**_LOG, doc="1.4826 × MAD of ln(value)"),
         "tail_up": Field(**_LOG, doc="scale of the tail of ln(value) above its quartile"),
         "tail_down": Field(**_LOG, doc="scale of the tail of ln(value) below its quartile")}
_BAND = {"band": Field(str, doc="band name, d1 … aL"),
         "f_lo": Field(float, minimum=0, maximum=1e12, doc="lower band limit, Hz"),
         "f_hi": Field(float, minimum=0, maximum=1e12, doc="upper band limit, Hz"),
         **{f: Field(dict, spec=_STAT) for f in FEATURES}}
_BIN = {
    "speed_index": Field((int, type(None)), default=None, doc="speed bin from nominal"),
    "load_index": Field((int, type(None)), default=None, doc="load bin from nominal"),
    "label": Field(str, default="any", doc="bin label"),
    "seconds": Field(float, minimum=0, maximum=1e12, doc="stream time learned over, s"),
    "n_windows": Field(int, minimum=1, doc="feature windows learned from"),
    "t_start": Field(float, minimum=-1e15, maximum=1e15, doc="first window's end, s"),
    "t_end": Field(float, minimum=-1e15, maximum=1e15, doc="last window's end, s"),
    "bands": Field(list, spec=_BAND, doc="one entry per band, d1 … dL, aL"),
    "lines": Field((list, type(None)), default=None,
                   doc="the levels of the lines a load change moves, over its first windows"),
}
_GRID = {"nominal_rpm": Field((float, type(None)), default=None, minimum=0, maximum=1e6),
         "speed_bin": Field(float, minimum=0, maximum=1),
         "nominal_load": Field((float, type(None)), default=None, minimum=0, maximum=1e12),
         "load_bin": Field(float, minimum=0, maximum=10),
         "load_units": Field(str),
         "load_scale": Field(str, default="linear", choices=("linear", "log"))}
_FILE = {
    "schema": Field(str, choices=(SCHEMA,), doc="baseline file schema"),
    "channel": Field(str, doc="channel name"),
    "fs": Field(float, minimum=0, exclusive=True, maximum=1e12, doc="sampling rate, Hz"),
    "levels": Field(int, minimum=0, maximum=30,
                    doc="decomposition levels (0: order-domain indicators)"),
    "mode": Field(str, choices=("reconstructed", "coefficients", "order"),
                  doc="band-signal mode, or 'order' for the indicators of a TSA"),
    "window": Field(float, minimum=0, exclusive=True, maximum=1e6, doc="feature window, s"),
    "hop": Field(float, minimum=0, exclusive=True, maximum=1e6, doc="feature hop, s"),
    "grid": Field(dict, spec=_GRID, doc="the operating bins the baselines belong to"),
    "bins": Field(list, spec=_BIN, doc="one entry per learned operating bin"),
}
_FILE_V1 = {**{k: _FILE[k] for k in ("channel", "fs", "levels", "mode", "window")},
            "schema": Field(str, choices=(SCHEMA_V1,)),
            **{k: _BIN[k] for k in ("seconds", "n_windows", "t_start", "t_end")},
            "bands": Field(list, doc="one entry per band, d1 … dL, aL")}


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Baseline:
    """Robust healthy levels of one channel's band features in one operating bin.

    Attributes
    ----------
    channel : str
    fs : float
        Sampling rate, Hz.
    levels : int
    mode : {"reconstructed", "coefficients"}
    window, hop : float
        Feature window and hop, s.
    seconds : float
        Stream time the learning windows cover, s (their union).
    n_windows : int
    t_start, t_end : float
        Stream time of the first and last learning window's end, s.
    median, spread, tail_up, tail_down : ndarray, shape (n_bands, 3)
        Band order, `monitor.events.FEATURES` order (module docstring); the median in the
        band signal's units, the others in natural-log units.
    key : (int or None, int or None)
        The operating bin (`monitor.detection.operating.Key`).
    label : str
        The bin's label.
    names : tuple of str, optional
        The indicators in the bands' place, with mode ``"order"``
        (`monitor.dsp.indicators`).
    lines : ndarray, optional
        The lines a load change moves, the median over the bin's first windows: the
        amplitudes of the mesh harmonics the load level is read from (1st first, in the
        signal's units), or, one value, how far the spectrum's lines stood above its floor
        against the speed reference (`monitor.detection.operating.OperatingState.line_factor`,
        as a ratio); None where they were not read (`monitor.runtime.channel`).
    """

    channel: str
    fs: float
    levels: int
    mode: str
    window: float
    hop: float
    seconds: float
    n_windows: int
    t_start: float
    t_end: float
    median: np.ndarray = field(repr=False)
    spread: np.ndarray = field(repr=False)
    tail_up: np.ndarray = field(repr=False)
    tail_down: np.ndarray = field(repr=False)
    key: Key = (None, None)
    label: str = "any"
    names: tuple[str, ...] | None = None
    lines: np.ndarray | None = field(default=None, repr=False)

    @property
    def bands(self):
        """The `monitor.dsp.bands.Band` s of this configuration, in order."""
        return _bands(self.fs, self.levels, self.names)

    @property
    def n_independent(self) -> float:
        """Windows that share no sample: the stream time learned over, in windows."""
        return self.seconds / self.window

    def _bin_dict(self) -> dict:
        bands = []
        for i, band in enumerate(self.bands):
            entry = {"band": band.name, "f_lo": band.f_lo, "f_hi": band.f_hi}
            for j, f in enumerate(FEATURES):
                entry[f] = {k: float(getattr(self, k)[i, j])
                            for k in ("median", "spread", "tail_up", "tail_down")}
            bands.append(entry)
        out = {"speed_index": self.key[0], "load_index": self.key[1], "label": self.label,
               "seconds": self.seconds, "n_windows": self.n_windows,
               "t_start": self.t_start, "t_end": self.t_end, "bands": bands}
        if self.lines is not None:
            out["lines"] = self.lines.tolist()
        return out


def _bands(fs: float, levels: int, names: tuple[str, ...] | None):
    return band_table(fs, levels) if names is None else indicator_bands(names)


def require(learned: Baseline | BaselineSet, channel: str, fs: float, levels: int, mode: str,
            window: float, file: str | None = None,
            names: tuple[str, ...] | None = None) -> None:
    """Raise `ConfigError` unless ``learned`` was learned with this channel configuration
    (with ``names``, the indicators of an order channel)."""
    wanted = {"channel": channel, "fs": float(fs), "levels": int(levels), "mode": mode,
              "window": float(window), "names": None if names is None else tuple(names)}
    for key, value in wanted.items():
        mine = getattr(learned, key)
        same = np.isclose(mine, value, rtol=1e-9) if isinstance(value, float) else mine == value
        if not same:
            raise ConfigError(f"baseline was learned with {key} = {mine!r}, but the channel is "
                              f"configured with {value!r}; learn it again", file, key)


def _stats_of(bands: list, names: tuple[str, ...], file: str | None, key: str
              ) -> dict[str, np.ndarray]:
    got = _names_of(bands)
    if got != names:
        raise ConfigError(f"expected bands {', '.join(names)}, got "
                          f"{', '.join(map(str, got))}", file, key)
    return {k: np.array([[b[f][k] for f in FEATURES] for b in bands])
            for k in ("median", "spread", "tail_up", "tail_down")}


def _lines_of(lines: list | None, file: str | None, key: str) -> np.ndarray | None:
    if lines is None:
        return None
    ok = [isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a)
          and 0 <= a <= _NUM["maximum"] for a in lines]
    if not lines or not all(ok):
        raise ConfigError("expected a list of amplitudes >= 0", file,
                          f"{key}.lines" + (f"[{ok.index(False)}]" if lines else ""))
    return np.array(lines, dtype=np.float64)


def _names_of(bands: list) -> tuple[str, ...]:
    return tuple(b["band"] if isinstance(b, dict) else repr(b) for b in bands)


class BaselineSet:
    """The learned baselines of one channel, one per operating bin, stored in one file.

    Parameters
    ----------
    channel : str
    fs, levels, mode, window, hop
        The pipeline configuration the baselines belong to.
    grid : dict
        The operating bins' grid (`monitor.detection.operating.Bins.to_dict`).
    names : tuple of str, optional
        The indicators of an order channel (mode ``"order"``).
    """

    def __init__(self, channel: str, fs: float, levels: int, mode: str, window: float,
                 hop: float, grid: dict, names: tuple[str, ...] | None = None):
        self.channel, self.fs, self.levels, self.mode = channel, float(fs), int(levels), mode
        self.window, self.hop, self.grid = float(window), float(hop), dict(grid)
        self.names = None if names is None else tuple(names)
        self.baselines: dict[Key, Baseline] = {}

    def __len__(self) -> int:
        return len(self.baselines)

    def get(self, key: Key) -> Baseline | None:
        return self.baselines.get(key)

    def add(self, baseline: Baseline) -> None:
        """Keep ``baseline`` as its bin's (replacing an older one)."""
        self.baselines[baseline.key] = baseline

    def forget(self, key: Key | None = None) -> int:
        """Drop the baseline of bin ``key`` (every bin when None); return how many went."""
        if key is None:
            n = len(self.baselines)
            self.baselines.clear()
            return n
        return int(self.baselines.pop(key, None) is not None)

    def require(self, channel: str, fs: float, levels: int, mode: str, window: float,
                grid: dict, file: str | None = None,
                names: tuple[str, ...] | None = None) -> None:
        """Raise `ConfigError` unless these baselines were learned with this configuration."""
        require(self, channel, fs, levels, mode, window, file, names)
        if self.baselines and self.grid != grid:
            raise ConfigError(f"baselines were learned in operating bins {self.grid}, but the "
                              f"configuration gives {grid}; learn them again (delete the file)",
                              file, "grid")

    def to_dict(self) -> dict:
        return {"schema": SCHEMA, "channel": self.channel, "fs": self.fs, "levels": self.levels,
                "mode": self.mode, "window": self.window, "hop": self.hop, "grid": self.grid,
                "bins": [b._bin_dict() for b in self.baselines.values()]}

    @classmethod
    def from_dict(cls, d: dict, file: str | None = None, grid: dict | None = None,
                  hop: float | None = None) -> BaselineSet:
        """Validate and build; errors name ``file`` and the key.

        ``grid`` and ``hop`` are what a single-bin ``/1`` file, which has neither, is taken
        to belong to (its baseline becomes the nominal bin's).
        """
        if not isinstance(d, dict):
            raise ConfigError(f"expected a JSON object, got {type(d).__name__}", file)
        if d.get("schema") == SCHEMA_V1:
            return cls._from_v1(d, file, grid or {}, hop)
        if "schema" in d and d["schema"] != SCHEMA:
            raise ConfigError(f"baseline schema {d['schema']!r} is not supported; "
                              f"expected {SCHEMA!r}", file, "schema")
        d = check(d, _FILE, file)
        names = None
        if d["mode"] == "order":  # the indicators, as the first bin names them
            first = d["bins"][0]["bands"] if d["bins"] and isinstance(d["bins"][0], dict) \
                else []
            names = _names_of(first)
        elif d["levels"] < 1:
            raise ConfigError(f"expected at least 1 level, got {d['levels']}", file, "levels")
        out = cls(d["channel"], d["fs"], d["levels"], d["mode"], d["window"], d["hop"],
                  d["grid"], names)
        for i, b in enumerate(d["bins"]):
            k = f"bins[{i}]"
            if not isinstance(b, dict):
                raise ConfigError(f"expected a table, got {b!r}", file, k)
            stats = _stats_of(b["bands"], names or band_names(d["levels"]), file,
                              f"{k}.bands")
            key = (b["speed_index"], b["load_index"])
            if key in out.baselines:
                raise ConfigError(f"bin {b['label']!r} is learned twice", file, k)
            out.add(Baseline(d["channel"], d["fs"], d["levels"], d["mode"], d["window"],
                             d["hop"], b["seconds"], b["n_windows"], b["t_start"], b["t_end"],
                             **stats, key=key, label=b["label"], names=names,
                             lines=_lines_of(b["lines"], file, k)))
        return out

    @classmethod
    def _from_v1(cls, d: dict, file: str | None, grid: dict, hop: float | None) -> BaselineSet:
        d = check(d, _FILE_V1, file)
        stat = {"median": Field(**_NUM), "spread": Field(**_NUM)}  # a linear spread
        band_spec = {**{k: _BAND[k] for k in ("band", "f_lo", "f_hi")},
                     **{f: Field(dict, spec=stat) for f in FEATURES}}
        bands = [check(b, band_spec, file, f"bands[{i}]") if isinstance(b, dict) else b
                 for i, b in enumerate(d["bands"])]
        names = band_names(d["levels"])
        got = tuple(b["band"] if isinstance(b, dict) else repr(b) for b in bands)
        if got != names:
            raise ConfigError(f"expected bands {', '.join(names)} for {d['levels']} levels, "
                              f"got {', '.join(map(str, got))}", file, "bands")
        median = np.array([[b[f]["median"] for f in FEATURES] for b in bands])
        linear = np.array([[b[f]["spread"] for f in FEATURES] for b in bands])
        with np.errstate(divide="ignore", invalid="ignore"):
            spread = np.where(median > 0, linear / median, 0.0)
        hop = d["window"] if hop is None else hop
        key = (0 if grid.get("nominal_rpm") else None, 0 if grid.get("nominal_load") else None)
        out = cls(d["channel"], d["fs"], d["levels"], d["mode"], d["window"], hop, grid)
        out.add(Baseline(d["channel"], d["fs"], d["levels"], d["mode"], d["window"], hop,
                         d["seconds"], d["n_windows"], d["t_start"], d["t_end"], median, spread,
                         NORMAL_TAIL * spread, NORMAL_TAIL * spread, key=key))
        return out

    def save(self, path: str | Path) -> None:
        """Write atomically: a crash at any point leaves the previous file or this one."""
        atomic.write_text(path, json.dumps(self.to_dict(), indent=1, allow_nan=False))


def load_baselines(path: str | Path, grid: dict | None = None,
                   hop: float | None = None) -> BaselineSet:
    """Read a baseline file; a missing, unreadable or invalid file is a `ConfigError`.

    ``grid`` and ``hop`` place the baseline of a single-bin ``/1`` file.
    """
    return BaselineSet.from_dict(load_json(path), str(path), grid, hop)


class BaselineLearner:
    """Learns a `Baseline` from the feature windows of ``seconds`` of healthy stream time.

    Parameters
    ----------
    channel : str
    fs : float
        Sampling rate, Hz.
    levels : int
    mode : {"reconstructed", "coefficients"}
    window, hop : float
        Feature window and hop of the pipeline, s.
    seconds : float
        Stream time to learn over, s, at least one ``window``: learning ends with the window
        that brings the stream time the windows taken cover to ``seconds`` (to within half a
        hop): a contiguous stretch of ``seconds``, ``(seconds - window) / hop + 1`` windows.
        Windows need not be contiguous: a bin the rig passes through now and then learns
        across visits, each visit covering its windows' stretch.
    key, label
        The operating bin learned.
    names : tuple of str, optional
        The indicators of an order channel (mode ``"order"``), in the bands' place.
    normalise : bool
        Learn each window over the factor common to its features (the median of their log
        ratios to the features' medians), as a detector that judges them so sees them
        (`monitor.detection.detector.Detector.add_channel`): the scatter the limits are set
        from is then the scatter judged.

    Feed it only windows of a healthy channel (the caller holds back sensor faults). Memory is
    one row per window: 3 × n_bands floats per hop.
    """

    def __init__(self, channel: str, fs: float, levels: int, mode: str, window: float,
                 hop: float, seconds: float, key: Key = (None, None), label: str = "any",
                 normalise: bool = False, names: tuple[str, ...] | None = None):
        if not (math.isfinite(seconds) and seconds >= window):
            raise ConfigError(f"baseline learning time must be at least one window "
                              f"({window:g} s), got {seconds!r}", key="thresholds.baseline_seconds")
        self.channel, self.fs, self.levels = channel, float(fs), int(levels)
        self.mode, self.window, self.hop = mode, float(window), float(hop)
        self.seconds, self.key, self.label = float(seconds), key, label
        self.normalise = normalise
        self.indicators = None if names is None else tuple(names)
        self.names = self.indicators or band_names(self.levels)
        self._rows: list[np.ndarray] = []  # (k, n_bands, 3) per push
        self._t: list[np.ndarray] = []
        self._covered = 0.0  # stream time the windows taken cover, s
        self._last = -math.inf  # the last window's end, s

    @property
    def done(self) -> bool:
        return self._covered >= self.seconds - 0.5 * self.hop

    def push(self, batch) -> bool:
        """Add a `monitor.dsp.features.FeatureBatch`'s whole rows; True once complete."""
        got = tuple(b.name for b in batch.bands)
        if got != self.names:
            raise ConfigError(f"feature bands {', '.join(got)} do not match the baseline's "
                              f"{', '.join(self.names)}", key=f"channels.{self.channel}")
        values = np.stack([np.asarray(getattr(batch, f), dtype=np.float64) for f in FEATURES],
                          axis=-1)
        return self.push_rows(np.asarray(batch.t, dtype=np.float64), values)

    def push_rows(self, t: np.ndarray, values: np.ndarray) -> bool:
        """Add windows ending at ``t`` (k,) with values (k, n_bands, 3); True once complete.

        Windows after the one that completes learning are ignored.
        """
        if self.done or not len(t):
            return self.done
        t = np.asarray(t, dtype=np.float64)
        covered = self._covered + np.cumsum(_new_cover(t, self._last, self.window))
        k = min(len(t), int(np.searchsorted(covered, self.seconds - 0.5 * self.hop)) + 1)
        self._t.append(t[:k])
        self._rows.append(np.asarray(values[:k], dtype=np.float64))
        self._covered, self._last = float(covered[k - 1]), float(t[k - 1])
        return self.done

    @property
    def progress(self) -> float:
        """Fraction of the learning done, 0 … 1."""
        return min(1.0, self._covered / self.seconds)

    @property
    def covered(self) -> float:
        """Stream time the windows taken so far cover, s."""
        return self._covered

    @property
    def span(self) -> tuple[float, float] | None:
        """Stream time of the first window's start and the last window's end, s; None
        before the first."""
        if not self._t:
            return None
        return float(self._t[0][0]) - self.window, self._last

    def result(self) -> Baseline:
        """The learned baseline (call once `done`; earlier gives the windows seen so far)."""
        if not self._t:
            raise ConfigError(f"no feature windows of channel {self.channel!r} to learn a "
                              "baseline from")
        return self._learned(np.concatenate(self._t), np.concatenate(self._rows),
                             self._covered)

    def visits(self, gap: float, least: int) -> tuple[Baseline, Baseline] | None:
        """The baselines of the windows before and after the last pause of more than ``gap``
        seconds between two windows (the bin left and met again), each of ``least``
        windows or more; None where the windows are one visit or a side has fewer."""
        if not self._t:
            return None
        t, x = np.concatenate(self._t), np.concatenate(self._rows)
        pauses = np.flatnonzero(np.diff(t) > gap)
        if not pauses.size:
            return None
        cut = int(pauses[-1]) + 1
        if min(cut, t.size - cut) < least:
            return None
        parts = []
        for a, b in ((0, cut), (cut, t.size)):
            covered = float(np.sum(_new_cover(t[a:b], -math.inf, self.window)))
            parts.append(self._learned(t[a:b], x[a:b], covered))
        return parts[0], parts[1]

    def _learned(self, t: np.ndarray, x: np.ndarray, covered: float) -> Baseline:
        """The baseline of windows ending at ``t`` with values ``x`` (n_windows, n_bands, 3),
        covering ``covered`` s of stream."""
        # A window holding a non-finite sample gives NaN features; it is left out. So is a
        # value of 0 (a dead band), whose log is not finite.
        with np.errstate(divide="ignore", invalid="ignore"):
            y = np.where(x > 0, np.log(x), np.nan)
        # a feature no band measures (an order channel's p2p and rms) is not learned
        ok = np.isfinite(x).any(axis=0) | ~np.isfinite(x).any(axis=(0, 1))
        if not ok.all():
            b, f = np.argwhere(~ok)[0]
            raise ConfigError(f"no finite {FEATURES[f]} window in band {self.names[b]} of "
                              f"channel {self.channel!r} to learn a baseline from")
        dead = ~np.isfinite(y).any(axis=0)
        y[:, dead] = 0.0
        # numpy's nan-functions take a slow path cell by cell (ms per channel, while every
        # channel's worker waits its turn); without a NaN the plain ones give the same
        median_of, quantile_of = ((np.nanmedian, np.nanquantile) if np.isnan(y).any() else
                                  (np.median, np.quantile))
        med = median_of(y, axis=0)
        if self.normalise:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a window of dead bands only
                common = np.nanmedian(np.where(dead, np.nan, y - med).reshape(len(y), -1),
                                      axis=1)
            y = np.where(dead, 0.0, y - np.nan_to_num(common)[:, None, None])
            med = median_of(y, axis=0)
        dev = y - med
        spread = _MAD_TO_STD * median_of(np.abs(dev), axis=0)
        q_hi, q_lo = quantile_of(dev, 0.75, axis=0), quantile_of(dev, 0.25, axis=0)
        with np.errstate(invalid="ignore"):
            up, down = _tail_scale(dev - q_hi), _tail_scale(q_lo - dev)
        median = np.where(dead, 0.0, np.exp(med))
        # the stream time to a nanosecond: a sum of window steps carries float noise, and
        # 4 s must count as the 20 windows it holds (`Baseline.n_independent`)
        return Baseline(self.channel, self.fs, self.levels, self.mode, self.window, self.hop,
                        round(covered, 9), int(t.size), float(t.min()), float(t.max()),
                        median, np.where(dead, 0.0, spread), np.where(dead, 0.0, up),
                        np.where(dead, 0.0, down), key=self.key, label=self.label,
                        names=self.indicators)


def _new_cover(t: np.ndarray, last: float, window: float) -> np.ndarray:
    """Stream time each of the windows ending at ``t`` (in order, after one ending at
    ``last``) adds to what the earlier ones cover, s."""
    return np.clip(np.diff(t, prepend=last), 0.0, window)


def _tail_scale(excess: np.ndarray) -> np.ndarray:
    """Median of the positive values along the first axis over ln 2 (0 where there are none):
    the scale of an exponential tail."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a band feature without a tail
        median = np.nanmedian(np.where(excess > 0, excess, np.nan), axis=0)
    return np.nan_to_num(median) / math.log(2.0)
