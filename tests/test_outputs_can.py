"""CAN output on python-can's virtual bus, frames decoded by cantools from the shipped DBC."""

from __future__ import annotations

import itertools
import math
import time

import can
import pytest
from alarms import make_alarm

from monitor.errors import ConfigError
from monitor.events import ChannelState
from monitor.outputs import Journal, OutputContext, OutputError, Outputs, create_output
from monitor.outputs.can import CanOutput, band_index, database

_bus_names = itertools.count()


@pytest.fixture
def channel():
    """A virtual bus channel of its own for each test."""
    return f"gw-test-{next(_bus_names)}"


def alarm(seq: int, channel: str = "ae", **kw):
    fields = dict(t=1.5, level="danger", previous="alert", band="d4", f_lo=3125.0, f_hi=6250.0,
                  feature="p2p", value=0.75, threshold=0.5, source="learned", latched=True)
    return make_alarm(seq, channel, **(fields | kw))


def receive(bus: can.BusABC, name: str, n: int = 1, timeout: float = 5.0) -> list[dict]:
    """Decode the next ``n`` frames of message ``name`` (others are skipped)."""
    msg_def = database().get_message_by_name(name)
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        msg = bus.recv(timeout=0.2)
        if msg is not None and msg.arbitration_id == msg_def.frame_id:
            out.append(msg_def.decode(msg.data))
    assert len(out) == n, f"received {len(out)} of {n} {name} frames"
    return out


def make(channel: str, **options) -> CanOutput:
    ctx = OutputContext(rig="paper", channels=("vs", "ae"))
    return create_output("can", {"interface": "virtual", "channel": channel} | options, ctx)


def test_band_index_follows_band_order():
    assert [band_index(b) for b in ("d1", "d6", "a6", "a9", None)] == [0, 5, 6, 9, 15]


def test_alarm_frames_decode_with_the_shipped_dbc(channel):
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel) as out:
        assert out.publish_alarm(alarm(70000))
        (a,) = receive(rx, "GW_Alarm")
        (lim,) = receive(rx, "GW_AlarmThreshold")
    assert a["Channel"] == 1 and a["Band"] == 3
    assert (str(a["Feature"]), str(a["Level"]), str(a["Previous"])) == ("p2p", "danger", "alert")
    assert a["Latched"] == 1 and a["Seq"] == 70000 % 65536
    assert a["Value"] == pytest.approx(0.75)
    assert (lim["Channel"], lim["Seq"], str(lim["Source"])) == (1, a["Seq"], "learned")
    assert lim["Threshold"] == pytest.approx(0.5)


def test_sensor_fault_is_channel_wide_with_nan_values(channel):
    fault = alarm(
        0,
        channel="vs",
        level="sensor_fault",
        previous="normal",
        band=None,
        feature=None,
        value=None,
        threshold=None,
        source=None,
        latched=False,
    )
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel) as out:
        assert out.publish_alarm(fault)
        (a,) = receive(rx, "GW_Alarm")
    assert (a["Channel"], a["Band"], str(a["Feature"])) == (0, 15, "none")
    assert str(a["Level"]) == "sensor_fault" and math.isnan(a["Value"])


def test_cyclic_state_and_heartbeat_recover_a_missed_alarm(channel, tmp_path):
    # the alarm goes out before the receiver is on the bus; the state frame tells it anyway
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config(
        {"can": {"interface": "virtual", "channel": channel, "cycle": 0.05}},
        rig="paper",
        channels=("vs", "ae"),
        journal=journal,
    )
    with outs:
        outs.publish_alarm(alarm(4))
        outs.publish_state(
            [
                ChannelState(
                    "ae", t=1.5, level="danger", dropped_samples=3, active={"d4.p2p": "danger"}
                ),
                ChannelState("vs", t=1.5, level="normal"),
            ]
        )
        with can.Bus(interface="virtual", channel=channel) as rx:
            states = receive(rx, "GW_State", n=4)
            (hb,) = receive(rx, "GW_Heartbeat")
    journal.close()
    ae = next(s for s in states if s["Channel"] == 1)
    vs = next(s for s in states if s["Channel"] == 0)
    assert str(ae["Level"]) == "danger" and str(ae["Health"]) == "ok"
    assert (ae["HasAlarm"], ae["LastSeq"], ae["ActiveCount"], ae["DroppedSamples"]) == (1, 4, 1, 3)
    assert (vs["HasAlarm"], str(vs["Level"])) == (0, "normal")
    assert hb["Channels"] == 2 and str(hb["WorstLevel"]) == "danger"


