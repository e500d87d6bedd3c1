"""Comparing a recording with the BIM: the library entry point behind ``bimloc compare``.

It maps the recording by SLAM, aligns and judges it against the storey
(:func:`bimloc.mapping.pipeline.map_and_compare`), writes the comparison graph, optionally
applies the proposed switches, and writes the JSON report and plot. It never prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bimloc.core.files import check_writable, write_atomic
from bimloc.core.progress import Progress
from bimloc.mapping.config import MappingConfig
from bimloc.mapping.pipeline import MapComparison


@dataclass(frozen=True)
class CompareRun:
    """One ``bimloc compare``: the report as written, and the map and comparison it came from."""

    report: dict  # as written to the report file
    result: MapComparison  # the map, its self-check, the comparison


def load_recording(path: Path, scan_topic: str = "/scan", odom_topic: str = "/odom"):
    """A bag (ROS1/ROS2) or a CARMEN log (``.log``/``.clf``, optionally gzipped) as scans."""
    from bimloc.mapping.carmen import read_carmen
    from bimloc.mapping.sources import from_bag

    name = path.name.lower()
    if name.endswith((".log", ".log.gz", ".clf", ".clf.gz")):
        return read_carmen(path)
    return from_bag(path, scan_topic=scan_topic, odom_topic=odom_topic)


def compare_recording(
    recording: Path,
    store: str,
    storey: str,
    initial_pose: tuple[float, float, float],
    report_path: Path,
    cfg: MappingConfig,
    *,
    plot_path: Path | None = None,
    apply: bool = False,
    comparison_id: str | None = None,
    localized: Path | None = None,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    agent: str | None = None,
    progress: Progress | None = None,
) -> CompareRun:
    """Compare ``recording``, started at ``initial_pose`` (x, y in m, yaw in rad, storey frame),
    with the storey in ``store``; the report is also written to ``report_path`` and the settings
    used beside it (``<stem>.config.toml``). ``localized``
    (a TUM trajectory of the same recording from ``bimloc localize``) cross-checks the SLAM.
    ``apply`` switches off the features of absent elements, and is refused (nothing written)
    when the alignment is too weak to judge. ``progress(stage)`` hears when each stage begins."""
    import datetime as dt

    from bimloc.core.config import used_path, write_used
    from bimloc.core.errors import BimlocError
    from bimloc.mapping import writeback
    from bimloc.mapping.pipeline import map_and_compare
    from bimloc.mapping.report import report
    from bimloc.ontology import comparison_graph
    from bimloc.query.map import resolve_storey, storey_features
    from bimloc.query.open import opened

    check_writable(report_path, plot_path)  # before the comparison is done and stored for nothing
    loc = None
    if localized is not None:
        from bimloc.core.tum import read_tum

        loc = read_tum(localized)
    note = progress or (lambda *_: None)
    started = writeback.now()
    note("reading the recording")
    seq = load_recording(recording, scan_topic, odom_topic)
    with opened(store) as gs:
        storey_iri = resolve_storey(gs, storey)
        feats = storey_features(gs, storey_iri)
        note(f"SLAM and comparison ({len(seq)} scans)")
        mc = map_and_compare(seq, feats, np.array(initial_pose, float), cfg, loc)
        note("writing the comparison graph")
        if apply and mc.check.weak_alignment:
            raise BimlocError(f"--apply refused, nothing written: {mc.check.weak_alignment}", recording)
        rep = report(mc, str(recording), storey_iri)
        cid = (
            comparison_id or f"{recording.name}-{dt.datetime.now(dt.timezone.utc).strftime('%Y%m%dT%H%M%S')}"
        )
        rep["comparison"] = writeback.write_comparison(gs, mc.comparison, cid, recording, storey_iri, started)
        rep["graph"] = comparison_graph(cid)
        proposed = sorted({i for e in mc.comparison.elements if e.status == "absent" for i, _ in e.features})
        rep["proposed_disable"] = proposed
        if apply and proposed:
            act, done = writeback.apply_disable(gs, mc.comparison, agent)
            rep["applied"] = {"toggle": act, "features": list(done)}
    write_atomic(report_path, json.dumps(rep, indent=2))
    write_used(cfg, used_path(report_path))
    if plot_path:
        from bimloc.mapping.plot import plot

        note("plotting")
        plot(mc, feats, plot_path)
    return CompareRun(rep, mc)
