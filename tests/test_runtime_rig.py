"""`monitor.runtime.rig`: the runs of blocks it joins, and the detector state file
`RigMonitor` keeps beside the journal, and the order channel it runs beside a channel."""

import json
import logging
import subprocess

import numpy as np
import pytest
from disks import fill, small_disk

from drivers import Block, ChannelSpec
from monitor.errors import ConfigError
from monitor.outputs import journal as journal_module
from monitor.runtime.config import from_dict
from monitor.runtime.rig import RigMonitor, merge

FS = 10_000.0


def test_a_run_of_blocks_that_lie_one_after_the_other_in_one_array_is_a_view_of_it():
    x = np.arange(100.0)
    (run,) = merge([Block("a", i / 100, 1000.0, x[10 * i:10 * i + 10], i) for i in range(10)])
    assert np.shares_memory(run.samples, x)
    np.testing.assert_array_equal(run.samples, x)
    # the same stream from blocks apart in the array, or each an array of its own: a copy
    for parts in ([x[20 * i:20 * i + 10] for i in range(5)], [x[:10].copy() for _ in range(5)]):
        (run,) = merge([Block("a", i / 100, 1000.0, p, i) for i, p in enumerate(parts)])
        assert not np.shares_memory(run.samples, x)
        np.testing.assert_array_equal(run.samples, np.concatenate(parts))


def rig(state) -> RigMonitor:
    return RigMonitor(from_dict({
        "rig": {"name": "r", "state_dir": str(state)},
        "thresholds": {"profile": "baseline", "baseline_seconds": 2.0},
        "sources": {"s": {"driver": "replay"}},
        "channels": {"a": {"source": "s"}, "b": {"source": "s"}},
    }))


def feed(monitor: RigMonitor, seconds: float, gain: dict[str, float], t0: float = 0.0):
    rng, n, alarms = np.random.default_rng(0), int(0.1 * FS), []
    for k in range(round(seconds / 0.1)):
        for name in ("a", "b"):
            x = gain[name] * rng.standard_normal(n)
            block = Block(name, t0 + 0.1 * k, FS, x, round(t0 * 10) + k)
            alarms += monitor.handle(block, ChannelSpec(name, "vs", FS, "m/s^2")).alarms
    return alarms


def test_an_alarm_on_one_channel_leaves_every_channels_state_in_the_file(tmp_path):
    m = rig(tmp_path)
    assert feed(m, 3.0, {"a": 1.0, "b": 1.0}) == []
    m.save_state()
    before = json.loads(m.detector_state_path.read_text())
    alarms = feed(m, 1.0, {"a": 4.0, "b": 1.0}, t0=3.0)  # only a moves
    assert alarms and {a.channel for a in alarms} == {"a"}
    saved = json.loads(m.detector_state_path.read_text())
    assert set(saved["channels"]) == {"a", "b"}
    assert saved["channels"]["b"] == before["channels"]["b"]  # as last written
    assert saved["channels"]["a"]["t"] > before["channels"]["a"]["t"]  # anew, at its alarm
    assert np.max(saved["channels"]["a"]["level"]) > 0  # raised
    m.close()
    again = rig(tmp_path)  # a restart reads it back
    for name in ("a", "b"):
        again.channel(ChannelSpec(name, "vs", FS, "m/s^2"))
    assert again.detector.state_dict()["channels"]["a"]["level"] == saved["channels"]["a"][
        "level"]


def test_a_state_taken_earlier_never_overwrites_one_taken_later(tmp_path):
    # Workers write the file outside the rig's lock: the one that took its state first may
    # come to write it last.
    m = rig(tmp_path)
    feed(m, 3.0, {"a": 1.0, "b": 1.0})
    earlier = m._encode_state(None)
    feed(m, 0.5, {"a": 1.0, "b": 1.0}, t0=3.0)
    later = m._encode_state(None)
    m._write_state(later)
    m._write_state(earlier)
    assert m.detector_state_path.read_text() == later[1] != earlier[1]
    m.close()


def test_the_features_armed_by_default_follow_whether_a_model_is_there(tmp_path):
    from monitor.runtime.config import from_dict
    from monitor.runtime.rig import RigMonitor

    def limits(profile):
        rig = RigMonitor(from_dict({
            "rig": {"name": "r", "state_dir": str(tmp_path / profile)},
            "thresholds": {"profile": profile},
            "sources": {"s": {"driver": "replay"}}, "channels": {"vs": {"source": "s"}},
        }))
        rig.close()
        return rig.limits.features

    # the steadiest of the three, armed from the baseline alone where the model has no ratio
    assert limits("builtin") == ("peak", "p2p", "rms")
    assert limits("baseline") == ("peak", "p2p", "rms")


