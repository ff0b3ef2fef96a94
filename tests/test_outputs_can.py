"""CAN output on python-can's virtual bus, frames decoded by cantools from the shipped DBC."""

from __future__ import annotations

import itertools
import math
import time

import can
import pytest
from alarms import make_alarm

from monitor.errors import ConfigError
from monitor.events import ChannelState, OperatingPoint
from monitor.outputs import Journal, OutputContext, OutputError, Outputs, create_output
from monitor.outputs.can import NOT_BINNED, CanOutput, band_index, database

_bus_names = itertools.count()


@pytest.fixture
def channel():
    """A virtual bus channel of its own for each test."""
    return f"gw-test-{next(_bus_names)}"


def alarm(seq: int, channel: str = "ae", **kw):
    fields = dict(t=1.5, level="danger", previous="alert", band="d4", f_lo=3125.0, f_hi=6250.0,
                  feature="p2p", value=0.75, threshold=0.5, source="learned", latched=True,
                  direction="rise", test="window", ratio=1.5)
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


def test_an_order_channels_indicators_have_band_indices_of_their_own():
    names = ("fm0", "fm4", "na4", "nb4", "er", "mesh30_1x", "mesh47_3x", "sideband30_2x",
             "residual_var", "envelope_var", "mesh30_4x")
    assert [band_index(b) for b in names] == [0, 1, 2, 3, 4, 5, 7, 9, 11, 12, 13]
    assert "fm4" in database().get_message_by_name("GW_Alarm").get_signal_by_name("Band").comment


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
    assert (str(lim["Direction"]), str(lim["Test"])) == ("rise", "window")


def test_a_fall_found_by_the_sequential_test_on_a_baseline_limit(channel):
    fall = alarm(3, level="alert", previous="normal", value=0.2, threshold=0.3,
                 source="baseline", direction="fall", test="cusum", ratio=0.6)
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel) as out:
        assert out.publish_alarm(fall)
        (lim,) = receive(rx, "GW_AlarmThreshold")
    assert (str(lim["Source"]), str(lim["Direction"]), str(lim["Test"])) == (
        "baseline", "fall", "cusum")
    assert lim["Threshold"] == pytest.approx(0.3)


def test_a_refused_baseline_s_notice_is_channel_wide_of_test_learning(channel):
    notice = alarm(4, channel="vs", level="normal", previous="normal", band=None,
                   feature=None, value=None, threshold=None, source=None, latched=False,
                   direction=None, test="learning", ratio=None,
                   reason="baseline of 1487 rpm, mesh level 0.2 refused: d2 peak ×2.3")
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel) as out:
        assert out.publish_alarm(notice)
        (a,) = receive(rx, "GW_Alarm")
        (lim,) = receive(rx, "GW_AlarmThreshold")
    assert (a["Band"], str(a["Level"]), str(a["Previous"])) == (15, "normal", "normal")
    assert str(lim["Test"]) == "learning"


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
        direction=None,
        test=None,
        ratio=None,
    )
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel) as out:
        assert out.publish_alarm(fault)
        (a,) = receive(rx, "GW_Alarm")
        (lim,) = receive(rx, "GW_AlarmThreshold")
    assert (a["Channel"], a["Band"], str(a["Feature"])) == (0, 15, "none")
    assert str(a["Level"]) == "sensor_fault" and math.isnan(a["Value"])
    assert (str(lim["Source"]), str(lim["Direction"]), str(lim["Test"])) == ("none",) * 3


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
                    "ae", t=1.5, level="danger", dropped_samples=3, active={"d4.p2p": "danger"},
                    storage="disk full, history degraded"
                ),
                ChannelState("vs", t=1.5, level="normal", mode="learning", bin="1487 rpm",
                             progress=0.4),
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
    assert (ae["DiskFull"], ae["HistoryDegraded"]) == (1, 1)  # the rig's storage, every channel
    assert (vs["DiskFull"], vs["HistoryDegraded"]) == (0, 0)
    assert (str(ae["Mode"]), str(vs["Mode"])) == ("armed", "learning")
    assert hb["Channels"] == 2 and str(hb["WorstLevel"]) == "danger"


def test_every_mode_reaches_the_state_frame(channel):
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel, cycle=0.05) as out:
        for mode in ("armed", "learning", "waiting", "transient"):
            out.publish_state([ChannelState("vs", t=1.0, level="normal", mode=mode)])
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:  # the frame of the mode before may be under way
                (state,) = receive(rx, "GW_State")
                if str(state["Mode"]) == mode:
                    break
            assert str(state["Mode"]) == mode


def test_operating_point_frames_with_bins_numbered_as_met(channel):
    points = [
        OperatingPoint(t=0.1, speed_rpm=1487.3, load=12.5, load_units="N·m",
                       speed_source="tacho", steady=True, bin="1487 rpm"),
        OperatingPoint(t=0.2, speed_rpm=1102.0, load=8.0, speed_source="mesh", steady=False,
                       bin="1100 rpm"),
        OperatingPoint(t=0.3, speed_rpm=1490.0, load=12.4, speed_source="spectrum",
                       bin="1487 rpm"),
        OperatingPoint(t=0.4),  # nothing known, not binned
        OperatingPoint(t=0.5, speed_rpm=99_999.0, speed_source="config"),  # beyond the range
    ]
    with can.Bus(interface="virtual", channel=channel) as rx, make(channel) as out:
        for p in points:
            out.publish_operating(p)
        frames = receive(rx, "GW_Operating", n=len(points))
    first, second, again, unknown, fast = frames
    assert first["SpeedRpm"] == pytest.approx(1487.25) and first["Load"] == pytest.approx(12.5)
    assert (first["SpeedKnown"], first["Steady"], str(first["SpeedSource"]), first["Bin"]) == (
        1, 1, "tacho", 0)
    assert (second["Steady"], str(second["SpeedSource"]), second["Bin"]) == (0, "mesh", 1)
    assert (again["Bin"], str(again["SpeedSource"])) == (0, "spectrum")
    assert again["SpeedRpm"] == pytest.approx(1490.0)
    assert (unknown["SpeedKnown"], unknown["Bin"], str(unknown["SpeedSource"])) == (
        0, NOT_BINNED, "none")
    assert math.isnan(unknown["Load"])
    assert fast["SpeedRpm"] == pytest.approx(16383.75) and fast["SpeedKnown"] == 1


def test_a_late_receiver_gets_the_operating_point_every_cycle(channel):
    with make(channel, cycle=0.05) as out:
        out.publish_operating(OperatingPoint(t=3.0, speed_rpm=1487.0, load=0.5, bin="1487 rpm"))
        with can.Bus(interface="virtual", channel=channel) as rx:
            late = receive(rx, "GW_Operating", n=2)
    assert [f["SpeedRpm"] for f in late] == [1487.0, 1487.0]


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
    with pytest.raises(ConfigError, match=r"key 'outputs.can.interface': expected a python-can "
                                          r"interface, one of .*virtual, got 'nonesuch'"):
        make(channel, interface="nonesuch")
    with pytest.raises(ConfigError, match=r"key 'outputs.can.log': expected a file python-can "
                                          r"writes \(.asc, .blf"):
        make(channel, log="frames.xyz")
    assert make(channel, log="frames.ASC.gz").options["log"] == "frames.ASC.gz"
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
