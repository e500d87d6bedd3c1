"""Associations back into the graph, one named graph per run, with PROV-O.

Written in batches as keyframes leave the horizon, so a long replay never holds them all. Each
batch is one ``add_quads`` transaction with an id of its own (``<run>.<writer>.<n>``): through an
endpoint it is one atomic request, and a retry after a timeout cannot store it twice. Crash-safe by the catalog marker: ``blc:complete true`` is
written last; a run without it is incomplete (``bimloc explain`` says so).
"""

from __future__ import annotations

import json
import uuid
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pyoxigraph as ox

from bimloc import ontology
from bimloc.core.errors import BimlocError
from bimloc.localizer.covariance import principal
from bimloc.localizer.horizon import Keyframe
from bimloc.query.store import GraphStore

XSD_DOUBLE = ox.NamedNode(ontology.XSD + "double")
XSD_INT = ox.NamedNode(ontology.XSD + "integer")
XSD_BOOL = ox.NamedNode(ontology.XSD + "boolean")
XSD_DT = ox.NamedNode(ontology.XSD + "dateTime")
A = ox.NamedNode(ontology.RDF + "type")


def run_iri(run_id: str) -> str:
    return f"{ontology.BASE}run/{ontology.slug(run_id)}"


def _n(x: float) -> ox.Literal:
    return ox.Literal(repr(float(x)), datatype=XSD_DOUBLE)


def _dt(stamp: float) -> ox.Literal:
    return ox.Literal(datetime.fromtimestamp(stamp, timezone.utc).isoformat(), datatype=XSD_DT)


def run_exists(store: GraphStore, run_id: str) -> bool:
    q = "ASK { GRAPH ?c { ?run ?p ?o } }"
    return store.ask(q, {"c": ox.NamedNode(ontology.CATALOG_GRAPH), "run": ox.NamedNode(run_iri(run_id))})


