"""Validation of TOML/JSON tables against a small declarative spec.

Every configuration file of the package (daemon config, rig description, replay manifest,
instrument command table, thresholds profile) is checked with `check`, so an unknown key, a
wrong type or a value out of range is one `ConfigError` naming the file, the key and what was
expected. `load_toml` and `load_json` turn every way a file can fail to parse (not found, a
folder, not UTF-8, bad syntax, nested too deeply) into such an error too.

A number must be finite and, on each side without an explicit limit, within ±`MAGNITUDE`:
no quantity in these files is larger in its SI unit, so 1e300 is a typing mistake, not a
value (a field that truly needs infinity says ``finite=False``).

Examples
--------
>>> spec = {"fs": Field(float, minimum=0, exclusive=True), "name": Field(str, default="vs")}
>>> check({"fs": 10000}, spec, file="rig.toml", prefix="channels.vs")
{'fs': 10000.0, 'name': 'vs'}
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError

_REQUIRED = object()

#: Largest magnitude of a number whose field sets no limit on that side.
MAGNITUDE = 1e15

_TYPE_NAMES = {bool: "true or false", int: "a whole number", float: "a number", str: "a string",
               list: "a list", tuple: "a list", dict: "a table", Path: "a path",
               type(None): "none"}


@dataclass(frozen=True)
class Field:
    """One key of a table.

    Parameters
    ----------
    type : type or tuple of types
        Expected Python type; ``float`` accepts integers and converts them.
    default : optional
        Value when the key is absent; absent and no default means required.
    minimum, maximum : float, optional
        Inclusive limits (strict with ``exclusive=True``) for numbers; a side without one is
        limited to ±`MAGNITUDE`.
    finite : bool
        Refuse NaN and ±infinity (the default).
    choices : tuple, optional
        Allowed values.
    spec : dict, optional
        Nested spec for a table value; for a list, applied to each element that is a table.
    doc : str
        What the key means, with units; used in error messages.
    """

    type: Any
    default: Any = _REQUIRED
    minimum: float | None = None
    maximum: float | None = None
    exclusive: bool = False
    finite: bool = True
    choices: tuple | None = None
    spec: dict | None = None
    doc: str = ""

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED


def _expected(f: Field) -> str:
    types = f.type if isinstance(f.type, tuple) else (f.type,)
    text = " or ".join(_TYPE_NAMES.get(t, t.__name__) for t in types)
    if f.choices:
        text = "one of " + ", ".join(repr(c) for c in f.choices)
    lo, hi = f.minimum, f.maximum
    op = ">" if f.exclusive else ">="
    if lo is not None and hi is not None:
        text += f" in [{lo:g}, {hi:g}]" if not f.exclusive else f" in ({lo:g}, {hi:g})"
    elif lo is not None:
        text += f" {op} {lo:g}"
    elif hi is not None:
        text += f" {'<' if f.exclusive else '<='} {hi:g}"
    return text + (f" ({f.doc})" if f.doc else "")


def _value(value: Any, f: Field, file: str | None, key: str) -> Any:
    types = f.type if isinstance(f.type, tuple) else (f.type,)
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
    if not ok and float in types and isinstance(value, int) and not isinstance(value, bool):
        if abs(value) > 1e308:  # beyond float64
            raise ConfigError(f"expected {_expected(f)}, got an integer beyond ±1e308", file,
                              key)
        value, ok = float(value), True
    if not ok:
        raise ConfigError(f"expected {_expected(f)}, got {_short(value)}", file, key)
    if f.choices is not None and value not in f.choices:
        raise ConfigError(f"expected {_expected(f)}, got {_short(value)}", file, key)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        _number(value, f, file, key)
    if f.spec is not None and isinstance(value, dict):
        value = check(value, f.spec, file, key)
    elif f.spec is not None and isinstance(value, list):
        value = [check(v, f.spec, file, f"{key}[{i}]") if isinstance(v, dict) else v
                 for i, v in enumerate(value)]
    return value


def _short(value: Any) -> str:
    """``repr(value)`` cut to 80 characters: an error is one readable line."""
    if isinstance(value, int) and value.bit_length() > 256:
        return "an integer beyond ±1e77"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _number(value: float, f: Field, file: str | None, key: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        if f.finite or value != value:
            raise ConfigError(f"expected a finite number: {_expected(f)}, got {value!r}",
                              file, key)
        return
    lo, hi = f.minimum, f.maximum
    bad = False
    if lo is not None:
        bad |= value <= lo if f.exclusive else value < lo
    if hi is not None:
        bad |= value >= hi if f.exclusive else value > hi
    if bad:
        raise ConfigError(f"expected {_expected(f)}, got {_short(value)}", file, key)
    if (lo is None and value < -MAGNITUDE) or (hi is None and value > MAGNITUDE):
        raise ConfigError(f"expected {_expected(f)} of magnitude at most {MAGNITUDE:g}, got "
                          f"{_short(value)}", file, key)


def check(table: dict, spec: dict[str, Field], file: str | None = None,
          prefix: str = "") -> dict:
    """Validate ``table`` against ``spec``; return a new dict with defaults filled in.

    Raises
    ------
    ConfigError
        On an unknown key, a missing required key, a wrong type or a value out of range.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"expected a table, got {_short(table)}", file, prefix or None)
    join = (lambda k: f"{prefix}.{k}") if prefix else (lambda k: k)
    unknown = sorted(set(table) - set(spec))
    if unknown:
        raise ConfigError(f"unknown key; allowed keys are: {', '.join(sorted(spec))}",
                          file, join(unknown[0]))
    out = {}
    for name, f in spec.items():
        if name in table:
            out[name] = _value(table[name], f, file, join(name))
        elif f.required:
            raise ConfigError(f"missing; expected {_expected(f)}", file, join(name))
        elif f.spec is not None and isinstance(f.default, dict):
            out[name] = check(f.default, f.spec, file, join(name))
        else:
            out[name] = copy.deepcopy(f.default)  # never share a mutable default
    return out


def _text(path: Path) -> str:
    """The UTF-8 text of a file; any failure is a `ConfigError` naming the file."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError("file not found", str(path)) from None
    except IsADirectoryError:
        raise ConfigError("is a folder, not a file", str(path)) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror or exc}", str(path)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text: byte 0x{data[exc.start]:02x} at byte offset "
                          f"{exc.start}", str(path)) from None


def load_toml(path: str | Path) -> dict:
    """Read a TOML file; a syntax error becomes a `ConfigError` naming the file and line."""
    path = Path(path)
    text = _text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(path)) from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise ConfigError("not valid TOML: arrays or tables nested too deeply",
                          str(path)) from None


def parse_json(text: str, file: str | None = None) -> Any:
    """Parse JSON text; a syntax error becomes a `ConfigError` naming the file and byte."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"not valid JSON at line {exc.lineno} column {exc.colno} "
                          f"(byte {exc.pos}): {exc.msg}", file) from None
    except RecursionError:  # json decodes nested arrays and objects recursively
        raise ConfigError("not valid JSON: arrays or objects nested too deeply", file) from None
    except ValueError as exc:  # an integer longer than sys.get_int_max_str_digits()
        raise ConfigError(f"not valid JSON: {exc}", file) from None


def load_json(path: str | Path) -> Any:
    """Read a JSON file; every failure is a `ConfigError` naming the file."""
    path = Path(path)
    return parse_json(_text(path), str(path))
