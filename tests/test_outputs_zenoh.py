"""Zenoh output against other Zenoh sessions over tcp/ and tls/127.0.0.1."""

from __future__ import annotations

import datetime
import ipaddress
import json
import logging
import queue
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import zenoh
from alarms import make_alarm
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.errors import ConfigError
from monitor.events import Alarm, ChannelState, OperatingPoint
from monitor.net import free_port
from monitor.outputs import Journal, OutputContext, Outputs, create_output
from monitor.outputs.zenoh import beyond_loopback, peer_config
from monitor.runtime.config import from_dict, load_config
from monitor.runtime.rig import RigMonitor


def zenoh_table(port: int) -> dict:
    """The monitor's side: connect to the test's peer, no listening."""
    return {
        "connect": [f"tcp/127.0.0.1:{port}"],
        "listen": [],
        "config": {
            "connect/retry": {
                "period_init_ms": 50,
                "period_max_ms": 200,
                "period_increase_factor": 2,
            }
        },
    }


def alarm(seq: int, channel: str = "vs", **fields):
    return make_alarm(seq, channel, **fields)


class Receiver:
    """A second Zenoh session collecting what the monitor sends."""

    def __init__(self, port: int | None = None, config: zenoh.Config | None = None):
        self.session = zenoh.open(config or peer_config(listen=[f"tcp/127.0.0.1:{port}"]))
        self.samples: queue.Queue = queue.Queue()
        self.sub = self.session.declare_subscriber(
            "gearwatch/paper/**",
            lambda s: self.samples.put((str(s.key_expr), json.loads(s.payload.to_bytes()))),
        )

    def take(self, n: int, key_suffix: str, timeout: float = 10.0) -> list[dict]:
        out, deadline = [], time.monotonic() + timeout
        while len(out) < n and time.monotonic() < deadline:
            try:
                key, value = self.samples.get(timeout=0.1)
            except queue.Empty:
                continue
            if key.endswith(key_suffix):
                out.append(value)
        return out

    def replies(self, selector: str) -> list[tuple[bool, object]]:
        """``(ok, JSON)`` of every reply to ``selector``."""
        return [
            (r.ok is not None, json.loads((r.ok or r.err).payload.to_bytes()))
            for r in self.session.get(selector, timeout=5.0)
        ]

    def query(self, selector: str) -> list:
        return [value for ok, value in self.replies(selector) if ok]

    def close(self):
        self.sub.undeclare()
        self.session.close()


def deliver_all(outs: Outputs, timeout: float = 15.0) -> int:
    deadline = time.monotonic() + timeout
    while (pending := outs.poll()) and time.monotonic() < deadline:
        time.sleep(0.05)
    return pending


def wait_until(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.05)
    return predicate()


@pytest.fixture
def port():
    return free_port()


