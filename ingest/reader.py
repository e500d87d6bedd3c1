"""Open an IFC file with a one-line, user-facing error for every way it can be unusable.

ifcopenshell reports bad files as assorted exceptions (or, for some truncations, not at all);
``open_ifc`` turns each into a :class:`BimlocError` naming the file and the problem, so the CLI
never shows a traceback for bad input.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from bimloc.core.errors import BimlocError

if TYPE_CHECKING:
    import ifcopenshell

SUPPORTED_SCHEMAS = ("IFC2X3", "IFC4", "IFC4X3_ADD2")
_SCHEMA_RE = re.compile(rb"FILE_SCHEMA\s*\(\s*\(\s*'([^']*)'", re.IGNORECASE)
_HEAD = 64 * 1024  # the header is at the start; reading more is wasted work
_INSTANCE_RE = re.compile(rb"^[ \t]*#(\d+)[ \t]*=", re.MULTILINE)  # an entity instance line
_REF_RE = re.compile(rb"#(\d+)")
_STRING_RE = re.compile(rb"'(?:[^']|'')*'")  # a STEP string ('' is a quote inside it)


def declared_schema(path: Path) -> str | None:
    """The schema named in FILE_SCHEMA, read from the header without parsing the model."""
    with path.open("rb") as fh:
        head = fh.read(_HEAD)
    m = _SCHEMA_RE.search(head)
    return m.group(1).decode("ascii", "replace").strip() if m else None


def _check_text(path: Path) -> None:
    size = path.stat().st_size
    if size == 0:
        raise BimlocError("file is empty", path)
    with path.open("rb") as fh:
        head = fh.read(_HEAD)
        fh.seek(max(0, size - 4096))
        tail = fh.read()
    if not head.lstrip().upper().startswith(b"ISO-10303-21"):
        raise BimlocError("not an IFC file (no ISO-10303-21 STEP header)", path)
    schema = declared_schema(path)
    if schema is None:
        raise BimlocError("not an IFC file (header has no FILE_SCHEMA)", path)
    if schema.upper() not in SUPPORTED_SCHEMAS:
        raise BimlocError(
            f"unsupported IFC schema '{schema}' (supported: {', '.join(SUPPORTED_SCHEMAS)})", path
        )
    if b"END-ISO-10303-21" not in tail.upper():
        raise BimlocError("file is truncated (no END-ISO-10303-21 trailer)", path)


def open_ifc(path: str | Path) -> ifcopenshell.file:
    """Open ``path`` as an IFC model, or raise :class:`BimlocError` saying what is wrong."""
    import ifcopenshell

    p = Path(path)
    if not p.exists():
        raise BimlocError("file not found", p)
    if not p.is_file():
        raise BimlocError("not a file", p)
    _check_text(p)
    try:
        model = ifcopenshell.open(str(p))
    except Exception as exc:  # ifcopenshell raises several unrelated types for bad files
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "schema" in text.lower():
            raise BimlocError(f"unsupported IFC schema: {text}", p) from None
        raise BimlocError(f"cannot read IFC file: {text}", p) from None
    if not any(True for _ in model):
        raise BimlocError("IFC file has no entities in its DATA section", p)
    _check_complete(p, model)
    return model


def _check_complete(path: Path, model: ifcopenshell.file) -> None:
    """What ifcopenshell lets through silently: it stops at the first syntax error in DATA and
    returns the entities before it (a partial model), and it reads a reference to a missing
    instance as None (which code reading required attributes then trips over). Every ``#N=``
    must have become an entity and every ``#N`` outside strings must be defined (ISO 10303-21).
    0.14 s for Office_A (4 MB)."""
    data = path.read_bytes()
    body = _STRING_RE.sub(b"''", data[max(0, data.find(b"DATA;")) :])
    declared = _INSTANCE_RE.findall(body)
    parsed = sum(1 for _ in model)
    if parsed < len(declared):
        have = {e.id() for e in model}
        missing = next((m for m in _INSTANCE_RE.finditer(data) if int(m.group(1)) not in have), None)
        what = "duplicate entity ids (#N= used twice)"
        if missing:
            line = data.count(b"\n", 0, missing.start()) + 1
            what = f"syntax error from line {line} (#{int(missing.group(1))})"
        raise BimlocError(
            f"cannot read IFC file: {what}; only {parsed:,} of {len(declared):,} entities parsed", path
        )
    dangling = set(_REF_RE.findall(body)) - set(declared)
    if dangling:
        first = min(dangling, key=int)
        raise BimlocError(
            f"broken IFC file: {len(dangling)} reference(s) to entities that do not exist (e.g. #{int(first)})",
            path,
        )


def length_unit_scale(model: ifcopenshell.file) -> float:
    """Metres per file length unit (0.001 for mm, 0.3048 for feet)."""
    import ifcopenshell.util.unit

    return float(ifcopenshell.util.unit.calculate_unit_scale(model))
