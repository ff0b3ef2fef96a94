"""``gearwatch view FILE.rrd [--web]``: open a rerun recording in the rerun viewer."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from monitor import portable
from monitor.errors import ConfigError, GearwatchError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "view",
        help="open a rerun recording (.rrd) in the viewer, or in a browser (--web)",
        description="Open a recording written by 'gearwatch run', 'replay' or 'demo' in the "
        "rerun viewer (started as its own process; it needs a display), or with --web serve "
        "rerun's web viewer with the recording loaded and print the address to open in a "
        "browser, until Ctrl-C. From another host, forward both ports over SSH: "
        "ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 rig-pc.",
    )
    p.add_argument("file", type=Path, metavar="FILE.rrd", help="the recording")
    p.add_argument("--web", action="store_true",
                   help="serve the web viewer over HTTP instead of opening a window")
    p.add_argument("--port", type=int, default=9090,
                   help="port of the web viewer's page (default %(default)s)")
    p.add_argument("--grpc-port", type=int, default=9876,
                   help="port the page reads the recording from (default %(default)s)")
    p.add_argument("--bind", default="127.0.0.1", metavar="IP",
                   help="address to listen on (default %(default)s: this machine only); "
                        "another lets every host that reaches the ports see the recording, "
                        "without a login")
    p.set_defaults(func=run)


def check_recording(path: Path) -> str:
    """The application id of the recording in ``path``; a `GearwatchError` if it has none."""
    import rerun as rr

    if not path.is_file():
        raise GearwatchError(f"{path}: {'is a folder' if path.is_dir() else 'no such file'}")
    try:
        stores = rr.chunk.RrdReader(str(path)).recordings()
    except (RuntimeError, ValueError) as exc:
        reason = str(exc).removeprefix(f"Failed to read RRD file at {path}: ")
        raise GearwatchError(f"{path}: not a rerun recording ({reason})") from None
    if not stores:
        raise GearwatchError(f"{path}: the file holds no recording")
    return stores[0].application_id


def run(args) -> int:
    app = check_recording(args.file)
    return serve_web(args, app) if args.web else open_native(args.file, app)


def open_native(path: Path, app: str) -> int:
    """Start the native viewer on ``path`` as its own process."""
    from monitor.outputs.viewer import rerun_command

    if not portable.has_desktop():
        raise GearwatchError(f"no display for the rerun viewer (DISPLAY and WAYLAND_DISPLAY are "
                             f"unset): 'gearwatch view --web {path}' shows it in a browser")
    try:
        # the viewer of the installed rerun-sdk, so it reads what this version wrote; its
        # own server on this machine only (rerun's default is every interface); out of
        # this terminal's session or console group, so that its Ctrl-C leaves the viewer open
        viewer = subprocess.Popen(
            [*rerun_command(), "--bind", "127.0.0.1", str(path)],
            start_new_session=True, stdin=subprocess.DEVNULL,
            creationflags=getattr(subprocess, "CREATE_NEW_PROCESS_GROUP", 0),
        )
    except OSError as exc:
        raise GearwatchError(f"cannot start the rerun viewer: {exc}") from None
    try:
        code = viewer.wait(timeout=2.0)  # a viewer that cannot start says so at once
    except subprocess.TimeoutExpired:
        print(f"opening {path} ({app}) in the rerun viewer")
        return 0
    raise GearwatchError(f"the rerun viewer ended at start (exit status {code}; its own "
                         f"messages above say why); 'gearwatch view --web {path}' shows it in "
                         "a browser")


def serve_web(args, app: str) -> int:
    """Serve the web viewer with ``args.file`` loaded until Ctrl-C."""
    from monitor.net import check_bind, port_in_use
    from monitor.outputs.viewer import WebViewer

    try:
        loopback = check_bind(args.bind)
    except ValueError:
        raise ConfigError(f"expected an IP address such as 127.0.0.1, got {args.bind!r}",
                          key="--bind") from None
    for option, port in (("--port", args.port), ("--grpc-port", args.grpc_port)):
        if not 0 < port < 65536:
            raise ConfigError(f"expected a port from 1 to 65535, got {port}", key=option)
        if port_in_use(args.bind, port):
            raise ConfigError(f"{args.bind}:{port} is in use; choose another port", key=option)
    if args.port == args.grpc_port:
        raise ConfigError("the page and the recording need a port each", key="--grpc-port")
    if not loopback:
        print(f"warning: listening on {args.bind}: every host that reaches ports {args.port} "
              f"and {args.grpc_port} can see this recording, without a login", file=sys.stderr)
    viewer = WebViewer(str(args.file.resolve()), args.bind, args.port, args.grpc_port)
    # SIGTERM (and Ctrl-Break) stops it as Ctrl-C does, and Ctrl-C does even when its
    # starter ignored SIGINT (as a shell does for a command it puts in the background): the
    # server goes too
    portable.on_stop(_interrupt)
    print(f"serving {args.file} ({app}) in rerun's web viewer; open in a browser:\n"
          f"  {viewer.url}\nCtrl-C stops it.", flush=True)
    try:
        code = viewer.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.stop()
    raise GearwatchError(f"the rerun web viewer ended (exit status {code})")


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
