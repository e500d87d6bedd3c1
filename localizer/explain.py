"""``bimloc explain``: which building elements a run used, how often, and how well they fit,
and where the pose was degenerate (its covariance says nothing in view fixed it), answered by
SPARQL over the run's graph (nothing but the graph is needed)."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np
import pyoxigraph as ox

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.localizer.writeback import run_iri
from bimloc.query.store import GraphStore

_ELEMENTS = (
    ontology.sparql_prefixes()
    + """
SELECT ?g ?run ?element ?gid ?cls ?kind (COUNT(?a) AS ?n) (SUM(IF(?in, 1, 0)) AS ?inliers)
       (AVG(?res) AS ?mean_residual) (MIN(?t) AS ?first) (MAX(?t) AS ?last)
       (GROUP_CONCAT(STR(?off); separator=" ") AS ?offsets) WHERE {
  GRAPH ?g { ?a a blc:Association ; prov:wasGeneratedBy ?run ; blc:ofElement ?element ;
             blc:globalId ?gid ; blc:measurementKind ?kind ; blc:residual ?res ; blc:inlier ?in ;
             prov:atTime ?t .
             OPTIONAL { ?a blc:wallOffset ?off } }
  OPTIONAL { ?element blc:ifcClass ?cls }
  %s
} GROUP BY ?g ?run ?element ?gid ?cls ?kind ORDER BY DESC(?n) ?gid
"""
)

_POSES = (
    ontology.sparql_prefixes()
    + """
SELECT ?g ?run ?scan ?t ?x ?y ?sigma ?dir ?deg WHERE {
  GRAPH ?g { ?p a blc:PoseEstimate ; prov:wasGeneratedBy ?run ; blc:scanIndex ?scan ; prov:atTime ?t ;
             blc:poseX ?x ; blc:poseY ?y ; blc:sigmaMajor ?sigma ; blc:weakDirection ?dir ;
             blc:degenerate ?deg }
  %s
} ORDER BY ?scan
"""
)

# pyoxigraph binds only projected variables: ?g ?run are projected (and grouped) on purpose
_STATUS = (
    ontology.sparql_prefixes()
    + "SELECT * WHERE { GRAPH ?c { ?run blc:graph ?graph . OPTIONAL { ?run blc:complete ?complete } } }"
)


def explain(store: GraphStore, run_id: str, at: float | None = None, offset_flag: float = 0.05) -> dict:
    """Per element: associations, inliers, mean whitened residual, first and last time, and,
    for walls, the median estimated offset over its associations: an element whose wall stands
    more than ``offset_flag`` metres from where the model has it does not fit. Then the
    stretches of the run where the pose was degenerate (``degenerate``), and the keyframes'
    position sigmas (``uncertainty``)."""
    run = ox.NamedNode(run_iri(run_id))
    status = store.select(_STATUS, {"c": ox.NamedNode(ontology.CATALOG_GRAPH), "run": run})
    if not status:
        raise BimlocError(f"no localization run {run_id!r} in the store", store.location)
    b: dict = {"g": status[0]["graph"], "run": run}
    cutoff = ""
    if at is not None:
        # pyoxigraph's substitutions do not reach below GROUP BY; the cut-off is a float we
        # formatted ourselves and serialised by pyoxigraph, so no user text enters the query
        lit = ox.Literal(
            datetime.fromtimestamp(float(at), timezone.utc).isoformat(),
            datatype=ox.NamedNode(ontology.XSD + "dateTime"),
        )
        cutoff = f"FILTER({lit} >= ?t)"
    rows = store.select(_ELEMENTS % cutoff, b)
    elements = [
        {
            "element": r["element"].value,
            "global_id": r["gid"].value,
            "ifc_class": r["cls"].value if "cls" in r else "",
            "kind": r["kind"].value,
            "associations": int(r["n"].value),
            "inliers": int(r["inliers"].value),
            "mean_residual": float(r["mean_residual"].value),
            "first": r["first"].value,
            "last": r["last"].value,
            **_offset(r, offset_flag),
        }
        for r in rows
    ]
    complete = "complete" in status[0] and status[0]["complete"].value == "true"
    poses = store.select(_POSES % cutoff, b)
    sigmas = [float(r["sigma"].value) for r in poses]
    return {
        "run": run_id,
        "complete": complete,
        "elements": elements,
        "uncertainty": {
            "keyframes": len(sigmas),
            "sigma_median": float(np.median(sigmas)) if sigmas else None,
            "sigma_max": max(sigmas) if sigmas else None,
        },
        "degenerate": _stretches(poses),
    }


def _offset(row: dict, flag: float) -> dict:
    values = [float(v) for v in row["offsets"].value.split()] if "offsets" in row else []
    if not values:
        return {"offset": None, "fits": True}
    off = float(np.median(values))
    return {"offset": off, "fits": abs(off) <= flag}


def _stretches(rows: list) -> list[dict]:
    """Consecutive degenerate keyframes as one stretch: where, when, how uncertain, which way."""
    out: list[dict] = []
    current: list = []
    for r in [*rows, None]:
        if r is not None and r["deg"].value == "true":
            current.append(r)
            continue
        if current:
            worst = max(current, key=lambda x: float(x["sigma"].value))
            out.append(
                {
                    "first": current[0]["t"].value,
                    "last": current[-1]["t"].value,
                    "keyframes": len(current),
                    "from": [float(current[0]["x"].value), float(current[0]["y"].value)],
                    "to": [float(current[-1]["x"].value), float(current[-1]["y"].value)],
                    "sigma_max": float(worst["sigma"].value),
                    "direction": float(worst["dir"].value),
                }
            )
        current = []
    return out
