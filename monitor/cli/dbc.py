"""``gearwatch dbc``: print the DBC file describing the CAN frames."""

from __future__ import annotations

import sys
from pathlib import Path

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "dbc",
        help="print the DBC file of the CAN frames",
        description="Print the DBC file describing gearwatch's CAN frames "
        "(alarm, alarm threshold, channel state, operating point, heartbeat).",
    )
    p.add_argument(
        "-o",
        "--output",
        metavar="FILE",
        type=Path,
        help="write the DBC to FILE instead of standard output",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from monitor.outputs.can import dbc_text

    text = dbc_text()
    if args.output is None:
        sys.stdout.write(text)
        return 0
    try:
        args.output.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise GearwatchError(f"{args.output}: cannot write the DBC: {exc.strerror}") from None
    return 0
