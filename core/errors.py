"""User-facing errors: the CLI prints them as one line and exits non-zero, without a traceback."""

from __future__ import annotations

from pathlib import Path


class BimlocError(Exception):
    """An error caused by input or environment, not by a bug: shown to the user as one line."""

    exit_code = 2

    def __init__(self, message: str, source: str | Path | None = None) -> None:
        self.source = str(source) if source is not None else None
        super().__init__(f"{self.source}: {message}" if self.source else message)


class StoreBusyError(BimlocError):
    """Another process owns the on-disk store (pyoxigraph holds an exclusive lock)."""

    exit_code = 3
