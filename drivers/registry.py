"""`open_source(kind, **options)`: the backend registry, like ``can.Bus(interface=...)``.

Built-in kinds are listed in `BUILTIN`; third-party drivers register a `Source` subclass
under the entry-point group ``gearwatch.drivers``.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from .base import Source, SourceConfigError

#: kind -> "module:Class", imported on first use so a missing optional peer costs nothing.
BUILTIN: dict[str, str] = {
    "replay": "drivers.replay:ReplaySource",
    "simulated": "drivers.simulated:SimulatedSource",
    "mtx1054": "drivers.mtx1054:MTX1054Source",
    "pocket_ae2": "drivers.pocket_ae2:PocketAE2Source",
}

ENTRY_POINT_GROUP = "gearwatch.drivers"


def available_kinds() -> list[str]:
    """Names of every built-in and installed driver."""
    return sorted(set(BUILTIN) | {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def source_class(kind: str) -> type[Source]:
    """The `Source` subclass registered under ``kind``."""
    if kind in BUILTIN:
        module, _, name = BUILTIN[kind].partition(":")
        return getattr(importlib.import_module(module), name)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == kind:
            return ep.load()
    raise SourceConfigError(
        f"unknown source kind {kind!r}; available: {', '.join(available_kinds())}")


def open_source(kind: str, **options) -> Source:
    """Create and open the source of the given ``kind`` with its ``options``."""
    return source_class(kind)(**options).open()
