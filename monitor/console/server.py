"""The console served by uvicorn on a thread of its own: on 127.0.0.1 unless told otherwise,
over TLS when given a certificate."""

from __future__ import annotations

import asyncio
import ipaddress
import socket
import ssl
import threading
from pathlib import Path

import uvicorn

from monitor.errors import GearwatchError
from monitor.net import port_check_option


def loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is reached from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class ConsoleServer:
    """``app`` on ``host:port`` (port 0: any free one, see `url`).

    Parameters
    ----------
    app : ASGI application
    host : str
    port : int
    certificate, key : Path, optional
        PEM files: served over HTTPS.
    """

    def __init__(self, app, host: str = "127.0.0.1", port: int = 0,
                 certificate: Path | None = None, key: Path | None = None):
        self.host, self.tls = host, certificate is not None
        # the socket is bound here, so a port in use is the caller's error at once
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_STREAM)
        try:
            # as every server here: a port in TIME_WAIT is free, a listening one is not
            self._socket.setsockopt(socket.SOL_SOCKET, port_check_option(), 1)
            self._socket.bind((host, port))
            self._socket.listen(128)  # connections wait from now on, before uvicorn serves
        except OSError as exc:
            self._socket.close()
            raise GearwatchError(f"cannot serve the console on {host}:{port}: "
                                 f"{exc.strerror}") from None
        self.port = self._socket.getsockname()[1]
        config = uvicorn.Config(app, log_level="warning", access_log=False,
                                ssl_certfile=certificate, ssl_keyfile=key,
                                timeout_graceful_shutdown=1)
        try:
            config.load()  # a certificate that does not load is told now, not on a thread
        except (OSError, ssl.SSLError) as exc:
            self._socket.close()
            raise GearwatchError(f"cannot serve HTTPS with {certificate} and {key}: "
                                 f"{exc}") from None
        self._server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{'https' if self.tls else 'http'}://{host}:{self.port}/"

    def start(self) -> ConsoleServer:
        def serve() -> None:
            asyncio.run(self._server.serve(sockets=[self._socket]))

        self._thread = threading.Thread(target=serve, name="console-web", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self._socket.close()


class Console:
    """The console over a fleet view's watcher: its hub, its application and its server.

    Parameters
    ----------
    fleet : monitor.fleet.state.Fleet
    session : zenoh.Session
        The watcher's (`monitor.fleet.watch.Watcher.session`).
    host, port, certificate, key
        See `ConsoleServer`.
    logins : monitor.console.users.Logins, optional
    open_session : callable, optional
        See `monitor.console.app.console_app`.
    timeout : float
        Wait for a query's replies and a command's outcome, s.
    """

    def __init__(self, fleet, session, host: str = "127.0.0.1", port: int = 0,
                 logins=None, certificate: Path | None = None, key: Path | None = None,
                 open_session=None, timeout: float = 2.0):
        from .app import console_app
        from .hub import Hub

        self.hub = Hub(fleet, session, timeout)
        try:
            app = console_app(self.hub, logins, secure=certificate is not None,
                              open_session=open_session)
            self.server = ConsoleServer(app, host, port, certificate, key)
        except BaseException:
            self.hub.close()
            raise
        self.logins = logins

    @property
    def url(self) -> str:
        return self.server.url

    def start(self) -> Console:
        self.server.start()
        return self

    def stop(self) -> None:
        self.server.stop()
        if self.logins is not None:
            self.logins.close()
        self.hub.close()
