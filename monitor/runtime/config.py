"""The daemon configuration (``gearwatch run --config rig.toml``), validated on load.

Layout::

    [rig]
    name = "paper-rig"                 # key prefix on Zenoh: gearwatch/<name>/...
    state_dir = "/var/lib/gearwatch"   # journal, learned baseline, detector state

    [thresholds]
    profile = "builtin"                # a profile JSON (gearwatch model thresholds), or
                                       # "baseline": no model, every band from the baseline
    mode = "learned"                   # "learned": baseline × model ratios; "model": absolute
    baseline_seconds = 10.0            # stream time spent learning each operating bin
    baseline_file = ""                 # stored baselines to load ("" = in state_dir)
    danger_ratio = 2.0                 # profile "baseline": danger at × (and ÷) this

    [detector]
    features = []                      # band features that raise alarms ([]: peak and p2p
                                       # with a model's profile, peak, p2p and rms without)
    false_alarms_per_hour = 0.1        # of a healthy channel, all tests together
    min_shift = 0.05                   # smallest lasting change the CUSUM is tuned for
    cusum = true                       # sequential test for small persistent shifts
    hysteresis = 0.05                  # clear at least this fraction back from a limit …
    hysteresis_spreads = 4.0           # … and at least this many of the feature's spreads
    on_delay = 2                       # windows beyond a limit before a level is raised
    off_delay = 3                      # windows back before it is cleared
    latch = false                      # hold alert/danger until acknowledged

    [operating]                        # speed and load bins, see monitor.detection.operating
    speed = "auto"                     # "tacho", "mesh", "none"

    [sources.scope]                    # one acquisition source; any name
    driver = "mtx1054"                 # drivers.open_source kind
    options = { resource = "TCPIP0::10.0.0.5::5025::SOCKET" }

    [channels.vs]                      # one pipeline per channel the sources deliver
    source = "scope"
    profile_channel = ""               # the profile's channel, if named otherwise
    levels = 6
    band_signal = "reconstructed"      # or "coefficients" (MHz AE rates)
    window = 0.2                       # s
    hop = 0.1                          # s

    [health]                           # sensor checks, see monitor.detection.health.SETTINGS_SPEC
    flatline_seconds = 2.0

    [outputs.zenoh]  ...               # see monitor.outputs for each kind's keys
    [outputs.can]    ...
    [outputs.rerun]  ...

Every error names the file, the key and what was expected. Every path in the file is relative
to the file's folder: the state dir, the profile and baseline files, the driver options of
`PATH_OPTIONS`, the outputs' files (`OUTPUT_PATHS`, and the Zenoh output's own). A path that
begins with ``{user_data}`` lies in the user's data folder instead (`USER_DATA`).
"""

from __future__ import annotations

import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import platformdirs
import pywt

from monitor.detection.health import SETTINGS_SPEC as HEALTH
from monitor.detection.operating import SPEC as OPERATING
from monitor.errors import ConfigError
from monitor.events import FEATURES
from monitor.schema import Field, check, load_toml

