"""``gearwatch view``."""

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="(in development)")
    p.set_defaults(func=run)


def run(args) -> int:
    raise GearwatchError("'gearwatch view' is not available yet")
