"""The configuration reference, generated from the specs the package checks its files with.

Every file gearwatch reads is checked by `monitor.schema.check` against a spec, a dict of
`monitor.schema.Field`: the daemon configuration (`monitor.runtime.config.TOP` and the tables
it nests, each output kind's ``SPEC``), the drivers' options, a recording's sidecar and a
manifest (`drivers.manifest`), the Zenoh commands (`monitor.outputs.ACK_SPEC`,
`monitor.outputs.LEARN_SPEC`) and the rig description of the gear model
(`offline_model.rig.SPEC`). This module walks them and writes one Markdown page with every
key: its type and limits as the error messages say them, its default and what it means.

A key's meaning is its field's ``doc``; where that is short or absent, ``config-notes.toml``
beside this file adds the words (keyed by the key's dotted name, ``*`` for a table's own
name). `rows` lists every key with its description, which ``tests/test_docs.py`` checks.

Run as a Sphinx extension (the page is written when the build starts), or by hand::

    python3 docs/_ext/configref.py > reference.md
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path

from numpydoc.docscrape import NumpyDocString

from monitor.schema import Field, _expected

HERE = Path(__file__).resolve().parent
NOTES = HERE / "config-notes.toml"
PAGE = HERE.parent / "guide" / "config-reference.md"


@dataclasses.dataclass(frozen=True)
class Row:
    """One key of one table of the reference."""

    part: str  # which file: "The daemon configuration", "Driver options", …
    table: str  # "[outputs.zenoh]", "[[recordings]]", "driver 'replay'"
    key: str  # dotted name, for the notes: "outputs.zenoh.mode"
    name: str  # as written in the file: "mode"
    expected: str
    default: str
    meaning: str


def notes() -> dict[str, str]:
    """The words added to a key's meaning, by dotted key."""
    return tomllib.loads(NOTES.read_text(encoding="utf-8"))


def _default(field: Field | None, default=inspect.Parameter.empty) -> str:
    value = field.default if field is not None and not field.required else default
    if field is not None and field.required or value is inspect.Parameter.empty:
        return "required"
    if value is None:
        return "none"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, dict) and not value:
        return "`{}`"
    if isinstance(value, float) and len(repr(value)) > 10:
        return f"`{value:.6g}`"  # 0.0101972, not 0.010197162129779284
    return f"`{value!r}`"


def _meaning(key: str, doc: str, extra: dict[str, str]) -> str:
    words = [w for w in (doc, extra.get(key, "")) if w]
    return "; ".join(words)


def _walk(spec: dict[str, Field], part: str, table: str, key: str, shown: str,
          extra: dict[str, str]) -> Iterator[Row]:
    """The rows of ``spec``, then of the tables it nests. ``key`` is the dotted prefix of the
    notes, ``shown`` that of the nested tables' names as written in the file."""
    nested = []
    for name, field in spec.items():
        dotted = f"{key}.{name}" if key else name
        if field.spec is not None and field.type in (dict, list):
            nested.append((name, field, dotted))
            if field.type is dict:
                continue
        plain = dataclasses.replace(field, doc="")
        yield Row(part, table, dotted, name, _expected(plain), _default(field),
                  _meaning(dotted, field.doc, extra))
    for name, field, dotted in nested:
        inner = f"{shown}.{name}" if shown else name
        sub = f"[{inner}]" if field.type is dict else f"[[{inner}]]"
        yield from _walk(field.spec, part, sub, dotted, inner, extra)


def _outputs(extra: dict[str, str]) -> Iterator[Row]:
    from monitor.outputs import BUILTIN

    yield Row(DAEMON, "[outputs.NAME]", "outputs.*.kind", "kind",
              "one of " + ", ".join(repr(k) for k in BUILTIN), "the table's name",
              _meaning("outputs.*.kind", "", extra))
    for kind, target in BUILTIN.items():
        module, _, name = target.partition(":")
        cls = getattr(importlib.import_module(module), name)
        yield from _walk(cls.SPEC, DAEMON, f"[outputs.{kind}]", f"outputs.{kind}",
                         f"outputs.{kind}", extra)


