"""Text files of records: writing one so that a reader never sees half of it, and reading
its data lines."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator
from pathlib import Path

from bimloc.core.errors import BimlocError


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) beside ``path`` and rename it into place (a rename within
    one folder is atomic), creating the folder if needed: a crash leaves the old file or the new
    one, and writers racing for one path leave one of their files whole. A path :func:`check_writable` refuses is refused the same way."""
    p = Path(path)
    tmp = partial_path(p)
    check_writable(p)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
        tmp.replace(p)
    except OSError as exc:  # named by the file meant, not by the folder or partial file that failed
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise BimlocError(f"cannot write the file ({exc.strerror or exc})", p) from None
    return p


def partial_path(path: str | Path) -> Path:
    """Where a file is written before it is renamed to ``path``: beside it, hidden, one per
    writing process and thread."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}-{threading.get_ident()}.partial")


def check_writable(*paths: str | Path | None) -> None:
    """Refuse, before a long run, an output that could not be written at its end: one whose
    nearest existing folder is a file or not writable (None: no such output)."""
    for path in paths:
        if path is None:
            continue
        p = Path(path)
        folder = next(a for a in p.absolute().parents if a.exists())
        if not folder.is_dir():
            raise BimlocError(f"cannot write the file: {folder} is not a folder", p)
        if not os.access(folder, os.W_OK):
            raise BimlocError(f"cannot write the file: {folder} is not writable", p)


def data_lines(path: Path, what: str) -> Iterator[tuple[int, str]]:
    """Each data line of the text file ``path`` (stripped) with its number from 1: blank lines
    and ``#`` comments are skipped. A missing file is ``BimlocError("<what> not found")``."""
    if not path.exists():
        raise BimlocError(f"{what} not found", path)
    for k, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield k, s
