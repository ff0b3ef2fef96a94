"""``gearwatch view FILE.rrd``: open a rerun recording in the rerun viewer."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "view",
        help="open a rerun recording (.rrd) in the viewer",
        description="Open a recording written by 'gearwatch run', 'replay' or "
        "'demo' in the rerun viewer (started as its own process).",
    )
    p.add_argument("file", type=Path, metavar="FILE.rrd", help="the recording")
    p.set_defaults(func=run)


def check_recording(path: Path) -> str:
    """The application id of the recording in ``path``; a `GearwatchError` if it has none."""
    import rerun as rr

    if not path.is_file():
        raise GearwatchError(f"{path}: {'is a folder' if path.is_dir() else 'no such file'}")
    try:
        stores = rr.chunk.RrdReader(str(path)).recordings()
    except (RuntimeError, ValueError) as exc:
        reason = str(exc).removeprefix(f"Failed to read RRD file at {path}: ")
        raise GearwatchError(f"{path}: not a rerun recording ({reason})") from None
    if not stores:
        raise GearwatchError(f"{path}: the file holds no recording")
    return stores[0].application_id


def run(args) -> int:
    app = check_recording(args.file)
    try:
        # the viewer of the installed rerun-sdk, so it reads what this version wrote
        subprocess.Popen(
            [sys.executable, "-m", "rerun", str(args.file)],
            start_new_session=True,
            stdin=subprocess.DEVNULL,
        )
    except OSError as exc:
        raise GearwatchError(f"cannot start the rerun viewer: {exc}") from None
    print(f"opening {args.file} ({app}) in the rerun viewer")
    return 0
