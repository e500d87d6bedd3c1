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
from bimloc.mapping.crossing import DROPOUT, THROUGH, BeamIndex, Crossings, crossings, spread
from bimloc.mapping.footprint import judge_footprint, outline, translation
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
    origins: np.ndarray  # (K, 2) where each keyframe's laser was (its first beam's origin)
    reach: np.ndarray  # (P,) range each return was measured at (m)
    max_free: float  # returns measured within this range are the grid's hits (m)
    bound: float  # the largest error along a surface's normal a far return may have to count (m)

    def error(self, i: np.ndarray, normal: np.ndarray, cfg: CompareConfig) -> np.ndarray:
        """Expected error (m) along ``normal`` of the returns ``i``: range noise along the beam,
        and the map's heading error times the return's lever along the surface. A far return
        met head-on is as well placed across a wall as a near one met at a slant."""
        rho = self.reach[i]
        cos = np.clip(np.abs(self.dirs[i] @ normal), 0.0, 1.0)
        sin = np.sqrt(1.0 - cos**2)
        return np.hypot((cfg.range_sigma + cfg.range_sigma_per_m * rho) * cos, rho * sin * cfg.heading_sigma)

    def within(self, max_range: float) -> Evidence:
        """The returns measured within ``max_range`` (m) alone."""
        k = self.reach <= max_range
        tree = cKDTree(self.pts[k]) if k.any() else cKDTree(np.zeros((1, 2)))
        return replace(
            self,
            pts=self.pts[k],
            dirs=self.dirs[k],
            scan=self.scan[k],
            explained_by=self.explained_by[k],
            reach=self.reach[k],
            tree=tree,
        )


def evidence(
    features: list[MapFeature],
    beams: Beams,
    grid: OccupancyGrid,
    cfg: CompareConfig,
    distrusted: np.ndarray | None = None,
) -> Evidence:
    """Static returns within the grid's ``max_free`` (as the grid counts them), and those from
    beyond it on cells that are static once they are counted: :meth:`Evidence.error` decides,
    per surface, which of the far ones are placed well enough to count. The bound is the error
    a return within ``max_free`` can have at most (met grazing, or head-on, at ``max_free``)."""
    hit = beams.hit
    ends, dirs, scan = beams.endpoints[hit], beams.direction[hit], beams.scan[hit]
    reach = beams.length[hit]
    static = grid.lookup(grid.static(), ends).astype(bool)
    far = beams.far
    fends = beams.far_endpoints()
    fstatic = grid.static_with(fends)
    pts = np.concatenate([ends[static], fends[fstatic]])
    dirs = np.concatenate([dirs[static], beams.direction[far][fstatic]])
    scan = np.concatenate([scan[static], beams.scan[far][fstatic]])
    freach = beams.reach[far] if beams.reach is not None else np.zeros(0)
    reach = np.concatenate([reach[static], freach[fstatic]])
    mf = grid.config.max_free
    bound = max(cfg.range_sigma + cfg.range_sigma_per_m * mf, mf * cfg.heading_sigma)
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
    origins = np.zeros((n, 2))
    origins[beams.scan[::-1]] = beams.origin[::-1]
    return Evidence(
        pts,
        dirs,
        scan,
        explained,
        tree,
        BeamIndex.build(beams),
        {e: i for i, e in enumerate(order)},
        bad,
        origins,
        reach,
        mf,
        bound,
    )


def _through(s: Surface, ev: Evidence, edges: np.ndarray, cfg: CompareConfig):
    """Per bin, the beams that went through the surface and returned from beyond it; the
    origins of them; the counts of every kind of crossing (for the report); and the bin of
    every dropout that crossed it (for the reason when only those did)."""
    c = crossings(s.a, s.b, ev.beams, cfg.band, cfg.max_incidence)
    inside = (c.position >= edges[0]) & (c.position <= edges[-1])
    kinds = Crossings(c.position[inside], c.kind[inside], c.scan[inside], c.origin[inside])
    t, drop = kinds.kind == THROUGH, kinds.kind == DROPOUT
    bins = np.clip(np.searchsorted(edges, kinds.position) - 1, 0, len(edges) - 2)
    return bins[t], kinds.origin[t], kinds.scan[t], kinds.counts(), bins[drop]


