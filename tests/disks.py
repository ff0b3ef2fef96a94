"""A small filesystem that fills up for real, for the tests of a full state disk."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest


def small_disk(path: Path, size: str = "2m") -> list[str]:
    """Mount a tmpfs of ``size`` on ``path``; skips the test where mounting is not permitted.
    Returns the command that unmounts it."""
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small filesystem here: {mounted.stderr.strip()}")
    return ["umount", "-l", str(path)]


def fill(path: Path) -> None:
    """Write ``path`` until the disk it is on is full, to the last byte it takes."""
    with open(path, "wb", buffering=0) as fh:
        for size in (65536, 4096, 512, 1):
            try:
                while True:
                    fh.write(b"\0" * size)
            except OSError:
                pass
