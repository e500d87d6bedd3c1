"""Settings of the map extraction. The perception rules and sensor height live in the rules file
(data a user edits); these are the geometric tolerances and the machine knobs."""

from __future__ import annotations

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from bimloc.core.errors import BimlocError
from bimloc.ingest.robotmap.walls import WallGeometry


@dataclass(frozen=True)
class MapConfig:
    cut_height: float | None = None  # metres above each storey; None: the rules' mounting height
    follow_floor: bool = True  # cut above the floor most walls stand on, where it is above the frame
    # ifcopenshell.geom.iterator threads. 1: on 2 shared cores a second thread cost 1.6x the CPU
    # time for no wall-time gain (UNTERAEGERI-A1, measured); raise it on an idle many-core machine.
    threads: int = 1
    walls: WallGeometry = field(default_factory=WallGeometry)

    @classmethod
    def from_toml(cls, path: str | Path, section: str = "robotmap") -> MapConfig:
        """``[robotmap]`` (cut_height, threads) and ``[robotmap.walls]`` (the WallGeometry fields)."""
        try:
            data = tomllib.loads(Path(path).read_text()).get(section, {})
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise BimlocError(f"cannot read map config: {exc}", path) from None
        walls = data.pop("walls", {})
        known = {f.name for f in fields(cls)} - {"walls"}
        wall_known = {f.name for f in fields(WallGeometry)}
        unknown = (set(data) - known) | {f"walls.{k}" for k in set(walls) - wall_known}
        if unknown:
            raise BimlocError(f"unknown map setting(s): {', '.join(sorted(unknown))}", path)
        return cls(**data, walls=WallGeometry(**walls))