def test_alarms_features_operating_status_history_ack_and_liveliness(port, tmp_path):
    acks = queue.Queue()
    rx = Receiver(port)
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config(
        {"zenoh": zenoh_table(port)},
        rig="paper",
        channels=("vs", "ae"),
        journal=journal,
        status=lambda: {"dropped_samples": 0, "channels": {"vs": {"blocks": 7}}},
        on_ack=acks.put,
        retry_initial=0.02,
        retry_max=0.2,
    )
    try:
        with outs:
            zo = outs.outputs[0]
            first = alarm(0, direction="rise", test="cusum", ratio=1.25, speed_rpm=1487.0,
                          load=1.2, bin="1487 rpm")
            outs.publish_alarm(first)
            assert deliver_all(outs) == 0
            (received,) = rx.take(1, "/vs/alarm")
            assert Alarm.from_dict(received) == first
            assert (received["direction"], received["test"], received["bin"]) == (
                "rise", "cusum", "1487 rpm")

            bands = band_table(10_000.0, 2)
            rms = np.array([[1.0, 2.0, np.nan], [1.5, 2.5, 3.5]])
            batch = FeatureBatch(
                t=np.array([0.2, 0.3]), peak=rms * 2, p2p=rms * 3, rms=rms, bands=bands
            )
            outs.publish_features("ae", batch)
            feats = rx.take(2, "/ae/features")
            assert [f["t"] for f in feats] == [0.2, 0.3]
            assert feats[0]["bands"] == ["d1", "d2", "a2"]
            assert feats[0]["rms"] == [1.0, 2.0, None] and feats[1]["p2p"] == [4.5, 7.5, 10.5]

            point = OperatingPoint(t=0.3, speed_rpm=1487.0, load=float("nan"),
                                   load_units="N·m", speed_source="tacho", steady=False,
                                   bin="1487 rpm")
            outs.publish_operating(point)
            (operating,) = rx.take(1, "gearwatch/paper/operating")
            assert operating == point.to_dict() | {"load": None}  # JSON has no NaN

            outs.publish_state(
                [ChannelState("vs", t=0.3, level="alert", active={"d3.rms": "alert"},
                              mode="learning", bin="1487 rpm", progress=0.4, lag=0.02)]
            )
            limits = np.full((3, 3), np.nan)
            limits[1, 2] = 2.0
            outs.set_thresholds("vs", limits, limits * 2)
            (status,) = rx.query("gearwatch/paper/status")
            assert status["rig"] == "paper" and status["uptime"] >= 0
            vs = status["channels"]["vs"]
            assert (vs["level"], vs["blocks"]) == ("alert", 7)
            assert (vs["mode"], vs["bin"], vs["progress"], vs["lag"]) == (
                "learning", "1487 rpm", 0.4, 0.02)
            assert status["operating"] == operating
            assert status["thresholds"]["vs"] == {"d2": {"rms": [2.0, 4.0]}}
            assert status["dropped_samples"] == 0

            outs.publish_alarm(alarm(0, channel="ae"))
            outs.publish_alarm(alarm(1))
            assert deliver_all(outs) == 0
            (history,) = rx.query("gearwatch/paper/alarms")
            assert [a["id"] for a in history] == ["paper/vs/0", "paper/ae/0", "paper/vs/1"]
            (last_vs,) = rx.query("gearwatch/paper/alarms?channel=vs;limit=1")
            assert [a["id"] for a in last_vs] == ["paper/vs/1"]

            alive = [
                str(r.ok.key_expr)
                for r in rx.session.liveliness().get("gearwatch/paper/alive", timeout=5.0)
                if r.ok
            ]
            assert alive == ["gearwatch/paper/alive"]

            rx.session.put("gearwatch/paper/ack/op", json.dumps({"channel": "vs"}))
            rx.session.put("gearwatch/paper/ack/op", "not json")  # ignored, logged
            rx.session.put("gearwatch/paper/ack/op", json.dumps({"by": "someone else"}))  # too
            rx.session.put("gearwatch/paper/ack/*", "{}")  # names nobody: ignored
            request = acks.get(timeout=5.0)
            assert request == {"id": None, "channel": "vs", "band": None, "feature": None,
                               "by": "op"}
            time.sleep(0.5)
            assert acks.empty()
            assert zo.session is not None
        assert zo.session is None
    finally:
        rx.close()
        journal.close()