def _dropouts_only(
    dropout_bins: np.ndarray,
    crossed: np.ndarray,
    any_hit: np.ndarray,
    counts: dict[str, int],
    cfg: CompareConfig,
) -> str:
    """Why a face with no verdict looks crossed only if dropouts were free space: where beams
    with no return (+inf) cross enough of its bins, as ``absent`` would need returns from
    beyond to. A 2D LiDAR inside cannot tell glass with nothing behind it in range (a facade
    onto the outside) from a dark or shiny wall: both give dropouts and no return from beyond,
    so the face stays unobserved and the report says why. "" where that is not the case."""
    nb = len(crossed)
    dark = (np.bincount(dropout_bins, minlength=nb) >= cfg.min_passes) & ~any_hit & ~crossed
    seen = dark | crossed | any_hit
    if seen.mean() < cfg.min_coverage or dark.sum() < cfg.pass_ratio * seen.sum():
        return ""
    return (
        f"crossed only by dropouts ({counts['dropout']} beams with no return, {counts['through']} "
        "returned from beyond it): no return from beyond it, so no evidence it is absent "
        "(glass with nothing behind it in range looks like a dark wall)"
    )


def _visits(scan: np.ndarray, gap: int) -> np.ndarray:
    """Visit number of each keyframe index: a new visit starts after ``gap`` keyframes unseen."""
    u = np.unique(scan)
    first = u[np.r_[True, np.diff(u) > gap]]
    return np.searchsorted(first, scan, side="right") - 1


def _passes_disagree(e: np.ndarray, scan: np.ndarray, cfg: CompareConfig) -> tuple[float, int]:
    """Largest difference between the median offsets of two visits that each saw the surface
    well (m), 0 with one visit; and how many visits did. The same wall seen on two passes must
    come out in one place."""
    v = _visits(scan, cfg.visit_gap)
    med = [np.median(e[v == k]) for k in np.unique(v) if (v == k).sum() >= cfg.visit_min_hits]
    return (float(max(med) - min(med)) if len(med) > 1 else 0.0), len(med)


def _bend(along: np.ndarray, residual: np.ndarray, cfg: CompareConfig) -> float:
    """Largest median departure of a ``bend_step`` stretch of a face from its fitted line (m).
    A built wall is straight, moved or not: a face whose stretches lie off one line is a map
    that bends there (heading drifting within one pass), and its offset is the map's."""
    if not len(along):
        return 0.0
    seg = np.floor((along - along.min()) / cfg.bend_step).astype(int)
    med = [np.median(residual[seg == k]) for k in np.unique(seg) if (seg == k).sum() >= cfg.bend_min_returns]
    return float(np.abs(med).max()) if len(med) > 1 else 0.0


def _moved(offset: float, angle: float, length: float, cfg: CompareConfig) -> bool:
    """Displaced: moved beyond the tolerance, or an end moved that far by a rotation alone, or
    turned beyond the angle tolerance."""
    rot = abs(np.tan(angle)) * length / 2
    return abs(offset) > cfg.tolerance or rot > cfg.tolerance or abs(angle) > cfg.angle_tolerance


@dataclass(frozen=True)
class LocalReference:
    """How far the map is off the model around one element (storey frame, m), from the other
    elements' seen faces nearby: ``shift`` is the translation most of them agree on; the
    normals and elements of the faces seen there and which of them agree (none seen: the global
    alignment is the only reference); ``reason`` why the neighbours give none ("" if they do)."""

    shift: np.ndarray
    normals: np.ndarray  # (C, 2) unit normals of the neighbouring seen faces
    owners: np.ndarray  # (C,) their elements
    agree: np.ndarray  # (C,) bool: the face agrees with ``shift``
    reason: str = ""
    # the map is as aligned here and the faces off it moved each on its own (no two elements
    # facing one way agree on another offset): a face is judged by the ones that agree alone
    lone_movers: bool = False

    def along(self, n: np.ndarray, cos: float) -> tuple[int, int]:
        """Elements facing within ``acos(cos)`` of ``n``: how many, and how many of them agree."""
        facing = np.abs(self.normals @ n) >= cos if len(self.normals) else np.zeros(0, bool)
        return len(np.unique(self.owners[facing])), len(np.unique(self.owners[facing & self.agree]))

    def spans(self) -> bool:
        """Whether the agreeing faces fix the map's offset in every direction (two of them at
        more than 30 degrees to each other): a column moves in 2D."""
        n = self.normals[self.agree]
        return bool(
            len(n) and (np.abs(n[:, None, 0] * n[None, :, 1] - n[:, None, 1] * n[None, :, 0]) > 0.5).any()
        )

    @classmethod
    def none(cls, reason: str = "") -> LocalReference:
        """No faces to refer to: with ``reason`` "" the global alignment is the reference (no
        neighbours needed), else the map's offset there is unknown, and why."""
        return cls(np.zeros(2), np.zeros((0, 2)), np.zeros(0, str), np.zeros(0, bool), reason)


