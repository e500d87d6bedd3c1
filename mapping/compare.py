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

from dataclasses import dataclass, replace

import numpy as np
import shapely
from scipy import ndimage
from scipy.spatial import cKDTree

from bimloc.mapping.align import model_reference, oriented_samples
from bimloc.mapping.config import CompareConfig
from bimloc.mapping.crossing import THROUGH, BeamIndex, Crossings, crossings, spread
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
    reason: str = ""  # why unobserved although there was evidence


@dataclass
class Comparison:
    elements: list[ElementResult]
    unmodelled: list[shapely.Geometry]


def _dominant(values: np.ndarray, width: float) -> np.ndarray:
    """Mask of the values within ``width`` of the densest value (a crude mode)."""
    d = np.abs(values[:, None] - values[None, :]) <= width
    return d[np.argmax(d.sum(1))]


@dataclass(frozen=True)
class Evidence:
    """What the map offers every surface: static returns (with the direction they came from,
    their keyframe, and the element whose modelled surface already explains them) and the beams
    that could cross it. Storey frame, metres."""

    pts: np.ndarray  # (P, 2) static returns
    dirs: np.ndarray  # (P, 2) unit direction of the beam that made each
    scan: np.ndarray  # (P,) its keyframe
    explained_by: np.ndarray  # (P,) element index of a modelled surface within cfg.explained, or -1
    tree: cKDTree
    beams: BeamIndex
    element_index: dict[str, int]
    distrusted: np.ndarray  # (K,) bool per keyframe: the map's self-check found it inconsistent


def evidence(
    features: list[MapFeature],
    beams: Beams,
    grid: OccupancyGrid,
    cfg: CompareConfig,
    distrusted: np.ndarray | None = None,
) -> Evidence:
    hit = beams.hit
    ends, dirs, scan = beams.endpoints[hit], beams.direction[hit], beams.scan[hit]
    static = grid.lookup(grid.static(), ends).astype(bool)
    pts, dirs, scan = ends[static], dirs[static], scan[static]
    order = list(dict.fromkeys(s.feature.element for s in surfaces(features)))
    explained = np.full(len(pts), -1)
    if order and len(pts):
        spts, _, el = oriented_samples(features)
        d, j = cKDTree(spts).query(pts, distance_upper_bound=cfg.explained)
        ok = np.isfinite(d)
        explained[ok] = el[j[ok]]
    n = int(beams.scan.max()) + 1 if len(beams.scan) else 0
    bad = np.zeros(n, bool) if distrusted is None else np.asarray(distrusted, bool)
    tree = cKDTree(pts) if len(pts) else cKDTree(np.zeros((1, 2)))
    return Evidence(
        pts, dirs, scan, explained, tree, BeamIndex.build(beams), {e: i for i, e in enumerate(order)}, bad
    )


def _through(s: Surface, ev: Evidence, edges: np.ndarray, cfg: CompareConfig):
    """Per bin, the beams that went through the surface and returned from beyond it; the
    origins of them; and the counts of every kind of crossing (for the report)."""
    c = crossings(s.a, s.b, ev.beams, cfg.band, cfg.max_incidence)
    inside = (c.position >= edges[0]) & (c.position <= edges[-1])
    kinds = Crossings(c.position[inside], c.kind[inside], c.scan[inside], c.origin[inside])
    t = kinds.kind == THROUGH
    bins = np.clip(np.searchsorted(edges, kinds.position[t]) - 1, 0, len(edges) - 2)
    return bins, kinds.origin[t], kinds.scan[t], kinds.counts()


def _visits(scan: np.ndarray, gap: int) -> np.ndarray:
    """Visit number of each keyframe index: a new visit starts after ``gap`` keyframes unseen."""
    u = np.unique(scan)
    first = u[np.r_[True, np.diff(u) > gap]]
    return np.searchsorted(first, scan, side="right") - 1


def _passes_disagree(e: np.ndarray, scan: np.ndarray, cfg: CompareConfig) -> float:
    """Largest difference between the median offsets of two visits that each saw the surface
    well (m); 0 with one visit. The same wall seen on two passes must come out in one place."""
    v = _visits(scan, cfg.visit_gap)
    med = [np.median(e[v == k]) for k in np.unique(v) if (v == k).sum() >= cfg.visit_min_hits]
    return float(max(med) - min(med)) if len(med) > 1 else 0.0


def _moved(offset: float, angle: float, length: float, cfg: CompareConfig) -> bool:
    """Displaced: moved beyond the tolerance, or an end moved that far by a rotation alone, or
    turned beyond the angle tolerance."""
    rot = abs(np.tan(angle)) * length / 2
    return abs(offset) > cfg.tolerance or rot > cfg.tolerance or abs(angle) > cfg.angle_tolerance


