"""Real scans, once (issue 12, item 6): bimloc and AMCL on a real CARMEN log against an IFC
modelled from that log's corrected map.

1. ``benchmarks/carmen_ifc.py`` traces the building's walls from the log's corrected poses and
   scans and writes them as ``IfcWall``s; ``bimloc ingest`` ingests that IFC as a user would.
2. The *raw* log (wheel odometry + scans; the corrected poses left out) becomes a ROS 1 bag
   (``/scan``, ``/odom``, ``/tf_static`` with the laser at the base origin, as the log's
   ``robot_frontlaser_offset 0.0`` says), the input ``bimloc localize`` takes.
3. bimloc (its defaults, a pose per scan) and AMCL (``benchmarks/localize.py``'s baseline, on
   the grid rasterised from the same map) replay that bag from the first corrected pose.
4. Both are scored against the corrected poses, beside the raw odometry alone (started at the
   first corrected pose). Those are another SLAM result (a
   Rao-Blackwellised particle filter's, by the log's NEFF lines), and the model was traced from
   them, so the figure is **agreement** with that SLAM, not accuracy: a localizer can agree to
   within the noise of the tracing and still both be wrong.

Skips, saying why, where ``../shared/data/slam-benchmark`` is absent. Usage::

    .venv/bin/python benchmarks/real_log.py [--no-amcl] [--log LOG ...] [--keep DIR]

(default: fr079, which traces cleanly, and Intel, whose odometry is raw; see the README).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import carmen_ifc
from _ingest import ingest
from localize import _line, replay_both

from bimloc.core import se2
from bimloc.core.rosbag import Messages, typestore, write_bag, yaw_quat
from bimloc.core.rosbag import ns as to_ns
from bimloc.localizer.evaluate import accuracy
from bimloc.mapping.scans import ScanSequence

INTEL_LOG = carmen_ifc.DEFAULT_LOG.with_name("intel-corrected.log.gz")
TOPICS = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
}


def log_bag(seq: ScanSequence, path: Path) -> Path:
    """The raw log as a ROS 1 bag: each scan, and the wheel odometry the log had before it
    (stamped with the scan), ``odom -> base_link``; the laser (frame ``laser``) at ``seq.laser``."""
    ts = typestore("ros1")
    m = Messages(ts, ros1=True)
    inc = float(seq.angles[1] - seq.angles[0])
    t0 = to_ns(seq.stamps[0])
    lx, ly, lyaw = (float(v) for v in seq.laser)

    def items():
        yield "tf_static", t0, m.tf([m.transform(t0, "base_link", "laser", (lx, ly, 0.0), yaw_quat(lyaw))])
        for t, odo, r in zip(seq.stamps, seq.odom, seq.ranges, strict=True):
            k = to_ns(t)
            yield (
                "odom",
                k,
                m.make(
                    "nav_msgs/msg/Odometry",
                    header=m.header(k, "odom", "odom"),
                    child_frame_id="base_link",
                    pose=m.make("geometry_msgs/msg/PoseWithCovariance", pose=m.pose2d(odo)),
                ),
            )
            yield (
                "scan",
                k,
                m.make(
                    "sensor_msgs/msg/LaserScan",
                    header=m.header(k, "laser", "scan"),
                    angle_min=float(seq.angles[0]),
                    angle_max=float(seq.angles[-1]),
                    angle_increment=inc,
                    range_min=0.05,
                    range_max=float(seq.max_range),
                    ranges=r.astype(np.float32),
                ),
            )

    return write_bag(path, "ros1", ts, TOPICS, items(), latched=("tf_static",), callerid="/carmen")


def storey_map(store: Path) -> tuple[list, float]:
    """The one storey's map features and minimum face length from an ingested store."""
    from bimloc.query import map as qmap
    from bimloc.query.open import opened

    with opened(store) as gs:
        storey = qmap.resolve_storey(gs, "Ground floor")
        return qmap.storey_features(gs, storey), qmap.min_face_length(gs, storey)


def one_log(log: Path, work: Path, with_amcl: bool) -> None:
    """Trace, ingest, convert and localize one log in ``work``; print its agreement lines."""
    ifc = work / f"{log.name.split('.')[0]}.ifc"
    seq, faces, walls = carmen_ifc.build(log, ifc)
    print(f"{ifc.name}: {len(walls)} IfcWall traced from {len(faces)} faces of the corrected map")
    store = work / "store"
    err = ingest(ifc, store)
    if err:
        print(f"{log.name}: ingest of the traced IFC failed: {err}")
        return
    feats, min_face = storey_map(store)
    bag = log_bag(seq, work / "raw.bag")
    span = float(seq.stamps[-1] - seq.stamps[0])
    metres = float(np.sum(np.hypot(*np.diff(seq.reference[:, :2], axis=0).T)))
    print(
        f"{log.name}: {len(seq.stamps)} scans over {span:.0f} s, {metres:.0f} m by the corrected poses; "
        f"{sum(f.kind == 'wall_face' for f in feats)} wall faces in the map"
    )
    r = replay_both(bag, feats, seq.reference[0], min_face, (seq.stamps, seq.reference), with_amcl)
    print("  agreement with the log's corrected poses (another SLAM result, NOT ground truth):")
    print(_line("bimloc", *r["bimloc"]))
    odo = se2.compose(seq.reference[0], se2.between(seq.odom[0], seq.odom))
    print(_line("odom", accuracy(seq.stamps, seq.reference, seq.stamps, odo), np.inf, len(odo), np.inf))
    if "amcl" in r:
        print(_line("AMCL", *r["amcl"]))
    if r["events"]:
        print(f"  events: {', '.join(r['events'])}")
    print(f"  walls bimloc found not to fit: {len(r['misfits'])}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, nargs="+", default=[carmen_ifc.DEFAULT_LOG, INTEL_LOG])
    ap.add_argument("--no-amcl", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="keep the IFCs, stores and bags in this folder")
    args = ap.parse_args(argv)
    for log in args.log:
        if not log.exists():
            print(
                f"{log.name}: skipped, {log} is absent (the CARMEN logs live in ../shared/data/slam-benchmark)"
            )
            continue
        with tempfile.TemporaryDirectory() as tmp:
            work = (args.keep / log.name.split(".")[0]) if args.keep else Path(tmp)
            work.mkdir(parents=True, exist_ok=True)
            one_log(log, work, not args.no_amcl)


if __name__ == "__main__":
    main()
