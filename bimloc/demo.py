"""``bimloc demo``: the whole loop on the example building, as the commands a user would type.

Each step runs the real CLI in a subprocess and echoes the command first, so the demo doubles as
a tutorial: IFC -> ingest -> graph -> simulate a bag -> localize -> explain -> evaluate ->
compare with the BIM. Nothing here is special-cased; it only chains the public commands.
"""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Annotated

import typer

from bimloc.core.errors import BimlocError

# The example building and scenario ship as package data (``examples/`` is ``bimloc.examples``),
# so the demo runs from any install, a wheel included.
EXAMPLES = resources.files("bimloc.examples")
STOREY = "Level 0"


def _run(*args: str) -> None:
    typer.secho("$ bimloc " + " ".join(shlex.quote(a) for a in args), fg="cyan", bold=True)
    done = subprocess.run([sys.executable, "-m", "bimloc", *args], check=False)
    if done.returncode:
        raise BimlocError(f"step failed (exit {done.returncode}): bimloc {' '.join(args)}")


def _first_pose(tum: Path) -> tuple[float, float, float]:
    """The start pose from the simulator's ground truth: the operator's initial pose estimate."""
    from bimloc.core.tum import read_tum

    _, poses = read_tum(tum)
    return float(poses[0, 0]), float(poses[0, 1]), float(poses[0, 2])


def demo(
    out: Annotated[Path, typer.Option(help="folder for the store, bag, trajectories and plots")] = Path(
        "out/demo"
    ),
    fresh: Annotated[bool, typer.Option(help="start from an empty folder")] = True,
) -> None:
    """Ingest the example building, simulate a bag, localize, and show what the robot used."""
    ifc = Path(str(EXAMPLES / "building.ifc"))
    if not ifc.is_file():
        raise BimlocError("the example building is missing from the installation", ifc)
    if fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    store, bag, truth, est = out / "store", out / "run.bag", out / "truth.tum", out / "estimate.tum"

    _run("ingest", str(ifc), "--store", str(store))
    _run(
        "simulate", "--store", str(store), "--storey", STOREY, "--config", str(EXAMPLES / "scenario.toml"),
        "--out", str(bag), "--truth", str(truth),
    )  # fmt: skip
    x, y, yaw = _first_pose(truth)
    pose = [f"{x:.3f}", f"{y:.3f}", f"{yaw:.4f}"]
    _run(
        "localize", str(bag), "--store", str(store), "--storey", STOREY, "--initial-pose", *pose,
        "--run-id", "demo", "--trajectory", str(est), "--plot", str(out / "localize.png"),
        "--out-bag", str(out / "run.mcap"),
    )  # fmt: skip
    from bimloc.localizer.ros.view import render_bag

    render_bag(out / "run.mcap", out / "run-mcap.png")  # the output bag read back, as rviz draws it
    _run("export", "--store", str(store), "--format", "nav2", "-o", str(out / "nav2"))
    _run("export", "--store", str(store), "--format", "geojson", "-o", str(out / "geojson"))  # WGS84
    _run("explain", "--store", str(store), "--run", "demo")
    _run("evaluate", str(truth), str(est))
    _run(
        "compare", str(bag), "--store", str(store), "--storey", STOREY, "--initial-pose", *pose,
        "--report", str(out / "compare.json"), "--plot", str(out / "compare.png"),
        "--bcf", str(out / "compare.bcf"),
    )  # fmt: skip
    typer.secho(
        f"\nall outputs in {out}/ (plots: localize.png, compare.png; Foxglove / rviz: run.mcap, drawn in "
        "run-mcap.png; Nav2 maps: nav2/; GeoJSON in WGS84: geojson/; BCF topics for BIM tools: compare.bcf)",
        fg="green",
    )


def register(app: typer.Typer) -> None:
    app.command("demo")(demo)
