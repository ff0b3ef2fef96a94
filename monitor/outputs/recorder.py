"""The rerun recording in a process of its own (``[outputs.rerun] process = true``).

The rerun SDK does most of its work in Python while it holds the interpreter's lock: encoding
a few hundred series a second into Arrow chunks takes as long as every channel's DSP. In a
process of its own that work runs beside the channels instead of between them. The monitor's
side reduces each signal to its envelope first (`monitor.outputs.rerun.RerunOutput.log_signal`),
so what crosses the pipe is the recording's own points, some 2000 per second and series.

The recorder is a program of its own (``python -m monitor.outputs.recorder_main``), not a fork of
a threaded monitor nor a re-run of its script, and alike on Linux and Windows: it connects
back to a socket the monitor listens on at 127.0.0.1, proves itself with a one-time token that
it read from its standard input, and that connection is the pipe (Windows passes a child no
descriptor but its standard streams).

Calls go down the pipe in order, a batch at a time (up to `BATCH_CALLS` calls, none held
longer than about `BATCH_SECONDS`), and are not answered, but for the start (a sink that cannot
open raises `OutputError` in the monitor, as in-process) and the end (the recording is flushed
before `RecorderProcess.close` returns). A recorder that ended early refuses what follows, and
the alarms it refuses are sent again from the journal when the monitor restarts. The recorder
ignores SIGINT, SIGTERM and Ctrl-Break, which reach a whole process group or console: it ends
when the monitor closes it, or when the pipe closes because the monitor is gone. It runs at a
lower priority (`monitor.outputs.recorder_main.NICE`; on Windows the below-normal class): when
the cores are contended the channels' work, which the recorder can lag behind by a batch or
two, gets them first.
"""

from __future__ import annotations

import hmac
import logging
import pickle
import secrets
import socket
import subprocess
import threading
import time
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler

from monitor.portable import python

from .base import OutputContext, OutputError

log = logging.getLogger(__name__)

START_TIMEOUT = 60.0  # s for the recorder to import rerun and open its sinks
TOKEN_BYTES = 32  # the one-time secret a recorder proves itself with
# Each send costs the monitor a wait for the interpreter's lock after the write: a batch pays
# it once for many calls.
BATCH_CALLS = 256
# Pickle protocol of the batches: numpy pickles an array 5x faster in protocol 5 than in 4,
# `Connection.send`'s own (44 -> 9 us for a call of two 900-point series); `recv` reads both.
PROTOCOL = 5
BATCH_SECONDS = 0.25
CLOSE_TIMEOUT = 120.0  # s for it to flush and close its recording