def local_shift(
    per: dict[str, list[tuple[Surface, SurfaceResult]]], cfg: CompareConfig
) -> dict[str, np.ndarray]:
    """Per element, how far the map is off the model around it: the translation that the other
    elements' confirmed faces within ``local_radius`` agree with (least squares over their
    normals, directions they do not constrain left at 0). A SLAM map a few cm off locally would
    otherwise push a wall just over the tolerance, or add its error to a displaced wall's offset."""
    rows = [
        (el, (s.a + s.b) / 2, r.normal, r.offset, r.hit_bins)
        for el, items in per.items()
        for s, r in items
        if r.status == "confirmed" and s.normal is not None and r.hit_bins >= cfg.local_min_hits
    ]
    if len(rows) < 3:
        return {}
    owner = np.array([r[0] for r in rows])
    c, n, o, w = (np.array([r[i] for r in rows], float) for i in (1, 2, 3, 4))
    tree = cKDTree(c)
    out = {}
    for el, items in per.items():
        mid = np.mean([(s.a + s.b) / 2 for s, _ in items], axis=0)
        k = np.asarray(tree.query_ball_point(mid, cfg.local_radius), int)
        k = k[owner[k] != el]
        if len(k) < 3:
            continue
        sw = np.sqrt(w[k])[:, None]
        v = np.linalg.lstsq(n[k] * sw, o[k] * sw[:, 0], rcond=0.2)[0]
        out[el] = v if np.hypot(*v) <= cfg.tolerance else np.zeros(2)
    return out


def judge(s: Surface, ev: Evidence, cfg: CompareConfig) -> SurfaceResult:
    d = s.b - s.a
    L = float(np.hypot(*d))
    u = d / max(L, 1e-12)
    n0 = np.array([-u[1], u[0]])
    trim = min(cfg.end_trim, 0.2 * L)
    nb = max(int((L - 2 * trim) / cfg.step), 1)
    edges = np.linspace(trim, L - trim, nb + 1)
    pts = ev.pts
    idx = np.asarray(ev.tree.query_ball_point((s.a + s.b) / 2, r=L / 2 + cfg.band), int) if len(pts) else []
    idx = np.asarray(idx, int)
    q, qd, qs, qx = pts[idx], ev.dirs[idx], ev.scan[idx], ev.explained_by[idx]
    along = (q - s.a) @ u
    near = (along >= trim) & (along <= L - trim) & (np.abs((q - s.a) @ n0) <= cfg.band)
    q, qd, qs, qx, along = q[near], qd[near], qs[near], qx[near], along[near]
    bins = np.clip(np.searchsorted(edges, along) - 1, 0, nb - 1)
    any_hit = np.bincount(bins, minlength=nb) > 0  # any return near the surface: not free there
    tb, torg, tscan, kinds = _through(s, ev, edges, cfg)
    crossed = (np.bincount(tb, minlength=nb) >= cfg.min_passes) & ~any_hit
    # a return on another element's modelled surface is that element's evidence, not a sign
    # that this one moved there
    me = ev.element_index.get(s.feature.element, -2)
    own = (qx == -1) | (qx == me)
    best: SurfaceResult | None = None
    for n in [s.normal] if s.normal is not None else [n0, -n0]:
        front = own & ((qd @ n) < 0)  # the beam travelled against the normal: it came from that side
        e, bb, es, af = (q[front] - s.a) @ n, bins[front], qs[front], along[front] - L / 2
        hit = np.bincount(bb, minlength=nb) > 0
        observed = hit | crossed
        cov = float(observed.mean())
        r = SurfaceResult("unobserved", normal=n, coverage=cov, hit_bins=int(hit.sum()), crossings=kinds)
        r.crossed_share = float(crossed.sum() / max(observed.sum(), 1))
        if best is None or r.hit_bins > best.hit_bins:
            best = r
        if cov < cfg.min_coverage:
            continue
        if r.crossed_share >= cfg.pass_ratio:
            through = crossed[tb]
            r.viewpoints = spread(torg[through])
            r.distrust = float(ev.distrusted[tscan[through]].mean()) if through.any() else 0.0
            if r.viewpoints < cfg.min_baseline:
                r.reason = f"crossed from one viewpoint only ({r.viewpoints:.2f} m apart)"
            else:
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
        # a slope over a few centimetres of wall is noise, not a rotation
        span = float(np.ptp(pos[keep])) if keep.sum() > 1 else 0.0
        if span < cfg.min_angle_span:
            c0, c1 = float(np.median(med[keep])) if keep.any() else float(c0), 0.0
        r.offset, r.angle = float(c0), float(np.arctan(c1))
        displaced = _moved(r.offset, r.angle, L, cfg)
        r.status = "displaced" if displaced else "confirmed"
        on = np.abs(e - (c0 + c1 * af)) <= cfg.agree  # the returns on the fitted surface
        r.distrust = float(ev.distrusted[es[on]].mean()) if on.any() else 0.0
        if displaced:
            win = np.abs(e - (c0 + c1 * af)) <= cfg.pass_window  # both laps of a doubled wall
            gap = _passes_disagree(e[win], es[win], cfg) if win.any() else 0.0
            if gap > cfg.pass_agree:
                r.status, r.reason = "unobserved", f"passes disagree by {gap:.3f} m"
    assert best is not None
    return best


