"""Zenoh output against a second Zenoh session over tcp/127.0.0.1."""

from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh
from alarms import make_alarm

from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.errors import ConfigError
from monitor.events import Alarm, ChannelState
from monitor.outputs import Journal, OutputContext, Outputs, create_output
from monitor.outputs.zenoh import peer_config


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def zenoh_table(port: int) -> dict:
    """The monitor's side: connect to the test's peer, no multicast, no listening."""
    return {
        "connect": [f"tcp/127.0.0.1:{port}"],
        "listen": [],
        "multicast_scouting": False,
        "config": {
            "connect/retry": {
                "period_init_ms": 50,
                "period_max_ms": 200,
                "period_increase_factor": 2,
            }
        },
    }


def alarm(seq: int, channel: str = "vs"):
    return make_alarm(seq, channel)


class Receiver:
    """A second Zenoh session listening on 127.0.0.1 and collecting what the monitor sends."""

    def __init__(self, port: int):
        self.session = zenoh.open(peer_config(listen=[f"tcp/127.0.0.1:{port}"]))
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

    def query(self, selector: str) -> list:
        return [
            json.loads(r.ok.payload.to_bytes())
            for r in self.session.get(selector, timeout=5.0)
            if r.ok is not None
        ]

    def close(self):
        self.sub.undeclare()
        self.session.close()


def deliver_all(outs: Outputs, timeout: float = 15.0) -> int:
    deadline = time.monotonic() + timeout
    while (pending := outs.poll()) and time.monotonic() < deadline:
        time.sleep(0.05)
    return pending


@pytest.fixture
def port():
    return free_port()


def test_alarms_features_status_history_ack_and_liveliness(port, tmp_path):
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
            outs.publish_alarm(alarm(0))
            assert deliver_all(outs) == 0
            (received,) = rx.take(1, "/vs/alarm")
            assert Alarm.from_dict(received) == alarm(0)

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

            outs.publish_state(
                [ChannelState("vs", t=0.3, level="alert", active={"d3.rms": "alert"})]
            )
            limits = np.full((3, 3), np.nan)
            limits[1, 2] = 2.0
            outs.set_thresholds("vs", limits, limits * 2)
            (status,) = rx.query("gearwatch/paper/status")
            assert status["rig"] == "paper" and status["uptime"] >= 0
            assert status["channels"]["vs"]["level"] == "alert"
            assert status["channels"]["vs"]["blocks"] == 7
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

            rx.session.put("gearwatch/paper/ack", json.dumps({"channel": "vs", "by": "op"}))
            rx.session.put("gearwatch/paper/ack", "not json")  # ignored, logged
            request = acks.get(timeout=5.0)
            assert request == {
                "id": None,
                "channel": "vs",
                "band": None,
                "feature": None,
                "by": "op",
            }
            assert zo.session is not None
        assert zo.session is None
    finally:
        rx.close()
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


def test_bad_settings_name_the_key():
    ctx = OutputContext(rig="paper", channels=("vs",))
    out = create_output("zenoh", {"connect": ["not-an-endpoint"]}, ctx, file="rig.toml")
    with pytest.raises(ConfigError, match=r"rig.toml: key 'outputs.zenoh.connect': Zenoh rejects"):
        out.config()
    out = create_output("zenoh", {"config": {"no/such/setting": 1}}, ctx, file="rig.toml")
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.config.no/such/setting'"):
        out.config()
    with pytest.raises(ConfigError, match=r"key 'outputs.zenoh.tls.root_ca'"):
        create_output("zenoh", {"tls": {"root_ca": "x.pem"}}, ctx)
    with pytest.raises(ConfigError, match="cannot be part of a Zenoh key"):
        create_output("zenoh", {}, OutputContext(rig="my rig", channels=("vs",)))


def test_tls_and_user_settings_reach_the_zenoh_config():
    ctx = OutputContext(rig="paper", channels=("vs",))
    out = create_output(
        "zenoh",
        {
            "tls": {"root_ca_certificate": "/etc/gw/ca.pem", "enable_mtls": True},
            "user": "gearwatch",
            "password": "s3cret",
        },
        ctx,
    )
    cfg = out.config()
    assert json.loads(cfg.get_json("transport/link/tls/root_ca_certificate")) == "/etc/gw/ca.pem"
    assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "gearwatch"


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