def _consensus(
    n: np.ndarray, o: np.ndarray, w: np.ndarray, owner: np.ndarray, gate: float, cos: float
) -> tuple[np.ndarray, np.ndarray]:
    """The translation ``v`` that the most elements agree with (``|n_i . v - o_i| <= gate`` for
    one of their faces), hypotheses from pairs of the best-seen faces with distinct normals and
    from single faces (along their normal); refitted on its inliers, weighted by ``w``. Returns
    ``v`` and the inlier mask. Elements vote, not returns: one long displaced wall must not
    outvote many short unchanged ones. A face's vote counts only if another element facing its
    way (within ``acos(cos)``) agrees too: a direction only one element faces is fitted by it
    whatever it did. Between equally many votes, the smallest shift wins."""
    top = np.argsort(-w)[:20]
    hyps = [n[i] * o[i] for i in top]
    for a, i in enumerate(top):
        for j in top[a + 1 :]:
            A = np.stack([n[i], n[j]])
            if abs(np.linalg.det(A)) > 0.5:
                hyps.append(np.linalg.solve(A, [o[i], o[j]]))
    H = np.array(hyps)
    inl = np.abs(H @ n.T - o) <= gate  # (H, R)
    _, el = np.unique(owner, return_inverse=True)
    peer = ((np.abs(n @ n.T) >= cos) & (el[:, None] != el[None, :])).astype(np.float32)
    backed = inl & ((inl.astype(np.float32) @ peer) > 0)
    onehot = np.zeros((len(el), el.max() + 1), np.float32)
    onehot[np.arange(len(el)), el] = 1
    votes = ((backed.astype(np.float32) @ onehot) > 0).sum(1)
    tied = np.flatnonzero(votes == votes.max())
    best = backed[tied[np.argmin(np.hypot(*H[tied].T))]]
    if not best.any():
        return np.zeros(2), np.abs(o) <= gate
    sw = np.sqrt(w[best])[:, None]
    v = np.linalg.lstsq(n[best] * sw, o[best] * sw[:, 0], rcond=0.2)[0]
    return v, np.abs(n @ v - o) <= gate


def _backed(n: np.ndarray, o: np.ndarray, owner: np.ndarray, off: np.ndarray, cfg: CompareConfig) -> bool:
    """Whether two of the faces ``off`` the model, of different elements facing one way (within
    ``acos(cfg.reference_cos)``), agree on one offset other than the model's (within
    ``cfg.agree``). Seen from the same keyframes, a map that is off moves every face facing one
    way alike; a displaced element moves alone. Faces off the model that back no offset of their
    own are moved elements, and faces seen from those keyframes where the model says show the
    map is as aligned there: a displaced neighbour cannot fake that, a map error would move
    them too."""
    i = np.flatnonzero(off)
    c = n[i] @ n[i].T
    same = np.abs(np.sign(c) * o[i][:, None] - o[i][None, :]) <= cfg.agree
    return bool(((owner[i][:, None] != owner[i][None, :]) & (np.abs(c) >= cfg.reference_cos) & same).any())


