"""The storey's perceivable geometry as an occupancy grid, and as a Nav2 ``map_server`` map.

One rasteriser serves both the AMCL baseline (``benchmarks/localize.py``) and
``bimloc export --format nav2``, so Nav2/AMCL beside bimloc runs on exactly the map the
benchmark compares against. Only what the 2D LiDAR perceives is occupied: opaque wall faces
and column outlines that are ``perceivable_by`` the sensor now (glass, corners and switched-off
features are not); every other cell is free, since a robot's planner treats the building as
the space between its walls.

The map_server files follow ``nav2_map_server``'s ``map_io``: a YAML with ``image``,
``resolution`` (m/cell), ``origin`` (x, y, yaw of the lower-left cell's corner in the map
frame, here the storey frame), ``mode: trinary``, ``negate: 0`` and the thresholds, and a binary
PGM whose first row is the top (largest y) of the map: occupied 0, free 254, unknown 205
(``map_saver``'s values; with ``free_thresh`` 0.196, as ROS 1's map_saver wrote, 205 reads back
as unknown).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bimloc.core.errors import BimlocError
from bimloc.core.files import write_atomic
from bimloc.query.features import MapFeature

OCCUPIED, FREE, UNKNOWN = 100, 0, -1
_PGM = {OCCUPIED: 0, FREE: 254, UNKNOWN: 205}
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196


@dataclass(frozen=True)
class OccupancyGrid:
    """``cells[row, col]``: row = y index from the bottom (origin), col = x index (ROS's
    nav_msgs/OccupancyGrid order); values 100 occupied, 0 free, -1 unknown."""

    cells: np.ndarray  # (rows, cols) int8
    resolution: float  # m per cell
    origin: tuple[float, float]  # x, y of cell (0, 0)'s lower-left corner, storey frame, m

    def occupied_points(self) -> np.ndarray:
        """(n, 2) centres of the occupied cells, storey frame, m."""
        r, c = np.nonzero(self.cells == OCCUPIED)
        return np.stack(
            [self.origin[0] + (c + 0.5) * self.resolution, self.origin[1] + (r + 0.5) * self.resolution], 1
        )


def _segments(features: list[MapFeature]) -> list[tuple[np.ndarray, np.ndarray]]:
    segs = []
    for f in features:
        if f.glass or f.kind == "corner" or not f.perceivable:
            continue
        c = np.asarray((f.geometry.exterior if f.kind == "column" else f.geometry).coords)[:, :2]
        segs += list(itertools.pairwise(c))
    return segs


def rasterise(features: list[MapFeature], resolution: float = 0.05, margin: float = 1.0) -> OccupancyGrid:
    """Occupied cells along every perceivable opaque face and column edge, free elsewhere, in
    the bounding box of that geometry grown by ``margin`` metres."""
    if not resolution > 0:
        raise BimlocError(f"resolution must be a positive number of metres, got {resolution!r}")
    segs = _segments(features)
    if not segs:
        raise BimlocError("the storey has no perceivable walls or columns to rasterise")
    step = resolution / 2  # two samples per cell: no cell along a segment is skipped
    pts = np.concatenate(
        [a + np.outer(np.linspace(0, 1, max(2, int(np.hypot(*(b - a)) / step) + 1)), b - a) for a, b in segs]
    )
    x0, y0 = pts.min(axis=0) - margin
    ij = np.floor((pts - (x0, y0)) / resolution).astype(int)
    cols, rows = (np.floor((pts.max(axis=0) + margin - (x0, y0)) / resolution).astype(int) + 1).tolist()
    cells = np.full((rows, cols), FREE, dtype=np.int8)
    cells[ij[:, 1], ij[:, 0]] = OCCUPIED
    return OccupancyGrid(cells, float(resolution), (float(x0), float(y0)))


def write_nav2(grid: OccupancyGrid, directory: str | Path, name: str) -> Path:
    """``DIR/name.yaml`` + ``DIR/name.pgm`` for ``nav2_map_server``; returns the YAML's path.
    Each file is written beside and renamed, so a reader never sees half a map."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    img = np.vectorize(_PGM.__getitem__, otypes=[np.uint8])(grid.cells)[::-1]  # first PGM row = top
    rows, cols = img.shape
    pgm = d / f"{name}.pgm"
    write_atomic(pgm, f"P5\n# bimloc: perceivable geometry\n{cols} {rows}\n255\n".encode() + img.tobytes())
    x0, y0 = grid.origin
    yaml = (
        f"image: {pgm.name}\nmode: trinary\nresolution: {grid.resolution!r}\n"
        f"origin: [{x0!r}, {y0!r}, 0.0]\nnegate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\nfree_thresh: {FREE_THRESH}\n"
    )
    out = d / f"{name}.yaml"
    write_atomic(out, yaml.encode())
    return out


def read_nav2(yaml_path: str | Path) -> OccupancyGrid:
    """A map_server YAML + PGM read back the way ``nav2_map_server`` reads it (trinary mode)."""
    from ruamel.yaml import YAML, YAMLError  # rosbags' YAML library, already installed

    p = Path(yaml_path)
    try:
        meta = YAML(typ="safe", pure=True).load(p.read_text())
        image = p.parent / meta["image"]
        res, origin = float(meta["resolution"]), meta["origin"]
        occ_t, free_t, negate = (
            float(meta["occupied_thresh"]),
            float(meta["free_thresh"]),
            int(meta["negate"]),
        )
    except (OSError, KeyError, TypeError, ValueError, YAMLError) as exc:
        raise BimlocError(f"not a map_server YAML ({type(exc).__name__}: {exc})", p) from None
    pix = _read_pgm(image)
    shade = pix.astype(float) / 255.0
    occ = shade if negate else 1.0 - shade
    cells = np.where(occ > occ_t, OCCUPIED, np.where(occ < free_t, FREE, UNKNOWN)).astype(np.int8)
    return OccupancyGrid(cells[::-1].copy(), res, (float(origin[0]), float(origin[1])))


def _read_pgm(path: Path) -> np.ndarray:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BimlocError(f"cannot read the map image: {exc.strerror}", path) from None
    fields: list[bytes] = []
    i = 0
    while len(fields) < 4:  # magic, width, height, maxval; '#' comments between them
        while i < len(data) and data[i : i + 1].isspace():
            i += 1
        if data[i : i + 1] == b"#":
            i = data.index(b"\n", i) + 1
            continue
        j = i
        while j < len(data) and not data[j : j + 1].isspace():
            j += 1
        fields.append(data[i:j])
        i = j
    if fields[0] != b"P5" or int(fields[3]) > 255:
        raise BimlocError("not an 8-bit binary PGM (P5)", path)
    w, h = int(fields[1]), int(fields[2])
    pix = np.frombuffer(data, dtype=np.uint8, count=w * h, offset=i + 1)
    return pix.reshape(h, w)