def _drivers(extra: dict[str, str]) -> Iterator[Row]:
    """Every option of every built-in driver: its constructor's parameters, checked by the
    module's option spec where it has one, described by the field or the class docstring."""
    from drivers.registry import BUILTIN

    for kind, target in BUILTIN.items():
        module_name, _, name = target.partition(":")
        module = importlib.import_module(module_name)
        cls = getattr(module, name)
        fields = getattr(module, "_OPTIONS", {})
        params = {}
        for section in ("Parameters", "Other Parameters"):
            for p in NumpyDocString(inspect.getdoc(cls) or "")[section]:
                for n in p.name.split(","):
                    params[n.strip()] = " ".join(p.desc)
        table = f"driver {kind!r}"
        for pname, param in inspect.signature(cls.__init__).parameters.items():
            if pname == "self" or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
                continue
            key = f"drivers.{kind}.{pname}"
            field = fields.get(pname)
            expected = "—" if field is None else _expected(dataclasses.replace(field, doc=""))
            # the class docstring says it at length; the field's doc is the short form
            doc = params.get(pname) or (field.doc if field is not None else "")
            default = _default(None, param.default)
            yield Row(DRIVERS, table, key, pname, expected, default, _meaning(key, doc, extra))


def rows() -> list[Row]:
    """Every key of every file gearwatch reads, in the order of the reference page."""
    from drivers import manifest
    from monitor.outputs import ACK_SPEC, LEARN_SPEC
    from monitor.runtime.config import CHANNEL, SOURCE, TOP
    from offline_model.rig import SPEC as RIG

    extra = notes()
    out: list[Row] = []
    top = {k: f for k, f in TOP.items() if f.spec is not None}
    out += _walk(top, DAEMON, "", "", "", extra)
    out += _walk(SOURCE, DAEMON, "[sources.NAME]", "sources.*", "", extra)
    out += _walk(CHANNEL, DAEMON, "[channels.NAME]", "channels.*", "", extra)
    out += _outputs(extra)
    out += _drivers(extra)
    out += _walk(manifest.RECORDING_SPEC, RECORDINGS, "a sidecar, or a manifest's top level",
                 "sidecar", "", extra)
    top_manifest = {k: f for k, f in manifest.MANIFEST_SPEC.items()
                    if k not in manifest.RECORDING_SPEC}
    out += _walk(top_manifest, RECORDINGS, "a manifest", "manifest", "", extra)
    out += _walk(ACK_SPEC, COMMANDS, "`gearwatch/<rig>/ack/<operator>`", "ack", "", extra)
    out += _walk(LEARN_SPEC, COMMANDS, "`gearwatch/<rig>/learn/<operator>`", "learn", "",
                 extra)
    out += _walk(RIG, MODEL, "the rig file's top level", "rigfile", "", extra)
    return out


DAEMON = "The daemon configuration"
DRIVERS = "Driver options"
RECORDINGS = "Recordings: sidecars and manifests"
COMMANDS = "Zenoh commands"
MODEL = "The rig description"

#: Each part of the page, with the words that open it.
_PARTS = {
    DAEMON: "`gearwatch run --config rig.toml`: every path in it is relative to the file's "
            "folder. A table of `[outputs]` is named by its kind (`[outputs.can]`), or names "
            "its `kind` (`[outputs.can_rig2]` with `kind = \"can\"`).",
    DRIVERS: "The `options` of a `[sources.NAME]` table, by its `driver` (the same keywords "
             "as the driver's class in the [API reference](../api.md)).",
    RECORDINGS: "A recording's sidecar `<file>.toml`, and a manifest that lists several "
                "(see [Sidecars and manifests](drivers.md#sidecars-and-manifests)): a "
                "manifest's top-level `fs`, `labels` and `channels` are defaults for every "
                "recording, which may override them.",
    COMMANDS: "The JSON an operator puts on a command key (see [Security](security.md)).",
    MODEL: "The gear model's rig file (`gearwatch model … --rig FILE`; the built-in one is "
           "`offline_model/rigs/paper.toml`).",
}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render() -> str:
    """The reference page, Markdown."""
    lines = ["# Configuration reference", "",
             "Generated from the specs every file is checked with when it is read "
             "(`monitor.schema`): an unknown key, a wrong type or a value out of range stops "
             "with one line naming the file, the key and what was expected, as the "
             "*expected* column says it.", ""]
    parts: dict[str, dict[str, list[Row]]] = {part: {} for part in _PARTS}
    for row in rows():
        parts[row.part].setdefault(row.table, []).append(row)
    for part, tables in parts.items():
        lines += [f"## {part}", "", _PARTS[part], ""]
        for table, items in tables.items():
            lines += [f"### {table}", "", "| key | expected | default | meaning |",
                      "|---|---|---|---|"]
            lines += [f"| `{r.name}` | {_cell(r.expected)} | {_cell(r.default)} | "
                      f"{_cell(r.meaning)} |" for r in items]
            lines.append("")
    return "\n".join(lines)


def _write(app) -> None:
    text = render()
    if not PAGE.exists() or PAGE.read_text(encoding="utf-8") != text:
        PAGE.write_text(text, encoding="utf-8")


def setup(app):
    app.connect("builder-inited", _write)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    sys.stdout.write(render())
