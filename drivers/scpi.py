"""SCPI transports: a raw TCP socket or any VISA resource, with IEEE 488.2 block reads.

`open_transport` picks the link from the resource string: ``tcp://host:port`` is a raw socket
(the LAN port of most oscilloscopes, 5025 by convention); anything else is a VISA resource
opened through pyvisa (``TCPIP0::host::5025::SOCKET``, ``USB0::…::INSTR``, ``ASRL1::INSTR``)
with the pure-Python pyvisa-py backend ``"@py"`` unless told otherwise.

Every failure is a `SourceConnectionError` naming the resource and the command whose reply
was awaited, so a user sees ``tcp://10.0.0.7:5025: no reply to 'TRAC? INT1' within 2 s``.
"""

from __future__ import annotations

import abc
import re
import socket

from .base import SourceConnectionError, SourceFormatError

_TCP = re.compile(r"^tcp://(?P<host>[^:/]+):(?P<port>\d+)/?$")
_VISA_SOCKET = re.compile(r"^TCPIP\d*::(?P<host>[^:]+)::(?P<port>\d+)::SOCKET$", re.IGNORECASE)

#: Upper bound on one text reply, bytes: a longer line is not a SCPI reply.
MAX_LINE = 1 << 16


class Transport(abc.ABC):
    """A message link to one instrument: commands out, text lines and raw bytes in.

    Parameters
    ----------
    resource : str
        The resource as the user wrote it; every error names it.
    timeout : float
        Seconds to wait for any reply before a `SourceConnectionError`.
    """

    def __init__(self, resource: str, timeout: float):
        self.resource = resource
        self.timeout = timeout
        self.command = "connect"  # the command whose reply is awaited, for error messages

    def write(self, command: str) -> None:
        """Send one command line."""
        self.command = command
        self._send((command + "\n").encode("ascii"))

    def query(self, command: str, timeout: float | None = None) -> str:
        """Send ``command`` and return its one-line reply without the terminator."""
        self.write(command)
        return self.read_line(timeout)

    def read_line(self, timeout: float | None = None) -> str:
        """Read up to and without the next ``\\n`` (a trailing ``\\r`` is dropped too)."""
        line = self._read_until(b"\n", MAX_LINE, timeout)
        return line.rstrip(b"\r").decode("ascii", errors="replace")

    def read_until(self, marker: bytes, limit: int) -> bytes:
        """Read bytes up to and without ``marker``; more than ``limit`` bytes is an error."""
        return self._read_until(marker, limit, None)

    def read_block(self, limit: int = 1 << 28) -> bytes:
        """Read one IEEE 488.2 definite-length block ``#<n><len><data>`` after its ``#``.

        The ``#`` itself must already have been consumed (see `read_until`). A block that
        announces more than ``limit`` bytes is refused before any of its data is read.
        """
        n = self.read_exact(1)
        if not n.isdigit() or n == b"0":
            raise SourceFormatError(
                f"reply to {self.command!r} is not a definite-length block: "
                f"'#' followed by {n!r} instead of a digit 1-9", where=self.resource)
        digits = self.read_exact(int(n))
        if not digits.isdigit():
            raise SourceFormatError(
                f"reply to {self.command!r}: block length field {digits!r} is not a number",
                where=self.resource)
        if int(digits) > limit:
            raise SourceFormatError(
                f"reply to {self.command!r} announces a block of {int(digits)} bytes, more "
                f"than the {limit} expected at most", where=self.resource)
        return self.read_exact(int(digits))

    def _read_until(self, marker: bytes, limit: int, timeout: float | None) -> bytes:
        out = bytearray()
        while not out.endswith(marker):
            if len(out) > limit:
                raise SourceFormatError(
                    f"reply to {self.command!r} has no {marker!r} within {limit} bytes",
                    where=self.resource)
            out += self._read_some(1, timeout)
        return bytes(out[: -len(marker)])

    def read_exact(self, n: int, timeout: float | None = None) -> bytes:
        """Read exactly ``n`` bytes."""
        out = bytearray()
        while len(out) < n:
            out += self._read_some(n - len(out), timeout)
        return bytes(out)

    def _lost(self, what: str) -> SourceConnectionError:
        return SourceConnectionError(f"{what} during {self.command!r}", where=self.resource)

    def _timed_out(self, timeout: float | None) -> SourceConnectionError:
        t = self.timeout if timeout is None else timeout
        return SourceConnectionError(f"no reply to {self.command!r} within {t:g} s",
                                     where=self.resource)

    @abc.abstractmethod
    def _send(self, data: bytes) -> None:
        """Send raw bytes."""

    @abc.abstractmethod
    def _read_some(self, n: int, timeout: float | None) -> bytes:
        """Return 1 … ``n`` bytes; raise on timeout or a closed link, never return empty."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the link; safe to call twice."""