GEARS = {
    "stages": Field(list, default=[],
                    doc="[driving, driven] teeth of each stage, from the input shaft on"),
    "shaft": Field(int, default=0, minimum=0, maximum=100,
                   doc="shaft whose time-synchronous average is taken (0: input)"),
    "nominal_rpm": Field(float, default=0.0, minimum=0, maximum=1e6,
                         doc="nominal speed of that shaft, rpm (0 = [operating] nominal_rpm, "
                             "or the profile's, through the gear ratio)"),
    "average": Field(int, default=20, minimum=1, maximum=10_000,
                     doc="revolutions in a TSA"),
    "revolutions": Field(int, default=10, minimum=1, maximum=10_000,
                         doc="revolutions between two TSAs; divides average"),
    "harmonics": Field(int, default=3, minimum=1, maximum=50, doc="mesh harmonics used"),
}
RIG = {
    "name": Field(str, doc="rig name, used in Zenoh keys and alarm ids"),
    "state_dir": Field(str, default="gearwatch-state",
                       doc="folder for the journal, baseline and detector state (relative to "
                           "the file; '{user_data}/…' in the user's data folder)"),
    "gears": Field(dict, default={}, spec=GEARS,
                   doc="the gear train, for the order-domain indicators of channels with "
                       "order = true"),
}
THRESHOLDS = {
    "profile": Field(str, default="builtin",
                     doc="'builtin', 'baseline' (no model) or a thresholds profile JSON path"),
    "mode": Field(str, default="learned", choices=("learned", "model")),
    "baseline_seconds": Field(float, default=10.0, minimum=0, exclusive=True,
                              maximum=30 * 86400.0,
                              doc="stream time to learn each operating bin's baseline, s"),
    "baseline_file": Field(str, default="", doc="stored baseline JSON; '' = in state_dir"),
    "danger_ratio": Field(float, default=2.0, minimum=1, exclusive=True, maximum=1e6,
                          doc="profile 'baseline': danger at × and ÷ this of the baseline"),
}
DETECTOR = {
    "features": Field(list, default=[],
                      doc="features that raise alarms ([] = peak, p2p and rms; a model's "
                          "profile gives ratios for peak and p2p, where the paper found RMS "
                          "the least telling, and rms is armed from the baseline, RMS "
                          "being the steadiest of the three)"),
    "false_alarms_per_hour": Field(float, default=0.1, minimum=0, exclusive=True,
                                   maximum=3600, doc="of a healthy channel, all tests"),
    "min_shift": Field(float, default=0.05, minimum=0, exclusive=True, maximum=10,
                       doc="smallest lasting change the CUSUM is tuned for, ratio − 1 (with "
                           "a model's profile, at least half its least ratio − 1 for the "
                           "features it does not rank)"),
    "cusum": Field(bool, default=True, doc="sequential test for small persistent shifts"),
    "hysteresis": Field(float, default=0.05, minimum=0, maximum=0.9),
    "hysteresis_spreads": Field(float, default=4.0, minimum=0, maximum=100,
                                doc="least clearance in spreads of the feature"),
    "on_delay": Field(int, default=2, minimum=1, maximum=1000, doc="windows"),
    "off_delay": Field(int, default=3, minimum=1, maximum=1000, doc="windows"),
    "latch": Field(bool, default=False),
}
SOURCE = {
    "driver": Field(str, doc="acquisition driver kind"),
    "options": Field(dict, default={}, doc="keyword options of the driver"),
}
CHANNEL = {
    "source": Field(str, doc="name of a [sources.*] table"),
    "profile_channel": Field(str, default="",
                             doc="the profile's channel for this one ('' = same name)"),
    "levels": Field(int, default=6, minimum=1, maximum=20),
    "wavelet": Field(str, default="db5", doc="an orthogonal pywt wavelet"),
    "band_signal": Field(str, default="reconstructed", choices=("reconstructed", "coefficients")),
    "window": Field(float, default=0.2, minimum=1e-6, maximum=3600.0, doc="s"),
    "hop": Field(float, default=0.1, minimum=1e-6, maximum=3600.0, doc="s"),
    "queue_blocks": Field(int, default=64, minimum=1, maximum=100_000,
                          doc="bounded queue between source and pipeline, blocks"),
    "order": Field(bool, default=False,
                   doc="also watch the TSA indicators of [rig.gears] as channel "
                       "'<name>.tsa'"),
}

#: Suffix of the channel that carries a channel's order-domain indicators.
ORDER_SUFFIX = ".tsa"
TOP = {
    "rig": Field(dict, spec=RIG),
    "thresholds": Field(dict, default={}, spec=THRESHOLDS),
    "detector": Field(dict, default={}, spec=DETECTOR),
    "sources": Field(dict),
    "channels": Field(dict),
    "health": Field(dict, default={}, spec=HEALTH),
    "operating": Field(dict, default={}, spec=OPERATING),
    "outputs": Field(dict, default={}),
}


#: Options of the built-in drivers that name files.
PATH_OPTIONS = {"replay": ("path",), "pocket_ae2": ("path",), "mtx1054": ("commands",),
                "simulated": ("rig",)}
#: Keys of the outputs' tables, by kind, that name files (Zenoh resolves its own).
OUTPUT_PATHS = {"rerun": ("path",), "can": ("log",)}


