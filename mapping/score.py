"""Scoring a comparison against a simulated run's known perturbations: per element, the status
the as-built world implies; precision and recall of the deviations and of unmodelled objects."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from bimloc.core.raycast import first_hits, geometry_segments
from bimloc.mapping.compare import Comparison
from bimloc.mapping.config import CompareConfig
from bimloc.mapping.crossing import spread
from bimloc.query.features import MapFeature

TRUTH_STATUS = {"glass": "absent", "missing": "absent", "displaced": "displaced"}


@dataclass
class Score:
    correct: list[str] = field(default_factory=list)  # perturbed elements with the right verdict
    wrong: list[tuple[str, str, str]] = field(default_factory=list)  # (gid, expected, got)
    false_alarms: list[tuple[str, str]] = field(default_factory=list)  # unperturbed, reported off
    offset_errors: dict[str, float] = field(default_factory=dict)  # displaced: |est - truth| (m)
    unmodelled_found: int = 0
    unmodelled_objects: int = 0
    unmodelled_spurious: int = 0

    @property
    def precision(self) -> float:
        return len(self.correct) / self.reported if self.reported else 1.0

    @property
    def reported(self) -> int:
        """Deviations reported: right ones, false alarms, and perturbed elements given a wrong
        deviation (a displaced wall called absent, or displaced by the wrong offset)."""
        wrong = sum(g in ("displaced", "absent") for _, _, g in self.wrong)
        return len(self.correct) + len(self.false_alarms) + wrong

    @property
    def recall(self) -> float:
        n = len(self.correct) + len(self.wrong)
        return len(self.correct) / n if n else 1.0

    def summary(self) -> dict[str, Any]:
        return {
            "precision": round(self.precision, 3),
            "recall": round(self.recall, 3),
            "correct": sorted(self.correct),
            "wrong": self.wrong,
            "false_alarms": self.false_alarms,
            "offset_error_max_m": round(max(self.offset_errors.values(), default=0.0), 4),
            "unmodelled_found": f"{self.unmodelled_found}/{self.unmodelled_objects}",
            "unmodelled_spurious": self.unmodelled_spurious,
        }


def score(cmp: Comparison, run, offset_tolerance: float = 0.03, object_distance: float = 0.3) -> Score:
    """``run`` is a :class:`bimloc.sim.scenario.SimRun`."""
    truth = {p["global_id"]: p for p in run.world.perturbations if "global_id" in p}
    s = Score()
    for e in cmp.elements:
        p = truth.get(e.global_id)
        if p is None:
            if e.status in ("displaced", "absent"):
                s.false_alarms.append((e.global_id, e.status))
            continue
        want = TRUTH_STATUS[p["kind"]]
        ok = e.status == want
        if want == "displaced" and e.status == "displaced":
            err = float(np.hypot(e.offset[0] - p["dx"], e.offset[1] - p["dy"]))
            s.offset_errors[e.global_id] = err
            ok = err <= offset_tolerance
        if ok:
            s.correct.append(e.global_id)
        else:
            s.wrong.append((e.global_id, want, e.status))
    w = run.world
    objects = []
    for k, label in enumerate(w.labels):
        if label.startswith(("clutter:", "partition:")):
            segs = w.segments[w.owner == k]
            objects.append(shapely.multilinestrings(np.stack([segs[:, :2], segs[:, 2:]], 1)))
    s.unmodelled_objects = len(objects)
    s.unmodelled_found = sum(any(o.distance(u) <= object_distance for u in cmp.unmodelled) for o in objects)
    s.unmodelled_spurious = sum(all(o.distance(u) > object_distance for o in objects) for u in cmp.unmodelled)
    return s


@dataclass
class StatusScore:
    """Per status, precision and recall of the deviations a comparison reports, against a list
    of the as-built errors (any source: a simulated run, a validation drive's truth.json)."""

    precision: dict[str, float]
    recall: dict[str, float]
    offset_errors: dict[str, float]  # displaced and found displaced: |estimate - truth| (m)
    unchanged_flagged: list[tuple[str, str]]  # (GlobalId, status) of unchanged elements called off
    missed: list[tuple[str, str, str]]  # (GlobalId, expected, got)
    # as-built errors no LiDAR on the drive's path could see (:func:`unobservable`), with the
    # status given them: counted apart, not in the recall
    unobservable: dict[str, str] = field(default_factory=dict)


def expected_from_run(run) -> dict[str, tuple[str, np.ndarray | None]]:
    """GlobalId -> (status the as-built world implies, offset) from a simulated run."""
    out = {}
    for p in run.world.perturbations:
        if "global_id" in p:
            st = TRUTH_STATUS[p["kind"]]
            out[p["global_id"]] = (st, np.array([p["dx"], p["dy"]]) if st == "displaced" else None)
    return out


def expected_from_truth(
    truth: dict[str, Any],
) -> tuple[dict[str, tuple[str, np.ndarray | None]], set[str]]:
    """The same from a drive's ``truth.json`` (the validation drives' schema, which bimloc's
    seeded drives share): glass and missing walls absent, displaced walls and columns displaced;
    and the walls the model already calls glass, which are neither an error nor unchanged."""
    absent = [*truth.get("glass_walls", []), *truth.get("missing_walls", [])]
    out: dict[str, tuple[str, np.ndarray | None]] = {g: ("absent", None) for g in absent}
    for key in ("displaced_walls", "displaced_columns"):
        for g, v in truth.get(key, {}).items():
            out[g] = ("displaced", np.asarray(v, float))
    return out, set(truth.get("modelled_glass_walls", []))


def viewpoints(poses: np.ndarray, step: float = 0.5, turn: float = 0.5) -> np.ndarray:
    """Indices of ``poses`` (``(N, 3)`` x, y, yaw) at least ``step`` m or ``turn`` rad from the
    last kept one: the places a drive looked from, without its thousands of near repeats."""
    keep, last = [], None
    for i, p in enumerate(poses):
        if not np.isfinite(p).all():
            continue
        if (
            last is None
            or np.hypot(*(p[:2] - last[:2])) >= step
            or abs(np.angle(np.exp(1j * (p[2] - last[2])))) >= turn
        ):
            keep.append(i)
            last = p
    return np.asarray(keep, int)


def unobservable(
    features: list[MapFeature],
    expected: dict[str, tuple[str, np.ndarray | None]],
    poses: np.ndarray,
    max_range: float,
    cfg: CompareConfig | None = None,
    angles: np.ndarray | None = None,
    outlines: dict[str, np.ndarray] | None = None,
) -> set[str]:
    """Of the as-built errors ``expected`` (:func:`expected_from_truth`), those no 2D LiDAR on
    the drive's true path could see, from the model, the errors and the path alone (no SLAM, no
    comparison). The building as built is the model with displaced elements moved and absent
    ones (glass, removed) gone; rays are cast from ``poses`` (storey frame) at ``angles`` (rad
    from the heading: the scanner's beams; default the full circle at 0.5 deg), to
    ``max_range`` (m, the scanner's), and count within
    ``cfg.max_incidence`` of the surface's normal, from viewpoints at least ``cfg.min_baseline``
    apart, meeting ``cfg.min_displaced_seen`` of it (in ``cfg.step`` cells): the evidence a
    verdict needs, if the map were perfect.

    - ``absent``: a ray shows an element absent only if it crosses its place and returns from
      something at least ``cfg.band`` behind it; dropouts say nothing
      (:mod:`bimloc.mapping.crossing`). Glass on the building's outline with nothing behind it
      in range is unobservable by design, by any 2D LiDAR inside, whatever the comparison does.
    - ``displaced``: rays must reach its faces where it stands as built (not hidden behind
      other surfaces): a moved wall never in view is no miss of the comparison's.

    ``outlines``: per GlobalId the element's surfaces as ``(n, 4)`` segments (m), closed at the
    wall ends as built (a model's wall has only its long faces, and rays slip between them at a
    wall's end); default: the features' lines alone, which lets more rays through, so more is
    called observable. Furniture and people are not in the model: they hide more than this
    counts, so an element called observable here may still have been hidden, never the other
    way."""
    cfg = cfg or CompareConfig()
    physical = [f for f in features if f.kind in ("wall_face", "column") and not f.geometry.is_empty]
    if outlines is None:
        outlines = {}
        for f in physical:
            outlines[f.global_id] = np.vstack(
                [outlines.get(f.global_id, np.zeros((0, 4))), geometry_segments(f.geometry)]
            )
    glass = {f.global_id for f in physical if f.glass}

    def as_built(g: str) -> np.ndarray:
        st, off = expected.get(g, ("", None))
        if st == "absent" or g in glass:
            return np.zeros((0, 4))
        return outlines[g] + np.tile(off, 2) if st == "displaced" and off is not None else outlines[g]

    built = {g: as_built(g) for g in outlines}
    ang = np.linspace(-np.pi, np.pi, 720, endpoint=False) if angles is None else np.asarray(angles, float)
    out = set()
    for g, (st, _) in sorted(expected.items()):
        if st not in ("absent", "displaced") or g not in outlines:
            continue
        mine = outlines[g] if st == "absent" else built[g]
        rest = np.vstack([np.zeros((0, 4)), *(b for h, b in built.items() if h != g)])
        if not len(mine):
            continue
        e = mine[:, 2:] - mine[:, :2]
        e /= np.maximum(np.hypot(*e.T), 1e-12)[:, None]
        origins, spots = [], [np.zeros((0, 2))]
        for p in poses:
            d = np.stack([np.cos(p[2] + ang), np.sin(p[2] + ang)], 1)
            dg, k, _ = first_hits(p[:2], d, mine[:, :2], mine[:, 2:], max_range)
            ok = np.isfinite(dg)
            if not ok.any():
                continue
            r = first_hits(p[:2], d[ok], rest[:, :2], rest[:, 2:], max_range)[0]
            cos = np.abs(d[ok, 0] * e[k[ok], 1] - d[ok, 1] * e[k[ok], 0])
            if st == "absent":
                seen = (r > dg[ok]) & np.isfinite(r) & ((r - dg[ok]) * cos >= cfg.band)
            else:
                seen = r > dg[ok]
            seen &= cos >= np.cos(cfg.max_incidence)
            if seen.any():
                origins.append(p[:2])
                spots.append(p[:2] + d[ok][seen] * dg[ok][seen, None])
        # where on it the rays met it: a verdict needs some length of it, not a ray or two
        cells = len(np.unique(np.floor(np.vstack(spots) / cfg.step), axis=0))
        if (
            spread(np.asarray(origins).reshape(-1, 2)) < cfg.min_baseline
            or cells * cfg.step < cfg.min_displaced_seen
        ):
            out.add(g)
    return out


def status_score(
    cmp: Comparison,
    expected: dict[str, tuple[str, np.ndarray | None]],
    statuses=("displaced", "absent"),
    ignore: set[str] | frozenset[str] = frozenset(),
    unseeable: set[str] | frozenset[str] = frozenset(),
) -> StatusScore:
    """Elements not in ``expected`` (nor in ``ignore``) are unchanged. A displaced element counts
    as right with its status; its offset error is reported beside (the 3 cm target). Expected
    errors in ``unseeable`` (:func:`unobservable`) are counted apart: the recall is over the
    ones a LiDAR on the path could see, and each unseeable one is listed with its status."""
    got = {e.global_id: e for e in cmp.elements if e.global_id not in ignore}
    prec, rec, errs, flagged, missed = {}, {}, {}, [], []
    for st in statuses:
        want = {g for g, (s, _) in expected.items() if s == st}
        said = {g for g, e in got.items() if e.status == st}
        tp = len(want & said)
        prec[st] = tp / len(said) if said else 1.0
        seeable = want - set(unseeable)
        rec[st] = len(seeable & said) / len(seeable) if seeable else 1.0
    for g, (st, off) in expected.items():
        e = got.get(g)
        if e is None or e.status != st:
            missed.append((g, st, e.status if e else "not in the model"))
        elif st == "displaced" and off is not None:
            errs[g] = float(np.hypot(*(e.offset - off)))
    for g, e in got.items():
        if g not in expected and e.status in ("displaced", "absent"):
            flagged.append((g, e.status))
    apart = {
        g: got[g].status if g in got else "not in the model" for g in sorted(set(unseeable) & set(expected))
    }
    return StatusScore(prec, rec, errs, flagged, missed, apart)