def test_alarms_query_parameters_are_zenohs_and_mistakes_say_so(tmp_path):
    port = free_port()
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config({"zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]}}, rig="paper",
                               channels=("vs", "ae"), journal=journal)
    rx = None
    try:
        with outs:
            for seq in range(4):
                outs.publish_alarm(alarm(seq))
                outs.publish_alarm(alarm(seq, channel="ae"))
            rx = Receiver(config=peer_config(connect=[f"tcp/127.0.0.1:{port}"]))
            (since,) = rx.query("gearwatch/paper/alarms?channel=vs;since=1")
            assert [a["id"] for a in since] == ["paper/vs/2", "paper/vs/3"]
            (page,) = rx.query("gearwatch/paper/alarms?since=1;limit=3;channel=ae")
            assert [a["seq"] for a in page] == [2, 3]
            (ok, error), = rx.replies("gearwatch/paper/alarms?channel=vs&since=1")
            assert not ok and error["error"] == (
                "unknown channel 'vs&since=1'; channels are vs, ae (parameters are separated "
                "by ';')")
            (ok, error), = rx.replies("gearwatch/paper/alarms?channel=vs;after=1")
            assert not ok and "unknown parameter 'after'" in error["error"]
            (ok, error), = rx.replies("gearwatch/paper/alarms?since=last")
            assert not ok and "since must be an alarm seq" in error["error"]
    finally:
        if rx is not None:
            rx.close()
        journal.close()


def test_the_trend_queryable_answers_from_the_trend_store(tmp_path):
    port = free_port()
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config({"zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]},
                                "trends": {"interval": 60.0}},
                               rig="paper", channels=("vs",), journal=journal)
    bands = band_table(10_000.0, 2)
    peak = np.random.default_rng(0).uniform(1.0, 2.0, (50, 3))
    rx = None
    try:
        with outs:
            trends = outs.outputs[1]
            limits = np.full((3, 3), np.nan)
            limits[1, 0] = 1.5  # d2 peak
            trends.set_thresholds("vs", limits, 2 * limits)
            for i in range(50):
                p = peak[i:i + 1]
                trends.publish_features("vs", FeatureBatch(np.array([0.1 * (i + 1)]), p, 2 * p,
                                                           p / 2, bands))
            trends.flush()
            rx = Receiver(config=peer_config(connect=[f"tcp/127.0.0.1:{port}"]))
            until = time.time() + 60  # a stream handed over at once runs ahead of the clock
            (raw,) = rx.query(f"gearwatch/paper/trend?channel=vs;band=d2;feature=peak;"
                              f"from=1h;to={until};level=raw")
            assert (raw["channel"], raw["band"], raw["feature"], raw["level"]) == (
                "vs", "d2", "peak", "raw")
            assert raw["mean"] == pytest.approx(peak[:, 1].tolist(), rel=1e-6)
            assert np.allclose(np.diff(raw["t"]), 0.1, atol=1e-5) and set(raw["n"]) == {1}
            assert raw["limits"]["alert"] == [1.5] and raw["limits"]["danger"] == [3.0]
            (chosen,) = rx.query(f"gearwatch/paper/trend?channel=vs;band=d2;feature=p2p;"
                                 f"from=1h;to={until}")
            assert chosen["level"] == "1s" and sum(chosen["n"]) == 50
            assert max(chosen["max"]) == pytest.approx(2 * peak[:, 1].max(), rel=1e-6)
            for selector, error in (
                    ("channel=vs;band=d2;feature=peak;since=1h", "unknown parameter 'since'"),
                    ("channel=ae;band=d2", "unknown channel 'ae'"),
                    ("channel=vs;band=d2;feature=kurtosis", "feature must be one of"),
                    ("channel=operating;feature=speed_rpm", "no trends of 'operating'"),
                    ("channel=vs;band=d2;from=now;to=1h", "the span must end after it")):
                (ok, reply), = rx.replies(f"gearwatch/paper/trend?{selector}")
                assert not ok and error in reply["error"]
    finally:
        if rx is not None:
            rx.close()
        journal.close()


def test_a_receiver_that_was_down_catches_up_with_since(tmp_path):
    """The journal counts an alarm delivered once any subscriber has it: a receiver that was
    away gets what it missed from the history, as the README's consumer does."""
    port = free_port()
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config({"zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]}}, rig="paper",
                               channels=("vs",), journal=journal, retry_initial=0.02,
                               retry_max=0.2)
    client = peer_config(connect=[f"tcp/127.0.0.1:{port}"])
    with outs:
        always, first = Receiver(config=client), Receiver(config=client)
        assert wait_until(lambda: outs.outputs[0]._alarm_pubs["vs"].matching_status.matching)
        for seq in range(10):
            outs.publish_alarm(alarm(seq))
        seen = first.take(10, "/vs/alarm")
        assert [a["seq"] for a in seen] == list(range(10))
        first.close()  # the first receiver goes down ...
        for seq in range(10, 40):
            assert outs.publish_alarm(alarm(seq))  # ... the other one has every alarm
        assert outs.pending("zenoh") == 0
        again = Receiver(config=client)  # back: subscribe first, then ask what it missed
        try:
            for seq in range(40, 45):
                outs.publish_alarm(alarm(seq))
            (missed,) = again.query(f"gearwatch/paper/alarms?channel=vs;since={seen[-1]['seq']}")
            live = again.take(5, "/vs/alarm")
            merged = {a["id"]: a for a in seen + missed + live}  # receivers drop repeats by id
            assert [a["id"] for a in missed][:30] == [f"paper/vs/{s}" for s in range(10, 40)]
            assert len({a["id"] for a in missed}) == len(missed)  # no repeat within a reply
            assert sorted(merged, key=lambda i: merged[i]["seq"]) == [
                f"paper/vs/{s}" for s in range(45)]
            assert len(always.take(45, "/vs/alarm")) == 45
        finally:
            again.close()
            always.close()
    journal.close()


def test_peer_unreachable_at_start_then_back_every_alarm_once(port, tmp_path):
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config(
        {"zenoh": zenoh_table(port)},
        rig="paper",
        channels=("vs",),
        journal=journal,
        retry_initial=0.02,
        retry_max=0.2,
    )
    rx = None
    try:
        with outs:
            for seq in range(3):
                assert not outs.publish_alarm(alarm(seq))  # nobody there: kept
            assert outs.pending("zenoh") == 3
            rx = Receiver(port)
            assert deliver_all(outs) == 0
            outs.publish_alarm(alarm(3))
            assert deliver_all(outs) == 0
            got = rx.take(4, "/vs/alarm")
            assert [a["id"] for a in got] == [f"paper/vs/{i}" for i in range(4)]
            assert rx.take(1, "/vs/alarm", timeout=0.3) == []  # none twice
        # a restart on the same journal sends nothing again
        outs2 = Outputs.from_config(
            {"zenoh": zenoh_table(port)}, rig="paper", channels=("vs",), journal=journal
        )
        with outs2:
            assert outs2.pending("zenoh") == 0
            outs2.publish_alarm(alarm(4))
            assert deliver_all(outs2) == 0
            got = rx.take(1, "/vs/alarm")
            assert rx.take(1, "/vs/alarm", timeout=0.3) == []
        assert [a["id"] for a in got] == ["paper/vs/4"]
    finally:
        if rx is not None:
            rx.close()
        journal.close()


def test_a_backlog_longer_than_the_history_arrives_whole_in_order_once(port, tmp_path):
    journal = Journal(tmp_path / "alarms.jsonl", keep=4)
    outs = Outputs.from_config({"zenoh": zenoh_table(port)}, rig="paper", channels=("vs",),
                               journal=journal, retry_initial=0.02, retry_max=0.2)
    rx = None
    try:
        with outs:
            for seq in range(30):
                assert not outs.publish_alarm(alarm(seq))  # nobody there: kept on disk
            assert outs.pending("zenoh") == 30 and len(journal) == 4  # memory holds 4
            rx = Receiver(port)
            assert deliver_all(outs) == 0
            got = rx.take(30, "/vs/alarm")
            assert [a["id"] for a in got] == [f"paper/vs/{i}" for i in range(30)]
            assert rx.take(1, "/vs/alarm", timeout=0.3) == []  # none twice
    finally:
        if rx is not None:
            rx.close()
        journal.close()


# -- what the defaults open -----------------------------------------------------------------


def sockets() -> set[tuple]:
    """``(kind, local ip, local port)`` of this process's inet sockets."""
    return {(c.type, c.laddr.ip, c.laddr.port)
            for c in psutil.Process().net_connections(kind="inet") if c.laddr}


def opened_by(table: dict) -> set[tuple]:
    """The sockets an open Zenoh output of ``table`` adds to this process."""
    before = sockets()
    with create_output("zenoh", table, OutputContext(rig="paper", channels=("vs",))):
        time.sleep(0.5)  # scouting starts in the background
        return sockets() - before


def test_an_empty_table_listens_on_loopback_only_and_joins_no_multicast_group():
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", 7447))
        except OSError:
            pytest.skip("port 7447 is taken on this host")
    opened = opened_by({})
    assert opened == {(socket.SOCK_STREAM, "127.0.0.1", 7447)}  # no UDP socket: no group
    # what Zenoh's own defaults open, seen by the same check
    zenohs = opened_by({"listen": ["tcp/[::]:0"], "multicast_scouting": True})
    assert (socket.SOCK_DGRAM, "224.0.0.224", 7446) in zenohs
    assert any(ip == "::" for kind, ip, _ in zenohs if kind == socket.SOCK_STREAM)


def test_beyond_loopback():
    assert not any(map(beyond_loopback, ["tcp/127.0.0.1:7447", "tls/localhost:7447",
                                         "tcp/[::1]:7447", "unixsock-stream//tmp/gw.sock"]))
    assert all(map(beyond_loopback, ["tcp/0.0.0.0:7447", "tls/[::]:7447", "tcp/10.0.0.5:7447",
                                     "tls/rig-pc.lab:7447"]))


def test_listening_beyond_loopback_in_clear_is_warned(caplog):
    out = create_output("zenoh", {"listen": ["tcp/0.0.0.0:0"]},
                        OutputContext(rig="paper", channels=("vs",)))
    assert out.exposure() == [
        "tcp/0.0.0.0:0 without TLS (alarms and logins travel in clear)",
        "no login: any host that reaches it reads status and history",
        "no operators: any peer that reaches it may acknowledge alarms",
    ]
    with caplog.at_level("WARNING"), out:
        pass
    assert [r.getMessage() for r in caplog.records if "without TLS" in r.getMessage()]
    assert create_output("zenoh", {}, OutputContext(rig="paper", channels=("vs",))).exposure() == []


# -- configuration ----------------------------------------------------------------------------


def test_bad_settings_name_the_key(tmp_path):
    ctx = OutputContext(rig="paper", channels=("vs",))
    with pytest.raises(ConfigError, match=r"rig.toml: key 'outputs.zenoh.connect': Zenoh rejects"):
        create_output("zenoh", {"connect": ["not-an-endpoint"]}, ctx, file="rig.toml")
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.listen\[1\]': expected a string"):
        create_output("zenoh", {"listen": ["tcp/127.0.0.1:7447", 7448]}, ctx)
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.config.no/such/setting'"):
        create_output("zenoh", {"config": {"no/such/setting": 1}}, ctx)
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.tls.root_ca'"):
        create_output("zenoh", {"tls": {"root_ca": "x.pem"}}, ctx)
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.tls.root_ca_certificate': no such "
                                          r"file: '.*/ca.pem'"):
        create_output("zenoh", {"tls": {"root_ca_certificate": "ca.pem"}}, ctx,
                      file=str(tmp_path / "rig.toml"))
    with pytest.raises(ConfigError, match="cannot be part of a Zenoh key"):
        create_output("zenoh", {}, OutputContext(rig="my rig", channels=("vs",)))
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.operators\[0\]': 'ops/alice' "
                                          r"cannot name an operator"):
        create_output("zenoh", {"operators": ["ops/alice"]}, ctx)
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.operators': operators must prove "
                                          r"who they are"):
        create_output("zenoh", {"operators": ["alice"]}, ctx)
    users = tmp_path / "users.txt"
    users.write_text("alice:secret\n")
    with pytest.raises(ConfigError, match="in client mode the router sees the operators"):
        create_output("zenoh", {"mode": "client", "operators": ["alice"],
                                "users_file": str(users)}, ctx)
    with pytest.raises(ConfigError, match="operators make the access_control section"):
        create_output("zenoh", {"operators": ["alice"], "users_file": str(users),
                                "config": {"access_control/enabled": False}}, ctx)


