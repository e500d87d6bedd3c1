"""``bimloc compare``: SLAM map from a bag (or CARMEN log), compared with a storey of the BIM."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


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
        bcf: Annotated[
            Path | None,
            typer.Option("--bcf", help="BCF file of the findings (updated in place if it exists)"),
        ] = None,
        bcf_version: Annotated[str, typer.Option("--bcf-version", help="3.0 | 2.1")] = "3.0",
    ) -> None:
        """Map the bag by SLAM (scans + odometry only), align the map to the storey, and judge
        every wall face and column: confirmed, displaced, absent, unobserved; plus unmodelled."""
        from bimloc.mapping.config import load_config
        from bimloc.mapping.run import compare_recording

        if bcf is not None:
            from bimloc.mapping.bcf import check_file

            check_file(bcf, bcf_version)  # before the comparison, which takes a while
        from bimloc.core.progress import bars

        cfg = load_config(config)
        with bars() as progress:
            run = compare_recording(
                bag, store, storey, initial_pose, report_path, cfg,
                plot_path=plot_path, apply=apply, comparison_id=comparison_id, localized=localized,
                scan_topic=scan_topic, odom_topic=odom_topic, agent=agent, progress=progress,
            )  # fmt: skip
            if bcf is not None:
                from bimloc.mapping.bcf import export_bcf

                progress("writing the BCF topics")
                bcf_summary = export_bcf(run, store, bcf, bcf_version, agent)
        rep, mc = run.report, run.result
        proposed = rep["proposed_disable"]
        c = rep["counts"]
        typer.echo(
            f"{len(rep['elements'])} elements: {c['confirmed']} confirmed, {c['displaced']} displaced, "
            f"{c['absent']} absent, {c['unobserved']} unobserved; {c['unmodelled']} unmodelled; report {report_path}"
        )
        if mc.check.weak_alignment:
            typer.echo(f"no verdicts: {mc.check.weak_alignment}")
        if mc.cross is not None:
            typer.echo(mc.cross.summary())
        if bcf is not None:
            typer.echo(bcf_summary.line())
        if proposed and not apply:
            typer.echo(
                f"proposed: disable perceivable_by for {len(proposed)} features of absent elements (--apply)"
            )
