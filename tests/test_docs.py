"""The documentation: the configuration reference generated from the specs, the README.

The reference (``docs/_ext/configref.py``) is built from the same specs every file is checked
with, so a key added to a spec appears in it by itself; these tests make sure it also says
what the key means, that the words the docs add name keys that exist, and that the page says
what the errors say. The README is what a newcomer reads first: short, with every command,
the test command CI runs, and links that lead somewhere.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import pytest

from monitor.cli import build_parser
from monitor.errors import ConfigError
from monitor.runtime.config import from_dict
from monitor.schema import load_toml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "_ext"))
import configref  # noqa: E402  (the reference's generator, beside the pages)

README = ROOT / "README.md"


def test_every_key_of_every_spec_says_what_it_means():
    rows = configref.rows()
    assert len(rows) > 200  # the daemon's tables, the outputs, the drivers, sidecars, the rig
    undocumented = [r.key for r in rows if not r.meaning.strip()]
    assert undocumented == [], "give these keys a doc= or a line in docs/_ext/config-notes.toml"


def test_the_notes_name_keys_that_exist():
    keys = {r.key for r in configref.rows()}
    stale = sorted(set(configref.notes()) - keys)
    assert stale == [], f"docs/_ext/config-notes.toml names keys no spec has: {stale}"


def test_the_reference_has_a_table_for_every_output_kind_and_driver():
    from drivers.registry import BUILTIN as DRIVERS
    from monitor.outputs import BUILTIN as OUTPUTS

    page = configref.render()
    for kind in OUTPUTS:
        assert f"### [outputs.{kind}]" in page
    for kind in DRIVERS:
        assert f"### driver {kind!r}" in page


def _row(page: str, table: str, key: str) -> str:
    section = page.split(f"### {table}\n", 1)[1].split("\n### ", 1)[0]
    return next(line for line in section.splitlines() if line.startswith(f"| `{key}` |"))


def test_the_reference_says_what_the_error_says(tmp_path):
    """A value out of range is refused with the words of the reference's *expected* column."""
    page = configref.render()
    table = {"rig": {"name": "r", "state_dir": str(tmp_path)}, "detector": {"hysteresis": 5.0},
             "sources": {"s": {"driver": "simulated"}}, "channels": {"vs": {"source": "s"}}}
    with pytest.raises(ConfigError) as info:
        from_dict(table, "rig.toml")
    expected = _row(page, "[detector]", "hysteresis").split(" | ")[1]
    assert expected == "a number in [0, 0.9]"
    assert expected in str(info.value) and "detector.hysteresis" in str(info.value)


def _dotted(table: dict, prefix: str = ""):
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and value:
            yield from _dotted(value, name)
        yield name


@pytest.mark.parametrize("example", sorted((ROOT / "examples").glob("*.toml")),
                         ids=lambda p: p.name)
def test_every_key_of_the_shipped_examples_is_in_the_reference(example):
    """Each key the examples set has its row: the daemon's tables and the drivers' options."""
    rows = {r.key for r in configref.rows()}
    config = load_toml(example)
    missing = []
    for name in _dotted(config):
        parts = name.split(".")
        if parts[0] in ("sources", "channels") and len(parts) > 1:
            parts[1] = "*"
        if parts[0] == "outputs" and len(parts) > 1:
            parts[1] = config["outputs"][parts[1]].get("kind", parts[1])
            if len(parts) > 3 and parts[2] == "config":
                continue  # any Zenoh setting, passed on as it is
        if parts[0] == "sources" and len(parts) > 3 and parts[2] == "options":
            driver = config["sources"][name.split(".")[1]]["driver"]
            parts = ["drivers", driver, parts[3]]  # an option's own table is its value
        key = ".".join(parts)
        if key not in rows and not any(r.startswith(key + ".") for r in rows):
            missing.append(name)
    assert missing == []


def test_the_readme_reads_in_five_minutes():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 300


def test_the_readme_has_the_test_command_ci_runs():
    command = 'python3 -m pip install -q -e ".[test]" && ruff check . && python3 -m pytest -q'
    assert command in README.read_text(encoding="utf-8")
    assert command in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


def test_the_readme_names_every_command():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    text = README.read_text(encoding="utf-8")
    commands = text.split("## Commands", 1)[1].split("\n## ", 1)[0]
    missing = [name for name in sub.choices if f"`gearwatch {name}" not in commands]
    assert missing == []


def test_the_readme_has_the_section_error_messages_point_to():
    from drivers.manifest import README as where

    title = re.fullmatch(r"'(.+)' in the README", where).group(1)
    assert f"\n## {title}\n" in README.read_text(encoding="utf-8")


WRITTEN = [README, ROOT / "CHANGELOG.md",
           *sorted(p for p in (ROOT / "docs").rglob("*.md")
                   if "_build" not in p.parts and p != configref.PAGE)]


@pytest.mark.parametrize("page", WRITTEN, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_leads_to_a_file(page):
    """A link to the generated reference leads to the page the build writes."""
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        path = target.split("#", 1)[0]
        if not path or re.match(r"[a-z]+:", path):
            continue
        if not (page.parent / path).exists() and (page.parent / path).resolve() != configref.PAGE:
            broken.append(target)
    assert broken == []
