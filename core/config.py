"""One typed configuration loader for every layer: frozen dataclasses filled from TOML.

A layer's settings are a (nested) frozen dataclass whose defaults make a sensible run. They are
overridden, in this order, by the table of the optional root file ``bimloc.toml`` named after
the layer (``[localizer]``, ``[sim]``, ...; looked up in the working directory, or the file
``$BIMLOC_CONFIG`` names), then by a file given on the command line (the layer's tables at its
top level), then by command-line options. Unknown keys and values of the wrong type are refused
with a one-line :class:`BimlocError` naming the file and the key; field comments give units.

The settings a run used are written beside its outputs (:func:`write_used`), so the run can be
repeated with ``--config`` on that file.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from bimloc.core.errors import BimlocError

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

T = TypeVar("T")
ROOT_FILE = "bimloc.toml"


class _SettingError(Exception):
    """A value that does not fit its field (``where`` names the key)."""

    def __init__(self, where: str, what: str) -> None:
        super().__init__(f"{where}: {what}" if where else what)


def _name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise _SettingError(where, "expected a table")
        return _build(tp, value, where)
    if origin in (Union, types.UnionType):
        options = get_args(tp)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in (o for o in options if o is not type(None)):
            try:
                return _convert(option, value, where)
            except _SettingError as exc:
                errors.append(str(exc))
        raise _SettingError(
            where, f"expected {' or '.join(_name(o) for o in options if o is not type(None))}"
        )
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise _SettingError(
                where, f"expected one of {', '.join(repr(c) for c in choices)}, got {value!r}"
            )
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list | tuple):
            raise _SettingError(where, "expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise _SettingError(where, f"expected a list of {len(args)} values")
        return tuple(
            _convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _SettingError(where, f"expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _SettingError(where, f"expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise _SettingError(where, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise _SettingError(where, f"expected a string, got {value!r}")
        return value
    raise _SettingError(where, f"settings of type {_name(tp)} cannot be given in a file")


def _build(cls: type[T], data: Mapping[str, Any], where: str) -> T:
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    kwargs = {}
    for key, value in data.items():
        at = f"{where}.{key}" if where else key
        if key not in names:
            raise _SettingError(at, f"unknown setting (known: {', '.join(names)})")
        kwargs[key] = _convert(hints[key], value, at)
    try:
        return cls(**kwargs)
    except BimlocError as exc:  # a __post_init__ check
        raise _SettingError(where, str(exc)) from None


def build(
    cls: type[T], data: Mapping[str, Any], source: str | Path | None = None, base: T | None = None
) -> T:
    """``cls`` from parsed TOML ``data`` over ``base`` (default: the defaults)."""
    merged = _merge(to_dict(base), data) if base is not None else data
    try:
        return _build(cls, merged, "")
    except _SettingError as exc:
        raise BimlocError(str(exc), source) from None


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as dicts; a missing or malformed file is a one-line error."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BimlocError("config file not found", p) from None
    except OSError as exc:
        raise BimlocError(f"cannot read config: {exc.strerror}", p) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BimlocError(f"not valid TOML: {exc}", p) from None


def root_file() -> Path | None:
    """The root ``bimloc.toml`` in use: ``$BIMLOC_CONFIG``, else one in the working directory."""
    given = os.environ.get("BIMLOC_CONFIG")
    if given:
        return Path(given)
    p = Path.cwd() / ROOT_FILE
    return p if p.is_file() else None


def _table(data: dict[str, Any], table: str) -> Any:
    for part in table.split("."):
        data = data.get(part, {}) if isinstance(data, dict) else {}
    return data


def load(cls: type[T], table: str, path: str | Path | None = None) -> T:
    """The settings of one layer: defaults, then the root file's ``[table]`` (a dotted name
    reaches a sub-table), then the file at ``path``: the layer's settings at its top level, or,
    shaped like ``bimloc.toml``, under ``[table]`` (no layer has a setting named like its table)."""
    cfg = cls()
    for source, whole in ((root_file(), True), (path, False)):
        if source is None:
            continue
        data = read_toml(source)
        head = table.split(".")[0]
        if whole or head in data:
            data = _table(data, table)
            where = f"{table}."
        else:
            where = ""
        if not isinstance(data, dict):
            raise BimlocError(f"[{table}] must be a table", source)
        if data:
            try:
                cfg = _build(cls, _merge(to_dict(cfg), data), "")
            except _SettingError as exc:
                raise BimlocError(f"{where}{exc}", source) from None
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain dicts and lists (tuples as lists, ``None`` left out: it means "the default")."""

    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return clean(dataclasses.asdict(cfg))


def used_path(output: Path) -> Path:
    """Where the settings behind ``output`` go: beside it, ``<stem>.config.toml``."""
    return output.with_name(f"{output.stem}.config.toml")


def write_used(cfg: Any, path: Path) -> Path:
    """Write the settings a run used as TOML (readable back with ``--config``), never half a file."""
    import tomli_w

    from bimloc.core.files import write_atomic

    return write_atomic(path, tomli_w.dumps(to_dict(cfg)).encode("utf-8"))
