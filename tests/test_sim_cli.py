"""``bimloc simulate`` on the ingested example building, the example scenario, and bad input."""

from __future__ import annotations

import json

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from bimloc.cli import app
from bimloc.core.errors import BimlocError
from bimloc.sim import config as sim_config

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "examples" / "scenario.toml"


def test_example_scenario_is_valid():
    cfg = sim_config.load_config(SCENARIO)
    assert cfg.seed == 7 and cfg.lidar.upside_down and cfg.world.people == 2
    assert cfg.trajectory.length == tomllib.loads(SCENARIO.read_text())["trajectory"]["length"]


def test_simulate_command_on_the_example_building(example_store_dir, tmp_path):
    data = tomllib.loads(SCENARIO.read_text())
    data["trajectory"]["length"] = 12.0  # a short drive keeps the test quick
    cfg_path = tmp_path / "short.toml"
    cfg_path.write_text(_toml(data))
    out = tmp_path / "run.bag"
    res = CliRunner().invoke(
        app,
        ["simulate", "--store", str(example_store_dir), "--storey", "Level 0", "--out", str(out),
         "--config", str(cfg_path), "--truth", str(tmp_path / "run.tum")],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "scans" in res.output
    doc = json.loads((tmp_path / "run.bag.json").read_text())
    from bimloc.query.map import storey_features
    from bimloc.query.open import opened

    with opened(example_store_dir, read_only=True) as store:
        feats = storey_features(store, "Level 0")
    gids = {f.global_id for f in feats}
    curtain = {f.global_id for f in feats if f.ifc_class == "IfcCurtainWall"}
    kinds = [p["kind"] for p in doc["perturbations"]]
    assert kinds.count("displaced") == 2 and kinds.count("person") == 2 and kinds.count("clutter") == 6
    assert all(p["global_id"] in gids for p in doc["perturbations"] if "global_id" in p)
    assert curtain and curtain <= {p["global_id"] for p in doc["perturbations"] if p["kind"] == "glass"}
    assert doc["storey"] == "Level 0" and doc["seed"] == 7 and doc["truth_tum"].endswith("run.tum")
    assert (tmp_path / "run.tum").read_text().count("\n") > 100


def _toml(data: dict) -> str:
    """A tiny TOML writer for the scenario's shape (tables of scalars and lists)."""

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    top = [f"{k} = {val(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = [
        f"[{k}]\n" + "\n".join(f"{kk} = {val(vv)}" for kk, vv in v.items())
        for k, v in data.items()
        if isinstance(v, dict)
    ]
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


@pytest.mark.parametrize(
    "text,match",
    [
        ("[lidar]\nbeams = 'many'\n", "lidar.beams: expected an integer"),
        ("[lidar]\nbeam = 720\n", "lidar.beam: unknown setting"),
        ("[trajectory]\nspeed = -1\n", "trajectory.speed"),
        ("[world\n", "not valid TOML"),
        ("[world]\ndisplaced = [{ global_id = 'x', offset = 'far' }]\n", "offset: expected a number"),
    ],
)
def test_bad_config_is_one_clear_error(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(BimlocError, match=match) as err:
        sim_config.load_config(p)
    assert str(p) in str(err.value)


def test_cli_errors_are_one_line_without_traceback(tmp_path):
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("bimloc")
    cases = [
        (
            ["--store", str(tmp_path / "nothing"), "--storey", "L", "--out", str(tmp_path / "x.bag")],
            "no store",
        ),
        (
            ["--store", str(tmp_path), "--storey", "L", "--out", str(tmp_path / "x.bag"), "--format", "ros9"],
            "format",
        ),
        (
            ["--store", str(tmp_path), "--storey", "L", "--out", "x", "--config", str(tmp_path / "no.toml")],
            "not found",
        ),
    ]
    for args, match in cases:
        res = subprocess.run([str(exe), "simulate", *args], capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res.stderr
        assert match in res.stderr and "Traceback" not in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1


def test_simulate_command_drives_a_route_with_turns_on_the_spot(example_store_dir, tmp_path):
    cfg_path = tmp_path / "route.toml"
    cfg_path.write_text(
        _toml(
            {
                "seed": 3,
                "trajectory": {"mode": "route", "length": 40.0, "uturns": 1},
                "lidar": {"rate": 10.0, "beams": 360, "time_increment": 1e-5},
                "odometry": {"turn_slip": 0.02, "sigma_yaw_turn": 0.01, "drift": 0.1},
                "world": {"displaced_corridor": 1, "people": 1, "people_paths": "own"},
            }
        )
    )
    out = tmp_path / "run.bag"
    res = CliRunner().invoke(
        app,
        ["simulate", "--store", str(example_store_dir), "--storey", "Level 0", "--out", str(out),
         "--config", str(cfg_path)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "run.bag.json").read_text())
    assert any(abs(t["angle_rad"]) > 2.6 for t in doc["turns_in_place"]) and len(doc["goals"]) >= 2
    (moved,) = [p for p in doc["perturbations"] if "corridor_opposite" in p]
    assert 0.25 <= moved["offset"] <= 0.5 and doc["displaced_walls"] == {
        moved["global_id"]: [moved["dx"], moved["dy"]]
    }
    assert moved["corridor_opposite"] in doc["unchanged_walls"]