def test_failed_send_is_kept_and_retried_after_the_bus_comes_back(channel, tmp_path):
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config(
        {"can": {"interface": "virtual", "channel": channel, "retry_initial": 0.01}},
        rig="paper",
        channels=("vs", "ae"),
        journal=journal,
        retry_initial=0.01,
    )
    with can.Bus(interface="virtual", channel=channel) as rx, outs:
        out = outs.outputs[0]
        assert outs.publish_alarm(alarm(0))
        out.bus.shutdown()  # a real failure: sending on a closed bus raises CanOperationError
        assert not outs.publish_alarm(alarm(1))
        assert not outs.publish_alarm(alarm(2))  # queued behind alarm 1, in order
        assert outs.pending("can") == 2 and out.send_failures == 1
        deadline = time.monotonic() + 5.0
        while outs.poll() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert outs.pending("can") == 0
        seqs = [a["Seq"] for a in receive(rx, "GW_Alarm", n=3)]
    journal.close()
    assert seqs == [0, 1, 2]


def test_unopenable_bus_does_not_stop_the_monitor():
    # an interface that exists but whose channel is absent: retried in the background
    pytest.importorskip("can.interfaces.socketcan")
    out = make("no-such-can-device", interface="socketcan")
    with out:
        assert out.bus is None
        assert not out.publish_alarm(alarm(0))


def test_unknown_interface_and_bad_option_are_errors(channel):
    with pytest.raises(OutputError, match="interface 'nonesuch' is not available"):
        make(channel, interface="nonesuch").open()
    with pytest.raises(ConfigError, match="key 'outputs.can.cycle'"):
        make(channel, cycle=-1.0)
    with pytest.raises(ConfigError, match="key 'outputs.can.bitrat'"):
        make(channel, bitrat=500000)
    many = OutputContext(rig="paper", channels=tuple(f"ch{i}" for i in range(17)))
    with pytest.raises(ConfigError, match="at most 16 channels"):
        create_output("can", {}, many)


def test_frames_are_written_to_a_can_log(channel, tmp_path):
    path = tmp_path / "alarms.asc"
    with make(channel, log=str(path)) as out:
        assert out.publish_alarm(alarm(9))
    frames = [
        m
        for m in can.ASCReader(str(path))
        if m.arbitration_id == database().get_message_by_name("GW_Alarm").frame_id
    ]
    assert database().decode_message(frames[0].arbitration_id, frames[0].data)["Seq"] == 9


def test_socketcan_when_vcan_is_present():
    try:
        rx = can.Bus(interface="socketcan", channel="vcan0")
    except (OSError, can.CanError) as exc:
        pytest.skip(f"no vcan0 interface here: {exc}")
    ctx = OutputContext(rig="paper", channels=("vs", "ae"))
    with rx, create_output("can", {"interface": "socketcan", "channel": "vcan0"}, ctx) as out:
        assert out.publish_alarm(alarm(1))
        (a,) = receive(rx, "GW_Alarm")
    assert a["Seq"] == 1


def test_a_failing_bus_does_not_hold_up_the_other_outputs(channel, tmp_path):
    journal = Journal(tmp_path / "alarms.jsonl")
    outs = Outputs.from_config(
        {
            "can": {"interface": "virtual", "channel": channel, "retry_initial": 5.0},
            "recording": {"kind": "rerun", "path": str(tmp_path / "run.rrd")},
        },
        rig="paper",
        channels=("vs", "ae"),
        journal=journal,
    )
    with outs:
        outs.outputs[0].bus.shutdown()
        assert not outs.publish_alarm(alarm(0))
        outs.publish_state([ChannelState("ae", t=1.5, level="danger")])
        assert (outs.pending("can"), outs.pending("recording")) == (1, 0)
    journal.close()
    with Journal(tmp_path / "alarms.jsonl") as reopened:  # kept for the next start
        assert [a.id for a in reopened.undelivered("can")] == ["paper/ae/0"]


def test_unwritable_can_log_is_an_error_and_leaves_no_bus_open(channel, tmp_path):
    (tmp_path / "file").write_text("")
    out = make(channel, log=str(tmp_path / "file" / "frames.asc"))
    with pytest.raises(OutputError, match="cannot write CAN log"):
        out.open()
    assert out.bus is None