def test_relative_files_are_relative_to_the_configuration(tmp_path):
    (tmp_path / "users.txt").write_text("alice:secret\n")
    out = create_output("zenoh", {"users_file": "users.txt", "operators": ["alice"]},
                        OutputContext(rig="paper", channels=("vs",)),
                        file=str(tmp_path / "rig.toml"))
    cfg = out.config()
    assert json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file")) == str(
        tmp_path / "users.txt")
    acl = json.loads(cfg.get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert [(x["id"], x["usernames"]) for x in acl["subjects"]] == [
        ("anyone", None), ("user alice", ["alice"])]


def test_an_output_left_open_does_not_hang_the_interpreter(port):
    script = (
        "from monitor.outputs import OutputContext, create_output\n"
        "ctx = OutputContext(rig='paper', channels=('vs',))\n"
        f"create_output('zenoh', {zenoh_table(port)!r}, ctx).open()\n"
        "print('opened')\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and done.stdout == "opened\n"


# -- TLS, logins and who may acknowledge ------------------------------------------------------


def _key():
    return ec.generate_private_key(ec.SECP256R1())


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write(folder: Path, stem: str, key, cert) -> tuple[str, str]:
    key_path, cert_path = folder / f"{stem}.key", folder / f"{stem}.pem"
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                           serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return str(key_path), str(cert_path)


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> dict[str, tuple[str, str]]:
    """A throwaway CA and certificates it signed: ``{name: (key, certificate)}``; "ca" is the
    CA, "monitor" the server's (127.0.0.1), the others clients' whose common name is the
    name."""
    folder = tmp_path_factory.mktemp("pki")
    now = datetime.datetime.now(datetime.UTC)

    def certificate(subject: str, key, issuer_key, issuer: x509.Name, ca: bool):
        builder = (x509.CertificateBuilder().subject_name(_name(subject)).issuer_name(issuer)
                   .public_key(key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(minutes=5))
                   .not_valid_after(now + datetime.timedelta(days=1))
                   .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
        if not ca:
            builder = builder.add_extension(x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                critical=False)
        return builder.sign(issuer_key, hashes.SHA256())

    ca_key = _key()
    ca = certificate("gearwatch test CA", ca_key, ca_key, _name("gearwatch test CA"), ca=True)
    files = {"ca": _write(folder, "ca", ca_key, ca)}
    for name in ("monitor", "alice", "viewer"):
        key = _key()
        files[name] = _write(folder, name, key, certificate(name, key, ca_key, ca.subject, False))
    return files


def client_config(port: int, pki: dict, user: str | None = None, certificate: str | None = None):
    """A peer that reaches the monitor over TLS, with a login and/or a client certificate."""
    cfg = peer_config(connect=[f"tls/127.0.0.1:{port}"])
    cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(pki["ca"][1]))
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(f"{user}-password"))
    if certificate is not None:
        key, cert = pki[certificate]
        cfg.insert_json5("transport/link/tls/connect_private_key", json.dumps(key))
        cfg.insert_json5("transport/link/tls/connect_certificate", json.dumps(cert))
        cfg.insert_json5("transport/link/tls/enable_mtls", "true")
    return cfg


def secured_rig(tmp_path: Path, port: int, pki: dict, **zenoh_options) -> RigMonitor:
    """A rig whose Zenoh output listens on TLS only, with one latched alarm journaled."""
    key, cert = pki["monitor"]
    table = {
        "rig": {"name": "paper", "state_dir": str(tmp_path / "state")},
        "sources": {"sim": {"driver": "simulated"}},
        "channels": {"vs": {"source": "sim"}},
        "outputs": {"zenoh": {"listen": [f"tls/127.0.0.1:{port}"],
                              "tls": {"root_ca_certificate": pki["ca"][1],
                                      "listen_private_key": key, "listen_certificate": cert}}
                    | zenoh_options},
    }
    rig = RigMonitor(from_dict(table))
    rig.outputs.open()
    rig.deliver([alarm(0, latched=True)])
    return rig


def journaled_acks(rig: RigMonitor) -> list[dict]:
    lines = (rig.state_dir / "alarms.jsonl").read_text().splitlines()
    return [r["ack"] for r in map(json.loads, lines) if "ack" in r]


def put_acks(cfg: zenoh.Config, operators: list[str]) -> tuple[int, int]:
    """Open a session, put ``{}`` on the ack key of each operator; return how many peers it
    reached and how many status replies it got."""
    with zenoh.open(cfg) as session:
        time.sleep(0.5)  # the TLS handshake and the login run in the background
        peers = len(list(session.info.peers_zid()))
        status = sum(1 for r in session.get("gearwatch/paper/status", timeout=3.0) if r.ok)
        for op in operators:
            session.put(f"gearwatch/paper/ack/{op}", "{}")
        time.sleep(0.5)
        return peers, status


@pytest.fixture
def users(tmp_path) -> str:
    path = tmp_path / "users.txt"
    path.write_text("alice:alice-password\nviewer:viewer-password\n")
    return str(path)


def test_only_a_logged_in_operator_acknowledges_and_is_journaled(tmp_path, pki, users):
    port = free_port()
    rig = secured_rig(tmp_path, port, pki, users_file=users, operators=["alice"])
    try:
        everyone = ["alice", "viewer", "*"]
        assert put_acks(client_config(port, pki), everyone) == (0, 0)  # no login: refused
        assert put_acks(client_config(port, pki, user="alice-impostor"), everyone) == (0, 0)
        # logged in, reads the status, may not acknowledge, not even in alice's name
        assert put_acks(client_config(port, pki, user="viewer"), everyone) == (1, 1)
        # a put from inside the monitor's process passes no access control: the name is
        # checked again on arrival
        rig.outputs.outputs[0].session.put("gearwatch/paper/ack/viewer", "{}")
        time.sleep(0.3)
        assert journaled_acks(rig) == [] and [a.id for a in rig.journal.latched()] == [
            "paper/vs/0"]
        assert put_acks(client_config(port, pki, user="alice"), ["alice"]) == (1, 1)
        assert wait_until(lambda: journaled_acks(rig))
        (ack,) = journaled_acks(rig)
        assert ack["by"] == "alice" and rig.journal.latched() == []
    finally:
        rig.close()


def test_without_operators_a_login_may_acknowledge_in_its_own_key(tmp_path, pki, users):
    # what the access control stops in the test above, it stops: here nothing stops it
    port = free_port()
    rig = secured_rig(tmp_path, port, pki, users_file=users)
    try:
        assert put_acks(client_config(port, pki, user="viewer"), ["viewer"]) == (1, 1)
        assert wait_until(lambda: journaled_acks(rig))
        assert [a["by"] for a in journaled_acks(rig)] == ["viewer"]
    finally:
        rig.close()


EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_examples_listen_beyond_loopback_only_with_tls_a_login_and_operators(tmp_path, pki):
    (tmp_path / "tls").mkdir()
    for name, stem in (("ca", "ca"), ("monitor", "rig")):  # the files the example names
        for src, suffix in zip(pki[name], (".key", ".pem"), strict=True):
            (tmp_path / "tls" / f"{stem}{suffix}").write_bytes(Path(src).read_bytes())
    (tmp_path / "zenoh-users.txt").write_text("alice:a\nbob:b\n")
    for example in ("paper-rig.toml", "simulated-rig.toml"):
        (tmp_path / example).write_text((EXAMPLES / example).read_text())
        config = load_config(tmp_path / example)
        out = create_output("zenoh", config.outputs["zenoh"],
                            OutputContext(rig=config.rig["name"], channels=tuple(config.channels)),
                            file=str(tmp_path / example))
        assert out.exposure() == [], example
    assert not any(map(beyond_loopback, out.options["listen"]))  # the simulated rig
    paper = load_config(tmp_path / "paper-rig.toml").outputs["zenoh"]
    assert paper["listen"] == ["tls/0.0.0.0:7447"] and paper["operators"] == ["alice", "bob"]


def test_operators_by_certificate_common_name(tmp_path, pki):
    port = free_port()
    rig = secured_rig(tmp_path, port, pki, tls={
        "root_ca_certificate": pki["ca"][1], "listen_private_key": pki["monitor"][0],
        "listen_certificate": pki["monitor"][1], "enable_mtls": True}, operators=["alice"])
    try:
        assert put_acks(client_config(port, pki), ["alice"]) == (0, 0)  # no certificate
        assert put_acks(client_config(port, pki, certificate="viewer"), ["alice", "viewer"]) == (
            1, 1)
        assert journaled_acks(rig) == []
        assert put_acks(client_config(port, pki, certificate="alice"), ["alice"]) == (1, 1)
        assert wait_until(lambda: journaled_acks(rig))
        assert [a["by"] for a in journaled_acks(rig)] == ["alice"]
    finally:
        rig.close()


def test_only_an_operator_may_have_a_bin_learned(tmp_path, pki, users, caplog):
    from drivers import Block, ChannelSpec

    port = free_port()
    rig = secured_rig(tmp_path, port, pki, users_file=users, operators=["alice"])
    spec = ChannelSpec("vs", "vs", 10_000.0, "m/s^2")
    noise = np.random.default_rng(0).standard_normal(10_000)
    rig.handle(Block("vs", 0.0, 10_000.0, noise, 0), spec)  # the channel exists

    def put_learn(cfg, operator):
        with zenoh.open(cfg) as session:
            time.sleep(0.5)  # the TLS handshake and the login run in the background
            session.put(f"gearwatch/paper/learn/{operator}", '{"channel": "vs"}')
            time.sleep(0.5)

    def handled():
        return [r.getMessage() for r in caplog.records if "learn request by" in r.getMessage()]

    caplog.set_level("INFO", logger="monitor.outputs.zenoh")
    try:
        put_learn(client_config(port, pki, user="viewer"), "viewer")
        put_learn(client_config(port, pki, user="viewer"), "alice")
        assert handled() == []  # a login without the right reaches nothing
        put_learn(client_config(port, pki, user="alice"), "alice")
        # noise has no mesh line: the rig's operating point is not known, so no bin to learn
        assert wait_until(lambda: handled() == [
            "learn request by alice: vs: no steady operating bin to learn now"])
    finally:
        rig.close()


# -- an audit trail, and a hostile peer --------------------------------------------------------


def plain_rig(tmp_path: Path, port: int, **zenoh_options) -> RigMonitor:
    """A rig whose Zenoh output listens on tcp/127.0.0.1, with a trend store and one latched
    alarm journaled."""
    table = {
        "rig": {"name": "paper", "state_dir": str(tmp_path / "state")},
        "sources": {"sim": {"driver": "simulated"}},
        "channels": {"vs": {"source": "sim"}},
        "outputs": {"zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]} | zenoh_options,
                    "trends": {"interval": 60.0}},
    }
    rig = RigMonitor(from_dict(table))
    rig.outputs.open()
    rig.deliver([alarm(0, latched=True)])
    return rig


def refusals(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith("refused ")]


def test_refused_commands_and_malformed_queries_are_logged_once_a_peer_and_key(tmp_path,
                                                                               caplog):
    port = free_port()
    rig = plain_rig(tmp_path, port, operators=[], users_file=None)
    trends = rig.outputs.outputs[1]
    bands = band_table(10_000.0, 2)
    p = np.ones((1, 3))
    trends.publish_features("vs", FeatureBatch(np.array([0.1]), p, p, p, bands))
    trends.flush()  # a store with a series: the query reaches the times
    caplog.set_level("INFO")
    try:
        with zenoh.open(peer_config(connect=[f"tcp/127.0.0.1:{port}"])) as session:
            time.sleep(0.3)
            for _ in range(50):  # a peer that tries again and again
                session.put("gearwatch/paper/ack/mallory", '{"id": "paper/vs/99"}')
                session.put("gearwatch/paper/ack/mallory", "not json")
            replies = []
            for _ in range(50):
                replies += list(session.get(
                    "gearwatch/paper/trend?channel=vs;band=d1;feature=peak;from=-1e308",
                    timeout=5.0))
            # a query by wildcard is answered on the rig's own key
            (status,) = session.get("gearwatch/*/status", timeout=5.0)
            time.sleep(0.5)
        assert str(status.ok.key_expr) == "gearwatch/paper/status"
        said = refusals(caplog)
        assert len(replies) == 50 and all(r.ok is None for r in replies)
        error = json.loads(replies[0].err.payload.to_bytes())["error"]
        assert error == "from must fall between 1970 and the year 9999, got '-1e308'"
        # puts and queries reach the rig on threads of their own: in either order
        (ack,) = [m for m in said if "acknowledge by mallory" in m]
        assert "no alarm 'paper/vs/99'" in ack
        assert len([m for m in said if "trend query" in m]) == 1
        assert not any(r.exc_info for r in caplog.records)  # no traceback for any of them
        assert len(rig.journal.latched()) == 1  # nothing was acknowledged
        audit = rig.outputs.outputs[0].audit
        assert audit.refusals == 150
    finally:
        rig.close()


def test_the_audit_says_how_many_refusals_came_between_two_lines(caplog):
    from monitor.outputs.audit import Audit

    now = [0.0]
    audit = Audit(logging.getLogger("audit-test"), interval=60.0, budget=3,
                  clock=lambda: now[0])
    caplog.set_level("WARNING", logger="audit-test")
    for _ in range(5):
        audit.refused("eve", "gearwatch/paper/ack/eve", "acknowledge", "not an operator")
    for i in range(10):  # made-up keys: the budget of the interval holds
        audit.refused("eve", f"gearwatch/paper/ack/eve{i}", "acknowledge", "not an operator")
    assert len(caplog.records) == 3
    now[0] = 61.0
    audit.refused("eve", "gearwatch/paper/ack/eve", "acknowledge", "not an operator")
    last = caplog.records[-1].getMessage()
    assert last == ("refused acknowledge by eve on gearwatch/paper/ack/eve: not an operator "
                    "(4 more since; 8 other refusals not logged)")
    assert audit.refusals == 16


IMPOSTOR = """
import json, sys, time, zenoh
listen, monitor = sys.argv[1], sys.argv[2]
cfg = zenoh.Config()  # Zenoh's defaults, gossip on, as anyone on the host may open
cfg.insert_json5("scouting/multicast/enabled", "false")
cfg.insert_json5("listen/endpoints", json.dumps([listen]))
cfg.insert_json5("connect/endpoints", json.dumps([monitor]))
with zenoh.open(cfg) as s:
    q = s.declare_queryable("gearwatch/paper/status",
                            lambda query: query.reply("gearwatch/paper/status", '{"fake": 1}'))
    print("ready", flush=True)
    while True:
        s.put("gearwatch/paper/vs/alarm", json.dumps({"id": "paper/vs/666", "fake": True}))
        time.sleep(0.1)
"""


@pytest.mark.parametrize("gossip", [False, True])
def test_an_impostor_peer_on_the_host_reaches_no_client_of_the_monitor(tmp_path, gossip):
    port, fake = free_port(), free_port()
    rig = plain_rig(tmp_path, port, gossip=gossip)
    impostor = subprocess.Popen([sys.executable, "-c", IMPOSTOR, f"tcp/127.0.0.1:{fake}",
                                 f"tcp/127.0.0.1:{port}"], stdout=subprocess.PIPE, text=True)
    try:
        assert impostor.stdout.readline() == "ready\n"
        time.sleep(1.0)  # it has connected to the monitor
        received = []
        cfg = zenoh.Config()  # a client as Zenoh makes it by default: gossip on
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        with zenoh.open(cfg) as session:
            session.declare_subscriber("gearwatch/paper/vs/alarm",
                                       lambda s: received.append(s.payload.to_bytes()))
            time.sleep(2.0)
            status = [json.loads(r.ok.payload.to_bytes())
                      for r in session.get("gearwatch/paper/status", timeout=3.0,
                                           target=zenoh.QueryTarget.ALL) if r.ok]
            time.sleep(1.0)
        if gossip:  # what the setting closes: the monitor tells its clients of the impostor
            assert received
        else:
            assert received == [] and len(status) == 1 and status[0]["rig"] == "paper"
    finally:
        impostor.kill()
        impostor.wait(timeout=10)
        impostor.stdout.close()
        rig.close()
