"""``gearwatch console``: the operator's console in the browser, over a Zenoh network."""

from __future__ import annotations

import getpass
import json
import sys
import threading
from pathlib import Path

from monitor.errors import GearwatchError
from monitor.portable import on_stop

from .fleet import DEFAULT_WEB_PORT as DEFAULT_PORT
from .fleet import add_session_options, session_config


def add_parser(sub) -> None:
    p = sub.add_parser(
        "console", help="the operator's console in the browser: hall, rigs, trends, alarms",
        description="Serve the operator's console: every rig as a tile of the hall, a rig's "
        "channels against their baselines and limits, a channel's trend from a minute to a "
        "year, the alarm history, and (for users of --users who log in) acknowledge, learn "
        "and forget from the page, sent over Zenoh in the operator's name. Served on "
        "127.0.0.1 unless --host says otherwise, which needs TLS and a users file. "
        "Ctrl-C stops it.")
    add_session_options(p)
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1; another needs --tls-cert, "
                        "--tls-key and --users)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"port to serve on (default {DEFAULT_PORT})")
    p.add_argument("--users", type=Path, metavar="FILE.toml",
                   help="who may log in and give commands (see docs/guide/console.md); without it "
                        "the console only shows")
    p.add_argument("--operator-sessions", action="store_true",
                   help="open a Zenoh session for each login, as its operator with the "
                        "password typed (a router's access control then sees the operator)")
    p.add_argument("--tls-cert", type=Path, metavar="PEM", help="serve HTTPS: certificate")
    p.add_argument("--tls-key", type=Path, metavar="PEM", help="serve HTTPS: private key")
    p.add_argument("--poll", type=float, default=1.0, metavar="S",
                   help="interval of the status query to every rig, s (default 1)")
    p.add_argument("--hash-password", action="store_true",
                   help="read a password (twice) and print its hash for the users file")
    p.set_defaults(func=run)


def _hash_password() -> int:
    from monitor.console.users import hash_password

    if sys.stdin.isatty():
        first, second = getpass.getpass("password: "), getpass.getpass("again: ")
        if first != second:
            raise GearwatchError("the two passwords differ")
    else:
        first = sys.stdin.readline().rstrip("\n")
    if not first:
        raise GearwatchError("an empty password")
    print(hash_password(first))
    return 0


def _check(args) -> None:
    from monitor.console.server import loopback

    if args.poll <= 0:
        raise GearwatchError(f"--poll must be positive, got {args.poll:g}")
    if (args.tls_cert is None) != (args.tls_key is None):
        raise GearwatchError("--tls-cert and --tls-key go together")
    for option, path in (("--tls-cert", args.tls_cert), ("--tls-key", args.tls_key),
                         ("--users", args.users)):
        if path is not None and not path.is_file():
            raise GearwatchError(f"{option} {path}: no such file")
    if not loopback(args.host) and (args.tls_cert is None or args.users is None):
        raise GearwatchError(f"--host {args.host} serves beyond this machine: give --tls-cert "
                             "and --tls-key (HTTPS) and --users (logins), see "
                             "docs/guide/console.md")
    if args.operator_sessions and args.users is None:
        raise GearwatchError("--operator-sessions needs --users (the operators who log in)")


def run(args) -> int:
    if args.hash_password:
        return _hash_password()
    _check(args)
    import zenoh

    from monitor.console.server import Console
    from monitor.console.users import Logins, load_users
    from monitor.fleet.state import Fleet
    from monitor.fleet.watch import Watcher

    from .router import zenoh_error

    logins = Logins(load_users(args.users)) if args.users is not None else None

    def operator_session(operator: str, password: str):
        cfg = session_config(args.connect, args.config)
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(operator))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        return zenoh.open(cfg)

    stop = threading.Event()
    on_stop(lambda *_: stop.set())
    fleet = Fleet()
    try:
        watcher = Watcher(fleet, session_config(args.connect, args.config), poll=args.poll)
    except zenoh.ZError as exc:
        raise GearwatchError(f"cannot open the Zenoh session: {zenoh_error(exc)}") from None
    try:
        console = Console(fleet, watcher.session, args.host, args.port, logins, args.tls_cert,
                          args.tls_key, operator_session if args.operator_sessions else None)
        console.start()
        try:
            print(f"console: {console.url}", flush=True)
            stop.wait()
        finally:
            console.stop()
    finally:
        watcher.close()
    return 0
