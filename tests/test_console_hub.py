"""`monitor.console.hub` against real rigs' outputs through a Zenoh router on 127.0.0.1: the
history of alarms and commands, a rig's live features while watched, commands and their
outcomes."""

from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh
from alarms import make_alarm
from test_daemon import wait_for

from monitor.console.hub import Hub, QueryError
from monitor.dsp.bands import band_table
from monitor.dsp.features import FeatureBatch
from monitor.fleet.router import router_config
from monitor.fleet.state import Fleet
from monitor.fleet.watch import Watcher, client_config
from monitor.net import free_port
from monitor.outputs import Journal, Outputs


@pytest.fixture
def net(tmp_path):
    """A router, rigs "paper" (channels vs, ae; it acknowledges) and "rig-2", and a hub."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config([endpoint]))
    acks, rigs = [], {}
    fleet = Fleet()
    watcher = Watcher(fleet, client_config([endpoint]), poll=0.5, resync=2.0)
    hub = Hub(fleet, watcher.session, timeout=1.0)
    try:
        for name, channels in (("paper", ["vs", "ae"]), ("rig-2", ["vs"])):
            rigs[name] = Outputs.from_config(
                {"zenoh": {"mode": "client", "connect": [endpoint], "listen": []}},
                rig=name, channels=channels, journal=Journal(tmp_path / name / "alarms.jsonl"),
                on_ack=lambda request: acks.append(request) or [])
            rigs[name].open()
        assert wait_for(lambda: set(fleet.alive_rigs()) == {"paper", "rig-2"}, 20)
        yield hub, rigs, acks
    finally:
        hub.close()
        watcher.close()
        for out in rigs.values():
            out.close()
            out.journal.close()
        router.close()


def test_the_history_holds_every_rigs_alarms_and_commands_newest_first(net):
    hub, rigs, _ = net
    now = time.time()
    for seq, (rig, channel, level) in enumerate((("paper", "vs", "alert"),
                                                 ("paper", "ae", "danger"),
                                                 ("rig-2", "vs", "alert"))):
        rigs[rig].publish_alarm(make_alarm(seq, channel, id=f"{rig}/{channel}/{seq}", rig=rig,
                                           level=level, wall_time=now - 100 + seq))
    assert hub.command("paper", "ack", {"channel": "vs"}, "alice")["outcome"] == "done"
    refused = hub.command("paper", "ack", {"feature": "worst"}, "alice")
    assert refused["outcome"] == "refused" and "feature" in refused["detail"]

    every = hub.history()
    assert [(i["kind"], i.get("id") or i["outcome"]) for i in every] == [
        ("command", "refused"), ("command", "done"), ("alarm", "rig-2/vs/2"),
        ("alarm", "paper/ae/1"), ("alarm", "paper/vs/0")]
    assert all(i["by"] == "alice" for i in every if i["kind"] == "command")
    assert [i["id"] for i in hub.history(level="danger")] == ["paper/ae/1"]
    # a channel's: its alarms, and the commands to it or to the whole rig
    assert [(i["kind"], i.get("id")) for i in hub.history("paper", "ae")] == [
        ("command", None), ("alarm", "paper/ae/1")]
    assert [i["id"] for i in hub.history(start=now - 99.5, end=now - 97.5)] == [
        "rig-2/vs/2", "paper/ae/1"]
    with pytest.raises(QueryError, match="unknown channel 'gear'"):
        hub.history("paper", "gear")
    with pytest.raises(KeyError):
        hub.history(level="worse")


def test_a_rigs_features_come_while_a_page_watches_it(net):
    hub, rigs, _ = net
    bands = band_table(10_000.0, 2)

    def send(t: float) -> None:
        v = np.ones((1, len(bands)))
        rigs["paper"].publish_features("vs", FeatureBatch(np.array([t]), v, 2 * v, v, bands))

    send(1.0)
    assert hub.features("paper") == {}
    hub.watch_features("paper")
    hub.watch_features("paper")  # a second page
    assert wait_for(lambda: (send(2.0), hub.features("paper"))[1], 5)
    assert hub.features("paper")["vs"]["bands"] == [b.name for b in bands]
    hub.unwatch_features("paper")
    assert hub.features("paper")  # one page still open
    hub.unwatch_features("paper")
    assert hub.features("paper") == {}


def test_a_command_names_its_operator_and_a_rig_away_leaves_it_unanswered(net):
    hub, rigs, acks = net
    with pytest.raises(ValueError, match="not 'bin'"):
        hub.command("paper", "ack", {"bin": "1487 rpm"}, "alice")
    outcome = hub.command("rig-2", "ack", {"id": None, "channel": "vs"}, "bob")
    assert outcome["by"] == "bob" and outcome["request"]["channel"] == "vs"
    assert [a["by"] for a in acks] == ["bob"]
    assert hub.recent(0)[1][-1] == outcome  # heard as every console hears it
    rigs["rig-2"].close()
    away = hub.command("rig-2", "ack", {}, "bob")
    assert away["outcome"] == "unanswered" and "no answer from rig-2" in away["detail"]


def test_a_name_that_would_widen_a_key_is_refused(net):
    hub, _, _ = net
    for bad in ("*", "paper/vs", "pa per", "**"):
        with pytest.raises(ValueError, match="cannot be part of a Zenoh key"):
            hub.watch_features(bad)
        with pytest.raises(ValueError, match="cannot be part of a Zenoh key"):
            hub.history(bad)
    with pytest.raises(ValueError, match="band cannot hold"):
        hub.trend("paper", {"channel": "vs", "band": "d2;level=raw"})
