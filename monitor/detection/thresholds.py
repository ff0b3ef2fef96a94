"""The limits the detector applies to one channel in one operating bin.

Three sources (`monitor.events.SOURCES`):

- ``"model"``: the profile's absolute levels (the offline model's healthy level times its
  defect ratios), usable before the rig has ever run healthy; rises only, no CUSUM (the model
  knows no scatter);
- ``"learned"``: a `monitor.detection.baseline.Baseline` learned on the rig times the
  profile's ratios, ``alert = max(median × alert_ratio, statistical limit)``, so a feature that
  scatters widely on the healthy rig is not set closer to its median than its own scatter
  allows, even where that puts the limit past the model's danger ratio
  (`Thresholds.unseen` marks them: there a defect of the size the model predicts cannot be
  told from the healthy scatter by one window, only by the CUSUM or a longer baseline); the
  band features the profile does not monitor (RMS, and the bands the model does not rank)
  are armed from the baseline, as under ``"baseline"`` (a gearbox the model does not
  describe shows its faults in bands of its own: a tooth that meshes less once a turn lifts
  the shaft orders' band, which the paper rig's model does not rank), one window of them held
  to the profile's least ratio either way and their CUSUM tuned for a lasting change of half
  that ratio, and falls and the CUSUM watch every armed feature;
- ``"baseline"``: no model at all. Every band feature of every band is armed from the
  learned baseline alone: statistical limits both ways (`monitor.detection.limits`), danger
  at ``danger_ratio`` × (or ÷) the median, and the CUSUM.

The statistical limits and the CUSUM follow one setting, the channel's false alarms per hour
(`LimitSettings`). A raised level clears only once the value is back past its limit by
``hysteresis_spreads`` of the feature's spread — its learned (uncertainty-widened) spread, or
the spread it shows now (`spreads`: a defect often scatters more than the healthy gear did,
and the detector measures that online) — or by the fraction ``hysteresis``, whichever is
more, so a feature that hovers at a limit does not chatter.

A profile applies only to the configuration it was computed for: a channel whose sampling
rate, level count, band-signal mode, wavelet (or, for absolute levels, window) differ from the
profile's is refused with a `ConfigError` naming the profile key, because the bands or the
feature scale would not mean the same thing.

Arrays are ``(n_bands, 3)``: bands in `monitor.dsp.bands` order, features in
`monitor.events.FEATURES` order; NaN marks a band feature that is not armed.

Examples
--------
>>> from monitor.detection.profile import builtin_profile
>>> th = build_thresholds(builtin_profile(), "vs", fs=10_000, levels=6,
...                       mode="reconstructed", window=0.2, hop=0.1)  # doctest: +SKIP
>>> th.source, th.alert.shape                                        # doctest: +SKIP
('model', (7, 3))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from monitor.dsp.bands import Band, band_table, indicator_bands
from monitor.errors import ConfigError
from monitor.events import FEATURES

from . import limits
from .baseline import Baseline, require
from .channel_profile import ChannelProfile
from .operating import Bin
from .profile import Profile, ProfileError


@dataclass(frozen=True)
class LimitSettings:
    """How limits are set from a baseline; the ``[detector]`` and ``[thresholds]`` tables of
    the daemon configuration map onto it.

    Attributes
    ----------
    features : tuple of str
        Features armed; those a profile gives no ratios for (the paper found RMS the least
        telling on VS) from the baseline.
    false_alarms_per_hour : float
        False alarms a healthy channel may raise per hour, over all its armed band features
        and tests.
    min_shift : float
        Smallest persistent change, as a ratio − 1, the CUSUM is tuned for (besides one
        spread of the feature).
    cusum : bool
        Run the sequential test beside the window limits.
    hysteresis : float
        Least clearance, as a fraction of the limit, 0 ≤ h < 1.
    hysteresis_spreads : float
        Least clearance in spreads of the feature.
    danger_ratio : float
        ``"baseline"`` source: danger at this multiple (and fraction) of the median; and the
        fraction of the median a fall reaches danger at for the ``"learned"`` source.
    """

    features: tuple[str, ...] = ("peak", "p2p")
    false_alarms_per_hour: float = 0.1
    min_shift: float = 0.05
    cusum: bool = True
    hysteresis: float = 0.05
    hysteresis_spreads: float = 4.0
    danger_ratio: float = 2.0

    def __post_init__(self):
        object.__setattr__(self, "features", tuple(self.features))
        if not self.features or any(f not in FEATURES for f in self.features):
            raise ConfigError(f"expected a non-empty list of {', '.join(FEATURES)}, got "
                              f"{list(self.features)!r}", key="detector.features")
        checks = (("false_alarms_per_hour", 0.0, math.inf, "detector"),
                  ("min_shift", 0.0, 10.0, "detector"), ("hysteresis", 0.0, 1.0, "detector"),
                  ("hysteresis_spreads", -1e-300, 100.0, "detector"),
                  ("danger_ratio", 1.0, 1e6, "thresholds"))
        for name, lo, hi, table in checks:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo < v < hi
                    or name == "hysteresis" and v == 0.0):
                raise ConfigError(f"expected a number in ({lo:g}, {hi:g}), got {v!r}",
                                  key=f"{table}.{name}")


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Thresholds:
    """The limits of one channel in one operating bin.

    Attributes
    ----------
    channel : str
    bands : tuple of Band
    source : {"model", "learned", "baseline"}
    reference : ndarray
        The healthy level ratios are taken to: the learned median or the model's level.
    alert, danger : ndarray
        Upper limits in the band signal's units; NaN where rises are not watched.
    alert_low, danger_low : ndarray
        Lower limits; NaN where falls are not watched.
    clear : ndarray
        A raised level clears below its limit × ``clear`` (a fall: above limit / ``clear``).
    spreads : float
        Clearance in the spreads a feature shows now: the detector narrows ``clear`` to
        ``exp(−spreads × recent spread)`` where that is lower.
    scale_up, scale_down : ndarray
        Log spreads the CUSUM of each direction divides by; NaN where it does not run.
    k_up, k_down, h_up, h_down : ndarray
        CUSUM reference and decision interval, spreads.
    profile : ChannelProfile or None
        The profile channel whose signatures name the likely defect.
    bin : Bin or None
        The operating bin these limits belong to.
    unseen : ndarray of bool
        Where the statistical alert limit lies beyond the model's danger ratio: one window of
        the defects the model predicts does not reach it (``"learned"`` only).
    scatter : ndarray or None
        Log spread of one healthy window about `reference` (learned limits only): how far a
        window's ratio strays by itself, which the defect guess weighs each feature by.
    unseen_until : ndarray or None
        Where `unseen`: the baseline, s of stream, whose limit of the same scatter would come
        within the model's danger ratio (a short baseline's limits are widened for their
        uncertainty); inf where even `LONGEST_BASELINE` s would not (the scatter itself is
        too wide); NaN elsewhere.
    """

    channel: str
    bands: tuple[Band, ...]
    source: str
    reference: np.ndarray = field(repr=False)
    alert: np.ndarray = field(repr=False)
    danger: np.ndarray = field(repr=False)
    alert_low: np.ndarray = field(repr=False)
    danger_low: np.ndarray = field(repr=False)
    clear: np.ndarray = field(repr=False)
    spreads: float
    scale_up: np.ndarray = field(repr=False)
    scale_down: np.ndarray = field(repr=False)
    k_up: np.ndarray = field(repr=False)
    k_down: np.ndarray = field(repr=False)
    h_up: np.ndarray = field(repr=False)
    h_down: np.ndarray = field(repr=False)
    profile: ChannelProfile | None = field(default=None, repr=False)
    bin: Bin | None = None
    unseen: np.ndarray | None = field(default=None, repr=False)
    scatter: np.ndarray | None = field(default=None, repr=False)
    unseen_until: np.ndarray | None = field(default=None, repr=False)

    @property
    def armed(self) -> np.ndarray:
        """Band features watched one way or the other, ``(n_bands, 3)`` bool."""
        return np.isfinite(self.alert) | np.isfinite(self.alert_low)

    def diagnose(self, values: np.ndarray) -> dict | None:
        """Most likely defect for one window's feature values ``(n_bands, 3)``.

        Returns ``{"case", "type", "size", "unit", "distance", "confidence"}`` of the nearest
        model signature (size in ``unit``: ``"m"``, or ``""`` for a fraction; distance in
        log-ratio space; confidence its probability among the signatures), case
        ``"unknown"`` when it is not clearly nearer than the next
        (`monitor.detection.channel_profile.Diagnosis`), or None without a profile or signatures.
        """
        if self.profile is None:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = np.asarray(values, dtype=float) / self.reference
        cols = [FEATURES.index(f) for f in self.profile.features]
        # A band whose reference is zero carries no information about the defect: ratio 1.
        ratios = np.where(np.isfinite(ratios), ratios, 1.0)[:, cols]
        at = {} if self.bin is None else {"speed_rpm": self.bin.speed_rpm,
                                          "load": self.bin.torque}
        scatter = None if self.scatter is None else self.scatter[:, cols]
        if self.source == "learned":
            ratios, scatter = self._undiluted(ratios, scatter, cols, at)
        d = self.profile.classify(ratios, **at, scatter=scatter)
        if d is None:
            return None
        unit = next((s.unit for s in self.profile.signatures if s.case == d.case), "")
        return {**d.to_dict(), "unit": unit}


    def _undiluted(self, ratios: np.ndarray, scatter: np.ndarray | None, cols: list[int],
                   at: dict) -> tuple[np.ndarray, np.ndarray | None]:
        """Learned ratios as the model would see them, where the rig's healthy level lies
        above the model's: that band carries a background the model lacks (sensor noise,
        other machines), which a defect's added amplitude does not lift, so its ratio on the
        rig is diluted to ``1 + (r − 1) × model level / rig level``; undone here, with the
        window's scatter grown alike, before the signatures (the model's ratios) compare."""
        with np.errstate(divide="ignore", invalid="ignore"):
            louder = self.reference[:, cols] / self.profile.healthy_array(**at)
        louder = np.where(np.isfinite(louder), np.maximum(louder, 1.0), 1.0)
        ratios = np.maximum(1.0 + (ratios - 1.0) * louder, MIN_RATIO)
        return ratios, None if scatter is None else scatter * louder


#: Least ratio an undiluted fall is taken at (a fall deeper than the background allows).
MIN_RATIO = 0.01


def _grid(ch: ChannelProfile, array: np.ndarray) -> np.ndarray:
    """Spread a ``(n_bands, len(ch.features))`` array over all `FEATURES` (NaN elsewhere)."""
    out = np.full((len(ch.bands), len(FEATURES)), np.nan)
    for j, f in enumerate(ch.features):
        out[:, FEATURES.index(f)] = array[:, j]
    return out


def _feature_mask(n_bands: int, features) -> np.ndarray:
    mask = np.zeros((n_bands, len(FEATURES)), dtype=bool)
    mask[:, [FEATURES.index(f) for f in features]] = True
    return mask


def check_profile(profile: Profile, channel: str, *, fs: float, levels: int, mode: str,
                  window: float, wavelet: str = "db5", absolute: bool = True,
                  file: str | None = None) -> ChannelProfile:
    """The profile's channel, if it fits the channel's configuration; else `ConfigError`.

    ``absolute=False`` (levels to be learned) does not insist on the profile's window: its
    ratios hold for the window the baseline is learned with.
    """
    try:
        ch = profile.channel(channel)
    except ProfileError as exc:
        raise ProfileError(exc.message, file, exc.key) from None
    key = f"channels.{channel}"
    checks = [(f"{key}.fs", ch.fs, float(fs), "sampling rate (Hz)"),
              (f"{key}.levels", ch.levels, int(levels), "number of levels"),
              ("band_signal", profile.band_signal, mode, "band-signal mode"),
              ("wavelet", profile.wavelet, wavelet, "wavelet")]
    if absolute:
        checks.append(("window", profile.window, float(window), "feature window (s)"))
    for k, theirs, ours, what in checks:
        same = (np.isclose(theirs, ours, rtol=1e-9) if isinstance(ours, float)
                else theirs == ours)
        if not same:
            raise ConfigError(f"the profile's {what} is {theirs!r} but channel {channel!r} is "
                              f"configured with {ours!r}; compute a profile for this "
                              "configuration (gearwatch model thresholds), or use the "
                              "model-free profile 'baseline'", file, k)
    return ch


def _statistical(baseline: Baseline, armed: np.ndarray, settings: LimitSettings,
                 hop: float, min_shift=None) -> dict[str, np.ndarray]:
    """Window limits (log distances), clearance and CUSUM parameters of a baseline; the
    CUSUM tuned for ``min_shift`` (per feature; default ``settings.min_shift``)."""
    n_ind = baseline.n_independent
    rate = limits.per_test_rate(settings.false_alarms_per_hour, int(armed.sum()))
    p = rate * hop / 3600.0  # per window: one window per hop
    up = limits.window_limit(p, baseline.spread, baseline.tail_up, n_ind)
    down = limits.window_limit(p, baseline.spread, baseline.tail_down, n_ind)
    spread = np.maximum(baseline.spread, limits.MIN_SPREAD) * limits.uncertainty(n_ind)
    clear = np.minimum(1.0 - settings.hysteresis, np.exp(-settings.hysteresis_spreads * spread))
    out = {"up": up, "down": down, "clear": clear, "spread": spread}
    nan = np.full(armed.shape, np.nan)
    if not settings.cusum:
        return {**out, **dict.fromkeys(("scale_up", "scale_down", "k_up", "k_down", "h_up",
                                        "h_down"), nan)}
    # one CUSUM sample per window length: windows that share no sample
    samples_per_hour = 3600.0 / baseline.window
    arl = samples_per_hour / rate
    for d, tail in (("up", baseline.tail_up), ("down", baseline.tail_down)):
        scale = limits.cusum_scale(baseline.spread, tail, n_ind)
        k = limits.cusum_reference(scale, settings.min_shift if min_shift is None else
                                   min_shift, n_ind, baseline.spread)
        h = np.vectorize(lambda kk: limits.cusum_threshold(arl, kk))(k)
        out[f"scale_{d}"] = np.where(armed, scale, np.nan)
        out[f"k_{d}"], out[f"h_{d}"] = k, h
    return out


#: The longest healthy baseline, s of stream, a rig may be asked to learn over.
LONGEST_BASELINE = 3600.0


def _baseline_to_see(baseline: Baseline, armed: np.ndarray, settings: LimitSettings,
                     hop: float, ratio: np.ndarray) -> np.ndarray:
    """Stream time, s, a baseline of this scatter needs for its window limit to lie within
    ``ratio`` × its median (inf past `LONGEST_BASELINE`): the baseline doubled until it does."""
    rate = limits.per_test_rate(settings.false_alarms_per_hour, int(armed.sum()))
    p = rate * hop / 3600.0
    target = np.log(ratio)
    out = np.full(np.shape(ratio), np.inf)
    seconds = max(baseline.seconds, baseline.window)
    while seconds < LONGEST_BASELINE:
        seconds = min(2.0 * seconds, LONGEST_BASELINE)
        up = limits.window_limit(p, baseline.spread, baseline.tail_up, seconds / baseline.window)
        out = np.where(np.isinf(out) & (up <= target), seconds, out)
    return out


def build_thresholds(profile: Profile | None, channel: str, *, fs: float, levels: int,
                     mode: str, window: float, hop: float, wavelet: str = "db5",
                     baseline: Baseline | None = None,
                     settings: LimitSettings = LimitSettings(),
                     profile_file: str | None = None, baseline_file: str | None = None,
                     profile_channel: str | None = None, bin: Bin | None = None,
                     names: tuple[str, ...] | None = None) -> Thresholds:
    """Limits for ``channel``: learned from ``baseline`` if given, else the model's absolute.

    Parameters
    ----------
    profile : Profile or None
        None: the model-free ``"baseline"`` source (needs ``baseline``).
    channel : str
        Channel name in the daemon config (and in the profile, unless `profile_channel`).
    fs, levels, mode, window, hop, wavelet
        The channel's pipeline configuration (Hz, count, band-signal mode, s, s, name).
    baseline : Baseline, optional
        Learned healthy levels of the bin; selects the ``"learned"`` source with a profile.
    settings : LimitSettings
    profile_file, baseline_file : str, optional
        Named in errors.
    profile_channel : str, optional
        The profile's channel to take ratios from when its name differs (an AE channel
        ``ae1`` of a Pocket AE-2 under the profile's ``ae``).
    bin : Bin, optional
        The operating bin of the baseline.
    names : tuple of str, optional
        The indicators of an order channel (mode ``"order"``, `monitor.dsp.indicators`), in
        the bands' place: limits from ``baseline`` only (no model predicts them).

    Raises
    ------
    ConfigError
        The profile or baseline does not fit the channel's configuration.
    """
    bands = band_table(fs, levels) if names is None else indicator_bands(names)
    n = len(bands)
    nan = np.full((n, len(FEATURES)), np.nan)
    mask = _feature_mask(n, settings.features)
    # the profile's levels and ratios where this bin lies on its operating grid
    at = {} if bin is None else {"speed_rpm": bin.speed_rpm, "load": bin.torque}
    if profile is None:
        if baseline is None:
            raise ConfigError(f"channel {channel!r} has no profile and no baseline: it must "
                              "learn one first", key=f"channels.{channel}")
        ch = None
        require(baseline, channel, fs, levels, mode, window, baseline_file, names)
        armed = mask & (baseline.median > 0)
    else:
        ch = check_profile(profile, profile_channel or channel, fs=fs, levels=levels,
                           mode=mode, window=window, wavelet=wavelet,
                           absolute=baseline is None, file=profile_file)
        monitored = np.isfinite(_grid(ch, ch.threshold_array("alert", **at)))
        if baseline is None:
            alert = np.where(mask & monitored, _grid(ch, ch.threshold_array("alert", **at)),
                             np.nan)
            danger = np.where(mask & monitored, _grid(ch, ch.threshold_array("danger", **at)),
                              np.nan)
            return Thresholds(channel, bands, "model", _grid(ch, ch.healthy_array(**at)), alert,
                              danger, nan, nan, np.full(nan.shape, 1.0 - settings.hysteresis),
                              settings.hysteresis_spreads, nan, nan, nan, nan, nan, nan, ch,
                              bin)
        require(baseline, channel, fs, levels, mode, window, baseline_file)
        armed = mask & (baseline.median > 0)
    m = baseline.median
    # A feature the model does not rank here (RMS, which the paper found the least telling
    # of a tooth defect) is armed from the baseline, but it scatters so little that a speed
    # its bin still holds, or the first instant of a ramp, moves it past limits set from
    # that scatter alone. So one window of it is held to the profile's least ratio (`floor`)
    # either way, as one of the model's own, and its CUSUM, which sees a small lasting
    # change of it first (a band lifted by 15 %), is tuned for a change of half that ratio
    # rather than `LimitSettings.min_shift`.
    floor, min_shift = None, None
    ratio = None if ch is None else _grid(ch, ch.threshold_array("alert_ratio", **at))
    if ch is not None and monitored.any():
        floor = np.nanmin(ratio)
        min_shift = np.where(monitored, settings.min_shift,
                             max(settings.min_shift, 0.5 * (floor - 1.0)))
    stat = _statistical(baseline, armed, settings, hop, min_shift)
    with np.errstate(over="ignore"):
        high, low = m * np.exp(stat["up"]), m * np.exp(-stat["down"])
    if ch is None:
        source = "baseline"
        alert = high
        danger = np.maximum(alert, m * settings.danger_ratio)
    else:
        source = "learned"
        model_danger = m * _grid(ch, ch.threshold_array("danger_ratio", **at))
        # a channel whose ratios the model does not predict has no defect size to miss
        unseen = armed & (high > model_danger) & ch.predicted
        with np.errstate(divide="ignore", invalid="ignore"):
            until = np.where(unseen, _baseline_to_see(baseline, armed, settings, hop,
                                                      model_danger / m), np.nan)
        alert = np.maximum(m * ratio, high)
        danger = np.maximum(model_danger, alert)
        # the band features the model does not monitor, from the baseline
        alert = np.where(monitored, alert, high)
        danger = np.where(monitored, danger, np.maximum(high, m * settings.danger_ratio))
        if floor is not None:
            alert = np.where(monitored, alert, np.maximum(alert, m * floor))
            low = np.where(monitored, low, np.minimum(low, m / floor))
    danger_low = np.minimum(low, m / settings.danger_ratio)

    def armed_only(a):
        return np.where(armed, a, np.nan)

    return Thresholds(channel, bands, source, m, armed_only(alert), armed_only(danger),
                      armed_only(low), armed_only(danger_low), stat["clear"],
                      settings.hysteresis_spreads,
                      stat["scale_up"], stat["scale_down"], stat["k_up"], stat["k_down"],
                      stat["h_up"], stat["h_down"], ch, bin,
                      unseen if ch is not None else None, stat["spread"],
                      until if ch is not None else None)
