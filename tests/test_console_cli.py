"""``gearwatch console`` as people run it: through a router, over HTTPS with logins,
refused beyond loopback without them, SIGTERM."""

from __future__ import annotations

import json
import ssl
import subprocess
import sys
import urllib.error
import urllib.request

import pytest
from test_daemon import wait_for
from test_fleet_watch import start_router, stop
from test_outputs_zenoh import pki  # noqa: F401 - the throwaway CA, a fixture

from monitor.console.users import check_password, hash_password
from monitor.runtime.demo import free_port


def gearwatch(*args: str, stdin: str = "") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "monitor", "console", *args], input=stdin,
                          capture_output=True, text=True, timeout=60)


def test_a_password_hash_for_the_users_file():
    done = gearwatch("--hash-password", stdin="alice-secret\n")
    assert done.returncode == 0
    assert check_password("alice-secret", done.stdout.strip())


@pytest.mark.parametrize("args, message", [
    (("--host", "0.0.0.0"), "--host 0.0.0.0 serves beyond this machine: give --tls-cert"),
    (("--tls-cert", "cert.pem"), "--tls-cert and --tls-key go together"),
    (("--users", "no-such.toml"), "--users no-such.toml: no such file"),
    (("--operator-sessions",), "--operator-sessions needs --users"),
])
def test_a_mistake_on_the_command_line_is_one_line_and_exit_2(args, message):
    done = gearwatch(*args)
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"gearwatch: error: {message}")


def test_the_console_serves_https_with_logins_until_sigterm(tmp_path, pki):  # noqa: F811
    endpoint, port = f"tcp/127.0.0.1:{free_port()}", free_port()
    users = tmp_path / "users.toml"
    users.write_text(f'[users.alice]\npassword = "{hash_password("alice-secret")}"\n')
    key, certificate = pki["monitor"]
    router = start_router(endpoint)
    console = subprocess.Popen(
        [sys.executable, "-m", "monitor", "console", "--connect", endpoint, "--port", str(port),
         "--users", str(users), "--tls-cert", certificate, "--tls-key", key],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    trust = ssl.create_default_context(cafile=pki["ca"][1])
    url = f"https://127.0.0.1:{port}/"

    def post(path: str, body: dict):
        request = urllib.request.Request(url + path, data=json.dumps(body).encode(),
                                         method="POST",
                                         headers={"Content-Type": "application/json"})
        return urllib.request.urlopen(request, timeout=10, context=trust)

    try:
        assert console.stdout.readline().strip() == f"console: {url}"
        with urllib.request.urlopen(url + "api/me", timeout=10, context=trust) as reply:
            assert json.load(reply) == {"logins": True, "user": None, "operator": None}
        with pytest.raises(urllib.error.HTTPError) as err:
            post("api/login", {"user": "alice", "password": "wrong"})
        assert err.value.code == 401
        with post("api/login", {"user": "alice", "password": "alice-secret"}) as reply:
            cookie = reply.headers["Set-Cookie"]
        assert "HttpOnly" in cookie and "Secure" in cookie and "SameSite=strict" in cookie
        # plain HTTP on the HTTPS port: nothing served
        with pytest.raises((urllib.error.URLError, ConnectionError)):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/me", timeout=10)
        assert wait_for(lambda: console.poll() is None, 0.5)
    finally:
        status, out = stop(console)
        stop(router)
    assert status == 0, out
