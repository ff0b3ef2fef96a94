"""``gearwatch router``: a Zenoh router for a lab's rigs, fleet views and operators."""

from __future__ import annotations

import threading
from pathlib import Path

from monitor.errors import GearwatchError
from monitor.fleet.router import DEFAULT_LISTEN, router_config, zenoh_error
from monitor.portable import on_stop


def add_parser(sub) -> None:
    p = sub.add_parser(
        "router", help="run a Zenoh router that rig daemons and fleet views connect to",
        description="Run Zenoh's own router in this process: rig daemons in client mode "
        "('mode = \"client\"', 'connect') and 'gearwatch fleet' reach each other through it. "
        "Without --config it listens on 127.0.0.1 only; a lab's router (TLS, logins, access "
        "control) is a Zenoh JSON5 file, e.g. examples/lab-router.json5. SIGTERM or Ctrl-C "
        "stops it.")
    p.add_argument("--config", type=Path, metavar="FILE.json5",
                   help="Zenoh configuration of the router (its mode is set to router)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to accept on (repeatable; default {DEFAULT_LISTEN}, or "
                   "the file's)")
    p.set_defaults(func=run)


def run(args) -> int:
    import zenoh

    cfg = router_config(args.listen, args.config)
    stop = threading.Event()
    on_stop(lambda *_: stop.set())
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise GearwatchError(f"cannot start the router: {zenoh_error(exc)}") from None
    with session:
        print(f"gearwatch router {session.info.zid()} listening on "
              f"{cfg.get_json('listen/endpoints')}", flush=True)
        stop.wait()
    return 0
