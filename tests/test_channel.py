"""One channel's chain in its operating bins: learning on its own or on command, forgetting,
baselines across a restart, windows held until their operating point is known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drivers import Block, ChannelSpec
from monitor.errors import ConfigError
from monitor.runtime.config import from_dict
from monitor.runtime.rig import RigMonitor

FS = 10_000.0
VS = ChannelSpec("vs", "vs", FS, "m/s^2")
TACHO = ChannelSpec("tacho", "tacho", FS, "V", pulses_per_rev=1)


def rig(state, learn="auto", seconds=2.0) -> RigMonitor:
    return RigMonitor(from_dict({
        "rig": {"name": "r", "state_dir": str(state)},
        "thresholds": {"profile": "baseline", "baseline_seconds": seconds},
        "sources": {"s": {"driver": "replay"}},
        "channels": {"vs": {"source": "s"}},
        "operating": {"speed_channel": "tacho", "nominal_rpm": 1500.0, "learn": learn},
    }))


class Rig:
    """A gear at a speed that follows a schedule: a mesh tone whose strength grows with the
    speed (as a real gear's does), noise, and a once-per-turn tachometer."""

    def __init__(self, seed=0):
        self.t, self.phase, self.turn = 0.0, 0.0, 0.0
        self.rng = np.random.default_rng(seed)

    def run(self, monitor: RigMonitor, seconds: float, rpm: float, gain: float = 1.0):
        alarms, n = [], int(0.1 * FS)
        for _ in range(round(seconds / 0.1)):
            f = np.full(n, rpm / 60.0)
            turn = self.turn + np.cumsum(f) / FS
            mesh = self.phase + 2 * np.pi * 30 * np.cumsum(f) / FS
            vs = gain * (rpm / 1500.0) ** 2 * np.sin(mesh) + 0.05 * self.rng.standard_normal(n)
            tacho = np.where(turn % 1.0 < 0.5, 5.0, 0.0)
            self.turn, self.phase = turn[-1], mesh[-1]
            seq = round(self.t * 10)
            monitor.handle_operating(Block("tacho", self.t, FS, tacho, seq), TACHO)
            alarms += monitor.handle(Block("vs", self.t, FS, vs, seq), VS).alarms
            self.t += 0.1
        return alarms


def state(monitor: RigMonitor):
    (s,) = monitor.channel_states()
    return s


def test_each_speed_learns_its_own_baseline_and_a_speed_change_raises_nothing(tmp_path):
    m, g = rig(tmp_path), Rig()
    assert g.run(m, 4.0, 1500.0) == []
    assert state(m).mode == "armed" and state(m).bin == "1500 rpm"
    # at 0.8 × the tone is 0.64 × as strong: its own bin learns it instead of alarming
    assert [a for a in g.run(m, 5.0, 1200.0) if a.band] == []
    assert state(m).mode == "armed" and state(m).bin == "1200 rpm"
    labels = {b.label for b in m.monitors["vs"].baselines.baselines.values()}
    assert labels == {"1500 rpm", "1200 rpm"}
    # and a real change at 1200 rpm is one
    (first, *_) = [a for a in g.run(m, 3.0, 1200.0, gain=1.6) if a.band]
    assert (first.bin, first.direction) == ("1200 rpm", "rise")
    m.close()


def test_a_bin_waits_for_a_command_and_learns_when_told(tmp_path):
    m, g = rig(tmp_path, learn="command"), Rig()
    g.run(m, 3.0, 1500.0)
    assert state(m).mode == "waiting" and state(m).summary == "waiting at 1500 rpm"
    assert m.learn({}) == ["vs: learning 1500 rpm"]
    g.run(m, 1.0, 1500.0)
    assert state(m).mode == "learning" and 0 < state(m).progress < 1
    assert state(m).summary.startswith("learning at 1500 rpm (")
    g.run(m, 2.5, 1500.0)
    assert state(m).mode == "armed"
    g.run(m, 3.0, 1200.0)  # another bin: waits again, raises nothing
    assert state(m).mode == "waiting" and state(m).bin == "1200 rpm"
    m.close()


def test_forgetting_makes_a_bin_learn_again_and_unknown_bins_are_refused(tmp_path):
    m, g = rig(tmp_path), Rig()
    g.run(m, 4.0, 1500.0)
    assert m.learn({"forget": True}) == ["vs: forgot 1 bin"]
    g.run(m, 1.0, 1500.0)
    assert state(m).mode == "learning"
    with pytest.raises(ConfigError, match="no bin '900 rpm'"):
        m.learn({"bin": "900 rpm"})
    with pytest.raises(ConfigError, match="no channel 'ae'"):
        m.learn({"channel": "ae"})
    m.close()


def test_learned_bins_survive_a_restart(tmp_path):
    m, g = rig(tmp_path), Rig()
    g.run(m, 4.0, 1500.0)
    g.run(m, 5.0, 1200.0)
    m.close()
    again = rig(tmp_path)
    g2 = Rig(seed=1)
    g2.run(again, 1.5, 1200.0)  # no learning: armed as soon as the operating point is known
    assert state(again).mode == "armed"
    assert {b.label for b in again.monitors["vs"].baselines.baselines.values()} == {
        "1500 rpm", "1200 rpm"}
    again.close()


def test_windows_wait_for_their_operating_point(tmp_path):
    """A window is judged once the operating point is known half a settling time past it:
    before the tachometer's blocks of that time, nothing is judged."""
    m, g = rig(tmp_path), Rig()
    g.run(m, 4.0, 1500.0)
    mon = m.monitors["vs"]
    x = np.sin(2 * np.pi * 750.0 * np.arange(int(FS)) / FS)  # 1 s of VS, no tachometer
    before = state(m).t
    m.handle(Block("vs", g.t, FS, x, 99), VS)
    assert mon._waiting and state(m).t == before  # held: the speed past it is not known yet
    m.flush()  # the stream ended: judged with what is known
    assert not mon._waiting and state(m).t > g.t + 0.5
    # the last speed, from just before this block, still holds for a second
    assert state(m).mode == "armed" and state(m).bin == "1500 rpm"
    m.close()


def mesh_rig(state, learn="auto", seconds=2.0, others=()) -> RigMonitor:
    """No tachometer, no load channel: speed and load both come from the mesh line (of vs;
    ``others``: more channels)."""
    return RigMonitor(from_dict({
        "rig": {"name": "r", "state_dir": str(state)},
        "thresholds": {"profile": "baseline", "baseline_seconds": seconds},
        "sources": {"s": {"driver": "replay"}},
        "channels": {name: {"source": "s"} for name in ("vs", *others)},
        "operating": {"speed": "mesh", "speed_channel": "vs", "teeth": 30,
                      "nominal_rpm": 1500.0, "learn": learn},
    }))


class LoadedGear:
    """A gear at 1500 rpm whose mesh line (30 teeth: 750 Hz and two harmonics) grows with
    the load it carries; a broken tooth adds a knock once a turn that rings at 3.5 kHz."""

    def __init__(self, seed=0, harmonics=(0.4, 0.2), noise=0.05):
        self.t, self.rng, self.harmonics = 0.0, np.random.default_rng(seed), harmonics
        self.noise = noise

    def run(self, monitor: RigMonitor, seconds: float, load: float = 1.0,
            broken: bool = False, fundamental: float = 1.0, harmonics=None,
            others=()) -> list:
        """``harmonics``: the second and third for this run (default the gear's);
        ``others``: channel specs of sensors beside vs that hear the gear as it does."""
        alarms, n = [], int(0.1 * FS)
        ring = np.exp(-np.arange(200) / 25.0) * np.sin(2 * np.pi * 3500.0 * np.arange(200) / FS)
        for _ in range(round(seconds / 0.1)):
            t = self.t + np.arange(n) / FS
            mesh = 2 * np.pi * 750.0 * t
            second, third = harmonics or self.harmonics
            vs = load * (fundamental * np.sin(mesh) + second * np.sin(2 * mesh)
                         + third * np.sin(3 * mesh))
            vs += self.noise * self.rng.standard_normal(n)
            if broken:
                knocks = np.zeros(n + ring.size)
                knocks[np.flatnonzero(np.diff(np.floor(t * 25.0), prepend=np.floor(
                    self.t * 25.0 - 1e-9)) > 0)] = 3.0
                vs += np.convolve(knocks, ring)[:n]
            for spec in (VS, *others):
                block = Block(spec.name, self.t, FS, vs, round(self.t * 10))
                alarms += monitor.handle(block, spec).alarms
            self.t += 0.1
        return alarms


def test_a_load_step_without_a_load_channel_moves_to_a_bin_of_its_own(tmp_path):
    m, g = mesh_rig(tmp_path), LoadedGear()
    assert g.run(m, 6.0) == []
    first = state(m).bin
    assert state(m).mode == "armed" and first.startswith("1500 rpm, mesh level")
    # 20 % more load lifts the mesh line 20 %: a bin of its own learns it, nothing is raised
    assert g.run(m, 9.0, load=1.2) == []
    assert state(m).mode == "armed" and state(m).bin != first
    assert len(m.monitors["vs"].baselines) == 2
    # and 20 % less is a third bin, learned as quietly
    assert g.run(m, 9.0, load=0.8) == [] and len(m.monitors["vs"].baselines) == 3
    m.close()


def test_mesh_harmonics_that_move_apart_are_no_load_change_and_are_found(tmp_path, caplog):
    """The line at 750 Hz 30 % weaker, the second harmonic ×1.67 and the third halved: the
    mesh level falls by a quarter, past the bin's edge, and d3 and d2 both fall as a lighter
    load would lower them; but a lighter load lowers every harmonic, so the windows stay in
    the learned bin and the fall of d3 is found there (the measured broken tooth moved its
    harmonics so: the first ×1.76, the third ×0.11)."""
    beside = ChannelSpec("vs2", "vs", FS, "m/s^2")  # a second sensor: it cannot tell
    m, g = mesh_rig(tmp_path, others=["vs2"]), LoadedGear(harmonics=(0.3, 0.6))
    g.run(m, 6.0, others=[beside])
    (first,) = [s.bin for s in m.channel_states() if s.channel == "vs"]
    alarms = g.run(m, 8.0, fundamental=0.7, harmonics=(0.5, 0.3), others=[beside])
    for name in ("vs", "vs2"):  # each judged in the bin vs's harmonics did not leave
        found = [a for a in alarms if a.level != "normal" and a.channel == name]
        assert any(a.band == "d3" and a.direction == "fall" for a in found), name
        assert {a.bin for a in found} == {first}, name
        assert len(m.monitors[name].baselines) == 1, name  # nothing learned over the defect
    (said,) = [r.getMessage() for r in caplog.records if "moved apart" in r.getMessage()]
    assert "2nd ×1.6" in said and "3rd ×0.5" in said and "not a load change" in said
    m.close()


def test_the_learned_bins_mesh_harmonics_survive_a_restart(tmp_path):
    """The harmonics the learned bin is compared with are kept in its baseline file: a gear
    that breaks while the monitor is down is compared with the healthy gear's, not taken for
    a lighter load in a bin of its own."""
    m, g = mesh_rig(tmp_path), LoadedGear(harmonics=(0.3, 0.6))
    g.run(m, 6.0)
    (learned,) = m.monitors["vs"].baselines.baselines.values()
    m.close()
    (saved,) = json.loads(next(tmp_path.glob("*vs*.json")).read_text())["bins"]
    assert saved["lines"] == pytest.approx([1.0, 0.3, 0.6], rel=0.05)
    again = mesh_rig(tmp_path)
    alarms = g.run(again, 8.0, fundamental=0.7, harmonics=(0.5, 0.3))
    found = [a for a in alarms if a.level != "normal"]
    assert any(a.band == "d3" and a.direction == "fall" for a in found)
    assert {a.bin for a in found} == {learned.label}
    assert len(again.monitors["vs"].baselines) == 1
    again.close()


def test_a_mesh_line_that_rises_alone_is_no_load_change_and_is_found(tmp_path, caplog):
    """The line at 750 Hz 20 % stronger, its harmonics as they were: the mesh level the
    load is read from rises 17 %, past the bin's edge, but d2, which carries the harmonics,
    does not follow it; the windows stay in the learned bin and the rise of d3 is found."""
    m, g = mesh_rig(tmp_path), LoadedGear()
    g.run(m, 6.0)
    first = state(m).bin
    alarms = g.run(m, 8.0, fundamental=1.2)
    found = [a for a in alarms if a.level != "normal"]
    assert any(a.band == "d3" and a.direction == "rise" for a in found)
    assert {a.bin for a in found} == {first}  # judged in the bin it did not leave
    assert len(m.monitors["vs"].baselines) == 1  # nothing learned over the defect
    assert state(m).mode == "armed" and state(m).bin == first
    (said,) = [r.getMessage() for r in caplog.records if "did not follow" in r.getMessage()]
    assert "but d2 did not follow" in said and "not a load change" in said
    m.close()


def test_a_mesh_line_risen_alone_for_long_is_not_learned_from_windows_noise_lets_through(
        tmp_path):
    """With noise that fills d2, its RMS scatters, and a window now and then passes the
    check: a bin learned from such windows would take the risen line for healthy. A window
    the check keeps in the learned bin drops what the other has learned so far, so a minute
    on only the first bin is learned and d3's rise is still reported. Nor does a run of
    windows that pass, after a minute that did not, learn the bin before they outnumber
    those kept. An operator who knows the gear is healthy there still commands the learn:
    the level's bin is learned at once."""
    m, g = mesh_rig(tmp_path), LoadedGear(noise=0.3)
    g.run(m, 6.0)
    first = state(m).bin
    g.run(m, 60.0, fundamental=1.2)
    assert len(m.monitors["vs"].baselines) == 1
    s = state(m)
    assert s.bin == first and any(k.startswith("d3.") for k in s.active)
    g.run(m, 6.0, load=1.2)  # every harmonic up: as a load change, in the same bin
    assert len(m.monitors["vs"].baselines) == 1 and state(m).bin != first
    (said,) = m.learn({})
    alarms = g.run(m, 4.0, load=1.2)
    assert {a.level for a in alarms} == {"normal"}  # the rise, cleared there
    assert len(m.monitors["vs"].baselines) == 2 and said == f"vs: learning {state(m).bin}"
    assert state(m).mode == "armed"
    m.close()


def test_a_load_change_after_the_point_came_back_is_learned_as_any(tmp_path):
    """What the check kept counts for one visit of the bin: once the point has been back in
    the learned bin (the line mended), a load change into the same bin is learned."""
    m, g = mesh_rig(tmp_path), LoadedGear(noise=0.3)
    g.run(m, 6.0)
    g.run(m, 30.0, fundamental=1.2)
    g.run(m, 8.0)
    assert len(m.monitors["vs"].baselines) == 1
    g.run(m, 12.0, load=1.2)
    assert len(m.monitors["vs"].baselines) == 2 and state(m).mode == "armed"
    m.close()


def test_a_bin_commanded_to_learn_takes_the_windows_the_level_puts_there(tmp_path):
    """The operator knows better than the check: the line risen alone, once commanded, is
    learned where the level says, not kept in the learned bin."""
    m, g = mesh_rig(tmp_path), LoadedGear()
    g.run(m, 6.0)
    first = state(m).bin
    g.run(m, 8.0, fundamental=1.2)
    assert state(m).bin == first
    assert m.learn({}) != [f"vs: learning {first}"]
    g.run(m, 4.0, fundamental=1.2)
    assert len(m.monitors["vs"].baselines) == 2
    assert state(m).mode == "armed" and state(m).bin != first
    m.close()


def test_where_the_harmonics_are_too_weak_to_tell_a_load_step_still_learns_its_bin(
        tmp_path, caplog):
    """With harmonics a hundredth of the line, the noise fills d2: a load change would move
    it by less than its scatter, so it tells nothing, and 20 % more load is a bin of its
    own, as the level says, with nothing raised."""
    m, g = mesh_rig(tmp_path), LoadedGear(harmonics=(0.01, 0.005))
    g.run(m, 6.0)
    assert [a for a in g.run(m, 9.0, load=1.2) if a.level != "normal"] == []
    assert len(m.monitors["vs"].baselines) == 2
    assert not [r for r in caplog.records if "did not follow" in r.getMessage()]
    m.close()


def test_a_broken_gear_met_first_at_a_new_load_is_refused_not_learned(tmp_path):
    m, g = mesh_rig(tmp_path), LoadedGear()
    g.run(m, 6.0)
    alarms = g.run(m, 9.0, load=1.2, broken=True)
    (notice,) = [a for a in alarms if a.test == "learning"]
    assert (notice.level, notice.previous, notice.band) == ("normal", "normal", None)
    assert "refused" in notice.reason and "command the learn" in notice.reason
    assert not [a for a in alarms if a.level in ("alert", "danger")]  # nothing was judged
    s = state(m)
    assert s.mode == "waiting" and len(m.monitors["vs"].baselines) == 1
    assert "unlearned: load about ×1.2 of the learned bins" in s.summary
    # the operator who knows better commands the learn: it is learned without the check
    assert m.learn({}) == [f"vs: learning {s.bin}"]
    assert g.run(m, 4.0, load=1.2, broken=True) == []
    assert state(m).mode == "armed" and len(m.monitors["vs"].baselines) == 2
    m.close()


def test_a_tooth_that_breaks_between_two_visits_of_a_bin_is_not_learned_with_it(tmp_path):
    m, g = mesh_rig(tmp_path, seconds=4.0), LoadedGear()
    g.run(m, 8.0)
    # the rig passes through 20 % more load, healthy, for less than the learning time …
    assert g.run(m, 6.0, load=1.2) == [] and len(m.monitors["vs"].baselines) == 1
    g.run(m, 3.0)
    # … and comes back to it with a broken tooth: the windows of that visit finish the
    # bin's learning, and the bin taken over both visits still passes for a neighbour of
    # the first (the reason would be that check's)
    alarms = g.run(m, 8.0, load=1.2, broken=True)
    (notice,) = [a for a in alarms if a.test == "learning"]
    assert "refused: the visit from" in notice.reason and "of its windows up to" in notice.reason
    assert len(m.monitors["vs"].baselines) == 1 and state(m).mode == "waiting"
    m.close()


def test_an_estimated_load_s_bins_survive_a_restart_on_their_anchor(tmp_path):
    m, g = mesh_rig(tmp_path), LoadedGear()
    g.run(m, 6.0)
    g.run(m, 9.0, load=1.2)
    bins = {b.label for b in m.monitors["vs"].baselines.baselines.values()}
    m.close()
    again, g2 = mesh_rig(tmp_path), LoadedGear(seed=1)
    g2.run(again, 4.0, load=1.2)  # starts at the higher load: armed, nothing to learn
    assert state(again).mode == "armed"
    assert {b.label for b in again.monitors["vs"].baselines.baselines.values()} == bins
    again.close()


def test_a_load_change_within_a_bin_is_taken_out_and_a_defect_is_not(tmp_path):
    """10 % more load lifts the mesh line and its harmonics by 10 %: too little to leave the
    bin, and taken out as the factor common to every band with what it allows each band, so
    nothing is raised; a knock that rings in one band is no common factor, and is found."""
    m, g = mesh_rig(tmp_path), LoadedGear()
    g.run(m, 6.0)
    assert [a for a in g.run(m, 8.0, load=1.1) if a.level != "normal"] == []
    assert len(m.monitors["vs"].baselines) == 1  # the same bin all along
    found = [a for a in g.run(m, 4.0, load=1.1, broken=True) if a.level != "normal"]
    assert any(a.band == "d1" and a.direction == "rise" for a in found)
    assert all("beyond what the factor common to every band" in a.reason for a in found)
    m.close()


def test_with_a_tachometer_the_mesh_line_s_level_is_the_load_where_the_teeth_are_known(
        tmp_path):
    m = RigMonitor(from_dict({
        "rig": {"name": "r", "state_dir": str(tmp_path)},
        "thresholds": {"profile": "baseline", "baseline_seconds": 2.0},
        "sources": {"s": {"driver": "replay"}}, "channels": {"vs": {"source": "s"}},
        "operating": {"speed_channel": "tacho", "nominal_rpm": 1500.0, "teeth": 30},
    }))
    g = Rig()
    assert g.run(m, 6.0, 1500.0) == []
    first = state(m).bin
    assert first.startswith("1500 rpm, mesh level")
    # 25 % more load: the mesh tone 25 % stronger at the same speed learns a bin of its own
    assert [a for a in g.run(m, 9.0, 1500.0, gain=1.25) if a.level != "normal"] == []
    assert state(m).mode == "armed" and state(m).bin != first
    m.close()