class SocketTransport(Transport):
    """SCPI over a raw TCP socket.

    Parameters
    ----------
    resource : str
        ``tcp://host:port`` or ``TCPIP[n]::host::port::SOCKET``.
    timeout : float
        Connect and reply timeout, s.
    """

    def __init__(self, resource: str, timeout: float):
        super().__init__(resource, timeout)
        m = _TCP.match(resource) or _VISA_SOCKET.match(resource)
        if m is None:
            raise SourceConnectionError(
                "not a socket resource; expected tcp://host:port or TCPIP0::host::port::SOCKET",
                where=resource)
        self._buf = bytearray()
        try:
            self._sock = socket.create_connection((m["host"], int(m["port"])), timeout=timeout)
        except OSError as exc:
            raise SourceConnectionError(f"cannot connect: {exc}", where=resource) from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _read_until(self, marker: bytes, limit: int, timeout: float | None) -> bytes:
        # Search the receive buffer instead of reading byte by byte.
        while (i := self._buf.find(marker)) < 0:
            if len(self._buf) > limit:
                raise SourceFormatError(
                    f"reply to {self.command!r} has no {marker!r} within {limit} bytes",
                    where=self.resource)
            self._buf += self._recv(timeout)
        out = bytes(self._buf[:i])
        del self._buf[: i + len(marker)]
        return out

    def _recv(self, timeout: float | None) -> bytes:
        try:
            self._sock.settimeout(self.timeout if timeout is None else timeout)
            chunk = self._sock.recv(1 << 16)
        except TimeoutError:
            raise self._timed_out(timeout) from None
        except OSError as exc:
            raise self._lost(f"connection lost ({exc})") from None
        if not chunk:
            raise self._lost("connection closed by the instrument")
        return chunk

    def _send(self, data: bytes) -> None:
        try:
            self._sock.settimeout(self.timeout)
            self._sock.sendall(data)
        except TimeoutError:
            raise self._timed_out(None) from None
        except OSError as exc:
            raise self._lost(f"connection lost ({exc})") from None

    def _read_some(self, n: int, timeout: float | None) -> bytes:
        if not self._buf:
            self._buf += self._recv(timeout)
        out = bytes(self._buf[:n])
        del self._buf[:n]
        return out

    def close(self) -> None:
        # shutdown wakes a reader blocked in recv on another thread; close alone does not.
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # already disconnected
        self._sock.close()