def test_a_full_state_disk_holds_the_alarms_and_says_so_in_every_state(tmp_path,
                                                                       monkeypatch):
    state = tmp_path / "state"
    unmount = small_disk(state, "1m")
    monkeypatch.setattr(journal_module, "RETRY_SECONDS", 0.0)
    try:
        m = rig(state)
        feed(m, 3.0, {"a": 1.0, "b": 1.0})  # learned, its baselines saved
        fill(state / "filler")
        alarms, t0 = [], 3.0

        def shift_and_back():
            nonlocal t0
            for gain in (4.0, 1.0):
                alarms.extend(feed(m, 1.0, {"a": gain, "b": 1.0}, t0=t0))
                alarms.extend(m.acknowledge({"by": "test"}))  # latched: released
                t0 += 1.0

        while m.journal.trouble is None and t0 < 60.0:  # the last page of a file has room
            shift_and_back()
        assert alarms and m.journal.waiting > 0  # what the disk refused waits in memory
        assert [s.storage for s in m.channel_states()] == ["disk full", "disk full"]
        assert m.status()["storage"] == "disk full"
        (state / "filler").unlink()
        m.outputs.poll()
        assert [s.storage for s in m.channel_states()] == ["", ""]
        m.close()
        records = [json.loads(x) for x in (state / "alarms.jsonl").read_text().splitlines()]
        assert [r["alarm"]["id"] for r in records if "alarm" in r] == [a.id for a in alarms]
        again = rig(state)  # and it starts cleanly on it
        assert again.journal.last_seq("a") == max(a.seq for a in alarms if a.channel == "a")
        again.close()
    finally:
        subprocess.run(unmount, check=False)


def test_a_damaged_detector_state_is_moved_aside(tmp_path, caplog):
    (tmp_path / "detector.json").write_text('{"schema": "gearwatch.detector/')  # cut short
    m = rig(tmp_path)
    m.close()
    assert (tmp_path / "detector.json.damaged").read_text() == '{"schema": "gearwatch.detector/'
    assert any("damaged" in r.getMessage() for r in caplog.records)


def gear_rig(state, learn: float = 20.0) -> RigMonitor:
    """A vibration channel and its order channel: the TSA of the input shaft of a 30/47 pair,
    learning over ``learn`` s."""
    return RigMonitor(from_dict({
        "rig": {"name": "r", "state_dir": str(state), "gears": {"stages": [[30, 47]]}},
        "thresholds": {"profile": "baseline", "baseline_seconds": learn},
        "operating": {"speed": "mesh", "teeth": 30, "nominal_rpm": 1487.0,
                      "load_estimate": "none"},
        "sources": {"s": {"driver": "replay"}},
        "channels": {"vs": {"source": "s", "order": True}},
    }))


