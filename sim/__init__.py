"""Simulator: the BIM map of a storey -> a realistic 2D-LiDAR + odometry run with ground truth,
in the building as built (glass, displaced or missing walls, clutter, people).

Pure core: ``simulate(features, config, seed) -> SimRun`` (numpy arrays, no files). Writers:
``bimloc.sim.bag.write_bag(run, path, fmt)``, ``bimloc.sim.truth.write_tum`` and
``write_companion``. ``bimloc.sim.synthetic.ring_corridor()`` is a hand-built map for tests.
Seeded drives for benchmarks and tests (a bag, its truth and the as-built truth by GlobalId,
cached): ``bimloc.sim.scenarios.seeded_drive(model, storey, seed)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from bimloc.sim.config import SimConfig
    from bimloc.sim.scenario import SimRun, simulate

__all__ = ["SimConfig", "SimRun", "simulate"]


def __getattr__(name: str) -> Any:
    """``SimConfig``, ``SimRun`` and ``simulate``, imported on first use: the simulator's free
    space pulls in scipy, and every ``bimloc`` command (``--help`` too) imports this package to
    register ``bimloc simulate``, which should not cost it."""
    if name == "SimConfig":
        from bimloc.sim.config import SimConfig

        return SimConfig
    if name in ("SimRun", "simulate"):
        from bimloc.sim import scenario

        return getattr(scenario, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
