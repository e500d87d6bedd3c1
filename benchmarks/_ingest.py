"""Benchmark helper: ``bimloc ingest`` in a fresh process, as a user runs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def ingest(ifc: Path, store_dir: Path) -> str | None:
    """Ingest ``ifc`` into the store at ``store_dir``; the CLI's error line if it failed, else None."""
    p = subprocess.run(
        [sys.executable, "-c", "from bimloc.cli import main; main()", "ingest", str(ifc), "--store", str(store_dir)],
        capture_output=True,
        text=True,
    )
    if p.returncode:
        return p.stderr.strip().splitlines()[-1] if p.stderr.strip() else f"exit {p.returncode}"
    return None