#: A path's start that stands for the user's data folder: ``~/.local/share/gearwatch`` on
#: Linux, ``%LOCALAPPDATA%\\gearwatch`` on Windows, ``~/Library/Application Support/gearwatch``
#: on macOS (an example's state kept out of the folder it is read from).
USER_DATA = "{user_data}"


def _user_data(value: str) -> str:
    """``value`` with a leading `USER_DATA` replaced by the user's data folder."""
    if value.startswith(USER_DATA):
        home = platformdirs.user_data_dir("gearwatch", appauthor=False)
        return str(Path(home, value[len(USER_DATA):].lstrip("/\\")))
    return value


def _resolve(base: Path, value):
    """``value`` taken relative to ``base`` when it is a relative path (other values as
    they are)."""
    if isinstance(value, str | Path) and str(value):
        value = _user_data(str(value)) if isinstance(value, str) else value
        if not Path(value).is_absolute():
            return str(base / value)
    return value


def _resolve_paths(top: dict, sources: dict, base: Path) -> None:
    """Make every path of a configuration relative to ``base`` (its file's folder)."""
    th = top["thresholds"]
    if th["profile"] not in ("builtin", "baseline"):
        th["profile"] = _resolve(base, th["profile"])
    th["baseline_file"] = _resolve(base, th["baseline_file"])
    for src in sources.values():
        options = src["options"]
        for key in PATH_OPTIONS.get(src["driver"], ()):
            if key in options:
                options[key] = _resolve(base, options[key])
    for name, table in top["outputs"].items():
        for key in OUTPUT_PATHS.get(table.get("kind", name), ()):
            if key in table:
                table[key] = _resolve(base, table[key])


def _check_wavelet(name: str, file: str | None, key: str) -> None:
    """The streaming DWT needs a discrete orthogonal wavelet that pywt knows."""
    if name not in pywt.wavelist(kind="discrete"):
        raise ConfigError(f"unknown wavelet {name!r}; expected a discrete pywt wavelet such as "
                          "'db5' (pywt.wavelist(kind='discrete'))", file, key)
    if not pywt.Wavelet(name).orthogonal:
        raise ConfigError(f"wavelet {name!r} is not orthogonal; expected one such as 'db5'",
                          file, key)


def _check_folder(path: Path, file: str | None, key: str) -> None:
    """``path`` is a folder, or one can be made there: no part of it is a file."""
    if "\0" in str(path):  # no file system takes it; `os.stat` raises a bare ValueError
        raise ConfigError(f"{str(path)!r} cannot be a folder: it holds a NUL character", file,
                          key)
    for p in (path, *path.parents):
        try:
            mode = p.stat().st_mode
        except (FileNotFoundError, NotADirectoryError):  # a parent is missing or a file
            continue
        except OSError as exc:
            raise ConfigError(f"{str(path)!r} cannot be a folder: {exc.strerror}", file,
                              key) from None
        if not stat.S_ISDIR(mode):
            raise ConfigError(f"{str(path)!r} cannot be a folder: {str(p)!r} is a file", file,
                              key)
        return


@dataclass(frozen=True)
class Config:
    """A validated daemon configuration; tables as dicts with defaults filled in."""

    file: str | None
    rig: dict[str, Any]
    thresholds: dict[str, Any]
    detector: dict[str, Any]
    sources: dict[str, dict[str, Any]]
    channels: dict[str, dict[str, Any]]
    health: dict[str, Any]
    operating: dict[str, Any]
    outputs: dict[str, dict[str, Any]]

    @property
    def monitored(self) -> tuple[str, ...]:
        """Every channel the detector watches: the configured ones, each followed by its
        order channel (``"<name>.tsa"``) where it has ``order = true``."""
        return tuple(n for name, ch in self.channels.items()
                     for n in (name, name + ORDER_SUFFIX)[: 1 + ch["order"]])

    def gear_train(self):
        """The `monitor.dsp.order.GearTrain` of ``[rig.gears]``, None without stages."""
        from monitor.dsp.order import GearTrain

        stages = self.rig["gears"]["stages"]
        return GearTrain.from_table(stages, "rig.gears.stages") if stages else None

    @property
    def state_dir(self) -> Path:
        base = Path(self.file).parent if self.file else Path.cwd()
        return base / _user_data(self.rig["state_dir"])


