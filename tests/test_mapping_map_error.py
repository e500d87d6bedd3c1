"""A wall is displaced only relative to a map that is right where it was seen: the map's offset
there comes from the other faces the same keyframes saw, a wall that bends along its length is
the map bending, a face seen from one viewpoint is that viewpoint's error, and a loop the SLAM
removed does not make a stretch the other passes confirm untrusted. Hand-made evidence (no
SLAM run), so each rule is tested alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import shapely
from shapely.geometry import LineString

from bimloc.mapping import compare as cmp_mod
from bimloc.mapping.config import CheckConfig, CompareConfig, GridConfig
from bimloc.mapping.grid import Beams, build_grid
from bimloc.mapping.selfcheck import loop_distrust
from bimloc.mapping.slam import LoopResidual
from bimloc.mapping.surfaces import Surface, SurfaceResult, surfaces
from bimloc.query.features import MapFeature
from bimloc.sim.synthetic import ring_corridor


def face(gid: str, a, b, normal) -> Surface:
    f = MapFeature(
        iri=f"urn:test:face/{gid}",
        kind="wall_face",
        geometry=LineString([a, b]),
        element=f"urn:test:{gid}",
        global_id=gid,
        ifc_class="IfcWall",
    )
    return Surface(f, np.array(a, float), np.array(b, float), np.array(normal, float))


def seen(status: str, normal, parts: list[tuple[range, float]], **kw) -> SurfaceResult:
    """A seen face: ``parts`` are (keyframes, offset each of them places it at)."""
    scans = np.concatenate([np.repeat(np.array(k), 10) for k, _ in parts])
    offsets = np.concatenate([np.full(10 * len(k), o) for k, o in parts])
    r = SurfaceResult(status, offset=float(np.median(offsets)), normal=np.array(normal, float), hit_bins=50)
    r.scans, r.offsets, r.seen, r.viewpoints, r.visits = scans, offsets, 2.5, 3.0, 1
    for k, v in kw.items():
        setattr(r, k, v)
    return r


def judged(x: SurfaceResult, neighbours: dict) -> SurfaceResult:
    """Wall X (facing +y at y = 0) judged against neighbours A (facing -y, 2 m north), B
    (facing +y, 2 m south), C and D (facing +x, 2 m west and east)."""
    geo = {
        "A": ((0, 2), (3, 2), (0, -1)),
        "B": ((0, -2), (3, -2), (0, 1)),
        "C": ((-1, -1), (-1, 1), (1, 0)),
        "D": ((4, -1), (4, 1), (1, 0)),
    }
    s = face("X", (0, 0), (3, 0), (0, 1))
    per = {s.feature.element: [(s, x)]}
    for g, r in neighbours.items():
        f = face(g, *geo[g])
        per[f.feature.element] = [(f, r)]
    cfg = CompareConfig()
    ref = cmp_mod.local_reference(per, cfg)[s.feature.element]
    cmp_mod._against(s, x, ref, cfg)
    return x


ON = range(100, 120)  # the keyframes that saw X, placed 10 cm south of where they were
ELSEWHERE = range(0, 50)  # the keyframes of another pass, placed right


def test_the_map_offset_is_taken_from_faces_the_same_keyframes_saw() -> None:
    """Neighbours mostly seen from another pass sit where the model says; from X's keyframes
    they are 10 cm off too. Judged by their overall offsets X is displaced 10 cm; judged by what
    X's keyframes saw of them, it is where the model says."""
    x = seen("displaced", (0, 1), [(ON, -0.10)])
    nb = {
        "A": seen("confirmed", (0, -1), [(ELSEWHERE, 0.0), (ON, 0.10)]),
        "B": seen("confirmed", (0, 1), [(ELSEWHERE, 0.0), (ON, -0.10)]),
        "C": seen("confirmed", (1, 0), [(ELSEWHERE, 0.0), (ON, 0.0)]),
        "D": seen("confirmed", (1, 0), [(ELSEWHERE, 0.0), (ON, 0.0)]),
    }
    out = judged(x, nb)
    assert out.status == "confirmed" and abs(out.offset) < 0.01


