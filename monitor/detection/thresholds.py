"""Alert and danger levels of every band feature of a channel, from a thresholds profile.

Two sources, as the reference monitoring systems offer:

- ``"model"``: the profile's absolute levels (the offline model's healthy level times its
  defect ratios), usable before the rig has ever run healthy;
- ``"learned"``: a `monitor.detection.baseline.Baseline` learned on the rig times the
  profile's ratios,
  ``alert = max(median × alert_ratio, median + spread_margin × spread)`` and
  ``danger = max(median × danger_ratio, alert)``, so a feature that scatters widely on the
  healthy rig is not set closer to its median than its own scatter allows. The default
  margin of 8 spreads is what a noise-dominated band needs: on Gaussian noise through the
  pipeline, windowed peaks and peak-to-peaks cross 6 spreads a few times an hour per feature
  with an on-delay of two windows, and 8 spreads about once an hour or less; the ×1.2 a
  model ratio may ask for is well inside such a band's own scatter.

A profile applies only to the configuration it was computed for: a channel whose sampling
rate, level count, band-signal mode, wavelet (or, for absolute levels, window) differ from the
profile's is refused with a `ConfigError` naming the profile key, because the bands or the
feature scale would not mean the same thing.

Arrays are ``(n_bands, 3)``: bands in `monitor.dsp.bands` order, features in
`monitor.events.FEATURES` order; NaN marks a band feature the profile does not monitor.

Examples
--------
>>> from monitor.detection.profile import builtin_profile
>>> th = build_thresholds(builtin_profile(), "vs", fs=10_000, levels=6,
...                       mode="reconstructed", window=0.2)       # doctest: +SKIP
>>> th.source, th.alert.shape                                     # doctest: +SKIP
('model', (7, 3))
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from monitor.dsp.bands import Band
from monitor.errors import ConfigError
from monitor.events import FEATURES

from .baseline import Baseline
from .profile import ChannelProfile, Profile, ProfileError

SOURCES = ("model", "learned")


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Thresholds:
    """The levels the detector applies to one channel.

    Attributes
    ----------
    channel : str
    bands : tuple of Band
    source : {"model", "learned"}
    alert, danger : ndarray, shape (n_bands, 3)
        Levels in the band signal's units; NaN where not monitored.
    reference : ndarray, shape (n_bands, 3)
        The healthy level ratios are taken to: the learned median or the model's healthy level.
    profile : ChannelProfile
        The profile channel whose signatures name the likely defect.
    """

    channel: str
    bands: tuple[Band, ...]
    source: str
    alert: np.ndarray = field(repr=False)
    danger: np.ndarray = field(repr=False)
    reference: np.ndarray = field(repr=False)
    profile: ChannelProfile = field(repr=False)

    def diagnose(self, values: np.ndarray) -> dict | None:
        """Most likely defect for one window's feature values ``(n_bands, 3)``.

        Returns ``{"case", "type", "size", "unit", "distance"}`` of the nearest model
        signature (size in ``unit``: ``"m"``, or ``""`` for a fraction; distance in log-ratio
        space), or None when the profile has no signatures.
        """
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = np.asarray(values, dtype=float) / self.reference
        cols = [FEATURES.index(f) for f in self.profile.features]
        # A band whose reference is zero carries no information about the defect: ratio 1.
        ratios = np.where(np.isfinite(ratios), ratios, 1.0)[:, cols]
        d = self.profile.classify(ratios)
        if d is None:
            return None
        unit = next(s.unit for s in self.profile.signatures if s.case == d.case)
        return {**d.to_dict(), "unit": unit}


def _grid(ch: ChannelProfile, array: np.ndarray) -> np.ndarray:
    """Spread a ``(n_bands, len(ch.features))`` array over all `FEATURES` (NaN elsewhere)."""
    out = np.full((len(ch.bands), len(FEATURES)), np.nan)
    for j, f in enumerate(ch.features):
        out[:, FEATURES.index(f)] = array[:, j]
    return out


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
                              "configuration (gearwatch model thresholds)", file, k)
    return ch


def build_thresholds(profile: Profile, channel: str, *, fs: float, levels: int, mode: str,
                     window: float, wavelet: str = "db5", baseline: Baseline | None = None,
                     spread_margin: float = 8.0, profile_file: str | None = None,
                     baseline_file: str | None = None,
                     profile_channel: str | None = None) -> Thresholds:
    """Levels for ``channel``: learned from ``baseline`` if given, else the model's absolute.

    Parameters
    ----------
    profile : Profile
    channel : str
        Channel name in the daemon config (and in the profile, unless `profile_channel`).
    fs, levels, mode, window, wavelet
        The channel's pipeline configuration (Hz, count, band-signal mode, s, name).
    baseline : Baseline, optional
        Learned healthy levels; selects the ``"learned"`` source.
    spread_margin : float
        Learned alert levels lie at least this many spreads above the median.
    profile_file, baseline_file : str, optional
        Named in errors.
    profile_channel : str, optional
        The profile's channel to take ratios from when its name differs (an AE channel
        ``ae1`` of a Pocket AE-2 under the profile's ``ae``).

    Raises
    ------
    ConfigError
        The profile or baseline does not fit the channel's configuration.
    """
    ch = check_profile(profile, profile_channel or channel, fs=fs, levels=levels, mode=mode,
                       window=window, wavelet=wavelet, absolute=baseline is None,
                       file=profile_file)
    if baseline is None:
        return Thresholds(channel, ch.bands, "model", _grid(ch, ch.threshold_array("alert")),
                          _grid(ch, ch.threshold_array("danger")), _grid(ch, ch.healthy_array()),
                          ch)
    baseline.require(channel, fs, levels, mode, window, baseline_file)
    median = np.stack([baseline.median[f] for f in FEATURES], axis=1)
    spread = np.stack([baseline.spread[f] for f in FEATURES], axis=1)
    alert = np.maximum(median * _grid(ch, ch.threshold_array("alert_ratio")),
                       median + spread_margin * spread)
    danger = np.maximum(median * _grid(ch, ch.threshold_array("danger_ratio")), alert)
    return Thresholds(channel, ch.bands, "learned", alert, danger, median, ch)
