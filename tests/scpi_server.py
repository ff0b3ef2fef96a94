"""A small SCPI oscilloscope on 127.0.0.1 that speaks an MTX 1054 command table.

The server understands every command of the table it is given (placeholders become
parameters), keeps the configured timebase, record length and vertical scales, and answers
the fetch command with a DIF header and an IEEE 488.2 binary block of a known waveform, so a
client's decode can be compared sample for sample with `ScopeServer.expected`. Unknown
commands queue ``-113,"Undefined header"`` for the error query, as an instrument does.

Faults for the tests: `stall_after` (send only that many bytes of the next waveform reply,
then fall silent), `drop_fetches` (close the connection on the next N fetches),
`fetch_reply` (bytes sent instead of the waveform), `errors` (queue entries for the error
query) and `reject` (command names answered with an error).

Examples
--------
>>> with ScopeServer() as scope:                           # doctest: +SKIP
...     src = MTX1054Source(scope.resource, frames=1)
"""

from __future__ import annotations

import re
import socket
import string
import threading
from collections import deque

import numpy as np

from drivers.mtx1054 import load_commands


def _matcher(template: str) -> re.Pattern:
    parts = []
    for literal, field, _, _ in string.Formatter().parse(template):
        parts.append(re.escape(literal))
        if field is not None:
            parts.append(f"(?P<{field}>\\S+?)")
    return re.compile("^" + "".join(parts) + "$", re.IGNORECASE)


class ScopeServer:
    """A threaded SCPI instrument on ``127.0.0.1`` (ephemeral port).

    Parameters
    ----------
    commands : str or Path, optional
        Command table it speaks; default the shipped MTX 1054 table.
    idn : str
        Reply to the identify command.
    timeout : float
        Longest wait of a connection thread for a command, s (bounds shutdown).
    port : int
        TCP port to listen on; 0 for an ephemeral one.
    """

    def __init__(self, commands=None, idn: str = "METRIX,MTX1054,000123,V1.00",
                 timeout: float = 2.0, port: int = 0):
        self.table = load_commands(commands)
        self.idn = idn
        self.timeout = timeout
        model = self.table.model
        self.bits = model["adc_bits"]
        self.points = 1000
        self.seconds_per_div = 0.01
        self.volts_per_div = dict.fromkeys(range(1, model["inputs"] + 1), 1.0)
        self.log: list[str] = []
        self.connections = 0
        self.errors: deque[str] = deque()
        self.reject: set[str] = set()
        self.stall_after: int | None = None
        self.drop_fetches = 0
        self.fetch_reply: bytes | None = None
        self._patterns = []
        for name, tmpl in self.table.commands.items():
            for t in (tmpl if name == "setup" else [tmpl]):
                if t:
                    self._patterns.append((name, _matcher(t)))
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._listener = socket.create_server(("127.0.0.1", port))
        self._listener.settimeout(0.05)
        self.port = self._listener.getsockname()[1]

    @property
    def resource(self) -> str:
        """The raw-socket resource of this server."""
        return f"tcp://127.0.0.1:{self.port}"

    @property
    def visa_resource(self) -> str:
        """The same server as a VISA socket resource."""
        return f"TCPIP0::127.0.0.1::{self.port}::SOCKET"

    # -- the known waveform ------------------------------------------------------------------

    def counts(self, channel: int, points: int | None = None) -> np.ndarray:
        """ADC counts of `channel`'s frame: a sine near full scale plus a small staircase."""
        k = np.arange(self.points if points is None else points)
        half = 2 ** (self.bits - 1)
        wave = np.round((half - 40) * np.sin(2 * np.pi * k / 50 + channel)) + (k % 7) - 3
        return np.clip(wave, -half, half - 1).astype(np.int64)

    def volts_per_count(self, channel: int) -> float:
        return self.volts_per_div[channel] * self.table.model["vertical_divisions"] / 2**self.bits

    def sample_interval(self) -> float:
        return self.seconds_per_div * self.table.model["horizontal_divisions"] / self.points

    def expected(self, channel: int, sensitivity: float) -> np.ndarray:
        """The frame of `channel` in m/s², computed as a client must."""
        return self.counts(channel).astype(np.float64) * self.volts_per_count(channel) \
            / sensitivity

    def waveform_reply(self, channel: int) -> bytes:
        """The complete DIF reply to a fetch of `channel`."""
        dtype = self.table.dtype
        offset = 2 ** (self.bits - 1) if dtype.kind == "u" else 0
        data = (self.counts(channel) + offset).astype(dtype).tobytes()
        length = str(len(data)).encode()
        head = (f"(DIF (VERsion 1999.1)\n"
                f"(DIMension=X (SCALe {self.sample_interval()!r} SIZE {self.points} "
                f"UNITs \"S\"))\n"
                f"(DIMension=Y (SCALe {self.volts_per_count(channel)!r} SIZE {2**self.bits} "
                f"OFFSet {offset} UNITs \"V\"))\n"
                f"DATA(CURVe (").encode()
        return head + b"#" + str(len(length)).encode() + length + data + b")))\n"

    # -- server ----------------------------------------------------------------------------

    def __enter__(self) -> ScopeServer:
        t = threading.Thread(target=self._accept, daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._threads[0].join(timeout=self.timeout)  # no connection starts after this
        for t in self._threads[1:]:
            t.join(timeout=self.timeout)
        self._listener.close()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                self.connections += 1
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            t.start()
            self._threads.append(t)

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        buf = bytearray()
        silent = False
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                if silent:
                    continue
                buf += chunk
                while b"\n" in buf:
                    line, _, rest = bytes(buf).partition(b"\n")
                    buf = bytearray(rest)
                    reply = self._handle(line.decode("ascii").strip())
                    if reply == "drop":
                        conn.shutdown(socket.SHUT_RDWR)
                        return
                    if isinstance(reply, tuple):  # stall: a partial reply, then silence
                        conn.sendall(reply[0])
                        silent = True
                        break
                    if reply is not None:
                        conn.sendall(reply)

    def _handle(self, line: str):
        """Reply bytes, None, "drop" or (partial bytes,) for one command line."""
        self.log.append(line)
        for name, rx in self._patterns:
            m = rx.match(line)
            if m is None:
                continue
            if name in self.reject:
                self.errors.append('-222,"Data out of range"')
                return None
            return self._command(name, m.groupdict())
        self.errors.append('-113,"Undefined header"')
        return None

    def _command(self, name: str, args: dict):
        if name == "identify":
            return (self.idn + "\n").encode()
        if name == "error_query":
            return ((self.errors.popleft() if self.errors else '0,"No error"') + "\n").encode()
        if name == "wait":
            return b"1\n"
        if name == "vertical_scale":
            self.volts_per_div[int(args["channel"])] = float(args["volts_per_div"])
        elif name == "timebase":
            self.seconds_per_div = float(args["seconds_per_div"])
        elif name == "record_length":
            self.points = int(args["points"])
        elif name == "fetch":
            if self.drop_fetches > 0:
                self.drop_fetches -= 1
                return "drop"
            reply = self.fetch_reply or self.waveform_reply(int(args["channel"]))
            if self.stall_after is not None:
                return (reply[: self.stall_after],)
            return reply
        return None