class RunWriter:
    """Writes one run's keyframe poses and associations into its run graph as the keyframes leave
    the horizon (batched, each batch idempotent), and its catalog entry last, at :meth:`finish`."""

    def __init__(
        self,
        store: GraphStore,
        run_id: str,
        bag: Path | str,
        storey: str,
        config: dict,
        batch: int = 5000,
        degenerate_sigma: float = 0.05,
    ) -> None:
        """``bag``: the replayed bag, or (a ``str``) the IRI of what the run read instead (the live
        node's topics)."""
        if run_exists(store, run_id):
            raise BimlocError(f"run {run_id!r} already exists; pass another --run-id", store.location)
        self.store, self.batch, self.degenerate_sigma = store, batch, degenerate_sigma
        self.run = ox.NamedNode(run_iri(run_id))
        self.graph = ox.NamedNode(ontology.run_graph(run_id))
        self.count = 0
        self._buf: list[ox.Quad] = []
        # unique per writer: a run deleted and made again under its id must not be skipped
        self._batch_prefix = f"{ontology.slug(run_id)[:90]}.{uuid.uuid4().hex[:12]}"
        self.batches = 0  # batches written (the next one's number)
        g, r = self.graph, self.run
        bag_node = ox.NamedNode(bag if isinstance(bag, str) else Path(bag).resolve().as_uri())
        now = ox.Literal(datetime.now(timezone.utc).isoformat(), datatype=XSD_DT)
        cat = ox.NamedNode(ontology.CATALOG_GRAPH)
        self._write(
            [
                ox.Quad(r, A, ox.NamedNode(ontology.LOCALIZATION_RUN), g),
                ox.Quad(r, A, ox.NamedNode(ontology.PROV + "Activity"), g),
                ox.Quad(r, ox.NamedNode(ontology.PROV + "startedAtTime"), now, g),
                ox.Quad(r, ox.NamedNode(ontology.PROV + "used"), bag_node, g),
                ox.Quad(bag_node, A, ox.NamedNode(ontology.PROV + "Entity"), g),
                ox.Quad(r, ox.NamedNode(ontology.PROV + "used"), ox.NamedNode(storey), g),
                ox.Quad(r, ox.NamedNode(ontology.IN_STOREY), ox.NamedNode(storey), g),
                ox.Quad(
                    r,
                    ox.NamedNode(ontology.RDFS + "comment"),
                    ox.Literal(json.dumps(config, sort_keys=True)),
                    g,
                ),
                ox.Quad(r, A, ox.NamedNode(ontology.LOCALIZATION_RUN), cat),
                ox.Quad(r, ox.NamedNode(ontology.GRAPH), g, cat),
            ]
        )

    def keyframe(self, kf: Keyframe) -> None:
        """Every association of a keyframe that has left the horizon (final estimate), and the
        keyframe's online pose with its marginal covariance."""
        g, prov = self.graph, ontology.PROV
        self._pose(kf)
        for i, a in enumerate(kf.assocs):
            node = ox.NamedNode(f"{self.run.value}/assoc/{kf.scan}-{i}")
            q = [
                (A, ox.NamedNode(ontology.ASSOCIATION)),
                (A, ox.NamedNode(prov + "Entity")),
                (ox.NamedNode(prov + "wasGeneratedBy"), self.run),
                (ox.NamedNode(prov + "atTime"), _dt(kf.stamp)),
                (ox.NamedNode(ontology.SCAN_INDEX), ox.Literal(str(kf.scan), datatype=XSD_INT)),
                (ox.NamedNode(ontology.POSE_X), _n(kf.estimate[0])),
                (ox.NamedNode(ontology.POSE_Y), _n(kf.estimate[1])),
                (ox.NamedNode(ontology.POSE_YAW), _n(kf.estimate[2])),
                (ox.NamedNode(ontology.OF_FEATURE), ox.NamedNode(a.feature.iri)),
                (ox.NamedNode(prov + "wasDerivedFrom"), ox.NamedNode(a.feature.iri)),
                (ox.NamedNode(ontology.OF_ELEMENT), ox.NamedNode(a.feature.element)),
                (ox.NamedNode(ontology.GLOBAL_ID), ox.Literal(a.feature.global_id)),
                (ox.NamedNode(ontology.MEASUREMENT_KIND), ox.Literal(a.kind)),
                (ox.NamedNode(ontology.RESIDUAL), _n(kf.residual[i] if kf.residual else float("nan"))),
                (
                    ox.NamedNode(ontology.INLIER),
                    ox.Literal("true" if kf.inlier and kf.inlier[i] else "false", datatype=XSD_BOOL),
                ),
            ]
            if a.kind == "wall":
                q += [
                    (ox.NamedNode(ontology.MEASURED_DISTANCE), _n(a.z[0])),
                    (ox.NamedNode(ontology.MEASURED_ANGLE), _n(a.z[1])),
                ]
                off = kf.offset[i] if kf.offset else None
                if off is not None:
                    q.append((ox.NamedNode(ontology.WALL_OFFSET), _n(off)))
            else:
                q += [
                    (ox.NamedNode(ontology.MEASURED_RANGE), _n(a.z[0])),
                    (ox.NamedNode(ontology.MEASURED_BEARING), _n(a.z[1])),
                ]
            self._buf.extend(ox.Quad(node, p, o, g) for p, o in q)
            self._buf.append(ox.Quad(self.run, ox.NamedNode(prov + "used"), ox.NamedNode(a.feature.iri), g))
            self.count += 1
        if len(self._buf) >= self.batch:
            self.flush()

    def _pose(self, kf: Keyframe) -> None:
        """A blc:PoseEstimate: the pose as reported online, its covariance, whether degenerate."""
        if kf.online is None or kf.cov is None or not np.all(np.isfinite(kf.cov)):
            return
        node = ox.NamedNode(f"{self.run.value}/pose/{kf.scan}")
        sigma, direction, _ = principal(kf.cov)
        c = kf.cov
        q = [
            (A, ox.NamedNode(ontology.POSE_ESTIMATE)),
            (A, ox.NamedNode(ontology.PROV + "Entity")),
            (ox.NamedNode(ontology.PROV + "wasGeneratedBy"), self.run),
            (ox.NamedNode(ontology.PROV + "atTime"), _dt(kf.stamp)),
            (ox.NamedNode(ontology.SCAN_INDEX), ox.Literal(str(kf.scan), datatype=XSD_INT)),
            (ox.NamedNode(ontology.POSE_X), _n(kf.online[0])),
            (ox.NamedNode(ontology.POSE_Y), _n(kf.online[1])),
            (ox.NamedNode(ontology.POSE_YAW), _n(kf.online[2])),
            (ox.NamedNode(ontology.COV_XX), _n(c[0, 0])),
            (ox.NamedNode(ontology.COV_XY), _n(c[0, 1])),
            (ox.NamedNode(ontology.COV_XYAW), _n(c[0, 2])),
            (ox.NamedNode(ontology.COV_YY), _n(c[1, 1])),
            (ox.NamedNode(ontology.COV_YYAW), _n(c[1, 2])),
            (ox.NamedNode(ontology.COV_YAWYAW), _n(c[2, 2])),
            (ox.NamedNode(ontology.SIGMA_MAJOR), _n(sigma)),
            (ox.NamedNode(ontology.WEAK_DIRECTION), _n(direction)),
            (
                ox.NamedNode(ontology.DEGENERATE),
                ox.Literal("true" if sigma > self.degenerate_sigma else "false", datatype=XSD_BOOL),
            ),
        ]
        self._buf.extend(ox.Quad(node, p, o, self.graph) for p, o in q)

    def _write(self, quads: list[ox.Quad]) -> None:
        self.store.add_quads(quads, f"{self._batch_prefix}.{self.batches}")
        self.batches += 1

    def flush(self) -> None:
        if self._buf:
            self._write(self._buf)
            self._buf = []

    def finish(self, summary: dict) -> None:
        """Flush, then mark the run complete: the marker goes in its own, last transaction."""
        self.flush()
        g = self.graph
        end = ox.Literal(datetime.now(timezone.utc).isoformat(), datatype=XSD_DT)
        self._write(
            [
                ox.Quad(self.run, ox.NamedNode(ontology.PROV + "endedAtTime"), end, g),
                ox.Quad(
                    self.run,
                    ox.NamedNode(ontology.RDFS + "label"),
                    ox.Literal(json.dumps(summary, sort_keys=True)),
                    g,
                ),
            ]
        )
        self._write(
            [
                ox.Quad(
                    self.run,
                    ox.NamedNode(ontology.COMPLETE),
                    ox.Literal("true", datatype=XSD_BOOL),
                    ox.NamedNode(ontology.CATALOG_GRAPH),
                )
            ]
        )