def test_a_wall_no_other_face_was_seen_with_gets_no_verdict() -> None:
    """X seen from one pass whose keyframes saw nothing else: the map's offset there is
    unknown, so its 10 cm are no displacement (judged against the other pass's faces, they
    would be)."""
    x = seen("displaced", (0, 1), [(ON, -0.10)])
    nb = {
        g: seen("confirmed", n, [(ELSEWHERE, 0.0)])
        for g, n in (("A", (0, -1)), ("B", (0, 1)), ("C", (1, 0)), ("D", (1, 0)))
    }
    out = judged(x, nb)
    assert out.status == "unobserved" and "same keyframes" in out.reason


def test_a_displaced_face_seen_from_one_viewpoint_gets_no_verdict() -> None:
    x = seen("displaced", (0, 1), [(ON, -0.10)], viewpoints=0.3)
    nb = {
        "A": seen("confirmed", (0, -1), [(ON, 0.0)]),
        "B": seen("confirmed", (0, 1), [(ON, 0.0)]),
        "C": seen("confirmed", (1, 0), [(ON, 0.0)]),
        "D": seen("confirmed", (1, 0), [(ON, 0.0)]),
    }
    out = judged(x, nb)
    assert out.status == "unobserved" and "one viewpoint" in out.reason
    x = seen("displaced", (0, 1), [(ON, -0.10)])  # the same from viewpoints 3 m apart
    assert judged(x, {g: seen(r.status, r.normal, [(ON, 0.0)]) for g, r in nb.items()}).status == "displaced"


def cast(world: list[LineString], origins: np.ndarray, n: int = 360, max_range: float = 12.0) -> Beams:
    """Beams from each origin, returned by the nearest of the ``world`` segments."""
    lines = shapely.union_all(world)
    o, d, length, scan = [], [], [], []
    for k, p in enumerate(origins):
        for a in np.linspace(-np.pi, np.pi, n, endpoint=False):
            u = np.array([np.cos(a), np.sin(a)])
            hit = shapely.intersection(LineString([p, p + max_range * u]), lines)
            pts = shapely.get_coordinates(hit)
            r = float(np.hypot(*(pts - p).T).min()) if len(pts) else max_range
            o.append(p), d.append(u), length.append(r), scan.append(k)
    length = np.array(length)
    hit = length < max_range
    return Beams(np.array(o), np.array(d), length, hit, np.array(scan), hit)


def test_a_wall_that_bends_along_its_length_is_the_map_not_the_wall() -> None:
    """The south corridor of a ring, its outer wall's face seen 6-10 cm off along a curve (a
    map whose heading drifts within one pass): the other walls are straight where the model
    says. Without the straightness check the wall comes out displaced by ~7 cm."""
    feats = ring_corridor(width=10, depth=8, columns=False)
    ws = next(s for s in surfaces(feats) if s.feature.global_id == "W-S" and s.normal[1] > 0)
    x0, x1, y = min(ws.a[0], ws.b[0]), max(ws.a[0], ws.b[0]), ws.a[1]
    xs = np.linspace(x0, x1, 60)
    c, h = (x0 + x1) / 2, (x1 - x0) / 2
    bent = LineString(np.stack([xs, y + 0.06 + 0.04 * ((xs - c) / h) ** 2], 1))
    world = [bent] + [shapely.LineString(s.feature.geometry) for s in surfaces(feats) if s is not ws]
    origins = np.stack([np.linspace(1.2, 8.8, 30), np.full(30, 1.45)], 1)
    b = cast(world, origins)
    g = build_grid(b, GridConfig())
    out = {e.global_id: e for e in cmp_mod.compare(feats, b, g, CompareConfig()).elements}
    assert out["W-S"].status == "unobserved" and "bends" in out["W-S"].reason
    assert out["I-S"].status == "confirmed"
    straight = CompareConfig(max_bend=np.inf)
    assert {e.global_id: e.status for e in cmp_mod.compare(feats, b, g, straight).elements}[
        "W-S"
    ] == "displaced"


