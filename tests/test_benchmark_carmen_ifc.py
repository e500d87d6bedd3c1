"""benchmarks/carmen_ifc.py on a CARMEN log made here (a room with a partition, scans cast
against it): the IFC it writes is valid, its walls stand where the room's walls are, and
bimloc ingests it into wall faces."""

from __future__ import annotations

import gzip
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import carmen_ifc

from bimloc.mapping.carmen import bearings

# solid outlines: the room's inner faces (0..6 x 0..4) and a partition 0.1 m thick up to y = 2.5
EDGES = np.array(
    [
        [0, 0, 6, 0], [6, 0, 6, 4], [6, 4, 0, 4], [0, 4, 0, 0],
        [2.95, 0, 2.95, 2.5], [2.95, 2.5, 3.05, 2.5], [3.05, 2.5, 3.05, 0],
    ],
    float,
)  # fmt: skip


def _cast(pose: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Ranges from ``pose`` to the first edge along each beam (no hit: 81.9, CARMEN's no-return)."""
    a = pose[2] + angles
    d = np.stack([np.cos(a), np.sin(a)], 1)
    p, q = EDGES[:, :2], EDGES[:, 2:]
    e = q - p
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    w = p[None] - pose[None, None, :2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
        s = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / den
    t = np.where((np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1), t, np.inf)
    r = t.min(1)
    return np.where(np.isfinite(r), r, 81.9)


def _route() -> np.ndarray:
    """A drive along the room's north side, then down either side of the partition."""
    legs = [
        ((1.0, 3.3), (5.0, 3.3)),
        ((4.5, 3.3), (4.5, 0.8)),
        ((4.5, 0.8), (1.5, 3.3)),
        ((1.5, 3.3), (1.5, 0.8)),
    ]
    out = []
    for (x0, y0), (x1, y1) in legs:
        n = int(np.hypot(x1 - x0, y1 - y0) / 0.1)
        yaw = np.arctan2(y1 - y0, x1 - x0)
        out += [(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n, yaw) for k in range(n)]
    return np.array(out)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rng = np.random.default_rng(0)
    angles = bearings(180)
    path = tmp_path_factory.mktemp("carmen") / "room.log.gz"
    lines = []
    for k, pose in enumerate(_route()):
        r = _cast(pose, angles) + rng.normal(0, 0.01, len(angles))
        t = 0.25 * k
        odo = pose + rng.normal(0, 0.02, 3)  # raw odometry: not used for the map
        lines.append(f"ODOM {odo[0]:.4f} {odo[1]:.4f} {odo[2]:.4f} 0 0 0 {t:.3f} h {t:.3f}")
        p = " ".join(f"{v:.4f}" for v in pose)
        lines.append(f"FLASER 180 {' '.join(f'{v:.3f}' for v in r)} {p} {p} {t:.3f} h {t:.3f}")
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def test_traced_ifc_has_walls_where_the_room_is(log: Path, tmp_path: Path) -> None:
    import ifcopenshell
    import ifcopenshell.util.element

    out = tmp_path / "room.ifc"
    _seq, faces, walls = carmen_ifc.build(log, out)
    f = ifcopenshell.open(str(out))
    storeys = f.by_type("IfcBuildingStorey")
    ifc_walls = f.by_type("IfcWall")
    assert len(storeys) == 1 and len(ifc_walls) == len(walls) >= 5
    for w in ifc_walls:
        assert ifcopenshell.util.element.get_container(w) == storeys[0]
        (rep,) = [r for r in w.Representation.Representations if r.RepresentationIdentifier == "Body"]
        assert rep.Items[0].is_a("IfcExtrudedAreaSolid")
    # every straight face of the room is traced within 4 cm over most of its length
    for e in EDGES[[0, 1, 2, 3, 4, 6]]:
        p, q = e[:2], e[2:]
        u = (q - p) / np.linalg.norm(q - p)
        n = np.array([-u[1], u[0]])
        covered = 0.0
        for s in faces:
            if abs((s[:2] - p) @ n) < 0.04 and abs((s[2:] - p) @ n) < 0.04:
                t = np.sort([(s[:2] - p) @ u, (s[2:] - p) @ u])
                covered += max(0.0, min(t[1], np.linalg.norm(q - p)) - max(t[0], 0.0))
        assert covered > 0.7 * np.linalg.norm(q - p), e
    # the partition, seen from both sides, is one wall about 0.1 m thick
    inside = [w for w in walls if 2.9 < (w.p1[0] + w.p2[0]) / 2 < 3.1 and (w.p1[1] + w.p2[1]) / 2 < 2.5]
    assert any(abs(w.thickness - 0.1) < 0.04 for w in inside)


def test_bimloc_ingests_the_traced_ifc(log: Path, tmp_path: Path) -> None:
    from bimloc.ingest.pipeline import run_ingest
    from bimloc.query import map as qmap
    from bimloc.query.open import opened

    out = tmp_path / "room.ifc"
    carmen_ifc.build(log, out)
    run_ingest(out, tmp_path / "store")
    with opened(tmp_path / "store") as gs:
        storey = qmap.resolve_storey(gs, "Ground floor")
        faces = [x for x in qmap.storey_features(gs, storey) if x.kind == "wall_face"]
    assert len(faces) >= 6


def test_a_long_wall_off_the_axis_is_traced_where_its_scans_are() -> None:
    """A segment is turned onto the building's axis only as far as its inliers allow in the
    RANSAC band: a 6 m wall 2 degrees off stays where the scans put it; a 1 m piece 2 degrees
    off, or the 6 m wall 0.3 degrees off, is square to the building."""

    def seg(length: float, deg: float) -> list[float]:
        a = np.radians(deg)
        return [0.0, 0.0, length * np.cos(a), length * np.sin(a)]

    segs = np.array([seg(6.0, 2.0), seg(1.0, 2.0), seg(6.0, 0.3)])
    out = carmen_ifc.snap(segs, 0.0, np.radians(4.0), 0.04)
    angles = np.degrees(np.arctan2(out[:, 3] - out[:, 1], out[:, 2] - out[:, 0]))
    assert np.isclose(angles[0], 2.0) and np.allclose(angles[1:], 0.0, atol=1e-9)