def run_gear(monitor: RigMonitor, x: np.ndarray, fs: float) -> None:
    spec, n = ChannelSpec("vs", "vs", fs, "m/s^2"), int(0.1 * fs)
    for i in range(0, x.size, n):
        monitor.handle(Block("vs", i / fs, fs, x[i:i + n], i // n), spec)
    monitor.close()


def test_an_order_channel_learns_its_indicators_and_finds_a_broken_tooth(tmp_path):
    from gearsignal import GearboxParams, ToothFault, generate

    p = GearboxParams()
    healthy = generate(p, 60.0, seed=4)
    m = gear_rig(tmp_path / "healthy")
    run_gear(m, healthy.vs, p.fs)
    assert m.journal.history("vs.tsa") == []
    assert {s.channel: s.mode for s in m.channel_states()} == {"vs": "armed", "vs.tsa": "armed"}

    faulty = generate(p, 60.0, faults=[ToothFault(35.0, 1.0)], seed=4)
    m = gear_rig(tmp_path / "faulty")
    run_gear(m, faulty.vs, p.fs)
    raised = [a for a in m.journal.history("vs.tsa") if a.level == "alert"]
    assert raised and raised[0].t > 35.0 and raised[0].band in ("fm0", "fm4", "na4")
    assert raised[0].reason.startswith(raised[0].band + " ")  # an indicator: no feature named
    saved = json.loads((tmp_path / "faulty" / "baseline-vs.tsa.json").read_text())
    assert saved["mode"] == "order" and saved["levels"] == 0
    assert [b["band"] for b in saved["bins"][0]["bands"]][:5] == ["fm0", "fm4", "na4", "nb4",
                                                                  "er"]
    # a restart takes the learned indicators up again, NA4 and NB4 normalised by them
    again = gear_rig(tmp_path / "faulty")
    again.channel(ChannelSpec("vs", "vs", p.fs, "m/s^2"))
    order = again.orders["vs"]
    assert not order.learning and order.order.tracker.baseline is not None
    again.close()


def test_an_order_channel_says_how_many_tsas_its_angle_smeared(tmp_path, caplog):
    from gearsignal import GearboxParams, generate

    p = GearboxParams()  # its mesh phase carries the 47-tooth gear's eccentricity
    m = gear_rig(tmp_path, learn=10.0)
    with caplog.at_level(logging.WARNING, logger="monitor.runtime.channel"):
        run_gear(m, generate(p, 30.0, seed=4).vs, p.fs)
    tracker = m.orders["vs"].order.tracker
    assert tracker.smeared > 0.25 * tracker.tsas > 10
    said = [r.getMessage() for r in caplog.records if "measured nothing" in r.getMessage()]
    share = 100 * tracker.smeared / tracker.tsas
    assert said == [f"vs.tsa: {tracker.smeared} of its {tracker.tsas} TSAs ({share:.0f} %) "
                    "measured nothing: the shaft angle wandered over their revolutions (a "
                    "tachometer channel gives a steadier angle than a mesh phase)"]


def test_an_order_channel_refuses_to_learn_over_too_few_tsas(tmp_path):
    # a TSA of 20 revolutions at 1487 rpm is 0.807 s: one of them has no scatter to set
    # limits from, and four that share no revolution take 3.23 s
    m = gear_rig(tmp_path, learn=3.0)
    with pytest.raises(ConfigError, match=r"4 TSAs .* 3\.23 s or more, got 3 s") as exc:
        m.channel(ChannelSpec("vs", "vs", 20480.0, "m/s^2"))
    assert exc.value.key == "thresholds.baseline_seconds"
    m.close()
    m = gear_rig(tmp_path, learn=3.3)
    assert m.channel(ChannelSpec("vs", "vs", 20480.0, "m/s^2")).learning
    assert m.orders["vs"].learning
    m.close()


def test_without_a_model_the_gear_trains_speed_is_what_the_spectrum_is_followed_against(
        tmp_path):
    """Speed "auto" with no model and no [operating] speed: the input shaft's nominal speed
    of [rig.gears] (its output shaft's given, through the ratio), followed on the channel the
    gear data is for."""
    m = RigMonitor(from_dict({
        "rig": {"name": "r", "state_dir": str(tmp_path),
                "gears": {"stages": [[32, 80], [48, 64]], "shaft": 2, "nominal_rpm": 532.8}},
        "thresholds": {"profile": "baseline", "baseline_seconds": 20.0},
        "sources": {"s": {"driver": "replay"}},
        "channels": {"ae": {"source": "s"}, "vs": {"source": "s", "order": True}},
    }))
    try:
        assert (m.operating.speed_source, m.speed_channel) == ("spectrum", "vs")
        assert m.operating.bins.nominal_rpm == pytest.approx(1776.0)  # 532.8 / 0.3
        assert m.operating.bins.bin(m.operating.bins.key(1776.0, None)).label == "1776 rpm"
    finally:
        m.close()


def test_an_order_channel_needs_its_gear_train(tmp_path):
    table = {"rig": {"name": "r", "state_dir": str(tmp_path)},
             "thresholds": {"profile": "baseline"},
             "sources": {"s": {"driver": "replay"}},
             "channels": {"vs": {"source": "s", "order": True}}}
    with pytest.raises(ConfigError, match=r"\[rig.gears\] stages") as exc:
        from_dict(table)
    assert exc.value.key == "channels.vs.order"
    table["rig"]["gears"] = {"stages": [[30, 0]]}
    with pytest.raises(ConfigError) as exc:
        from_dict(table)
    assert exc.value.key == "rig.gears.stages"
    table["rig"]["gears"] = {"stages": [[30, 47]], "average": 15}
    with pytest.raises(ConfigError, match="multiple of revolutions") as exc:
        from_dict(table)
    table["rig"]["gears"] = {"stages": [[30, 47]]}  # no nominal speed anywhere
    with pytest.raises(ConfigError, match="nominal speed") as exc:
        RigMonitor(from_dict(table)).channel(ChannelSpec("vs", "vs", 10_000.0, "m/s^2"))
    assert exc.value.key == "rig.gears.nominal_rpm"
