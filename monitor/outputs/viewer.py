"""rerun's viewers run as programs of their own: the ``rerun`` command of the installed SDK,
and its web viewer served over HTTP (`WebViewer`) for ``gearwatch view --web`` and the rerun
output's ``serve_web``."""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

from monitor import portable
from monitor.errors import GearwatchError
from monitor.net import check_bind, url_host


def rerun_command() -> list[str]:
    """The ``rerun`` program of the installed rerun-sdk, which reads what this version writes:
    its binary itself where found, so that a signal reaches the server and not a wrapper."""
    import rerun_cli

    name = "rerun.exe" if portable.WINDOWS else "rerun"
    binary = Path(os.environ.get("RERUN_CLI_PATH") or Path(rerun_cli.__file__).with_name(name))
    return [str(binary)] if binary.is_file() else [portable.python(), "-m", "rerun"]


def _die_with_parent() -> None:
    """In a child process: be sent SIGTERM when the thread that started it ends (Linux's
    PR_SET_PDEATHSIG), so a monitor killed outright leaves no server holding its ports."""
    ctypes.CDLL(None).prctl(1, signal.SIGTERM)


class WebViewer:
    """rerun's web viewer served over HTTP by a rerun process of its own, until `stop`.

    The SDK's own ``rr.serve_web_viewer`` listens on every interface; the ``rerun`` command
    takes ``--bind``.

    Parameters
    ----------
    source : str
        An ``.rrd`` file, loaded into a gRPC server on ``grpc_port`` that the page reads, or
        the URL of a gRPC server (``rerun+http://…/proxy``) that the page connects to.
    bind : str
        IP address both servers listen on; 127.0.0.1 keeps them to this machine.
    web_port, grpc_port : int
    timeout : float
        How long the servers may take to listen, s.

    Attributes
    ----------
    url : str
        The page to open: the viewer with ``source`` loaded.

    Raises
    ------
    GearwatchError
        The rerun process ended before it listened (its last message says why), or it did not
        listen within ``timeout``.
    """

    def __init__(self, source: str, bind: str = "127.0.0.1", web_port: int = 9090,
                 grpc_port: int = 9876, timeout: float = 30.0):
        host = url_host(bind)
        cmd = [*rerun_command(), "--serve-web", "--bind", bind, "--web-viewer-port",
               str(web_port)]
        ports = [web_port]
        if source.startswith("rerun"):
            proxy = source
        else:
            ports.append(grpc_port)
            cmd += ["--port", str(grpc_port)]
            proxy = f"rerun+http://{host}:{grpc_port}/proxy"
        if not check_bind(bind):  # rerun's gRPC server answers pages from localhost only
            cmd += ["--cors-allow-origin", f"http://{host}:{web_port}"]
        self.url = f"http://{host}:{web_port}/?url={quote(proxy, safe='')}"
        self._log = tempfile.TemporaryFile()
        self.process = subprocess.Popen(
            [*cmd, source], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=self._log, env={**os.environ, "RUST_LOG": "warn"},
            preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        try:
            self._wait("127.0.0.1" if bind == "0.0.0.0" else "::1" if bind == "::" else bind,
                       ports, timeout)
        except BaseException:
            self.stop()
            raise

    def _wait(self, host: str, ports: list[int], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        waiting = list(ports)
        while waiting:
            if self.process.poll() is not None:
                self._log.seek(0)
                lines = self._log.read().decode(errors="replace").strip().splitlines()
                raise GearwatchError(f"the rerun web viewer ended at start: "
                                     f"{lines[-1] if lines else f'exit {self.process.returncode}'}")
            try:
                socket.create_connection((host, waiting[0]), timeout=1.0).close()
                waiting.pop(0)
            except OSError:
                if time.monotonic() > deadline:
                    raise GearwatchError(f"the rerun web viewer did not listen on port "
                                         f"{waiting[0]} within {timeout:g} s") from None
                time.sleep(0.1)

    def wait(self) -> int:
        """Until the rerun process ends; its exit status."""
        return self.process.wait()

    def stop(self) -> None:
        """End the rerun process (safe to call twice)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
