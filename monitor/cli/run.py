"""``gearwatch run``."""

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="(in development)")
    p.set_defaults(func=run)


def run(args) -> int:
    raise GearwatchError("'gearwatch run' is not available yet")
