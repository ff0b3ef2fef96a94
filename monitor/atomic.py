"""Crash-safe file replacement: a reader finds the old file or the new one, never half."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

MODE = 0o600
"""Permissions of the files written: the monitor's state is its owner's alone."""


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file, fsync, rename, fsync folder).

    The file is readable and writable by its owner only (`MODE`), whatever it was before.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            os.fchmod(fh.fileno(), MODE)  # mkstemp's 0600 is its own choice: say it here
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
