"""`monitor.fleet.table`: the terminal table, as rich draws it."""

from rich.console import Console
from test_fleet_state import alarm

from monitor.fleet.state import Fleet
from monitor.fleet.table import fleet_table


def test_a_row_per_rig_and_channel_with_state_and_active_alarms():
    fleet = Fleet()
    fleet.alive("rig-a", True)
    fleet.status({"rig": "rig-a", "operating": {"speed_rpm": 1100.2, "bin": "1115 rpm"},
                  "channels": {"vs": {"level": "danger", "health": "ok", "mode": "armed",
                                      "bin": "1115 rpm", "lag": 0.41,
                                      "storage": "disk full"}}})
    fleet.alarm(alarm(0, "danger", band="d4", rig="rig-a"))
    fleet.alive("rig-b", False)
    console = Console(record=True, width=220)
    console.print(fleet_table(fleet.snapshot()))
    lines = console.export_text().splitlines()
    assert "gearwatch fleet: 2 rigs, 1 active alarms" in lines[0]
    (a,) = [line for line in lines if "rig-a" in line]
    for text in ("alive", "1100 rpm, bin 1115 rpm", "vs", "danger", "ok, disk full",
                 "armed at 1115 rpm",
                 "0.41 s", "d4 peak danger ×1.80"):
        assert text in a
    (b,) = [line for line in lines if "rig-b" in line]
    assert "gone 0 s" in b


def test_a_bin_not_learned_says_how_far_its_load_lies():
    fleet = Fleet()
    fleet.alive("rig-a", True)
    fleet.status({"rig": "rig-a", "channels": {"vs": {
        "level": "normal", "health": "ok", "mode": "waiting", "bin": "1487 rpm, mesh level 0.2",
        "note": "unlearned: load about ×1.2 of the learned bins"}}})
    console = Console(record=True, width=260)
    console.print(fleet_table(fleet.snapshot()))
    (row,) = [line for line in console.export_text().splitlines() if "rig-a" in line]
    assert "waiting at 1487 rpm, mesh level 0.2 — unlearned: load about ×1.2" in row


def test_an_80_column_terminal_shows_every_word_of_every_cell():
    fleet = Fleet()
    fleet.alive("rig-a", True)
    fleet.status({"rig": "rig-a", "operating": {"speed_rpm": 1100.2, "bin": "1115 rpm"},
                  "channels": {"vs": {"level": "danger", "health": "ok", "mode": "armed",
                                      "bin": "1115 rpm", "lag": 0.41, "storage": "disk full",
                                      "note": "unlearned: load about ×1.2 of the learned bins"}}})
    fleet.alarm(alarm(0, "danger", band="d4", rig="rig-a"))
    fleet.alarm(alarm(1, "alert", band="d2", rig="rig-a"))
    console = Console(record=True, width=80)
    console.print(fleet_table(fleet.snapshot()))
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 80 and "…" not in text
    words = text.split()
    for word in ("rig", "seen", "operating", "channel", "state", "health", "mode", "lag",
                 "alarms", "rig-a", "alive", "danger", "0.41", "1115", "learned", "bins",
                 "d4", "d2", "alert", "×1.80;", "×1.80"):
        assert word in words, word
