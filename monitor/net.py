"""Ports and addresses on this machine, for the servers the monitor starts."""

from __future__ import annotations

import ipaddress
import socket

from monitor import portable


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def check_bind(bind: str) -> bool:
    """Whether ``bind`` is a loopback address; a `ValueError` if it is no IP address."""
    return ipaddress.ip_address(bind).is_loopback


def port_check_option() -> int:
    """The socket option under which a trial bind fails exactly when a server could not
    listen: SO_REUSEADDR on POSIX, as the servers set it (a port left in TIME_WAIT is free);
    SO_EXCLUSIVEADDRUSE on Windows, where SO_REUSEADDR lets a bind succeed over a listening
    socket and so takes a used port for free."""
    return socket.SO_EXCLUSIVEADDRUSE if portable.WINDOWS else socket.SO_REUSEADDR


def port_in_use(bind: str, port: int) -> bool:
    """Whether a server could not listen on ``bind``:``port`` now."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family) as s:
        s.setsockopt(socket.SOL_SOCKET, port_check_option(), 1)
        try:
            s.bind((bind, port))
        except OSError:
            return True
    return False


def url_host(bind: str) -> str:
    """How a browser names a server listening on ``bind``: the machine's name for every
    interface, else the address itself."""
    host = socket.getfqdn() if bind in ("0.0.0.0", "::") else bind
    return f"[{host}]" if ":" in host else host
