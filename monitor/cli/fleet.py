"""``gearwatch fleet``: every rig on a Zenoh network, in a live table and the console's pages."""

from __future__ import annotations

import shutil
import threading
from pathlib import Path

from monitor.errors import GearwatchError
from monitor.portable import on_stop

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
DEFAULT_WEB_PORT = 8470


def add_session_options(p) -> None:
    """``--connect`` and ``--config``: the Zenoh session of a view of the rigs
    (`session_config`)."""
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help=f"router or peer to reach (repeatable; default {DEFAULT_CONNECT})")
    p.add_argument("--config", type=Path, metavar="FILE.json5",
                   help="Zenoh configuration to start from (TLS, login: see the README)")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "fleet", help="watch every rig of a Zenoh network: a live table and a web page",
        description="Subscribe to the rigs' alarms through a Zenoh router (or a rig's peer) and "
        "show every rig and channel: state, operating point, active alarms, lag and when it "
        "was last seen. Alarms a rig raised while the link was down are fetched from its "
        "history when it is seen again; none is shown twice. The pages of the console "
        "(gearwatch console), without logins, are served on 127.0.0.1 only. Ctrl-C stops it.")
    add_session_options(p)
    p.add_argument("--web", type=int, default=DEFAULT_WEB_PORT, metavar="PORT",
                   help=f"port of the console's pages on 127.0.0.1, view only (default "
                        f"{DEFAULT_WEB_PORT}; 0: none)")
    p.add_argument("--no-table", action="store_true",
                   help="no terminal table (only the page)")
    p.add_argument("--poll", type=float, default=1.0, metavar="S",
                   help="interval of the status query to every rig, s (default 1)")
    p.set_defaults(func=run)


def session_config(connect: list[str] | None, file: Path | None):
    """The fleet's Zenoh configuration: ``file``'s, or a client of ``connect``."""
    import json

    from monitor.fleet.router import zenoh_file
    from monitor.fleet.watch import client_config

    if file is None:
        return client_config(connect or [DEFAULT_CONNECT])
    cfg = zenoh_file(file)
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(connect))
    return cfg


def run(args) -> int:
    import zenoh
    from rich.console import Console
    from rich.live import Live

    from monitor.console.server import Console as WebConsole
    from monitor.fleet.router import zenoh_error
    from monitor.fleet.state import Fleet
    from monitor.fleet.table import fleet_table
    from monitor.fleet.watch import Watcher

    if args.poll <= 0:
        raise GearwatchError(f"--poll must be positive, got {args.poll:g}")
    cfg = session_config(args.connect, args.config)
    stop = threading.Event()
    on_stop(lambda *_: stop.set())
    fleet = Fleet()
    try:
        watcher = Watcher(fleet, cfg, poll=args.poll)
    except zenoh.ZError as exc:
        raise GearwatchError(f"cannot open the Zenoh session: {zenoh_error(exc)}") from None
    server = None
    try:
        if args.web:
            try:
                server = WebConsole(fleet, watcher.session, port=args.web).start()
            except GearwatchError as exc:
                raise GearwatchError(f"--web {args.web}: {exc}") from None
        # the terminal's width (or $COLUMNS) where rich cannot see one: a pipe, a service
        console = Console(width=shutil.get_terminal_size().columns)
        if server is not None:
            console.print(f"fleet page: {server.url}")
        if args.no_table:
            stop.wait()
        else:
            with Live(fleet_table(fleet.snapshot()), console=console,
                      refresh_per_second=2) as live:
                while not stop.wait(0.5):
                    live.update(fleet_table(fleet.snapshot()))
    finally:
        if server is not None:
            server.stop()
        watcher.close()
    return 0