class RecorderProcess:
    """The monitor's handle on a recorder process.

    Parameters
    ----------
    name, key : str
        The output's name and configuration key, for messages.
    context : OutputContext
        Only its rig and channels cross to the recorder.
    options : dict
        The rerun output's options.
    url : str, optional
        The viewer the recording streams to, when the output spawned one.
    """

    def __init__(self, name: str, key: str, context: OutputContext, options: dict,
                 url: str | None):
        self.name, self.key = name, key
        self._ended = False
        self._process, self._conn = _start(key)
        self._calls: list[tuple[str, tuple]] = []  # not sent yet, oldest first
        self._since = 0.0  # monotonic s the oldest of them came
        self._conn.send((name, key, context.rig, tuple(context.channels), options, url,
                         _logging()))
        reply = self._reply(START_TIMEOUT, "start")
        if reply[0] != "open":
            self._ended = True
            self._conn.close()
            self._process.wait(5.0)
            raise OutputError(reply[1])
        self._lock = threading.Lock()  # the calls held: the workers add, the flusher sends
        self._closing = threading.Event()
        threading.Thread(target=self._flush_held, name=f"rerun-{name}-flush",
                         daemon=True).start()

    def _reply(self, timeout: float, what: str) -> tuple:
        if self._conn.poll(timeout):
            try:
                return self._conn.recv()
            except EOFError:
                pass
        code = self._process.poll()
        return ("error", f"{self.key}: the recording process did not {what} "
                f"({'still running' if code is None else f'exit code {code}'})")

    def send(self, method: str, args: tuple) -> bool:
        """Have the recorder call ``method(*args)``; False once it has ended."""
        with self._lock:
            if self._ended:
                return False
            if not self._calls:
                self._since = time.monotonic()
            self._calls.append((method, args))
            if len(self._calls) >= BATCH_CALLS:
                return self._flush()
            return True

    def _flush(self) -> bool:
        """Send the calls held (with the lock held)."""
        calls, self._calls = self._calls, []
        try:
            self._conn.send_bytes(ForkingPickler.dumps(calls, PROTOCOL))
            return True
        except (OSError, EOFError):
            self._ended = True
            log.error("rerun output %s: the recording process ended (exit code %s); nothing "
                      "more is recorded until the monitor restarts", self.name,
                      self._process.poll())
            return False

    def _flush_held(self) -> None:
        """Thread: send what waits longer than `BATCH_SECONDS`, until the close."""
        while not self._closing.wait(BATCH_SECONDS / 2):
            with self._lock:
                if (self._calls and not self._ended
                        and time.monotonic() - self._since >= BATCH_SECONDS):
                    self._flush()

    def close(self) -> None:
        """Flush and close the recording, and wait for the process to end."""
        self._closing.set()
        with self._lock:
            if not self._ended:
                self._calls.append(("close", ()))
                if self._flush():
                    reply = self._reply(CLOSE_TIMEOUT, "close its recording")
                    if reply[0] != "closed":
                        log.error("%s", reply[1])
            self._ended = True
            self._conn.close()
        try:
            self._process.wait(5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()


def _start(key: str) -> tuple[subprocess.Popen, Connection]:
    """Start a recorder process and take its connection back, or raise `OutputError`."""
    token = secrets.token_bytes(TOKEN_BYTES)
    with socket.create_server(("127.0.0.1", 0)) as listener:
        listener.settimeout(0.5)
        process = subprocess.Popen([python(), "-m", "monitor.outputs.recorder_main",
                                    str(listener.getsockname()[1])],
                                   stdin=subprocess.PIPE)
        try:
            # not in its arguments, which every user of the machine can list
            process.stdin.write(token.hex().encode() + b"\n")
            process.stdin.close()
            deadline = time.monotonic() + START_TIMEOUT
            while time.monotonic() < deadline and process.poll() is None:
                try:
                    sock, _ = listener.accept()
                except TimeoutError:
                    continue
                if _proves(sock, token):
                    sock.settimeout(None)
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    return process, Connection(sock.detach())
                sock.close()  # another program on this machine, not ours
        except BaseException:
            process.kill()
            process.wait()
            raise
    code = process.poll()
    if code is None:
        process.kill()
        process.wait()
    why = f"within {START_TIMEOUT:g} s" if code is None else f"exit code {code}"
    raise OutputError(f"{key}: the recording process did not connect back ({why})")


def _proves(sock: socket.socket, token: bytes) -> bool:
    """Whether what connected to the monitor's socket sends ``token`` first."""
    sock.settimeout(5.0)
    got = b""
    try:
        while len(got) < len(token) and (part := sock.recv(len(token) - len(got))):
            got += part
    except OSError:
        return False
    return hmac.compare_digest(got, token)


def _logging() -> tuple[int, logging.Formatter | None]:
    """The monitor's log level and format, for the recorder's lines to read as its own."""
    root = logging.getLogger()
    formatter = root.handlers[0].formatter if root.handlers else None
    try:
        pickle.dumps(formatter)
    except Exception:  # noqa: BLE001 - a formatter of the embedding program's own
        formatter = None
    return root.getEffectiveLevel(), formatter
