"""``bimloc simulate``: a storey of an ingested model -> a replayable bag with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bimloc.errors import BimlocError


def run_scenario(
    store: str | Path,
    storey: str,
    out: Path,
    fmt: str = "ros1",
    seed: int | None = None,
    truth: Path | None = None,
    config: Path | None = None,
    overwrite: bool = False,
) -> dict:
    """Read the storey's map, simulate, write bag + companion JSON (+ TUM). The demo calls this."""
    from bimloc.query.map import storey_features
    from bimloc.query.store import open_store
    from bimloc.sim import config as C
    from bimloc.sim.bag import FORMATS, write_bag
    from bimloc.sim.scenario import simulate
    from bimloc.sim.truth import companion_path, write_companion, write_tum

    if fmt not in FORMATS:
        raise BimlocError(f"unknown --format {fmt!r} (use one of {', '.join(FORMATS)})")
    cfg = C.load(config) if config else C.SimConfig()
    if not str(store).startswith(("http://", "https://")) and not Path(store).is_dir():
        raise BimlocError("no store here (ingest a model first: bimloc ingest)", store)
    gs = open_store(store, read_only=True)
    try:
        features = storey_features(gs, storey)
    finally:
        gs.close()
    run = simulate(features, cfg, seed)
    write_bag(run, out, fmt, overwrite=overwrite)
    side = companion_path(out)
    extra = {"store": str(store), "storey": storey, "bag": str(out), "bag_format": fmt}
    if truth is not None:
        write_tum(run, truth)
        extra["truth_tum"] = str(truth)
    write_companion(run, side, **extra)
    return {"run": run, "bag": out, "companion": side, "truth": truth}


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate_cmd(
        store: Annotated[str, typer.Option("--store", help="store directory (or SPARQL endpoint URL)")],
        storey: Annotated[str, typer.Option("--storey", help="storey name or IRI")],
        out: Annotated[Path, typer.Option("--out", help="bag to write (.bag file, or ROS2 bag directory)")],
        fmt: Annotated[str, typer.Option("--format", help="ros1 | ros2-sqlite3 | mcap")] = "ros1",
        seed: Annotated[
            int | None, typer.Option("--seed", help="random seed (default: the config's)")
        ] = None,
        truth: Annotated[Path | None, typer.Option("--truth", help="also write ground truth as TUM")] = None,
        config: Annotated[
            Path | None, typer.Option("--config", help="scenario TOML (see examples/scenario.toml)")
        ] = None,
        force: Annotated[bool, typer.Option("--force", help="replace an existing bag")] = False,
    ) -> None:
        """Simulate a robot with a 2D LiDAR driving a loop through a storey, as built."""
        res = run_scenario(store, storey, out, fmt, seed, truth, config, force)
        run = res["run"]
        typer.echo(
            f"{res['bag']}: {len(run.scan_times)} scans, {run.motion.length:.1f} m in "
            f"{run.times[-1] - run.times[0]:.1f} s, {len(run.perturbations)} perturbation(s) "
            f"listed in {res['companion']}"
        )