def _length(s: Surface) -> float:
    return float(np.hypot(*(s.b - s.a)))


_RANK = {"displaced": 3, "confirmed": 3, "absent": 2, "unobserved": 0}


def _element(
    feats: list[tuple[Surface, SurfaceResult]], cfg: CompareConfig
) -> tuple[str, np.ndarray, float, float, str]:
    """One verdict from an element's surfaces: seen surfaces outvote crossed ones (a wall seen
    from one side is crossed on neither), weighted by their hit bins. A rigid element moves as
    a whole: if its seen surfaces disagree with one translation, or its evidence comes from a
    part of the map the self-check distrusts, it gets no verdict, and the reason."""
    seen = [(s, r) for s, r in feats if r.status in ("confirmed", "displaced")]
    cov = max((r.coverage for _, r in feats), default=0.0)

    def none(why: str) -> tuple[str, np.ndarray, float, float, str]:
        return "unobserved", np.zeros(2), 0.0, cov, why

    if seen:
        w = {k: sum(r.hit_bins for _, r in seen if r.status == k) for k in ("confirmed", "displaced")}
        if w["displaced"] <= w["confirmed"]:
            return "confirmed", np.zeros(2), 0.0, cov, ""
        disp = [(s, r) for s, r in seen if r.status == "displaced"]
        ws = np.sqrt(np.array([r.hit_bins for _, r in seen], float))[:, None]
        N = np.array([r.normal for _, r in seen])
        o = np.array([r.offset for _, r in seen])
        vec = np.linalg.lstsq(N * ws, o * ws[:, 0], rcond=1e-3)[0]
        ang = float(np.average([r.angle for _, r in disp], weights=[r.hit_bins for _, r in disp]))
        misfit = float(np.abs(N @ vec - o).max())
        distrust = float(np.average([r.distrust for _, r in disp], weights=[r.hit_bins for _, r in disp]))
        # as judged per face: the offset at the farther end of each displaced face
        if not any(_moved(float(vec @ r.normal), ang, _length(s), cfg) for s, r in disp):
            return "confirmed", np.zeros(2), 0.0, cov, ""
        if misfit > cfg.element_agree:
            return none(f"its faces disagree with one offset by {misfit:.3f} m")
        if distrust > cfg.max_distrust:
            return none("seen from keyframes the map's self-check distrusts")
        return "displaced", vec, ang, cov, ""
    absent = [r for _, r in feats if r.status == "absent"]
    if absent:
        if float(np.mean([r.distrust for r in absent])) > cfg.max_distrust:
            return none("crossed from keyframes the map's self-check distrusts")
        return "absent", np.zeros(2), 0.0, cov, ""
    return none(next((r.reason for _, r in feats if r.reason), ""))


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
    features: list[MapFeature],
    beams: Beams,
    grid: OccupancyGrid,
    cfg: CompareConfig | None = None,
    distrusted: np.ndarray | None = None,
) -> Comparison:
    """``distrusted``: per keyframe, whether the map's self-check found it inconsistent."""
    cfg = cfg or CompareConfig()
    ev = evidence(features, beams, grid, cfg, distrusted)
    per: dict[str, list[tuple[Surface, SurfaceResult]]] = {}
    for s in surfaces([f for f in features if f.kind != "column"]):
        per.setdefault(s.feature.element, []).append((s, judge(s, ev, cfg)))
    for f in features:
        if f.kind == "column":  # one closed shape: its outline edges are too short to judge alone
            c = np.array(f.geometry.centroid.coords[0])
            r = judge_footprint(f.geometry, ev.tree, ev.pts, ev.dirs, beams, grid.resolution, cfg)
            per.setdefault(f.element, []).append((Surface(f, c, c, None), r))
    for el, v in local_shift(per, cfg).items():  # offsets relative to the map around them
        for s, r in per[el]:
            if r.status in ("confirmed", "displaced") and s.normal is not None:
                r.offset -= float(v @ r.normal)
                r.status = "displaced" if _moved(r.offset, r.angle, _length(s), cfg) else "confirmed"
    elements, explained = [], []
    for el, items in per.items():
        f = items[0][0].feature
        status, vec, ang, cov, why = _element(items, cfg)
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
                f.global_id, el, f.ifc_class, f.kind, status, vec, ang, cov, list(by_feature.items()), why
            )
        )
    elements.sort(key=lambda e: e.global_id)
    return Comparison(elements, unmodelled(grid, features, explained, cfg))


def withhold(cmp: Comparison, why: str) -> Comparison:
    """Every element unobserved, saying why: for a map too weakly tied to the model to judge."""
    out = [replace(e, status="unobserved", offset=np.zeros(2), angle=0.0, reason=why) for e in cmp.elements]
    return Comparison(out, cmp.unmodelled)