def from_dict(table: dict, file: str | None = None) -> Config:
    """Validate a parsed configuration table; raises `ConfigError`."""
    top = check(table, TOP, file)
    bad = [f for f in top["detector"]["features"] if f not in FEATURES]
    if bad:
        raise ConfigError(f"expected a list of {', '.join(FEATURES)} ([] for the default), got "
                          f"{top['detector']['features']!r}", file, "detector.features")
    sources = {name: check(t, SOURCE, file, f"sources.{name}")
               for name, t in top["sources"].items()}
    if not sources:
        raise ConfigError("expected at least one [sources.<name>] table", file, "sources")
    channels = {}
    for name, t in top["channels"].items():
        ch = check(t, CHANNEL, file, f"channels.{name}")
        if ch["source"] not in sources:
            raise ConfigError(f"no source named {ch['source']!r}; sources are "
                              f"{', '.join(sources)}", file, f"channels.{name}.source")
        _check_wavelet(ch["wavelet"], file, f"channels.{name}.wavelet")
        ratio = ch["window"] / ch["hop"]
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"window {ch['window']} s must be a whole multiple of hop "
                              f"{ch['hop']} s", file, f"channels.{name}.window")
        learn = top["thresholds"]["baseline_seconds"]
        if top["thresholds"]["mode"] == "learned" and learn < ch["window"]:
            raise ConfigError(f"expected at least the feature window of channel {name!r}, "
                              f"{ch['window']:g} s, got {learn:g}", file,
                              "thresholds.baseline_seconds")
        channels[name] = ch
    if not channels:
        raise ConfigError("expected at least one [channels.<name>] table", file, "channels")
    for kind, t in top["outputs"].items():
        if not isinstance(t, dict):
            raise ConfigError(f"expected a table, got {t!r}", file, f"outputs.{kind}")
    if file is not None:
        top["outputs"] = {k: dict(t) for k, t in top["outputs"].items()}
        sources = {k: {**t, "options": dict(t["options"])} for k, t in sources.items()}
        _resolve_paths(top, sources, Path(file).parent)
    op = top["operating"]
    if op["load_channel"] in channels:
        raise ConfigError(f"the load channel {op['load_channel']!r} has a [channels] table; a "
                          "load channel is read for its mean, not monitored", file,
                          "operating.load_channel")
    cfg = Config(file, top["rig"], top["thresholds"], top["detector"], sources, channels,
                 top["health"], op, top["outputs"])
    _check_folder(cfg.state_dir, file, "rig.state_dir")
    _check_gears(cfg)
    return cfg


def _check_gears(cfg: Config) -> None:
    """``[rig.gears]`` makes a gear train whose shaft exists, wherever a channel needs it."""
    g, file = cfg.rig["gears"], cfg.file
    try:
        train = cfg.gear_train()
    except ValueError as exc:
        raise ConfigError(str(exc), file, "rig.gears.stages") from None
    if g["average"] % g["revolutions"]:
        raise ConfigError(f"expected a whole multiple of revolutions ({g['revolutions']}), "
                          f"got {g['average']}", file, "rig.gears.average")
    for name, ch in cfg.channels.items():
        if not ch["order"]:
            continue
        if train is None:
            raise ConfigError("the order-domain indicators need the gear train: give "
                              "[rig.gears] stages = [[driving, driven], …]", file,
                              f"channels.{name}.order")
        if name + ORDER_SUFFIX in cfg.channels:
            raise ConfigError(f"the name {name + ORDER_SUFFIX!r} is that of this channel's "
                              "order channel", file, f"channels.{name + ORDER_SUFFIX}")
    if train is not None and not g["shaft"] < train.shafts:
        raise ConfigError(f"expected a shaft from 0 to {train.shafts - 1}, got {g['shaft']}",
                          file, "rig.gears.shaft")


def load_config(path: str | Path) -> Config:
    """Read and validate a daemon configuration TOML file."""
    return from_dict(load_toml(path), str(path))
