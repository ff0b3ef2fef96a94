"""The thresholds profile (schema ``gearwatch.thresholds/2``): what the monitor knows of a rig.

The offline diagnostic algorithm writes it; the detector reads it. Per acquisition channel
it holds the octave bands, the model's healthy feature levels, the ratio of each feature to
healthy under each simulated defect, the sensitive-band ranking, the alert and danger
thresholds (as ratios to a baseline learned on the rig and as absolute values from the model)
and one signature per defect for telling defect types apart online.

All of that is for the rig's nominal operating point. A profile may also say what that point
is (`Profile.operation`: teeth, speed, load) and hold, per channel, an `OperatingGrid`: the
same healthy levels, ratios and thresholds at other speeds and loads, which the arrays and
the classifier interpolate at the operating point they are given (bilinear over speed and
load, linear over a grid of one of them, clamped at its edges). Schema ``/1`` profiles (no
operating point, no grid) are read as before.

A channel may also say how far to trust the model: whether its ratios are predicted at all
(`ChannelProfile.predicted`: False when the model does not beat a no-change model against
the paper's measurements, and the thresholds then come from learned baselines only), the
range of each ratio over the rig's plausible parameters (`RatioEnvelope`), which band
features each defect reaches (`ChannelProfile.detectable`) and the model's error in a log
ratio (`ChannelProfile.signature_error`), which sets the classifier's confidence. These keys
are optional: a profile without them reads as before.

Examples
--------
>>> vs = builtin_profile().channel("vs")
>>> [(t.band, t.feature) for t in vs.thresholds][:2]
[('d1', 'peak'), ('d1', 'p2p')]
>>> vs.classify(vs.ratio_array("tip_2mm")).case      # current / learned baseline, online
'tip_2mm'
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from monitor.dsp.bands import band_names, band_table
from monitor.errors import ConfigError
from monitor.events import FEATURES
from monitor.schema import Field, check, load_json, parse_json

from .channel_profile import (
    SIGNATURE_ERROR,
    ChannelProfile,
    OperatingGrid,
    OperatingPoint,
    RatioEnvelope,
    Sensitivity,
    Signature,
    Threshold,
)

SCHEMA = "gearwatch.thresholds/2"
#: every schema this module reads; /1 has no operation and no grids
SCHEMAS = ("gearwatch.thresholds/1", SCHEMA)
BAND_SIGNALS = ("reconstructed", "coefficients")
KINDS = ("vs", "ae")

_BUILTIN = "paper_rig_profile.json"


class ProfileError(ConfigError):
    """A thresholds profile is missing, unreadable or does not follow the schema."""


def _wrap(fn, *args, **kwargs):
    """Call ``fn`` turning its `ConfigError` into a `ProfileError` (same file and key)."""
    try:
        return fn(*args, **kwargs)
    except ProfileError:
        raise
    except ConfigError as exc:
        raise ProfileError(exc.message, exc.file, exc.key) from None


@dataclass(frozen=True)
class Provenance:
    """Where a profile came from.

    Attributes
    ----------
    rig : str
        Name of the rig description.
    rig_sha256 : str
        SHA-256 of the rig file's bytes (hex).
    package_version : str
        gearwatch version that computed the profile.
    seed : int
        Random seed of the simulations.
    date : str
        UTC time of computation, ISO 8601.
    duration : float
        Simulated time analysed per case after the start-up transient, s.
    transient : float
        Start-up time discarded before the analysed part, s.
    dt : float
        Integrator step, s.
    aggregate : str
        How the windowed values of one run reduce to one level per band feature.
    noise_margin : float
        No threshold lies below ``noise_margin`` × the healthy level.
    dynamic_range_db : float
        Bands whose healthy RMS lies further below the signal's RMS are not monitored, dB.
    grid_duration : float or None
        Simulated time analysed per case at each point of the channels' operating grids, s
        (None without grids).
    uncertainty : dict or None
        How the ratios' envelopes were sampled: ``samples`` (rigs drawn), ``duration`` (s
        per case) and ``parameters`` (``{"section.key": [low, high]}`` of the rig file);
        None without envelopes.
    """

    rig: str
    rig_sha256: str
    package_version: str
    seed: int
    date: str
    duration: float
    transient: float
    dt: float
    aggregate: str
    noise_margin: float
    dynamic_range_db: float
    grid_duration: float | None = None
    uncertainty: dict[str, Any] | None = None


@dataclass(frozen=True)
class Operation:
    """The rig's nominal operating point, the one a profile's top-level tables are for.

    Attributes
    ----------
    z1, z2 : int
        Teeth of the driving and of the driven gear.
    speed_rpm : float
        Nominal speed of the driving gear, rpm.
    load_torque : float
        Nominal load torque on the driven shaft, N·m.
    """

    z1: int
    z2: int
    speed_rpm: float
    load_torque: float

    def mesh_frequency(self, speed_rpm: float | None = None) -> float:
        """Mesh frequency at ``speed_rpm`` of the driving gear (default nominal), Hz."""
        return self.z1 * (self.speed_rpm if speed_rpm is None else speed_rpm) / 60.0

    def to_dict(self) -> dict[str, Any]:
        return {"z1": self.z1, "z2": self.z2, "speed_rpm": self.speed_rpm,
                "load_torque_Nm": self.load_torque}


@dataclass(frozen=True)
class Profile:
    """A thresholds profile.

    Attributes
    ----------
    provenance : Provenance
    wavelet : str
        Wavelet of the decomposition (``"db5"``).
    band_signal : str
        ``"reconstructed"`` (band signals at the input rate) or ``"coefficients"``.
    window, hop : float
        Feature window length and step, s.
    cases : tuple of str
        Defect cases simulated, in the order of every ``ratios`` table.
    channels : dict of str to ChannelProfile
    operation : Operation or None
        The rig's nominal operating point (None when the profile does not say).
    """

    provenance: Provenance
    wavelet: str
    band_signal: str
    window: float
    hop: float
    cases: tuple[str, ...]
    channels: dict[str, ChannelProfile]
    operation: Operation | None = None

    def __post_init__(self):
        nominal = None if self.operation is None else (self.operation.speed_rpm,
                                                       self.operation.load_torque)
        for name, ch in self.channels.items():
            if ch.grid is not None and ch.grid.nominal != nominal:
                raise ProfileError(f"the grid's nominal point {ch.grid.nominal} is not the "
                                   f"profile's operation {nominal}", key=f"channels.{name}.grid")

    def channel(self, name: str) -> ChannelProfile:
        """The channel called ``name``; `ProfileError` if the profile has none."""
        if name not in self.channels:
            raise ProfileError(f"no channel {name!r}; the profile has "
                               f"{', '.join(self.channels) or 'none'}", key="channels")
        return self.channels[name]

    def to_dict(self) -> dict[str, Any]:
        d = {
            "schema": SCHEMA,
            "provenance": vars(self.provenance),
            "wavelet": self.wavelet,
            "band_signal": self.band_signal,
            "window": self.window,
            "hop": self.hop,
            "cases": list(self.cases),
            "channels": {name: ch.to_dict() for name, ch in self.channels.items()},
        }
        if self.operation is not None:
            d["operation"] = self.operation.to_dict()
        return d

    def save(self, path: str | Path) -> None:
        """Write the profile as JSON (validated first, so a saved profile always loads)."""
        d = self.to_dict()
        from_dict(d, str(path))
        try:
            Path(path).write_text(json.dumps(d, indent=1, allow_nan=False) + "\n")
        except OSError as exc:
            raise ProfileError(f"cannot write: {exc.strerror}", str(path)) from None


# -- validation ---------------------------------------------------------------------------

_NUM = {"type": float, "minimum": 0.0, "maximum": 1e300}  # also refuses JSON Infinity

_PROVENANCE = {
    "rig": Field(str, doc="rig name"),
    "rig_sha256": Field(str, doc="SHA-256 of the rig file, hex"),
    "package_version": Field(str),
    "seed": Field(int, minimum=0),
    "date": Field(str, doc="UTC, ISO 8601"),
    "duration": Field(float, minimum=0, exclusive=True, doc="s"),
    "transient": Field(float, minimum=0, doc="s"),
    "dt": Field(float, minimum=0, exclusive=True, doc="integrator step, s"),
    "aggregate": Field(str),
    "noise_margin": Field(float, minimum=1.0, doc="multiple of the healthy level"),
    "dynamic_range_db": Field(float, minimum=0, exclusive=True, doc="dB"),
    "grid_duration": Field((float, type(None)), default=None, minimum=0, exclusive=True,
                           doc="s per case at each grid point"),
    "uncertainty": Field((dict, type(None)), default=None, spec={
        "samples": Field(int, minimum=1, doc="rigs drawn"),
        "duration": Field(float, minimum=0, exclusive=True, doc="s per case"),
        "parameters": Field(dict, doc="'section.key' = [low, high] of the rig file"),
    }),
}

_OPERATION = {
    "z1": Field(int, minimum=1, doc="teeth of the driving gear"),
    "z2": Field(int, minimum=1, doc="teeth of the driven gear"),
    "speed_rpm": Field(float, minimum=0, exclusive=True, maximum=1e300,
                       doc="nominal speed of the driving gear, rpm"),
    "load_torque_Nm": Field(float, minimum=0, maximum=1e300,
                            doc="nominal load torque on the driven shaft, N·m"),
}

_TOP = {
    "schema": Field(str, doc=f"one of {', '.join(map(repr, SCHEMAS))}"),
    "provenance": Field(dict, spec=_PROVENANCE),
    "wavelet": Field(str),
    "band_signal": Field(str, choices=BAND_SIGNALS),
    "window": Field(float, minimum=0, exclusive=True, doc="s"),
    "hop": Field(float, minimum=0, exclusive=True, doc="s"),
    "cases": Field(list, doc="defect case names"),
    "channels": Field(dict),
    "operation": Field(dict, default=None, spec=_OPERATION),
}

_CHANNEL = {
    "kind": Field(str, choices=KINDS),
    "fs": Field(float, minimum=0, exclusive=True, doc="Hz"),
    "levels": Field(int, minimum=1, maximum=30),
    "units": Field(str),
    "bands": Field(list),
    "features": Field(list),
    "healthy": Field(dict),
    "ratios": Field(dict),
    "thresholds": Field(list),
    "ranking": Field(list),
    "signature_keys": Field(list),
    "signatures": Field(list),
    "grid": Field(dict, default=None),
    "predicted": Field(bool, default=True),
    "envelope": Field(dict, default=None, spec={
        "samples": Field(int, minimum=1), "low": Field(dict), "high": Field(dict)}),
    "detectable": Field(dict, default={}),
    "signature_error": Field(float, default=SIGNATURE_ERROR, minimum=0, exclusive=True,
                             maximum=10.0, doc="standard error of a log ratio"),
}

#: channel keys schema /1 does not have
_NEWER_CHANNEL_KEYS = ("grid", "predicted", "envelope", "detectable", "signature_error")

_GRID = {
    "speed_rpm": Field(list, doc="speeds of the driving gear, rpm, increasing"),
    "load_torque_Nm": Field(list, doc="load torques, N·m, increasing"),
    "points": Field(list, doc="one per (speed, load), speed-major"),
}

_POINT = {
    "speed_rpm": Field(float, minimum=0, exclusive=True, maximum=1e300, doc="rpm"),
    "load_torque_Nm": Field(float, minimum=0, maximum=1e300, doc="N·m"),
    "healthy": Field(dict),
    "ratios": Field(dict),
    "thresholds": Field(list),
}


def _items(values: list, spec: dict, file: str | None, key: str) -> list[dict]:
    out = []
    for i, v in enumerate(values):
        k = f"{key}[{i}]"
        if not isinstance(v, dict):
            raise ProfileError(f"expected a table, got {v!r}", file, k)
        out.append(check(v, spec, file, k))
    return out


def _one_of(value: str, allowed, file: str | None, key: str) -> str:
    if value not in allowed:
        raise ProfileError(f"expected one of {', '.join(map(repr, allowed))}, got {value!r}",
                           file, key)
    return value


def _names(values: list, allowed, file: str | None, key: str) -> tuple[str, ...]:
    for i, v in enumerate(values):
        if not isinstance(v, str):
            raise ProfileError(f"expected a string, got {v!r}", file, f"{key}[{i}]")
        _one_of(v, allowed, file, f"{key}[{i}]")
    if len(set(values)) != len(values):
        raise ProfileError("names must not repeat", file, key)
    return tuple(values)


def _grid(table: dict, names, features, file, key) -> dict[str, dict[str, float]]:
    feat = {f: Field(**_NUM) for f in features}
    spec = {b: Field(dict, spec=feat) for b in names}
    return check(table, spec, file, key)


def _channel(name: str, d: dict, cases: tuple[str, ...], operation: Operation | None,
             file: str | None) -> ChannelProfile:
    key = f"channels.{name}"
    c = check(d, _CHANNEL, file, key)
    fs, levels = c["fs"], c["levels"]
    table = band_table(fs, levels)
    names = band_names(levels)

    bands = _items(c["bands"], {"band": Field(str), "f_lo": Field(float), "f_hi": Field(float)},
                   file, f"{key}.bands")
    if len(bands) != len(table):
        raise ProfileError(f"expected {len(table)} bands ({', '.join(names)}) for "
                           f"{levels} levels, got {len(bands)}", file, f"{key}.bands")
    for i, (got, want) in enumerate(zip(bands, table, strict=True)):
        k = f"{key}.bands[{i}]"
        if got["band"] != want.name:
            raise ProfileError(f"expected band {want.name!r}, got {got['band']!r}", file,
                               f"{k}.band")
        for lim in ("f_lo", "f_hi"):
            if not math.isclose(got[lim], getattr(want, lim), rel_tol=1e-9, abs_tol=1e-9):
                raise ProfileError(f"expected {getattr(want, lim):g} Hz for band {want.name} "
                                   f"at fs = {fs:g} Hz, got {got[lim]!r}", file, f"{k}.{lim}")

    features = _names(c["features"], FEATURES, file, f"{key}.features")
    if not features or list(features) != [f for f in FEATURES if f in features]:
        raise ProfileError(f"expected a non-empty subset of {list(FEATURES)} in that order",
                           file, f"{key}.features")
    keys = {f"{b}.{f}" for b in names for f in features}

    healthy, ratios, thresholds = _tables(c, names, features, cases, file, key)

    ranking = []
    for i, r in enumerate(_items(c["ranking"], {"band": Field(str), "feature": Field(str),
                                                "score": Field(float)}, file, f"{key}.ranking")):
        _one_of(r["band"], names, file, f"{key}.ranking[{i}].band")
        _one_of(r["feature"], features, file, f"{key}.ranking[{i}].feature")
        ranking.append(Sensitivity(**r))

    sig_keys = _names(c["signature_keys"], sorted(keys), file, f"{key}.signature_keys")
    sig_spec = {"case": Field(str), "type": Field(str), "size": Field(float, minimum=0),
                "unit": Field(str, choices=("m", "")), "vector": Field(list)}
    signatures = []
    for i, s in enumerate(_items(c["signatures"], sig_spec, file, f"{key}.signatures")):
        k = f"{key}.signatures[{i}]"
        _one_of(s["case"], cases, file, f"{k}.case")
        vec = s["vector"]
        if len(vec) != len(sig_keys):
            raise ProfileError(f"expected {len(sig_keys)} values (one per signature key), "
                               f"got {len(vec)}", file, f"{k}.vector")
        for j, x in enumerate(vec):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ProfileError(f"expected a finite number, got {x!r}", file,
                                   f"{k}.vector[{j}]")
        signatures.append(Signature(s["case"], s["type"], s["size"], s["unit"],
                                    tuple(float(x) for x in vec)))

    grid = None
    if c["grid"] is not None:
        if operation is None:
            raise ProfileError("a grid of operating points needs the profile's 'operation' "
                               "(its nominal point)", file, f"{key}.grid")
        grid = _operating_grid(c["grid"], names, features, cases, operation, file,
                               f"{key}.grid")
    envelope = None
    if c["envelope"] is not None:
        e = c["envelope"]
        envelope = RatioEnvelope(e["samples"], *(
            {case: _grid(t, names, features, file, f"{key}.envelope.{side}.{case}")
             for case, t in check(e[side], {cs: Field(dict) for cs in cases}, file,
                                  f"{key}.envelope.{side}").items()}
            for side in ("low", "high")))
    detectable = {}
    for case, found in check(c["detectable"], {cs: Field(list, default=None) for cs in cases},
                             file, f"{key}.detectable").items():
        if found is not None:
            detectable[case] = _names(found, sorted(keys), file, f"{key}.detectable.{case}")
    return ChannelProfile(name, c["kind"], fs, levels, c["units"], features, healthy, ratios,
                          thresholds, tuple(ranking), sig_keys, tuple(signatures), grid,
                          c["predicted"], envelope, detectable, c["signature_error"])


def _tables(c: dict, names, features, cases, file: str | None, key: str):
    """The healthy levels, ratios and thresholds of one operating point."""
    healthy = _grid(c["healthy"], names, features, file, f"{key}.healthy")
    ratio_spec = {case: Field(dict) for case in cases}
    ratios = check(c["ratios"], ratio_spec, file, f"{key}.ratios")
    ratios = {case: _grid(t, names, features, file, f"{key}.ratios.{case}")
              for case, t in ratios.items()}

    pos = {"type": float, "minimum": 0.0, "exclusive": True}
    th_spec = {"band": Field(str), "feature": Field(str),
               "alert_ratio": Field(float, minimum=1.0), "danger_ratio": Field(float, minimum=1.0),
               "alert": Field(**pos), "danger": Field(**pos)}
    thresholds = []
    for i, t in enumerate(_items(c["thresholds"], th_spec, file, f"{key}.thresholds")):
        k = f"{key}.thresholds[{i}]"
        _one_of(t["band"], names, file, f"{k}.band")
        _one_of(t["feature"], features, file, f"{k}.feature")
        if t["danger_ratio"] < t["alert_ratio"]:
            raise ProfileError(f"danger_ratio must be >= alert_ratio ({t['alert_ratio']:g})",
                               file, f"{k}.danger_ratio")
        if t["danger"] < t["alert"]:
            raise ProfileError(f"danger must be >= alert ({t['alert']:g})", file, f"{k}.danger")
        thresholds.append(Threshold(**t))
    if len({(t.band, t.feature) for t in thresholds}) != len(thresholds):
        raise ProfileError("a band feature has more than one threshold", file,
                           f"{key}.thresholds")
    return healthy, ratios, tuple(thresholds)


def _axis(values: list, file: str | None, key: str) -> tuple[float, ...]:
    out = []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                math.isfinite(v) and v >= 0) or (out and not v > out[-1]):
            raise ProfileError(f"expected increasing finite numbers >= 0, got {v!r}", file,
                               f"{key}[{i}]")
        out.append(float(v))
    return tuple(out)


def _operating_grid(d: dict, names, features, cases, operation: Operation,
                    file: str | None, key: str) -> OperatingGrid:
    g = check(d, _GRID, file, key)
    speeds = _axis(g["speed_rpm"], file, f"{key}.speed_rpm")
    loads = _axis(g["load_torque_Nm"], file, f"{key}.load_torque_Nm")
    if not (speeds or loads):
        raise ProfileError("expected speeds, loads or both", file, f"{key}.speed_rpm")
    width = max(len(loads), 1)
    n = max(len(speeds), 1) * width
    if len(g["points"]) != n:
        raise ProfileError(f"expected {n} points (one per speed and load), got "
                           f"{len(g['points'])}", file, f"{key}.points")
    points = []
    for i, pt in enumerate(_items(g["points"], _POINT, file, f"{key}.points")):
        k = f"{key}.points[{i}]"
        for axis, index, coord in ((speeds, i // width, "speed_rpm"),
                                   (loads, i % width, "load_torque_Nm")):
            if axis and not math.isclose(pt[coord], axis[index], rel_tol=1e-9):
                raise ProfileError(f"expected {axis[index]:g} (the grid's {coord} of this "
                                   f"point), got {pt[coord]!r}", file, f"{k}.{coord}")
        points.append(OperatingPoint(pt["speed_rpm"], pt["load_torque_Nm"],
                                     *_tables(pt, names, features, cases, file, k)))
    return OperatingGrid(speeds, loads, tuple(points),
                         (operation.speed_rpm, operation.load_torque))


def _ranges(table: dict, file: str | None, key: str) -> None:
    """``{"section.key": [low, high]}`` with finite numbers, low < high."""
    for name, bounds in table.items():
        ok = (isinstance(bounds, list) and len(bounds) == 2
              and all(isinstance(b, (int, float)) and not isinstance(b, bool)
                      and math.isfinite(b) for b in bounds) and bounds[0] < bounds[1])
        if not ok:
            raise ProfileError(f"expected [low, high] of finite numbers, low < high, got "
                               f"{bounds!r}", file, f"{key}.{name}")


def _from_dict(d: dict, file: str | None) -> Profile:
    if not isinstance(d, dict):
        raise ProfileError(f"expected a JSON object, got {type(d).__name__}", file)
    schema = d.get("schema")
    if schema not in SCHEMAS:
        raise ProfileError(f"expected schema {SCHEMA!r} (or the older {SCHEMAS[0]!r}), got "
                           f"{schema!r}", file, "schema")
    if schema != SCHEMA:
        prov = d.get("provenance")
        newer = ["operation"] * ("operation" in d) + [
            f"provenance.{k}" for k in ("grid_duration", "uncertainty")
            if isinstance(prov, dict) and k in prov] + [
            f"channels.{n}.{k}" for n, ch in (d.get("channels") or {}).items()
            if isinstance(ch, dict) for k in _NEWER_CHANNEL_KEYS if k in ch]
        if newer:
            raise ProfileError(f"needs schema {SCHEMA!r}, the file says {schema!r}", file,
                               newer[0])
    top = check(d, _TOP, file)
    if top["provenance"]["uncertainty"] is not None:
        _ranges(top["provenance"]["uncertainty"]["parameters"], file,
                "provenance.uncertainty.parameters")
    operation = None
    if top["operation"] is not None:
        o = top["operation"]
        operation = Operation(o["z1"], o["z2"], o["speed_rpm"], o["load_torque_Nm"])
    if top["hop"] > top["window"]:
        raise ProfileError(f"hop must not exceed window ({top['window']:g} s)", file, "hop")
    cases = top["cases"]
    for i, c in enumerate(cases):
        if not isinstance(c, str) or not c:
            raise ProfileError(f"expected a case name, got {c!r}", file, f"cases[{i}]")
    if len(set(cases)) != len(cases):
        raise ProfileError("case names must not repeat", file, "cases")
    if not top["channels"]:
        raise ProfileError("expected at least one channel", file, "channels")
    channels = {name: _channel(name, ch, tuple(cases), operation, file)
                for name, ch in top["channels"].items()}
    return Profile(Provenance(**top["provenance"]), top["wavelet"], top["band_signal"],
                   top["window"], top["hop"], tuple(cases), channels, operation)


def from_dict(d: dict, file: str | None = None) -> Profile:
    """Validate a profile's JSON form and build it.

    Raises
    ------
    ProfileError
        Naming ``file`` and the dotted key that is wrong.
    """
    return _wrap(_from_dict, d, file)


def loads(text: str, file: str | None = None) -> Profile:
    """Parse a profile from JSON text."""
    return from_dict(_wrap(parse_json, text, file), file)


def load_profile(path: str | Path) -> Profile:
    """Read and validate the thresholds profile at ``path``."""
    return from_dict(_wrap(load_json, path), str(path))


def builtin_profile() -> Profile:
    """The profile computed for the paper's rig, shipped with the package."""
    name = f"monitor/data/{_BUILTIN}"
    try:
        text = resources.files("monitor").joinpath("data", _BUILTIN).read_text()
    except FileNotFoundError:
        raise ProfileError("the built-in profile is not installed", name) from None
    return loads(text, name)


