"""``gearwatch dbc`` prints the shipped DBC, which cantools reads back."""

from __future__ import annotations

import cantools

from monitor.cli import main


def test_dbc_prints_every_frame(capsys):
    assert main(["dbc"]) == 0
    db = cantools.database.load_string(capsys.readouterr().out, database_format="dbc")
    assert {m.name for m in db.messages} == {
        "GW_Alarm",
        "GW_AlarmThreshold",
        "GW_State",
        "GW_Heartbeat",
    }
    assert db.get_message_by_name("GW_State").cycle_time == 1000


def test_dbc_to_file(tmp_path):
    path = tmp_path / "gearwatch.dbc"
    assert main(["dbc", "-o", str(path)]) == 0
    assert cantools.database.load_file(path).get_message_by_name("GW_Alarm").frame_id == 0x300


def test_dbc_unwritable_file_is_a_one_line_error(tmp_path, capsys):
    assert main(["dbc", "-o", str(tmp_path / "missing" / "x.dbc")]) == 2
    err = capsys.readouterr().err
    assert "cannot write the DBC" in err and "Traceback" not in err