class VisaTransport(Transport):
    """SCPI over any VISA resource through pyvisa.

    Parameters
    ----------
    resource : str
        A VISA resource name (``TCPIP0::host::5025::SOCKET``, ``USB0::…::INSTR``, ``ASRL1::INSTR``).
    timeout : float
        Reply timeout, s.
    backend : str
        pyvisa backend: ``"@py"`` (pyvisa-py), ``"path/to/def.yaml@sim"`` (pyvisa-sim), or
        ``""`` for the system VISA library.
    """

    def __init__(self, resource: str, timeout: float, backend: str = "@py"):
        super().__init__(resource, timeout)
        import pyvisa

        self._pyvisa = pyvisa
        try:
            self._rm = pyvisa.ResourceManager(backend)
        except (OSError, ValueError, pyvisa.errors.Error) as exc:
            raise SourceConnectionError(f"cannot load VISA backend {backend!r}: {exc}",
                                        where=resource) from None
        try:
            self._inst = self._rm.open_resource(resource, read_termination="\n",
                                                write_termination="", timeout=timeout * 1e3)
        except Exception as exc:  # noqa: BLE001 - pyvisa-py: bare Exception for an unknown host
            self._rm.close()
            raise SourceConnectionError(f"cannot open: {exc}", where=resource) from None
        self._no_delay()

    def _no_delay(self) -> None:
        """Send each command at once: Nagle's algorithm costs ~40 ms per write-then-query."""
        import pyvisa

        try:
            self._inst.set_visa_attribute(pyvisa.constants.ResourceAttribute.tcpip_nodelay, True)
            return
        except Exception:  # noqa: BLE001 - backends differ in what they raise; it is optional
            pass
        # pyvisa-py 0.8 rejects VI_ATTR_TCPIP_NODELAY on sockets; set it on its socket.
        session = getattr(self._rm.visalib, "sessions", {}).get(self._inst.session)
        sock = getattr(session, "interface", None)
        if isinstance(sock, socket.socket):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def read_line(self, timeout: float | None = None) -> str:
        # pyvisa reads a whole message in one call, far faster than byte by byte.
        with self._tmo(timeout):
            line = self._inst.read_raw()
        return line.rstrip(b"\n").rstrip(b"\r").decode("ascii", errors="replace")

    def _send(self, data: bytes) -> None:
        with self._tmo(None):
            self._inst.write_raw(data)

    def _read_some(self, n: int, timeout: float | None) -> bytes:
        with self._tmo(timeout):
            return self._inst.read_bytes(n, break_on_termchar=False)

    def _tmo(self, timeout: float | None):
        return _VisaCall(self, self.timeout if timeout is None else timeout)

    def close(self) -> None:
        try:
            self._inst.close()
        finally:
            self._rm.close()


class _VisaCall:
    """Context of one pyvisa call: set its timeout, turn VISA errors into source errors."""

    def __init__(self, link: VisaTransport, timeout: float):
        self.link, self.timeout = link, timeout

    def __enter__(self):
        self.link._inst.timeout = self.timeout * 1e3
        return self

    def __exit__(self, typ, exc, tb):
        pyvisa = self.link._pyvisa
        if exc is None:
            return False
        if isinstance(exc, pyvisa.errors.VisaIOError):
            if exc.error_code == pyvisa.constants.StatusCode.error_timeout:
                raise self.link._timed_out(self.timeout) from None
            raise self.link._lost(f"VISA error {exc.abbreviation}") from None
        if isinstance(exc, (OSError, pyvisa.errors.InvalidSession)):
            raise self.link._lost(f"connection lost ({exc})") from None
        return False


def open_transport(resource: str, timeout: float = 2.0, transport: str = "auto",
                   backend: str = "@py") -> Transport:
    """Open the link to ``resource``.

    Parameters
    ----------
    resource : str
        ``tcp://host:port`` or a VISA resource name.
    timeout : float
        Connect and reply timeout, s.
    transport : {"auto", "socket", "visa"}
        ``"auto"`` uses a raw socket for ``tcp://`` and pyvisa for everything else;
        ``"socket"`` also takes ``TCPIP0::host::port::SOCKET`` without pyvisa.
    backend : str
        pyvisa backend for the VISA path (see `VisaTransport`).
    """
    if transport == "socket" or (transport == "auto" and resource.startswith("tcp://")):
        return SocketTransport(resource, timeout)
    return VisaTransport(resource, timeout, backend)
