"""Settings of the map extraction. The perception rules and sensor height live in the rules file
(data a user edits); these are the geometric tolerances and the machine knobs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bimloc.core import config
from bimloc.ingest.robotmap.walls import WallGeometry


@dataclass(frozen=True)
class MapConfig:
    """How the robot map is cut from the model: the cut height, whether it follows the floor, the
    geometry iterator's threads and the wall geometry tolerances (``[ingest.robotmap]``)."""

    cut_height: float | None = None  # metres above each storey; None: the rules' mounting height
    follow_floor: bool = True  # cut above the floor most walls stand on, where it is above the frame
    # ifcopenshell.geom.iterator threads: 1 suits a shared machine, more an idle many-core one
    # (benchmarks/robotmap.py times both)
    threads: int = 1
    walls: WallGeometry = field(default_factory=WallGeometry)


def load_config(path: str | Path | None = None) -> MapConfig:
    """The defaults, overridden by ``[ingest.robotmap]`` of ``bimloc.toml`` (``walls`` is a
    sub-table) and by the file at ``path``; see :mod:`bimloc.core.config`."""
    return config.load(MapConfig, "ingest.robotmap", path)
