"""A throwaway PostgreSQL server from the operating system's packages, on 127.0.0.1 only.

What the tests and `gearwatch bench trends` run the PostgreSQL store against: ``initdb`` in a
temporary folder, then ``pg_ctl`` on a free port of the loopback address and no Unix socket,
trust logins for the user ``gearwatch``. The server refuses to run as root, so under root it
runs as the ``postgres`` account the package makes (Windows has no root: it runs as whoever
runs the tests, from the EDB installer's ``%ProgramFiles%/PostgreSQL/<version>/bin`` or
``PATH``). Every wait is bounded.

Examples
--------
>>> with TemporaryPostgres() as pg:          # doctest: +SKIP
...     store = PostgresStore(pg.url)
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from monitor import portable
from monitor.errors import GearwatchError
from monitor.net import free_port

#: Seconds any start or stop may take.
TIMEOUT = 60


class PostgresMissing(GearwatchError):
    """No PostgreSQL server can be run here; the message says why."""


def binaries() -> Path:
    """The folder of ``initdb``, ``pg_ctl`` and ``postgres``: the newest of Debian's
    ``/usr/lib/postgresql/<version>/bin`` (on Windows the installer's
    ``%ProgramFiles%/PostgreSQL/<version>/bin``), else the one on ``PATH``."""
    if portable.WINDOWS:
        pattern = str(Path(os.environ.get("ProgramFiles", "C:/Program Files"), "PostgreSQL",
                           "*", "bin", "pg_ctl.exe"))
    else:
        pattern = "/usr/lib/postgresql/*/bin/pg_ctl"
    found = sorted(glob.glob(pattern),
                   key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0)
    pg_ctl = found[-1] if found else shutil.which("pg_ctl")
    if pg_ctl is None or not Path(pg_ctl).with_stem("initdb").exists():
        raise PostgresMissing("no PostgreSQL server binaries (initdb, pg_ctl): install the "
                              "'postgresql' package (apt-get install -y postgresql)")
    return Path(pg_ctl).parent


class TemporaryPostgres:
    """A PostgreSQL server in a temporary data folder, on ``127.0.0.1:<port>``.

    Parameters
    ----------
    port : int, optional
        Default: a free one.

    Attributes
    ----------
    url : str
        ``postgresql://gearwatch@127.0.0.1:<port>/postgres``.
    """

    def __init__(self, port: int | None = None):
        self.bin = binaries()
        self.port = port or free_port()
        self.url = f"postgresql://gearwatch@127.0.0.1:{self.port}/postgres"
        self._user = None
        if hasattr(os, "geteuid") and os.geteuid() == 0:  # POSIX only: Windows has no root
            import pwd

            try:
                self._user = pwd.getpwnam("postgres")
            except KeyError:
                raise PostgresMissing("PostgreSQL does not run as root and there is no "
                                      "'postgres' account to run it as") from None
        self.folder = Path(tempfile.mkdtemp(prefix="gearwatch-pg-"))
        self.data = self.folder / "data"
        self.log = self.folder / "server.log"
        if self._user is not None:
            os.chown(self.folder, self._user.pw_uid, self._user.pw_gid)

    def _run(self, tool: str, *args: str) -> None:
        try:
            subprocess.run([str(self.bin / tool), *args], cwd=self.folder, check=True,
                           capture_output=True, text=True, encoding="utf-8",
                           errors="replace", timeout=TIMEOUT,
                           user=self._user.pw_uid if self._user else None)
        except subprocess.CalledProcessError as exc:
            tail = (exc.stderr or exc.stdout or "").strip().splitlines()[-1:]
            log = self.log.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-1:] \
                if self.log.exists() else []
            raise PostgresMissing(f"{tool} failed: {' '.join(tail + log)}") from None
        except subprocess.TimeoutExpired:
            raise PostgresMissing(f"{tool} took more than {TIMEOUT} s") from None

    def start(self) -> TemporaryPostgres:
        """Start the server (made on the first start) and wait until it accepts connections."""
        if not self.data.exists():
            self._run("initdb", "-D", str(self.data), "-U", "gearwatch", "--auth=trust", "-E",
                      "UTF8", "--no-sync", "--no-instructions")
        options = (f"-c listen_addresses=127.0.0.1 -p {self.port} "
                   "-c unix_socket_directories=''")
        self._run("pg_ctl", "start", "-D", str(self.data), "-l", str(self.log), "-w", "-t",
                  str(TIMEOUT), "-o", options)
        return self

    def stop(self) -> None:
        """Stop the server (fast shutdown: sessions are cut, committed data is kept)."""
        if (self.data / "postmaster.pid").exists():
            self._run("pg_ctl", "stop", "-D", str(self.data), "-m", "fast", "-w", "-t",
                      str(TIMEOUT))

    def __enter__(self) -> TemporaryPostgres:
        try:
            return self.start()
        except BaseException:
            shutil.rmtree(self.folder, ignore_errors=True)
            raise

    def __exit__(self, *exc) -> None:
        try:
            self.stop()
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)
