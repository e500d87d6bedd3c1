"""The store the browser tests serve, made the way a user makes one: the example building through
`bimloc ingest`, a short simulated drive (`bimloc simulate`), a localization run on it
(`bimloc localize`) and an as-built comparison (`bimloc compare`). The drive is kept short (30 m,
10 Hz, 360 beams) so the whole preparation takes seconds, not minutes."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from web_e2e import browser

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "building.ifc"
STOREY = "Level 0"
RUN_ID = "web-e2e-run"
COMPARISON_ID = "web-e2e-compare"
SCENARIO = """
seed = 7
[trajectory]
length = 30.0
speed = 0.8
[lidar]
rate = 10.0
beams = 360
[world]
displaced_random = 2
displaced_range = [0.3, 0.5]
clutter = 2
people = 0
"""


@dataclass(frozen=True)
class Prepared:
    store: Path
    storey: str
    run: str  # the run's id, as `bimloc localize --run-id`
    comparison: str


def prepare_store(tmp: Path) -> Prepared:
    store = tmp / "store"
    browser.bimloc("ingest", str(EXAMPLE), "--store", str(store))
    scenario = tmp / "scenario.toml"
    scenario.write_text(SCENARIO)
    bag = tmp / "drive.bag"
    browser.bimloc(
        "simulate", "--store", str(store), "--storey", STOREY, "--out", str(bag), "--config", str(scenario)
    )
    start = json.loads(Path(f"{bag}.json").read_text())["start_pose"]
    pose = [f"{v:.6f}" for v in start]
    on_storey = ("--store", str(store), "--storey", STOREY, "--initial-pose", *pose)
    browser.bimloc("localize", str(bag), *on_storey, "--run-id", RUN_ID)
    browser.bimloc(
        "compare", str(bag), *on_storey, "--report", str(tmp / "compare.json"), "--id", COMPARISON_ID
    )
    return Prepared(store, STOREY, RUN_ID, COMPARISON_ID)
