"""The ``gearwatch`` entry point: commands, log formats, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from monitor.cli import COMMANDS, build_parser

REPLAY_DATA = Path(__file__).resolve().parents[1] / "replay_data"


def gearwatch(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "monitor", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_every_command_has_help():
    help_text = build_parser().format_help()
    for name in COMMANDS:
        assert name in help_text
    assert gearwatch("--version").stdout.startswith("gearwatch ")


def test_json_logs_are_one_object_per_line():
    proc = gearwatch("--log-format", "json", "-v", "replay", str(REPLAY_DATA / "healthy.npz"))
    assert proc.returncode == 0, proc.stderr
    records = [json.loads(line) for line in proc.stderr.splitlines() if line.startswith("{")]
    assert records and all({"time", "level", "logger", "message"} <= set(r) for r in records)
    assert any(r["logger"] == "monitor.runtime.rig" for r in records)


def test_user_mistakes_are_one_line():
    proc = gearwatch("bench", "nosuchsuite")
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("gearwatch: error: unknown bench suite 'nosuchsuite'; "
                                   "choose from dsp, model, drivers, daemon, trends, "
                                   "scale, console")


def _parsers(parser, prefix=("gearwatch",)):
    """Every (sub)command parser with its command words."""
    import argparse

    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*prefix, name))


def test_help_texts_are_plain_text():
    for words, parser in _parsers(build_parser()):
        text = parser.format_help()
        assert "``" not in text and ":func:" not in text and "`" not in text, words


def test_a_wrong_option_shows_the_usage_of_its_own_command():
    for argv, command in ((["replay", "x.npz", "--bogus"], "gearwatch replay"),
                          (["model", "report", "--out", "d", "--bogus"], "gearwatch model report"),
                          (["demo", "--duration", "abc"], "gearwatch demo")):
        proc = gearwatch(*argv, timeout=120)
        assert proc.returncode == 2
        assert proc.stderr.startswith(f"usage: {command} [-h]"), proc.stderr
        assert proc.stderr.strip().splitlines()[-1].startswith(f"{command}: error: ")