def _co_observed(
    k: np.ndarray, scans: np.ndarray, seen: list[SurfaceResult], o: np.ndarray, cfg: CompareConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The neighbouring faces ``k`` that the keyframes ``scans`` saw too, and (in ``o``) their
    offsets as those keyframes place them. A map's error is its poses': returns of one keyframe
    share it, so only faces seen from the same keyframes tell how far off the map is where an
    element was seen; a face nearby seen on another pass may sit on a part of the map placed
    differently."""
    keep = []
    for i in k:
        sel = np.isin(seen[i].scans, scans)
        if sel.sum() >= cfg.co_min_returns:
            o[i] = float(np.median(seen[i].offsets[sel]))
            keep.append(i)
    return np.asarray(keep, int), o


def local_reference(
    per: dict[str, list[tuple[Surface, SurfaceResult]]], cfg: CompareConfig
) -> dict[str, LocalReference]:
    """Per element, the map's offset from the model around it: the translation that most of the
    other elements' seen faces (confirmed or not) within ``local_radius`` agree on, directions
    they do not constrain left at 0. A SLAM map some centimetres off locally would otherwise call
    every wall there displaced (and none confirmed, so the offset could not come from confirmed
    faces alone), or add its error to a displaced wall's offset. Where the neighbours agree on no
    one offset the map is inconsistent there and there is no reference.

    For a seen element only the faces its own keyframes saw count (:func:`_co_observed`). Too
    few of them (under ``local_min_elements``) cannot establish an offset of their own, as one
    displaced neighbour could fake it; but they can confirm the global alignment's: if every one
    of them lies where the model says, the map there is as aligned, and the element is judged
    against it. A displaced neighbour cannot fake that agreement, and one that disagrees leaves
    the map's offset there unknown."""
    rows = [
        (el, (s.a + s.b) / 2, r.normal, r.offset, r.hit_bins, r)
        for el, items in per.items()
        for s, r in items
        if r.status in ("confirmed", "displaced")
        and s.normal is not None
        and r.hit_bins >= cfg.local_min_hits
    ]
    if not rows:
        return {el: LocalReference.none() for el in per}
    owner = np.array([r[0] for r in rows])
    c, n, o0, w = (np.array([r[i] for r in rows], float) for i in (1, 2, 3, 4))
    seen = [r[5] for r in rows]
    tree = cKDTree(c)
    out: dict[str, LocalReference] = {}
    for el, items in per.items():
        mid = np.mean([(s.a + s.b) / 2 for s, _ in items], axis=0)
        mine = [r.scans for s, r in items if r.status in ("confirmed", "displaced") and len(r.scans)]
        scans = np.unique(np.concatenate(mine)) if mine else None
        for radius in (cfg.local_radius, 2 * cfg.local_radius):  # few close by: look farther
            k = np.asarray(tree.query_ball_point(mid, radius), int)
            k, o = k[owner[k] != el], o0.copy()
            if scans is not None:  # what the other faces say from the keyframes that saw this element
                k, o = _co_observed(k, scans, seen, o, cfg)
            if len(np.unique(owner[k])) >= cfg.local_min_elements:
                break
        if len(np.unique(owner[k])) < cfg.local_min_elements:
            if scans is None:
                out[el] = LocalReference.none()
            elif len(k) and (np.abs(o[k]) <= cfg.agree).all():  # few, all where the model says
                out[el] = LocalReference(np.zeros(2), n[k], owner[k], np.ones(len(k), bool))
            else:
                why = (
                    "too few other elements were seen from the same keyframes to tell the map's offset there"
                )
                out[el] = LocalReference.none(why)
            continue
        v, inl = _consensus(n[k], o[k], w[k], owner[k], cfg.agree, cfg.reference_cos)
        agreeing = len(np.unique(owner[k][inl]))
        if agreeing < cfg.local_min_elements or agreeing < cfg.local_min_share * len(np.unique(owner[k])):
            at_model = np.abs(o[k]) <= cfg.agree
            if scans is not None and at_model.any() and not _backed(n[k], o[k], owner[k], ~at_model, cfg):
                out[el] = LocalReference(np.zeros(2), n[k], owner[k], at_model, lone_movers=True)
            else:
                out[el] = LocalReference.none("the map around it agrees with the model on no one offset")
            continue
        out[el] = LocalReference(v, n[k], owner[k], inl)
    return out


def _against(s: Surface, r: SurfaceResult, ref: LocalReference, cfg: CompareConfig) -> None:
    """A seen face's offset relative to the map around it, and the checks a displaced face must
    pass: neighbours facing its way that agree on the map's offset there (with none facing its
    way, the global alignment is the reference), both visits in one place, enough of it seen at
    the offset (a few centimetres of returns could be a neighbouring surface's end)."""
    if r.status not in ("confirmed", "displaced"):
        return
    if s.feature.kind == "column":  # one translation of the whole footprint
        v = r.offset * r.normal - (ref.shift if ref.agree.any() else 0.0)
        size = float(np.hypot(*v))
        r.offset, r.normal = size, (v / size if size > 1e-12 else np.zeros(2))
        r.status = "displaced" if size > cfg.tolerance else "confirmed"
        if r.status == "displaced" and (ref.reason or not ref.spans()):
            r.status = "unobserved"
            r.reason = ref.reason or "the map's offset around it is not known in every direction"
        if r.pass_gap > cfg.pass_agree:
            r.status, r.reason = "unobserved", f"passes disagree by {r.pass_gap:.3f} m"
        return
    if s.normal is None:
        return
    facing, agreeing = ref.along(r.normal, cfg.reference_cos)
    if agreeing >= cfg.reference_elements or (agreeing and (agreeing == facing or ref.lone_movers)):
        r.offset -= float(ref.shift @ r.normal)
        r.status = "displaced" if _moved(r.offset, r.angle, _length(s), cfg) else "confirmed"
    elif r.status == "displaced" and (facing or ref.reason):
        # neighbours facing its way disagree with each other: the map is inconsistent here
        r.status = "unobserved"
        r.reason = ref.reason or "the neighbouring surfaces facing its way disagree on the map's offset"
    elif r.status == "displaced" and len(r.scans) and r.visits < 2:
        r.status = "unobserved"
        r.reason = "no other surface facing its way was seen from the same keyframes: the map's offset there is unknown"
    if r.status == "displaced" and r.bend > cfg.max_bend:
        r.status = "unobserved"
        r.reason = f"it bends by {r.bend:.3f} m along its length: the map is not straight there"
    if r.status == "displaced" and r.viewpoints < cfg.min_baseline:
        r.status = "unobserved"
        r.reason = f"seen from one viewpoint only ({r.viewpoints:.2f} m apart)"
    if r.pass_gap > cfg.pass_agree:  # confirmed by one pass, moved by the other: neither is the wall
        r.status, r.reason = "unobserved", f"passes disagree by {r.pass_gap:.3f} m"
    if r.status == "displaced" and r.seen < cfg.min_displaced_seen:
        r.status = "unobserved"
        r.reason = (
            f"only {r.seen:.2f} m of it seen at one offset: too little to tell from a neighbouring surface"
        )


def _placed(
    ev: Evidence,
    i: np.ndarray,
    n: np.ndarray,
    bins: np.ndarray,
    nb: int,
    front: np.ndarray,
    cfg: CompareConfig,
) -> np.ndarray:
    """Which of the returns ``i`` (in the surface's ``bins`` of ``nb``; ``front``: from the side
    it faces) count for a surface facing ``n``: those within ``max_free``; where they hit too few
    bins for a verdict, also the far ones placed as well across it as a near one can be
    (:meth:`Evidence.error`). A far return carries the map's heading error over its lever along
    the surface, so it adds to near evidence only the map's errors at range (a second pass seen
    from afar, a bend), and is used where there is no near evidence to judge by."""
    near = ev.reach[i] <= ev.max_free
    if np.count_nonzero(np.bincount(bins[front & near], minlength=nb)) >= max(3, 0.2 * nb):
        return near
    return near | (ev.error(i, n, cfg) <= ev.bound + 1e-9)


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
    tb, torg, tscan, kinds, dropped = _through(s, ev, edges, cfg)
    crossed = (np.bincount(tb, minlength=nb) >= cfg.min_passes) & ~any_hit
    # a return on another element's modelled surface is that element's evidence, not a sign
    # that this one moved there
    me = ev.element_index.get(s.feature.element, -2)
    own = (qx == -1) | (qx == me)
    best: SurfaceResult | None = None
    for n in [s.normal] if s.normal is not None else [n0, -n0]:
        front = own & ((qd @ n) < 0)  # the beam travelled against the normal: it came from that side
        front &= _placed(ev, idx[near], n, bins, nb, front, cfg)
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
        r.scans, r.offsets = es[on], e[on]
        r.viewpoints = spread(ev.origins[np.unique(es[on])])
        r.bend = _bend(af[on], e[on] - (c0 + c1 * af[on]), cfg)
        win = np.abs(e - (c0 + c1 * af)) <= cfg.pass_window  # both laps of a doubled wall
        r.pass_gap, r.visits = _passes_disagree(e[win], es[win], cfg) if win.any() else (0.0, 0)
        r.seen = float(keep.sum() * (edges[1] - edges[0]))
    assert best is not None
    if best.status == "unobserved" and not best.reason:
        best.reason = _dropouts_only(dropped, crossed, any_hit, kinds, cfg)
    return best


def _footprint_passes(poly: shapely.Geometry, r: SurfaceResult, ev: Evidence, cfg: CompareConfig) -> None:
    """A found column's keyframes (of the returns on its outline where it was found), so the
    map's offset around it is taken from what the same keyframes saw; and, like a wall's, how
    far apart two visits place it (each visit's returns fitted alone) and how many visits."""
    if r.status not in ("confirmed", "displaced") or not len(ev.pts):
        return
    v = r.offset * r.normal
    c = np.array(poly.centroid.coords[0])
    reach = float(shapely.Point(c).hausdorff_distance(poly.exterior)) + abs(r.offset) + cfg.band
    idx = np.asarray(ev.tree.query_ball_point(c, reach), int)
    if not len(idx):
        return
    on = (
        shapely.distance(shapely.affinity.translate(poly.exterior, *v), shapely.points(ev.pts[idx]))
        <= cfg.agree
    )
    visit = _visits(ev.scan[idx], cfg.visit_gap)
    edges = outline(poly)
    fits = {
        k: translation(edges, ev.pts[idx][visit == k], ev.dirs[idx][visit == k], cfg)
        for k in np.unique(visit)
        if (visit == k).sum() >= cfg.visit_min_hits
    }
    # a visit that placed it elsewhere saw its sides parallel to the move on the outline too
    here = [k for k, t in fits.items() if np.hypot(*(t - v)) <= cfg.agree]
    r.scans = ev.scan[idx][on & np.isin(visit, here)] if here else ev.scan[idx][on]
    r.visits = len(fits)
    r.pass_gap = max((float(np.hypot(*(p - q))) for p in fits.values() for q in fits.values()), default=0.0)


def _length(s: Surface) -> float:
    return float(np.hypot(*(s.b - s.a)))


_RANK = {"displaced": 3, "confirmed": 3, "absent": 2, "unobserved": 0}


def _element(
    feats: list[tuple[Surface, SurfaceResult]], cfg: CompareConfig
) -> tuple[str, np.ndarray, float, float, str]:
    """One verdict from an element's surfaces: seen surfaces outvote crossed ones (a wall seen
    from one side is crossed on neither), weighted by their hit bins. A rigid element moves as
    a whole: if its seen surfaces disagree with one translation, or its evidence comes from a
    part of the map the self-check distrusts, it gets no verdict, and the reason. A seen surface
    whose returns come mostly from distrusted keyframes neither makes nor blocks the verdict
    where others were seen from trusted ones: its offset is the map's error there."""
    seen = [(s, r) for s, r in feats if r.status in ("confirmed", "displaced")]
    trusted = [(s, r) for s, r in seen if r.distrust <= cfg.max_distrust]
    seen = trusted or seen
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
    # an outline has no one normal to weigh a far return's error along: met grazing, the bound
    # admits returns within max_free only
    near = ev.within(grid.config.max_free)
    for f in features:
        if f.kind == "column":  # one closed shape: its outline edges are too short to judge alone
            c = np.array(f.geometry.centroid.coords[0])
            r = judge_footprint(f.geometry, near.tree, near.pts, near.dirs, beams, grid.resolution, cfg)
            _footprint_passes(f.geometry, r, near, cfg)
            per.setdefault(f.element, []).append((Surface(f, c, c, None), r))
    refs = local_reference(per, cfg)
    for el, items in per.items():  # offsets relative to the map around them
        for s, r in items:
            _against(s, r, refs[el], cfg)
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
