"""Per modelled element: is it where the model says (``confirmed``), elsewhere (``displaced``,
with an offset and angle), not there although beams crossed its place (``absent``: the glass
case), or never in view (``unobserved``: no verdict)? Plus static structure the model lacks
(``unmodelled``). All evidence is in the storey frame, after alignment.

Each wall face is cut into bins along its length. A bin is *hit* when
static returns lie within ``band`` of it and came from the side the surface faces; it is
*crossed* when beams passed through its cells and nothing static lies within the band. Offsets
are fitted to the per-bin median offsets around their dominant value, so furniture in front of
part of a wall does not move the wall. A column is judged as one closed footprint
(:mod:`bimloc.mapping.footprint`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from scipy.spatial import cKDTree

from bimloc.mapping.align import model_reference
from bimloc.mapping.config import CompareConfig
from bimloc.mapping.footprint import judge_footprint
from bimloc.mapping.grid import Beams, OccupancyGrid
from bimloc.mapping.surfaces import Surface, SurfaceResult, surfaces
from bimloc.query.features import MapFeature


@dataclass
class ElementResult:
    global_id: str
    element: str
    ifc_class: str
    kind: str  # wall_face | column
    status: str
    offset: np.ndarray  # (2,) storey frame (m)
    angle: float
    coverage: float
    features: list[tuple[str, SurfaceResult]]


@dataclass
class Comparison:
    elements: list[ElementResult]
    unmodelled: list[shapely.Geometry]


def _dominant(values: np.ndarray, width: float) -> np.ndarray:
    """Mask of the values within ``width`` of the densest value (a crude mode)."""
    d = np.abs(values[:, None] - values[None, :]) <= width
    return d[np.argmax(d.sum(1))]


def _crossed(grid: OccupancyGrid, pts: np.ndarray, nrm: np.ndarray, cfg: CompareConfig) -> np.ndarray:
    off = np.array([-1.0, 0.0, 1.0]) * grid.resolution
    probe = pts[:, None, :] + off[None, :, None] * nrm[None, None, :]
    P = grid.lookup(grid.passes, probe).sum(1)
    H = grid.lookup(grid.hits, probe).sum(1)
    return (cfg.min_passes <= P) & (H <= 0.1 * P)


def judge(
    s: Surface, tree: cKDTree, pts: np.ndarray, dirs: np.ndarray, grid: OccupancyGrid, cfg: CompareConfig
) -> SurfaceResult:
    d = s.b - s.a
    L = float(np.hypot(*d))
    u = d / max(L, 1e-12)
    n0 = np.array([-u[1], u[0]])
    trim = min(cfg.end_trim, 0.2 * L)
    nb = max(int((L - 2 * trim) / cfg.step), 1)
    edges = np.linspace(trim, L - trim, nb + 1)
    centres = s.a + u * ((edges[:-1] + edges[1:]) / 2)[:, None]
    idx = tree.query_ball_point((s.a + s.b) / 2, r=L / 2 + cfg.band) if len(pts) else []
    q = pts[idx] if len(idx) else np.zeros((0, 2))
    qd = dirs[idx] if len(idx) else np.zeros((0, 2))
    along = (q - s.a) @ u
    near = (along >= trim) & (along <= L - trim) & (np.abs((q - s.a) @ n0) <= cfg.band)
    q, qd, along = q[near], qd[near], along[near]
    bins = np.clip(np.searchsorted(edges, along) - 1, 0, nb - 1)
    any_hit = np.bincount(bins, minlength=nb) > 0
    crossed = _crossed(grid, centres, n0, cfg) & ~any_hit
    best: SurfaceResult | None = None
    for n in [s.normal] if s.normal is not None else [n0, -n0]:
        front = (qd @ n) < 0  # the beam travelled against the normal: it came from that side
        e, bb = (q[front] - s.a) @ n, bins[front]
        hit = np.bincount(bb, minlength=nb) > 0
        observed = hit | crossed
        cov = float(observed.mean())
        r = SurfaceResult("unobserved", normal=n, coverage=cov, hit_bins=int(hit.sum()))
        r.crossed_share = float(crossed.sum() / max(observed.sum(), 1))
        if best is None or r.hit_bins > best.hit_bins:
            best = r
        if cov < cfg.min_coverage:
            continue
        if r.crossed_share >= cfg.pass_ratio:
            r.status = "absent"
            continue
        if r.hit_bins < max(3, 0.2 * nb):
            continue
        order = np.argsort(bb)
        groups = np.split(e[order], np.cumsum(np.bincount(bb, minlength=nb))[:-1])
        med = np.array([np.median(g) for g in groups if len(g)])
        pos = ((edges[:-1] + edges[1:]) / 2)[hit] - L / 2
        keep = _dominant(med, cfg.agree)
        r.agreement = float(keep.mean())
        if r.agreement < cfg.min_agree:
            continue
        A = np.stack([np.ones(keep.sum()), pos[keep]], 1)
        for _ in range(3):  # refit around the fitted line
            c0, c1 = (
                np.linalg.lstsq(A, med[keep], rcond=None)[0] if keep.sum() > 1 else (med[keep].mean(), 0.0)
            )
            keep = np.abs(med - (c0 + c1 * pos)) <= cfg.agree
            A = np.stack([np.ones(keep.sum()), pos[keep]], 1)
            if keep.sum() < 2:
                break
        r.offset, r.angle = float(c0), float(np.arctan(c1))
        worst = abs(c0) + abs(c1) * L / 2
        displaced = worst > cfg.tolerance or abs(r.angle) > cfg.angle_tolerance
        r.status = "displaced" if displaced else "confirmed"
    assert best is not None
    return best


_RANK = {"displaced": 3, "confirmed": 3, "absent": 2, "unobserved": 0}


def _element(feats: list[tuple[Surface, SurfaceResult]]) -> tuple[str, np.ndarray, float, float]:
    """One verdict from an element's surfaces: seen surfaces outvote crossed ones (a wall seen
    from one side is crossed on neither), weighted by their hit bins."""
    seen = [(s, r) for s, r in feats if r.status in ("confirmed", "displaced")]
    cov = max((r.coverage for _, r in feats), default=0.0)
    if seen:
        w = {k: sum(r.hit_bins for _, r in seen if r.status == k) for k in ("confirmed", "displaced")}
        if w["displaced"] > w["confirmed"]:
            disp = [(s, r) for s, r in seen if r.status == "displaced"]
            if disp[0][0].feature.kind == "column":
                N = np.array([r.normal for _, r in disp])
                o = np.array([r.offset for _, r in disp])
                vec = np.linalg.lstsq(N, o, rcond=None)[0]
            else:
                ws = np.array([r.hit_bins for _, r in disp], float)
                vec = (np.array([r.offset * r.normal for _, r in disp]) * ws[:, None]).sum(0) / ws.sum()
            ang = float(np.average([r.angle for _, r in disp], weights=[r.hit_bins for _, r in disp]))
            return "displaced", vec, ang, cov
        return "confirmed", np.zeros(2), 0.0, cov
    if any(r.status == "absent" for _, r in feats):
        return "absent", np.zeros(2), 0.0, cov
    return "unobserved", np.zeros(2), 0.0, cov


def unmodelled(
    grid: OccupancyGrid, features: list[MapFeature], explained: list[shapely.Geometry], cfg: CompareConfig
) -> list[shapely.Geometry]:
    """Clusters of static cells far from every modelled surface and from where displaced
    elements were found, as polygons (unions of their cells)."""
    static = grid.static()
    xy = grid.centres(static)
    if not len(xy):
        return []
    far = np.ones(len(xy), bool)
    if features:
        d, _ = model_reference(features).tree.query(xy, k=1)
        far &= d > cfg.unmodelled_distance
    for g in explained:
        far &= shapely.distance(shapely.points(xy), g) > cfg.unmodelled_distance
    mask = np.zeros_like(static)
    i, j = np.nonzero(static)
    mask[i[far], j[far]] = True
    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    out = []
    sizes = np.bincount(lab.ravel())
    for k in range(1, n + 1):
        if sizes[k] < cfg.unmodelled_min_cells:
            continue
        c = grid.centres(lab == k)
        h = grid.resolution / 2
        cells = shapely.box(c[:, 0] - h, c[:, 1] - h, c[:, 0] + h, c[:, 1] + h)
        out.append(shapely.union_all(cells).simplify(h))
    return out


def compare(
    features: list[MapFeature], beams: Beams, grid: OccupancyGrid, cfg: CompareConfig | None = None
) -> Comparison:
    cfg = cfg or CompareConfig()
    hit_ends = beams.endpoints[beams.hit]
    hit_dirs = beams.direction[beams.hit]
    static = grid.lookup(grid.static(), hit_ends).astype(bool)
    pts, dirs = hit_ends[static], hit_dirs[static]
    tree = cKDTree(pts) if len(pts) else cKDTree(np.zeros((1, 2)))
    per: dict[str, list[tuple[Surface, SurfaceResult]]] = {}
    for s in surfaces([f for f in features if f.kind != "column"]):
        per.setdefault(s.feature.element, []).append((s, judge(s, tree, pts, dirs, grid, cfg)))
    for f in features:
        if f.kind == "column":  # one closed shape: its outline edges are too short to judge alone
            c = np.array(f.geometry.centroid.coords[0])
            r = judge_footprint(f.geometry, tree, pts, dirs, beams, grid.resolution, cfg)
            per.setdefault(f.element, []).append((Surface(f, c, c, None), r))
    elements, explained = [], []
    for el, items in per.items():
        f = items[0][0].feature
        status, vec, ang, cov = _element(items)
        if status == "displaced":
            explained.append(
                shapely.affinity.translate(shapely.union_all([s.feature.geometry for s, _ in items]), *vec)
            )
        by_feature: dict[str, SurfaceResult] = {}
        for s, r in items:
            prev = by_feature.get(s.feature.iri)
            if prev is None or _RANK[r.status] > _RANK[prev.status]:
                by_feature[s.feature.iri] = r
        elements.append(
            ElementResult(
                f.global_id, el, f.ifc_class, f.kind, status, vec, ang, cov, list(by_feature.items())
            )
        )
    elements.sort(key=lambda e: e.global_id)
    return Comparison(elements, unmodelled(grid, features, explained, cfg))