def test_a_removed_loop_whose_ends_the_other_passes_confirm_distrusts_nothing_there() -> None:
    loop = LoopResidual(j=20, k=80, translation=0.12, rotation=0.002, accepted=False)
    residual = np.full(100, np.nan)
    residual[[18, 22]] = 0.01  # re-matched near one end: agrees with the other passes
    bad, why = loop_distrust(100, [loop], CheckConfig(), residual)
    assert not bad[20] and bad[80] and "80+-8" in why[0]
    bad, _ = loop_distrust(100, [loop], CheckConfig())  # without the re-match both ends distrusted
    assert bad[20] and bad[80]
    kept = LoopResidual(j=20, k=80, translation=0.12, rotation=0.002, accepted=True)
    assert loop_distrust(100, [kept], CheckConfig(), residual)[0][20]  # a kept loop shapes the map


def test_a_wall_two_passes_place_apart_is_not_confirmed_either() -> None:
    """One pass where the model says, the other 14 cm off: the map disagrees with itself
    there, so the wall is neither confirmed nor displaced."""
    nb = {
        g: seen("confirmed", n, [(ON, 0.0)])
        for g, n in (("A", (0, -1)), ("B", (0, 1)), ("C", (1, 0)), ("D", (1, 0)))
    }
    out = judged(seen("confirmed", (0, 1), [(ON, 0.0)], pass_gap=0.14, visits=2), nb)
    assert out.status == "unobserved" and "passes disagree" in out.reason


def test_few_neighbours_where_the_model_says_confirm_the_global_alignment() -> None:
    """X's keyframes saw two other elements, both where the model says: too few to fit an
    offset of the map's own, but enough to show the map there is as aligned, so X's 30 cm are
    a displacement. Had one of them been off, the map's offset there would be unknown."""
    x = seen("displaced", (0, 1), [(ON, -0.30)], visits=2)
    nb = {"A": seen("confirmed", (0, -1), [(ON, 0.0)]), "B": seen("confirmed", (0, 1), [(ON, 0.0)])}
    out = judged(x, nb)
    assert out.status == "displaced" and abs(out.offset + 0.30) < 0.01
    nb["B"] = seen("confirmed", (0, 1), [(ON, -0.10)])
    out = judged(seen("displaced", (0, 1), [(ON, -0.30)], visits=2), nb)
    assert out.status == "unobserved" and "same keyframes" in out.reason


def test_the_neighbourhood_widens_when_few_faces_near_were_seen_from_the_same_keyframes() -> None:
    """Near X, three elements, but only two (facing across it) seen from X's keyframes, both
    10 cm off; a third 9 m away, also seen from them, agrees: the map is 10 cm off there and X,
    seen 40 cm off, moved 30 cm."""
    s = face("X", (0, 0), (3, 0), (0, 1))
    x = seen("displaced", (0, 1), [(ON, -0.40)], visits=2)
    per = {s.feature.element: [(s, x)]}
    for g, a, b, n, parts in (
        ("A", (0, 2), (3, 2), (0, -1), [(ON, 0.10)]),
        ("B", (0, -2), (3, -2), (0, 1), [(ON, -0.10)]),
        ("C", (-1, -1), (-1, 1), (1, 0), [(ELSEWHERE, 0.0)]),  # near, another pass only
        ("E", (0, -9), (3, -9), (0, 1), [(ON, -0.10)]),  # 9 m south
    ):
        f = face(g, a, b, n)
        per[f.feature.element] = [(f, seen("confirmed", n, parts))]
    cfg = CompareConfig()
    cmp_mod._against(s, x, cmp_mod.local_reference(per, cfg)[s.feature.element], cfg)
    assert x.status == "displaced" and abs(x.offset + 0.30) < 0.01


