"""Every benchmark script answers ``--help`` with its usage and runs nothing (the README's
Benchmarks table promises it; a script reading ``sys.argv`` by hand ran its whole benchmark
for ``--help`` and took unknown flags silently)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p for p in BENCH.glob("[a-z]*.py") if '__name__ == "__main__"' in p.read_text())


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_help_prints_usage_and_exits(script: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=120, cwd=BENCH.parent
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("usage:"), out.stdout[:500]


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_unknown_flag_is_refused(script: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(script), "--no-such-flag"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=BENCH.parent,
    )
    assert out.returncode == 2 and "unrecognized arguments: --no-such-flag" in out.stderr, out.stderr[-2000:]
