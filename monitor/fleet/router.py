"""The Zenoh router a lab's rigs, fleet views and operators meet at: its configuration
(`router_config`, run by ``gearwatch router`` and the fleet benchmark), and Zenoh's errors and
files read into one-line messages."""

from __future__ import annotations

import json
import re
from pathlib import Path

from monitor.errors import GearwatchError

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def zenoh_error(exc: Exception) -> str:
    """A Zenoh error on one line, without its Rust source location."""
    return re.sub(r"\s+at /\S+$", "", " ".join(str(exc).split()))


def zenoh_file(file: Path):
    """The Zenoh configuration in ``file``; a `GearwatchError` naming it if Zenoh cannot
    read it."""
    import zenoh

    try:
        return zenoh.Config.from_file(str(file))
    except zenoh.ZError as exc:
        message = zenoh_error(exc)
    raise GearwatchError(f"{file}: not a usable Zenoh configuration: {message}")


def router_config(listen: list[str] | None = None, file: Path | None = None):
    """A router's Zenoh configuration: ``file``'s (if any) in router mode, listening on
    ``listen`` (default: the file's, else `DEFAULT_LISTEN`), without multicast scouting
    unless the file turns it on. Raises `GearwatchError` naming what is wrong."""
    import zenoh

    cfg = zenoh_file(file) if file is not None else zenoh.Config()
    settings = {"mode": "router"}
    if file is None:
        settings["scouting/multicast/enabled"] = False
    if listen or file is None:
        settings["listen/endpoints"] = listen or [DEFAULT_LISTEN]
    for path, value in settings.items():
        try:
            cfg.insert_json5(path, json.dumps(value))
        except zenoh.ZError as exc:
            message = zenoh_error(exc)
            raise GearwatchError(f"Zenoh rejects {value!r} for '{path}': {message}") from None
    return cfg
