"""``gearwatch model``."""

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("model", help="(in development)")
    p.set_defaults(func=run)


def run(args) -> int:
    raise GearwatchError("'gearwatch model' is not available yet")
