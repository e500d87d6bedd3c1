"""evo (the trajectory evaluation tool robotics people use) reads bimloc's TUM files and agrees
with ``bimloc evaluate``: same ATE RMSE and max, same yaw RMSE, same number of poses."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from bimloc.cli import app
from bimloc.core.tum import write_tum

BIN = Path(sys.executable).parent


def _evo_ape(tmp: Path, truth: Path, est: Path, relation: str) -> dict:
    out = tmp / f"ape-{relation}.zip"
    env = {**os.environ, "HOME": str(tmp), "MPLBACKEND": "Agg"}  # evo keeps its settings in ~/.evo
    subprocess.run(
        [
            str(BIN / "evo_ape"),
            "tum",
            str(truth),
            str(est),
            "-r",
            relation,
            "--save_results",
            str(out),
            "--no_warnings",
        ],
        check=True,
        capture_output=True,
        env=env,
        timeout=120,
    )
    with zipfile.ZipFile(out) as z:
        return json.loads(z.read("stats.json"))


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A 40 Hz truth along a curving path and an estimate at every 4th scan with centimetre
    errors, plus two estimates after the truth ends (both tools must ignore them)."""
    tmp = tmp_path_factory.mktemp("evo")
    rng = np.random.default_rng(7)
    t = 1.7e9 + np.arange(1200) / 40.0
    s = np.linspace(0, 18, len(t))
    truth = np.stack(
        [3 * np.cos(s / 3) + s, 2 * np.sin(s / 2), np.unwrap(np.arctan2(np.cos(s / 2), 1 - np.sin(s / 3)))], 1
    )
    te = np.concatenate([t[::4], t[-1] + [0.5, 1.0]])
    est = np.concatenate([truth[::4], truth[-1:].repeat(2, 0)]) + rng.normal(
        0, [0.02, 0.015, 0.01], (len(te), 3)
    )
    return tmp, write_tum(tmp / "truth.tum", t, truth), write_tum(tmp / "est.tum", te, est), len(t[::4])


def test_evo_ape_agrees_with_bimloc_evaluate(pair):
    tmp, truth, est, n = pair
    r = CliRunner().invoke(app, ["evaluate", str(truth), str(est), "--format", "json"])
    assert r.exit_code == 0, r.output
    ours = json.loads(r.output)
    trans = _evo_ape(tmp, truth, est, "trans_part")
    yaw = _evo_ape(tmp, truth, est, "angle_rad")
    assert ours["poses"] == n
    assert trans["rmse"] == pytest.approx(ours["ate_rmse"], abs=1e-6)
    assert trans["max"] == pytest.approx(ours["ate_max"], abs=1e-6)
    assert yaw["rmse"] == pytest.approx(ours["yaw_rmse"], abs=1e-6)
    assert 0.015 < ours["ate_rmse"] < 0.035  # the noise put in, not a degenerate zero
