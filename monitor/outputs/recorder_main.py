"""The recorder process's program (``python -m monitor.outputs.recorder_main``): it connects
back to the monitor, opens the rerun recording and runs the calls the monitor sends, as
`monitor.outputs.recorder` describes."""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
from multiprocessing.connection import Connection

from monitor.portable import STOP_SIGNALS

from .base import OutputContext, OutputError

log = logging.getLogger(__name__)

# Niceness added to the recorder's. At 16 + 16 channels it takes half a core; at the same
# priority as the workers it took the core a worker waited for while the other one held the
# interpreter's lock (lag 1.23-1.31 s at 16 + 16; 0.70-1.09 s at 10, and no better at 19).
NICE = 10


def _connect(port: int, token: bytes) -> Connection:
    """In the recorder: connect back to the monitor and prove to be its recorder."""
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.sendall(token)
    return Connection(sock.detach())


def _lower_priority() -> None:
    """Let the monitor's channels have the cores first (`NICE`)."""
    if hasattr(os, "nice"):
        os.nice(NICE)
    else:  # Windows: priority classes, not niceness
        import psutil

        if hasattr(psutil, "BELOW_NORMAL_PRIORITY_CLASS"):
            psutil.Process().nice(psutil.BELOW_NORMAL_PRIORITY_CLASS)


def _serve(conn: Connection) -> None:
    """The recorder process: open the recording, then run the calls the monitor sends."""
    name, key, rig, channels, options, url, (level, formatter) = conn.recv()
    _lower_priority()
    for sig in STOP_SIGNALS:  # the monitor closes the recorder itself
        signal.signal(sig, signal.SIG_IGN)
    handler = logging.StreamHandler()
    if formatter is not None:
        handler.setFormatter(formatter)
    logging.basicConfig(level=level, handlers=[handler])
    from .rerun import RerunOutput  # here: the monitor's side needs no recording

    out = RerunOutput(name, OutputContext(rig, channels), key=key,
                      **{**options, "process": False})
    out.url = url
    try:
        out._start(options["path"])
    except OutputError as exc:
        conn.send(("error", str(exc)))
        return
    conn.send(("open",))
    try:
        while True:
            try:
                calls = conn.recv()
            except EOFError:  # the monitor is gone: keep what was recorded
                break
            if _run(out, calls):
                break
    finally:
        out._end()
    try:
        conn.send(("closed",))
    except OSError:
        pass


def _run(out, calls: list[tuple[str, tuple]]) -> bool:
    """Run a batch of calls on the output; True at the close."""
    for method, args in calls:
        if method == "close":
            return True
        try:
            getattr(out, method)(*args)
        except Exception:  # noqa: BLE001 - one bad call must not end the recording
            log.exception("%s failed", method)
    return False


if __name__ == "__main__":
    _serve(_connect(int(sys.argv[1]), bytes.fromhex(sys.stdin.readline())))
