"""``gearwatch demo``."""

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="(in development)")
    p.set_defaults(func=run)


def run(args) -> int:
    raise GearwatchError("'gearwatch demo' is not available yet")
