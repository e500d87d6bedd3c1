"""``bimloc compare``: SLAM map from a bag (or CARMEN log), compared with a storey of the BIM."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def load_recording(path: Path, scan_topic: str, odom_topic: str):
    from bimloc.mapping.carmen import read_carmen
    from bimloc.mapping.sources import from_bag

    name = path.name.lower()
    if name.endswith((".log", ".log.gz", ".clf", ".clf.gz")):
        return read_carmen(path)
    return from_bag(path, scan_topic=scan_topic, odom_topic=odom_topic)


def register(app: typer.Typer) -> None:
    @app.command("compare")
    def compare_cmd(
        bag: Annotated[Path, typer.Argument(help="ROS1/ROS2 bag (or a CARMEN .log/.log.gz)")],
        store: Annotated[str, typer.Option("--store", help="store directory or SPARQL endpoint URL")],
        storey: Annotated[str, typer.Option("--storey", help="storey name or IRI")],
        initial_pose: Annotated[
            tuple[float, float, float],
            typer.Option("--initial-pose", help="X Y YAW of the first scan, storey frame"),
        ],
        report_path: Annotated[Path, typer.Option("--report", help="JSON report to write")],
        plot_path: Annotated[
            Path | None, typer.Option("--plot", help="PNG overlay of BIM and SLAM map")
        ] = None,
        apply: Annotated[
            bool, typer.Option("--apply", help="switch off perceivable_by for absent elements")
        ] = False,
        comparison_id: Annotated[
            str | None, typer.Option("--id", help="comparison id (default: bag + time)")
        ] = None,
        config: Annotated[Path | None, typer.Option("--config", help="mapping TOML config")] = None,
        localized: Annotated[
            Path | None,
            typer.Option(
                "--localized", help="TUM trajectory of the same bag from bimloc localize (cross-check)"
            ),
        ] = None,
        scan_topic: Annotated[str, typer.Option("--scan-topic")] = "/scan",
        odom_topic: Annotated[str, typer.Option("--odom-topic")] = "/odom",
        agent: Annotated[str | None, typer.Option("--agent", help="who applies the switch (PROV)")] = None,
    ) -> None:
        """Map the bag by SLAM (scans + odometry only), align the map to the storey, and judge
        every wall face and column: confirmed, displaced, absent, unobserved; plus unmodelled."""
        import datetime as dt

        import numpy as np

        from bimloc.errors import BimlocError
        from bimloc.mapping import writeback as W
        from bimloc.mapping.config import MappingConfig
        from bimloc.mapping.pipeline import map_and_compare
        from bimloc.mapping.report import report
        from bimloc.ontology import comparison_graph
        from bimloc.query.map import resolve_storey, storey_features
        from bimloc.query.store import open_store

        cfg = MappingConfig.from_toml(config) if config else MappingConfig()
        loc = None
        if localized is not None:
            from bimloc.tum import read_tum

            loc = read_tum(localized)
        started = W.now()
        seq = load_recording(bag, scan_topic, odom_topic)
        gs = open_store(store)
        try:
            storey_iri = resolve_storey(gs, storey)
            feats = storey_features(gs, storey_iri)
            mc = map_and_compare(seq, feats, np.array(initial_pose, float), cfg, loc)
            if apply and mc.check.weak_alignment:
                raise BimlocError(f"--apply refused, nothing written: {mc.check.weak_alignment}", bag)
            rep = report(mc, str(bag), storey_iri)
            cid = comparison_id or f"{bag.name}-{dt.datetime.now(dt.timezone.utc).strftime('%Y%m%dT%H%M%S')}"
            rep["comparison"] = W.write_comparison(gs, mc.comparison, cid, bag, storey_iri, started)
            rep["graph"] = comparison_graph(cid)
            proposed = sorted(
                {i for e in mc.comparison.elements if e.status == "absent" for i, _ in e.features}
            )
            rep["proposed_disable"] = proposed
            if apply and proposed:
                act, done = W.apply_disable(gs, mc.comparison, agent)
                rep["applied"] = {"toggle": act, "features": list(done)}
        finally:
            gs.close()
        report_path.write_text(json.dumps(rep, indent=2))
        if plot_path:
            from bimloc.mapping.plot import plot

            plot(mc, feats, plot_path)
        c = rep["counts"]
        typer.echo(
            f"{len(rep['elements'])} elements: {c['confirmed']} confirmed, {c['displaced']} displaced, "
            f"{c['absent']} absent, {c['unobserved']} unobserved; {c['unmodelled']} unmodelled; report {report_path}"
        )
        if mc.check.weak_alignment:
            typer.echo(f"no verdicts: {mc.check.weak_alignment}")
        if mc.cross is not None:
            typer.echo(mc.cross.summary())
        if proposed and not apply:
            typer.echo(
                f"proposed: disable perceivable_by for {len(proposed)} features of absent elements (--apply)"
            )
