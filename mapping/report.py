"""The comparison as a JSON-ready dict: every element with GlobalId, IFC class, status, offset,
coverage, plus what the map and the alignment were like, so a reader can judge the evidence."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from bimloc.mapping.pipeline import MapComparison


def _p95(v: np.ndarray) -> float | None:
    v = v[np.isfinite(v)]
    return round(float(np.percentile(v, 95)), 4) if len(v) else None


def report(mc: MapComparison, source: str, storey: str) -> dict[str, Any]:
    """The comparison as the JSON report ``bimloc compare`` writes: the counts per verdict, the
    SLAM map and its alignment, the self-check, and each element's verdict with its evidence."""
    c = mc.comparison
    counts = {
        s: sum(e.status == s for e in c.elements) for s in ("confirmed", "displaced", "absent", "unobserved")
    }
    counts["unmodelled"] = len(c.unmodelled)
    return {
        "source": source,
        "storey": storey,
        "slam": {
            "keyframes": len(mc.poses),
            "loop_closures": len(mc.slam.loops),
            "loops_removed_for_residual": sum(not r.accepted for r in mc.slam.loop_residuals),
            "loop_attempts": mc.slam.loop_attempts,
            "local_match_failures": mc.slam.local_failures,
            "refused_as_turned_by_the_pin": mc.slam.pin_turned,
        },
        "alignment": {
            "fitted": mc.alignment.ok,
            "transform": [round(float(v), 5) for v in mc.alignment.transform],
            "inlier_ratio": round(mc.alignment.inlier_ratio, 3),
            "rmse_m": round(float(mc.alignment.rmse), 4) if np.isfinite(mc.alignment.rmse) else None,
            # small margin: another offset >10 cm away fits almost as many elements, so offsets
            # of single walls may be the alignment's, not the wall's
            "margin": round(mc.alignment.margin, 1) if np.isfinite(mc.alignment.margin) else None,
        },
        "self_check": {
            "weak_alignment": mc.check.weak_alignment or None,
            "keyframes_checked": int(np.isfinite(mc.check.residual).sum()),
            "keyframes_distrusted": int(mc.check.distrusted.sum()),
            "residual_p95_m": _p95(mc.check.residual),
            "loop_edges": mc.check.loops,
            "distrusted_because": mc.check.reasons,
        },
        "cross_check": None
        if mc.cross is None
        else {
            "threshold_m": mc.cross.threshold,
            "keyframes_compared": mc.cross.compared,
            "keyframes_disagreeing": int(np.nansum(mc.cross.gap > mc.cross.threshold)),
            "slam_judged_wrong": int(mc.cross.slam_wrong.sum()),
            "localizer_judged_wrong": int(mc.cross.localizer_wrong.sum()),
            "ties_given_their_stretch_verdict": int(mc.cross.carried.sum()),
            "stretches": mc.cross.intervals,
            "summary": mc.cross.summary(),
        },
        "counts": counts,
        "elements": [
            {
                "global_id": e.global_id,
                "element": e.element,
                "ifc_class": e.ifc_class,
                "kind": e.kind,
                "status": e.status,
                "offset_m": round(float(np.hypot(*e.offset)), 4),
                "offset_xy_m": [round(float(v), 4) for v in e.offset],
                "angle_rad": round(float(e.angle), 4),
                "coverage": round(float(e.coverage), 3),
                "reason": e.reason or None,
                "features": [
                    {
                        "feature": iri,
                        "status": r.status,
                        "normal_offset_m": round(r.offset, 4),
                        "coverage": round(r.coverage, 3),
                        "crossed_share": round(r.crossed_share, 3),
                        "agreement": round(r.agreement, 3),
                        "crossings": r.crossings,
                        "viewpoint_spread_m": round(r.viewpoints, 2),
                        "distrust": round(r.distrust, 3),
                        "reason": r.reason or None,
                    }
                    for iri, r in e.features
                ],
            }
            for e in c.elements
        ],
        "line_map_wkt": shapely.multilinestrings(mc.lines.reshape(-1, 2, 2)).wkt if len(mc.lines) else None,
        "unmodelled": [{"wkt": g.wkt, "area_m2": round(g.area, 3)} for g in c.unmodelled],
    }
