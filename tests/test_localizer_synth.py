"""Hand-made rooms and ray-cast scans for the localizer tests (imported by the other
``test_localizer_*`` modules), checked here against geometry worked out by hand."""

from __future__ import annotations

import numpy as np
import shapely

from bimloc.core import se2
from bimloc.core.raycast import ray_hits
from bimloc.query.features import MapFeature

BEAMS = np.linspace(-np.pi / 2, np.pi / 2, 720)  # the paper's sensor: 180 deg, 720 beams


def wall(name: str, x1: float, y1: float, x2: float, y2: float, glass: bool = False) -> MapFeature:
    return MapFeature(
        iri=f"urn:f:{name}",
        kind="wall_face",
        geometry=shapely.LineString([(x1, y1), (x2, y2)]),
        element=f"urn:el:{name}",
        global_id=f"G{name}",
        ifc_class="IfcWall",
        glass=glass,
    )


def corner(name: str, x: float, y: float) -> MapFeature:
    return MapFeature(f"urn:f:{name}", "corner", shapely.Point(x, y), f"urn:el:{name}", f"G{name}", "IfcWall")


def column(name: str, x: float, y: float, half: float = 0.2) -> MapFeature:
    box = shapely.box(x - half, y - half, x + half, y + half)
    return MapFeature(f"urn:f:{name}", "column", box, f"urn:el:{name}", f"G{name}", "IfcColumn")


def room() -> list[MapFeature]:
    """A 10 x 6 m room (inside faces), one column, its four corners."""
    feats = [
        wall("s", 0, 0, 10, 0),
        wall("e", 10, 0, 10, 6),
        wall("n", 10, 6, 0, 6),
        wall("w", 0, 6, 0, 0),
        column("c", 6.0, 2.0),
    ]
    feats += [corner(f"k{i}", x, y) for i, (x, y) in enumerate([(0, 0), (10, 0), (10, 6), (0, 6)])]
    return feats


def segments_of(features: list[MapFeature]) -> tuple[np.ndarray, np.ndarray]:
    a, b = [], []
    for f in features:
        if f.kind == "corner" or f.glass:
            continue
        ring = f.geometry.exterior if f.kind == "column" else f.geometry
        c = np.asarray(ring.coords)
        a.append(c[:-1])
        b.append(c[1:])
    return np.concatenate(a), np.concatenate(b)


def scan(
    features: list[MapFeature], pose: np.ndarray, sigma: float = 0.0, seed: int = 0, max_range: float = 30.0
) -> np.ndarray:
    """Ranges of a laser at ``pose`` (sensor = base frame), +inf where nothing is hit."""
    a, b = segments_of(features)
    ang = BEAMS + pose[2]
    r = ray_hits(pose[:2], np.stack([np.cos(ang), np.sin(ang)], axis=1), a, b)
    r = r + np.random.default_rng(seed).normal(0.0, sigma, len(r)) * np.isfinite(r)
    return np.where(r <= max_range, r, np.inf)


def test_scan_hits_the_walls_where_geometry_says() -> None:
    r = scan(room(), np.array([2.0, 3.0, 0.0]))
    mid = len(BEAMS) // 2
    assert abs(r[mid] - 8.0) < 1e-3 or abs(r[mid + 1] - 8.0) < 1e-2  # straight ahead: east wall
    assert abs(r[0] - 3.0) < 1e-3  # right (-90 deg): south wall
    assert abs(r[-1] - 3.0) < 1e-3  # left: north wall
    # the column at (6, 2) +-0.2 shadows the beam towards its centre
    d = se2.to_frame(np.array([2.0, 3.0, 0.0]), np.array([[6.0, 2.0]]))[0]
    k = int(np.argmin(np.abs(BEAMS - np.arctan2(d[1], d[0]))))
    assert r[k] < 4.3
