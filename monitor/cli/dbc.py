"""``gearwatch dbc``."""

from monitor.errors import GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser("dbc", help="(in development)")
    p.set_defaults(func=run)


def run(args) -> int:
    raise GearwatchError("'gearwatch dbc' is not available yet")
