"""``gearwatch replay``."""

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="(in development)")
    p.set_defaults(func=run)


def run(args) -> int:
    raise GearwatchError("'gearwatch replay' is not available yet")
