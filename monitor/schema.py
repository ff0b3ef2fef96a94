"""Validation of TOML/JSON tables against a small declarative spec.

Every configuration file of the package (daemon config, rig description, replay manifest,
instrument command table, thresholds profile) is checked with `check`, so an unknown key, a
wrong type or a value out of range is one `ConfigError` naming the file, the key and what was
expected.

Examples
--------
>>> spec = {"fs": Field(float, minimum=0, exclusive=True), "name": Field(str, default="vs")}
>>> check({"fs": 10000}, spec, file="rig.toml", prefix="channels.vs")
{'fs': 10000.0, 'name': 'vs'}
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError

_REQUIRED = object()

_TYPE_NAMES = {bool: "true or false", int: "a whole number", float: "a number", str: "a string",
               list: "a list", dict: "a table"}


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
        Inclusive limits (strict with ``exclusive=True``) for numbers.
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
        value, ok = float(value), True
    if not ok:
        raise ConfigError(f"expected {_expected(f)}, got {value!r}", file, key)
    if f.choices is not None and value not in f.choices:
        raise ConfigError(f"expected {_expected(f)}, got {value!r}", file, key)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi = f.minimum, f.maximum
        bad = value != value  # NaN
        if lo is not None:
            bad |= value <= lo if f.exclusive else value < lo
        if hi is not None:
            bad |= value >= hi if f.exclusive else value > hi
        if bad:
            raise ConfigError(f"expected {_expected(f)}, got {value!r}", file, key)
    if f.spec is not None and isinstance(value, dict):
        value = check(value, f.spec, file, key)
    elif f.spec is not None and isinstance(value, list):
        value = [check(v, f.spec, file, f"{key}[{i}]") if isinstance(v, dict) else v
                 for i, v in enumerate(value)]
    return value


def check(table: dict, spec: dict[str, Field], file: str | None = None,
          prefix: str = "") -> dict:
    """Validate ``table`` against ``spec``; return a new dict with defaults filled in.

    Raises
    ------
    ConfigError
        On an unknown key, a missing required key, a wrong type or a value out of range.
    """
    if not isinstance(table, dict):
        raise ConfigError(f"expected a table, got {table!r}", file, prefix or None)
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


def load_toml(path: str | Path) -> dict:
    """Read a TOML file; a syntax error becomes a `ConfigError` naming the file and line."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("file not found", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", str(path)) from None
