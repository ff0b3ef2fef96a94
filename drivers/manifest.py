"""Sidecar and manifest files: what a recording's channels are and what it shows.

A TOML **sidecar** ``<file>.toml`` beside a recording, or a **manifest** listing several, gives
what a file lacks (sampling rate, channel names, kinds, units, sensitivity) and its labels
(condition, defect, size, onset). Their format, with examples, is in the README, section
"Sidecars and manifests" (`README`); `RECORDING_SPEC` and `MANIFEST_SPEC` check it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from monitor.errors import ConfigError
from monitor.schema import Field, check, load_toml

from .base import CHANNEL_KINDS
from .formats import MAX_FS, MIN_FS

#: Where a person reads the format; errors about a recording's channels point there.
README = "'Sidecars and manifests' in the README"

CONDITIONS = ("healthy", "defect")
#: The defects the model makes signatures of, by the names its recordings are labelled with
#: (``gearwatch model simulate``); a label may name any other ("broken tooth") or none.
DEFECTS = ("tip", "crack", "pitting")

LABEL_SPEC = {
    "condition": Field(str, default=None, choices=CONDITIONS,
                       doc="what the recording shows; a defect's name, size or onset imply "
                       "'defect'"),
    "defect": Field(str, default=None, doc="what the defect is, in any words"),
    "size": Field(float, default=None, minimum=0, exclusive=True, doc="defect size, m"),
    "onset": Field(float, default=None, minimum=0, doc="s from the start of the recording"),
}

CHANNEL_SPEC = {
    "column": Field((str, int), default=None, doc="channel name or position in the file"),
    "name": Field(str, default=None, doc="channel name in Blocks"),
    "kind": Field(str, default=None, choices=CHANNEL_KINDS),
    "units": Field(str, default=None, doc="units after conversion"),
    "scale": Field(float, default=1.0, doc="file value -> volts"),
    "sensitivity": Field(float, default=None, minimum=0, exclusive=True,
                         doc="V per unit of the measurand"),
    "input_range": Field(float, default=None, minimum=0, exclusive=True,
                         doc="± full scale in units"),
    "adc_bits": Field(int, default=None, minimum=1, maximum=32),
    "pulses_per_rev": Field(int, default=None, minimum=1,
                            doc="pulses per shaft revolution of a tacho channel"),
}

RECORDING_SPEC = {
    "fs": Field(float, default=None, minimum=MIN_FS, maximum=MAX_FS, doc="sampling rate, Hz"),
    "labels": Field(dict, default=None, spec=LABEL_SPEC),
    "channels": Field(list, default=None, spec=CHANNEL_SPEC),
}

MANIFEST_SPEC = {
    **RECORDING_SPEC,
    "recordings": Field(list, spec={"file": Field(str, doc="path, relative to the manifest"),
                                    **RECORDING_SPEC}),
}


@dataclass(frozen=True)
class Labels:
    """The ground truth of a recording.

    Attributes
    ----------
    condition : {"healthy", "defect"}
    defect : str or None
        What the defect is, as labelled: one of `DEFECTS` or any other words; None for a
        healthy recording or a defect given no name.
    size : float or None
        Defect size, m.
    onset : float or None
        Time from the start of the recording from which the defect is present, s
        (None for a healthy recording; 0 for a defect throughout).
    """

    condition: str
    defect: str | None = None
    size: float | None = None
    onset: float | None = None

    def defect_at(self, t: float) -> bool:
        """Whether the defect is present at time ``t`` s from the start of the recording."""
        return self.condition == "defect" and t >= self.onset


@dataclass(frozen=True)
class ChannelMap:
    """How one channel of the file becomes a channel of the stream (see `README`)."""

    column: str | int | None = None
    name: str | None = None
    kind: str | None = None
    units: str | None = None
    scale: float = 1.0
    sensitivity: float | None = None
    input_range: float | None = None
    adc_bits: int | None = None
    pulses_per_rev: int | None = None


@dataclass(frozen=True)
class Recording:
    """One recorded file and what its sidecar or manifest says of it."""

    path: Path
    fs: float | None = None
    labels: Labels | None = None
    channels: tuple[ChannelMap, ...] | None = None


def _labels(table: dict | None, file: str, key: str) -> Labels | None:
    if table is None:
        return None
    named = [k for k in ("defect", "size", "onset") if table[k] is not None]
    if table["condition"] is None and not named:
        raise ConfigError("missing; expected one of 'healthy', 'defect' (what the recording "
                          "shows), or the defect's name, size or onset", file,
                          f"{key}.condition")
    if table["condition"] == "healthy":
        if named:
            raise ConfigError("a healthy recording has no defect, size or onset", file,
                              f"{key}.{named[0]}")
        return Labels("healthy")
    name = None if table["defect"] is None else table["defect"].strip()
    if name is not None and not (name and name.isprintable()):
        raise ConfigError(f"expected the defect's name on one line (\"broken tooth\"), or "
                          f"leave the key out, got {table['defect']!r}", file, f"{key}.defect")
    onset = 0.0 if table["onset"] is None else table["onset"]
    return Labels("defect", name, table["size"], onset)


def channel_maps(items: list | None, file: str | None,
                 key: str) -> tuple[ChannelMap, ...] | None:
    """The checked tables of a ``channels`` list (each already checked against
    `CHANNEL_SPEC`); None for None."""
    if items is None:
        return None
    if not items:
        raise ConfigError("expected at least one channel (leave the key out for all)", file, key)
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ConfigError(f"expected a table, got {item!r}", file, f"{key}[{i}]")
        if not (math.isfinite(item["scale"]) and item["scale"] != 0):
            raise ConfigError("expected a finite non-zero number", file, f"{key}[{i}].scale")
        if item["pulses_per_rev"] is not None and item["kind"] != "tacho":
            raise ConfigError("only a tacho channel (kind = \"tacho\") has pulses per "
                              "revolution", file, f"{key}[{i}].pulses_per_rev")
        out.append(ChannelMap(**item))
    names = [c.name or str(c.column) for c in out]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ConfigError(f"channel {dup!r} is listed twice", file, key)
    return tuple(out)


def _recording(table: dict, path: Path, file: str, prefix: str = "") -> Recording:
    join = (lambda k: f"{prefix}.{k}") if prefix else (lambda k: k)
    return Recording(path, table["fs"], _labels(table["labels"], file, join("labels")),
                     channel_maps(table["channels"], file, join("channels")))


def _exists(path: Path, file: str, key: str | None) -> bool:
    """Whether ``path`` exists; a name the system refuses (too long, a NUL) is an error."""
    try:
        path.stat()
    except (FileNotFoundError, NotADirectoryError):
        return False
    except (OSError, ValueError) as exc:  # ValueError: an embedded NUL byte
        raise ConfigError(f"cannot use path {str(path)[:100]!r}: "
                          f"{getattr(exc, 'strerror', None) or exc}", file, key) from None
    return True


def sidecar_path(path: str | Path) -> Path:
    """Where the sidecar of recording ``path`` lives: ``<file>.toml`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".toml")


def load_sidecar(path: str | Path) -> Recording:
    """The recording ``path`` with its sidecar applied (or bare if it has none)."""
    path = Path(path)
    side = sidecar_path(path)
    if not _exists(side, str(side), None):
        return Recording(path)
    table = check(load_toml(side), RECORDING_SPEC, str(side))
    return _recording(table, path, str(side))


def load_manifest(path: str | Path) -> tuple[Recording, ...]:
    """The recordings a manifest lists, with its defaults applied."""
    path = Path(path)
    file = str(path)
    table = check(load_toml(path), MANIFEST_SPEC, file)
    out = []
    for i, item in enumerate(table["recordings"]):
        key = f"recordings[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(f"expected a table, got {item!r}", file, key)
        given = {k: item.get(k) for k in RECORDING_SPEC}
        merged = {k: table[k] if given[k] is None else given[k] for k in RECORDING_SPEC}
        rec_path = (path.parent / item["file"])
        if not _exists(rec_path, file, f"{key}.file"):
            raise ConfigError(f"recording {str(rec_path)!r} not found", file, f"{key}.file")
        out.append(_recording(merged, rec_path, file, key))
    if not out:
        raise ConfigError("expected at least one recording", file, "recordings")
    return tuple(out)


def load(path: str | Path) -> tuple[Recording, ...]:
    """The recordings behind ``path``: a manifest (``.toml``) or a recording and its sidecar."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        return load_manifest(path)
    return (load_sidecar(path),)
