"""``bimloc simulate``: a storey of an ingested model -> a replayable bag with ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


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
        from bimloc.core.progress import bars
        from bimloc.sim.pipeline import run_scenario

        with bars() as progress:
            res = run_scenario(store, storey, out, fmt, seed, truth, config, force, progress)
        run = res["run"]
        typer.echo(
            f"{res['bag']}: {len(run.scan_times)} scans, {run.motion.length:.1f} m in "
            f"{run.times[-1] - run.times[0]:.1f} s, {len(run.perturbations)} perturbation(s) "
            f"listed in {res['companion']}"
        )
