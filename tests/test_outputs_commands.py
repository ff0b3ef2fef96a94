"""`monitor.outputs.commands`: the rig's log of commands, on disk, bounded."""

from __future__ import annotations

import json

from monitor.outputs.commands import CommandLog


def outcome(i: int, result: str = "done") -> dict:
    return {"rig": "paper", "command": "ack", "by": "alice", "request": {"channel": "vs"},
            "outcome": result, "detail": f"#{i}", "wall_time": 1000.0 + i}


def test_outcomes_survive_a_restart_and_a_torn_last_line(tmp_path):
    path = tmp_path / "zenoh-commands.jsonl"
    log = CommandLog(path)
    log.append(outcome(0))
    log.append(outcome(1, "refused"))
    with path.open("a") as fh:
        fh.write('{"rig": "paper", "comm')  # a crash in the middle of a write
    again = CommandLog(path)
    assert [o["detail"] for o in again.history()] == ["#0", "#1"]
    assert again.history(1)[0]["outcome"] == "refused"
    again.append(outcome(2))
    assert [o["detail"] for o in CommandLog(path).history()] == ["#0", "#1", "#2"]


def test_the_file_is_rewritten_with_the_last_ones_and_stays_bounded(tmp_path):
    path = tmp_path / "zenoh-commands.jsonl"
    log = CommandLog(path, keep=10)
    for i in range(45):
        log.append(outcome(i))
    lines = path.read_text().splitlines()
    assert len(lines) <= 20
    assert json.loads(lines[-1])["detail"] == "#44"
    assert [o["detail"] for o in log.history()] == [f"#{i}" for i in range(35, 45)]


def test_without_a_file_the_outcomes_are_kept_in_memory():
    log = CommandLog(None, keep=3)
    for i in range(5):
        log.append(outcome(i))
    assert [o["detail"] for o in log.history()] == ["#2", "#3", "#4"]
