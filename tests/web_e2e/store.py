"""The store the browser tests serve: the example building ingested by `bimloc ingest` when that
command exists, else the hand-written map of ``handmade.py`` loaded with `bimloc load`."""

from __future__ import annotations

import subprocess
from pathlib import Path

from web_e2e import browser as B
from web_e2e.handmade import turtle

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "building.ifc"


def has_command(name: str) -> bool:
    return subprocess.run([B.BIMLOC, name, "--help"], capture_output=True, timeout=60).returncode == 0


def prepare_store(tmp: Path) -> Path:
    store = tmp / "store"
    if EXAMPLE.exists() and has_command("ingest"):
        B.bimloc("ingest", str(EXAMPLE), "--store", str(store))
    else:
        trig = tmp / "handmade.trig"
        trig.write_text(turtle(2))
        B.bimloc("load", str(trig), "--store", str(store))
    return store
