"""Loop-closure verification helpers: which side of a surface a cloud saw it from.

A wall has two faces a wall's thickness apart. A keyframe on one side of it sees only the
near face; a revisit from the other side sees the far face. Point-to-line ICP with unsigned
normals pairs the far face with the near face's extension and slides the match by the wall's
thickness along the axis that wall alone fixes (a dead end's end wall, a corridor's only
cross wall), with information that looks certain. A face is only evidence for a match if
the other cloud's sensor stood on the side it was seen from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from bimloc.core import se2
from bimloc.mapping.scanmatch import Reference, normals, voxel_filter


@dataclass(frozen=True)
class SeenCloud:
    """Returns of several scans in one frame, thinned to one point per voxel, with the side
    each surface was seen from."""

    points: np.ndarray  # (N, 2) m
    normals: np.ndarray  # (N, 2) unit, pointing to the side the surface was seen from; NaN: not line-like
    viewpoints: np.ndarray  # (V, 2) sensor positions of the scans (m)

    def reference(self, keep: np.ndarray | None = None) -> Reference:
        """The points (those ``keep`` marks) as an ICP reference, with their own normals:
        all of them is what :meth:`Reference.build` makes of the returns."""
        if keep is None:
            return Reference(self.points, self.normals, cKDTree(self.points))
        p = self.points[keep]
        return Reference(p, self.normals[keep], cKDTree(p))


def seen_cloud(scans: list[np.ndarray], sensors: np.ndarray, voxel: float, k: int = 5) -> SeenCloud:
    """``scans[i]`` (M_i, 2) seen from ``sensors[i]`` (2,), all in one frame: voxel centroids,
    their PCA normals (as :class:`~bimloc.mapping.scanmatch.Reference` has them) turned towards
    the sensor of the nearest return."""
    raw = np.concatenate(scans) if scans else np.zeros((0, 2))
    sensors = np.asarray(sensors, float).reshape(-1, 2)
    if not len(raw):
        return SeenCloud(raw, raw.copy(), sensors)
    origin = np.repeat(sensors, [len(s) for s in scans], axis=0)
    pts = voxel_filter(raw, voxel)
    n = normals(pts, cKDTree(pts), k)
    _, near = cKDTree(raw).query(pts)
    n[((origin[near] - pts) * n).sum(1) < 0] *= -1
    return SeenCloud(pts, n, sensors)


def facing(cloud: SeenCloud, viewpoints: np.ndarray) -> np.ndarray:
    """(N,) True where the point has a normal and a sensor at one of ``viewpoints`` (V, 2)
    stands on the side its surface was seen from."""
    to = np.asarray(viewpoints, float)[None, :, :] - cloud.points[:, None, :]  # (N, V, 2)
    return (np.nan_to_num((to * cloud.normals[:, None, :]).sum(2), nan=-1.0) > 0).any(1)


def sensors(poses: np.ndarray, frame: np.ndarray, laser: np.ndarray) -> np.ndarray:
    """(K, 2) positions in ``frame`` of a sensor mounted at ``laser`` on bases at ``poses``."""
    return np.array(
        [se2.from_frame(se2.between(frame, p), np.asarray(laser, float)[None, :2])[0] for p in poses]
    )
