"""Writing a file so that a reader never sees half of it."""

from __future__ import annotations

from pathlib import Path


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` beside ``path`` and rename it into place (a rename within one folder is
    atomic), creating the folder if needed: a crash leaves the old file or the new one."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.partial")
    if isinstance(data, bytes):
        tmp.write_bytes(data)
    else:
        tmp.write_text(data)
    tmp.replace(p)
    return p