def uniform_profile(healthy: Mapping[str, tuple[str, float, int, np.ndarray]], *,
                    seconds: float, alert_ratio: float, danger_ratio: float, band_signal: str,
                    window: float, hop: float, wavelet: str = "db5",
                    date: str = "") -> Profile:
    """A profile for a rig without a model: the same ratios on every band feature.

    Parameters
    ----------
    healthy : mapping
        Channel name -> ``(kind, fs, levels, levels_array)`` with the measured healthy level
        of every band feature, ``(levels + 1, 3)`` in band and `FEATURES` order.
    seconds : float
        Stream time the healthy levels were measured over, s.
    alert_ratio, danger_ratio : float
        Alert and danger as multiples of the healthy level (or of a learned baseline).
    band_signal, window, hop, wavelet
        The pipeline configuration the levels were measured with.

    The profile has no defect cases, so alarms name no likely defect.
    """
    from monitor import __version__

    channels = {}
    for name, (kind, fs, levels, grid) in healthy.items():
        names = band_names(levels)
        grid = np.asarray(grid, dtype=float)
        levels_of = {b: {f: float(grid[i, j]) for j, f in enumerate(FEATURES)}
                     for i, b in enumerate(names)}
        thresholds = tuple(Threshold(b, f, alert_ratio, danger_ratio, alert_ratio * v,
                                     danger_ratio * v)
                           for b, row in levels_of.items() for f, v in row.items() if v > 0)
        channels[name] = ChannelProfile(
            name, kind, float(fs), int(levels), "m/s^2" if kind == "vs" else "V", FEATURES,
            levels_of, {}, thresholds, tuple(Sensitivity(t.band, t.feature, 0.0)
                                             for t in thresholds), (), ())
    # dt: the sample period of the fastest channel, where a model profile gives its step
    prov = Provenance(rig="uniform", rig_sha256="", package_version=__version__, seed=0,
                      date=date, duration=float(seconds), transient=0.0,
                      dt=1.0 / max(fs for _, fs, _, _ in healthy.values()),
                      aggregate="measured healthy levels", noise_margin=alert_ratio,
                      dynamic_range_db=300.0)  # every band kept
    return Profile(prov, wavelet, band_signal, float(window), float(hop), (), channels)
