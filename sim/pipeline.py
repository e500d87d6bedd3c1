"""Simulating a drive: the library entry point behind ``bimloc simulate`` (and the demo)."""

from __future__ import annotations

from pathlib import Path

from bimloc.core.errors import BimlocError
from bimloc.core.progress import Progress


def run_scenario(
    store: str | Path,
    storey: str,
    out: Path,
    fmt: str = "ros1",
    seed: int | None = None,
    truth: Path | None = None,
    config: Path | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> dict:
    """Read the storey's map, simulate, write bag + companion JSON (+ TUM). The demo calls this.
    ``progress(stage)`` hears when each stage begins."""
    note = progress or (lambda *_: None)
    from bimloc.core.config import used_path, write_used
    from bimloc.query.map import storey_features
    from bimloc.query.open import opened
    from bimloc.sim import config as sim_config
    from bimloc.sim.bag import FORMATS, write_bag
    from bimloc.sim.scenario import simulate
    from bimloc.sim.truth import companion_path, write_companion, write_tum

    if fmt not in FORMATS:
        raise BimlocError(f"unknown --format {fmt!r} (use one of {', '.join(FORMATS)})")
    cfg = sim_config.load_config(config)
    with opened(store, read_only=True) as gs:
        features = storey_features(gs, storey)
    note("simulating the drive")
    run = simulate(features, cfg, seed)
    note("writing the bag")
    write_bag(run, out, fmt, overwrite=overwrite)
    write_used(cfg, used_path(out))
    side = companion_path(out)
    extra = {"store": str(store), "storey": storey, "bag": str(out), "bag_format": fmt}
    if truth is not None:
        write_tum(run, truth)
        extra["truth_tum"] = str(truth)
    write_companion(run, side, **extra)
    return {"run": run, "bag": out, "companion": side, "truth": truth}
