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
from test_router import lab  # noqa: F401 - the example lab router on tcp/127.0.0.1, a fixture

from monitor.console.users import check_password, hash_password
from monitor.net import free_port
from monitor.outputs import Journal, Outputs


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


def test_with_operator_sessions_a_router_lets_through_the_commands_of_the_operator_logged_in(
        tmp_path, lab):  # noqa: F811
    """The lab's router (examples/lab-router.json5) lets alice alone put on …/ack/alice: the
    console's own login (the viewer "fleet") could not give her commands."""
    users = tmp_path / "users.toml"
    users.write_text(f'[users.alice]\npassword = "{hash_password("alice-secret")}"\n'
                     f'[users.mallory]\npassword = "{hash_password("m")}"\noperator = "bob"\n')
    zenoh_file = tmp_path / "console.json5"
    zenoh_file.write_text(json.dumps({
        "mode": "client", "connect": {"endpoints": [lab]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": "fleet", "password": "fleet-secret"}}}}))
    acks = []
    rig = Outputs.from_config({"zenoh": {"mode": "client", "connect": [lab], "listen": [],
                                         "user": "paper-rig", "password": "rig-secret"}},
                              rig="paper-rig", channels=["vs"],
                              journal=Journal(tmp_path / "alarms.jsonl"),
                              on_ack=lambda request: acks.append(request) or [])
    rig.open()
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    consoles = []
    try:
        for sessions in (True, False):
            proc = subprocess.Popen(
                [sys.executable, "-m", "monitor", "console", "--config", str(zenoh_file),
                 "--port", str(port), "--users", str(users)]
                + (["--operator-sessions"] if sessions else []),
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            consoles.append(proc)
            assert proc.stdout.readline().strip() == f"console: {url}"
            opener = urllib.request.build_opener(urllib.request.HTTPCookieProcessor())

            def post(path: str, body: dict, opener=opener):
                request = urllib.request.Request(
                    url + path, data=json.dumps(body).encode(), method="POST",
                    headers={"Content-Type": "application/json"})
                with opener.open(request, timeout=10) as reply:
                    return json.load(reply)

            assert wait_for(lambda: "paper-rig" in [
                r["rig"] for r in json.load(urllib.request.urlopen(url + "api/fleet"))["rigs"]],
                20, proc)
            if sessions:  # bob has no Zenoh login of that password: no console login either
                with pytest.raises(urllib.error.HTTPError) as err:
                    post("api/login", {"user": "mallory", "password": "m"})
                assert err.value.code == 401
                assert "the Zenoh network refused the login of bob" in err.value.read().decode()
            post("api/login", {"user": "alice", "password": "alice-secret"})
            outcome = post("api/command", {"rig": "paper-rig", "command": "ack",
                                           "channel": "vs"})
            if sessions:
                assert outcome["outcome"] == "done" and outcome["by"] == "alice"
                assert [a["by"] for a in acks] == ["alice"]
            else:  # put by the viewer's session in alice's name: the router drops it
                assert outcome["outcome"] == "unanswered"
                assert len(acks) == 1
            status, out = stop(proc)
            assert status == 0, out
    finally:
        for proc in consoles:
            if proc.poll() is None:
                stop(proc)
        rig.close()
        rig.journal.close()