def test_a_column_is_judged_against_what_its_own_keyframes_saw() -> None:
    """A ring corridor's south pilaster C-1 seen only from a pass placed 8 cm east; the west
    corridor seen right from another pass. Against the walls near it overall, C-1 moved 8 cm;
    what its own keyframes saw of them shows the map moved (east-west, one wall says so)."""
    feats = ring_corridor(width=10, depth=8)
    world = [
        shapely.LineString(s.feature.geometry) for s in surfaces([f for f in feats if f.kind != "column"])
    ]
    world += [f.geometry.exterior for f in feats if f.kind == "column"]
    south = np.stack([np.linspace(1.2, 8.8, 25), np.full(25, 1.45)], 1)
    west = np.stack([np.full(25, 1.45), np.linspace(1.2, 6.8, 25)], 1)
    b = cast(world, np.concatenate([south, west]), max_range=3.5)
    b = Beams(
        b.origin + np.where(b.scan[:, None] < 25, [0.08, 0.0], 0.0),
        b.direction,
        b.length,
        b.hit,
        b.scan,
        b.returned,
    )
    g = build_grid(b, GridConfig())
    status = {e.global_id: e.status for e in cmp_mod.compare(feats, b, g, CompareConfig()).elements}
    assert status["C-1"] != "displaced"


def test_a_displaced_column_needs_the_map_offset_known_in_every_direction() -> None:
    """A column found 10 cm east: judged against faces that all face north-south (nothing
    says where the map is east-west there), or against no reference at all, it gets no verdict."""
    col = face("P", (0, 0), (0, 0), (0, 1))
    col = Surface(replace(col.feature, kind="column"), col.a, col.b, None)
    cfg = CompareConfig()
    ns = cmp_mod.LocalReference(
        np.zeros(2), np.array([[0, 1.0], [0, -1.0]]), np.array(["a", "b"]), np.ones(2, bool)
    )
    both = cmp_mod.LocalReference(
        np.zeros(2), np.array([[0, 1.0], [1.0, 0]]), np.array(["a", "b"]), np.ones(2, bool)
    )
    for ref, want in (
        (ns, "unobserved"),
        (cmp_mod.LocalReference.none("no one offset"), "unobserved"),
        (both, "displaced"),
    ):
        r = SurfaceResult("displaced", offset=0.10, normal=np.array([1.0, 0.0]), hit_bins=20)
        cmp_mod._against(col, r, ref, cfg)
        assert r.status == want, (ref, r.reason)


def test_neighbours_that_moved_each_on_its_own_leave_the_map_as_aligned() -> None:
    """X's keyframes saw four other elements: two where the model says (A, C) and two moved,
    each its own way (B 25 cm south, D 40 cm east): no two of them agree on an offset of the
    map's, and a map that was off would have moved A and C too. X's 30 cm are a displacement,
    judged by A alone among the faces facing its way. If B and a second element facing its way
    agreed on one offset, that offset could be the map's, and X would get no verdict."""
    x = seen("displaced", (0, 1), [(ON, -0.30)], visits=2)
    nb = {
        "A": seen("confirmed", (0, -1), [(ON, 0.0)]),
        "B": seen("displaced", (0, 1), [(ON, -0.25)]),
        "C": seen("confirmed", (1, 0), [(ON, 0.0)]),
        "D": seen("displaced", (1, 0), [(ON, 0.40)]),
    }
    out = judged(x, nb)
    assert out.status == "displaced" and abs(out.offset + 0.30) < 0.01
    cfg = CompareConfig()
    n = np.array([[0, -1.0], [0, 1.0], [1.0, 0], [1.0, 0]])
    owner = np.array(["A", "B", "C", "D"])
    lone = np.array([0.0, -0.25, 0.0, 0.40])
    assert not cmp_mod._backed(n, lone, owner, np.abs(lone) > cfg.agree, cfg)
    shifted = np.array([0.10, -0.10, 0.0, 0.40])  # A and B: the map 10 cm south there
    assert cmp_mod._backed(n, shifted, owner, np.abs(shifted) > cfg.agree, cfg)
