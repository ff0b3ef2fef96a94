"""The import graph of the project: no circles, and no import from a lower layer to a higher.

Every import statement of every module counts, those inside functions and under
``TYPE_CHECKING`` too: a circle through a function-level import still ties two modules
together, and a type-only import still says one layer knows of another. A registry's
``"package.module:Name"`` (the outputs', the drivers') is imported by name when used: it must
not point up the layers either, though it may name the modules that import the registry.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("monitor", "drivers", "offline_model")
#: ``"package.module:Name"``, as a registry names what it imports when asked for it
BY_NAME = re.compile(rf"({'|'.join(PACKAGES)})(\.\w+)*:\w+")

#: The layers, lowest first; a module may import its own layer and those below it. A name
#: ending in ``.*`` is a package with every module in it; any other name is one module.
LAYERS: tuple[tuple[str, ...], ...] = (
    # the streaming DSP core imports nothing else of the project
    ("monitor.dsp.*",),
    # shared by every layer: the error family, configuration schema, events, files, network,
    # the kernels' cache, the plots' visual convention
    ("monitor", "monitor.errors", "monitor.schema", "monitor.events", "monitor.atomic",
     "monitor.portable", "monitor.writes", "monitor.net", "monitor.kernels",
     "monitor.plotstyle"),
    ("monitor.detection.*",),
    # the paper's model writes profiles; the simulated driver runs it
    ("offline_model.*",),
    ("drivers.*",),
    # the trend history: its levels, stores and queries (its writer is an output)
    ("monitor.trends.*",),
    ("monitor.outputs.*",),
    ("monitor.runtime.*",),
    ("monitor.fleet.*",),
    # the operator's console in the browser: the fleet's state on pages, commands from them
    ("monitor.console.*",),
    ("monitor.bench.*",),
    ("monitor.cli.*", "monitor.__main__"),
)


def modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the project's packages."""
    found = {}
    for package in PACKAGES:
        for file in sorted((ROOT / package).rglob("*.py")):
            parts = file.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = file
    return found


MODULES = modules()


def _module_of(name: str) -> str | None:
    """The project module that importing ``name`` runs last: ``name`` itself or the package
    it lies in (``monitor.outputs.Journal`` is ``monitor.outputs``)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports(module: str) -> list[tuple[str, int]]:
    """``(imported module, line)`` of every import of the project in ``module``."""
    file = MODULES[module]
    package = module if file.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"), str(file))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, *([base] if base else [])])
            # ``from monitor.outputs import rerun`` imports the module monitor.outputs.rerun
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                       for a in node.names]
        else:
            continue
        for target in targets:
            imported = _module_of(target)
            if imported is not None and imported != module:
                found.append((imported, node.lineno))
    return list(dict.fromkeys(found))  # one per module and line


def named(module: str) -> list[tuple[str, int]]:
    """``(module, line)`` of every ``"package.module:Name"`` string in ``module``."""
    file = MODULES[module]
    found = []
    for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"), str(file))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and BY_NAME.fullmatch(node.value):
            imported = _module_of(node.value.partition(":")[0])
            if imported is not None:
                found.append((imported, node.lineno))
    return found


GRAPH = {m: imports(m) for m in MODULES}
NAMED = {m: named(m) for m in MODULES}


def layer(module: str) -> int:
    """Index in `LAYERS` of ``module``'s layer; -1 when no layer names it."""
    for i, entries in enumerate(LAYERS):
        for entry in entries:
            package = entry.removesuffix(".*")
            if module == package or (entry.endswith(".*") and module.startswith(package + ".")):
                return i
    return -1


def name(rank: int) -> str:
    """What a message calls the layer at index ``rank`` of `LAYERS`."""
    return LAYERS[rank][0].removesuffix(".*")


def where(module: str, line: int) -> str:
    return f"{MODULES[module].relative_to(ROOT).as_posix()}:{line}"


def circles(graph: dict[str, list[tuple[str, int]]] = GRAPH) -> list[list[str]]:
    """Every strongly connected group of more than one module of ``graph`` (Tarjan's
    algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w, _ in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return groups


def test_every_module_has_a_layer():
    unplaced = [m for m in MODULES if layer(m) < 0]
    assert not unplaced, f"modules in no layer of LAYERS: {', '.join(unplaced)}"


def test_no_module_imports_a_higher_layer():
    upward = [f"{where(m, line)}: {m} (layer {name(layer(m))}) imports {t} "
              f"(layer {name(layer(t))})"
              for m in MODULES for t, line in GRAPH[m] + NAMED[m] if layer(t) > layer(m)]
    assert not upward, "imports up the layers:\n" + "\n".join(upward)


def test_no_modules_import_each_other_in_a_circle():
    found = []
    for group in circles():
        members = set(group)
        edges = [f"{where(m, line)}: {m} imports {t}"
                 for m in group for t, line in GRAPH[m] if t in members]
        found.append("; ".join(edges))
    assert not found, "circles:\n" + "\n".join(found)


@pytest.mark.parametrize("source, expected", [
    ("from .base import Output", [("monitor.outputs.base", 1)]),
    ("from . import base", [("monitor.outputs.base", 1)]),
    ("from .. import errors", [("monitor.errors", 1)]),
    ("import monitor.dsp.bands as bands", [("monitor.dsp.bands", 1)]),
    ("from monitor.outputs import Journal", [("monitor.outputs", 1)]),
    ("def f():\n    from monitor.cli.router import run", [("monitor.cli.router", 2)]),
    ("import numpy", []),
])
def test_imports_are_read_as_python_resolves_them(tmp_path, monkeypatch, source, expected):
    file = tmp_path / "probe.py"
    file.write_text(source, encoding="utf-8")
    monkeypatch.setitem(MODULES, "monitor.outputs.probe", file)
    assert imports("monitor.outputs.probe") == expected


def test_a_circle_is_found_through_any_number_of_modules():
    graph = {"a": [("b", 1)], "b": [("c", 4)], "c": [("a", 9), ("d", 2)], "d": [("e", 3)],
             "e": [("d", 5)], "f": [("a", 1)]}
    assert sorted(circles(graph)) == [["a", "b", "c"], ["d", "e"]]


def test_a_package_takes_every_module_in_it_and_a_plain_name_only_itself():
    assert layer("monitor.dsp.dwt") < layer("monitor.net") < layer("monitor.detection.profile")
    assert layer("monitor.fleet.router") < layer("monitor.bench.scale") < layer("monitor.cli")
    assert layer("monitor.somewhere_new") == -1


def test_a_registry_names_modules_by_their_import_path(tmp_path, monkeypatch):
    file = tmp_path / "probe.py"
    file.write_text('KINDS = {"x": "monitor.cli.router:run",\n         "y": "not a path:x"}\n',
                    encoding="utf-8")
    monkeypatch.setitem(MODULES, "monitor.outputs.probe", file)
    assert named("monitor.outputs.probe") == [("monitor.cli.router", 1)]
