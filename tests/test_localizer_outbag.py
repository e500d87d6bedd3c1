"""``--out-bag``: the run as a bag for Foxglove / rviz, read back and checked against the replay
it came from (poses, REP-105 map -> odom, markers of what was matched, the input scans)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import shapely

from bimloc.core import se2
from bimloc.core.bag import BagReplay
from bimloc.core.rosbag import Messages, typestore
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.replay import replay
from bimloc.localizer.ros.outbag import write_run_bag
from bimloc.localizer.ros.outputs import RosOutputs, covariance6
from bimloc.localizer.ros.view import read_outputs, render_bag
from bimloc.query.features import MapFeature
from bimloc.sim.bag import write_bag
from bimloc.sim.config import SimConfig, TrajectoryConfig
from bimloc.sim.scenario import simulate
from bimloc.sim.synthetic import ring_corridor


def _near(features: list[MapFeature]):
    tree = shapely.STRtree([f.geometry for f in features])
    return lambda x, y, r: [
        features[i] for i in tree.query(shapely.Point(x, y).buffer(r)) if features[i].perceivable
    ]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    d = tmp_path_factory.mktemp("outbag")
    run = simulate(
        ring_corridor(), SimConfig(trajectory=TrajectoryConfig(length=8.0, start=(15.0, 1.5))), seed=5
    )
    bag = write_bag(run, d / "in.bag", "ros1")
    kfs = []
    with BagReplay(bag) as b:
        result = replay(
            b, _near(ring_corridor()), run.scan_truth[0], 1.2, LocalizerConfig(query_radius=15.0), kfs.append
        )
    return d, b, result, kfs


@pytest.mark.parametrize("fmt", ["mcap", "ros2-sqlite3", "ros1"])
def test_out_bag_holds_the_run(replayed, fmt):
    d, replayed_bag, result, kfs = replayed
    bag = replayed_bag.path
    out = write_run_bag(
        d / ("out.bag" if fmt == "ros1" else f"out-{fmt}"), fmt, replayed_bag, result, ring_corridor(), kfs,
        covariances=result.covariances,
    )  # fmt: skip
    got = read_outputs(out)
    poses = got["pose"]
    assert len(poses) == len(result.poses)
    stamps = np.array([p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in poses])
    assert np.allclose(stamps, result.times, atol=1e-9)  # stamped with the scan's time
    xy = np.array([[p.pose.pose.position.x, p.pose.pose.position.y] for p in poses])
    assert np.allclose(xy, result.poses[:, :2], atol=1e-9)
    assert {p.header.frame_id for p in poses} == {"map"}
    # the localizer's per-pose marginal covariance, in ROS's 6x6 layout
    assert result.covariances is not None
    cov = np.array([p.pose.covariance for p in poses])
    want = np.array([covariance6(c) for c in result.covariances])
    assert np.allclose(cov, want) and np.count_nonzero(cov[:, 0]) > 0.9 * len(cov)
    # REP-105: map -> odom composed with the odometry at the scan gives the estimate
    tf = [t for m in got["tf"] for t in m.transforms if t.header.frame_id == "map"]
    assert len(tf) == len(result.poses) and {t.child_frame_id for t in tf} == {"odom"}
    with BagReplay(out) as b:
        for i in (0, len(tf) // 2, len(tf) - 1):
            tr = tf[i].transform
            mo = np.array([tr.translation.x, tr.translation.y, 2 * np.arctan2(tr.rotation.z, tr.rotation.w)])
            est = se2.compose(mo, b.odom_at(result.times[i]))
            assert np.allclose(est[:2], result.poses[i, :2], atol=1e-9)
            assert abs(se2.wrap(est[2] - result.poses[i, 2])) < 1e-9
        # the input scans are in the bag, unchanged
        assert b.count == len(result.poses)
        with BagReplay(bag) as a:
            for s_in, s_out in zip(a.scans(), b.scans(), strict=True):
                assert s_in.stamp == s_out.stamp and np.array_equal(s_in.ranges, s_out.ranges, equal_nan=True)
    # one association MarkerArray per detection; its green lines are the matched map walls
    assert len(got["associations"]) == len(result.detections)
    for arr, det in zip(got["associations"], result.detections, strict=True):
        lines = next(m for m in arr.markers if m.ns == "associations/map")
        pts = np.array([[p.x, p.y] for p in lines.points])
        want = np.concatenate([a.target for a in det.assocs if a.kind == "wall"] or [np.zeros((0, 2))])
        assert np.allclose(pts, want)
    walls = sum(1 for f in ring_corridor() if f.kind == "wall_face" and f.perceivable and not f.glass)
    grey = next(m for m in got["map"][0].markers if m.ns == "map/walls")
    assert len(grey.points) == 2 * walls  # straight faces: one segment each
    assert len(got["path"][-1].poses) == len(result.detections) + 1


def test_rendered_picture(replayed, tmp_path):
    d, bag, result, kfs = replayed
    out = write_run_bag(d / "pic-mcap", "mcap", bag, result, ring_corridor(), kfs)
    png = render_bag(out, tmp_path / "run.png")
    assert png.stat().st_size > 20_000


def test_flagged_walls_and_covariance_layout():
    feats = ring_corridor()
    wall = next(f for f in feats if f.kind == "wall_face")
    ros = RosOutputs(Messages(typestore("mcap"), False), feats)

    # what the horizon hands over: associations and their walls' estimated offsets
    ros.keyframe_done(SimpleNamespace(assocs=[SimpleNamespace(feature=wall)], offset=[0.12]))
    msgs = dict((k, m) for k, _t, m in ros.scan(1.0, np.zeros(3), None, np.zeros(3)))
    labels = [m.text for m in msgs["flagged"].markers if m.type == 9]
    assert labels == [f"{wall.global_id} +12 cm"]
    cov = np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]])
    c6 = covariance6(cov).reshape(6, 6)
    assert c6[0, 0] == 1 and c6[1, 1] == 2 and c6[5, 5] == 3 and c6[0, 5] == 0.2 and c6[5, 1] == 0.3
    assert not covariance6(np.full((3, 3), np.nan)).any()


pytest_plugins = ("hardening_util",)  # the example_run fixture: example building store + short bag


def test_cli_out_bag_on_the_example_building(example_run, tmp_path):
    import shutil

    from hardening_util import one_line_error, run

    store = tmp_path / "store"
    shutil.copytree(example_run[0], store)
    _, bag, pose = example_run
    args = ["localize", str(bag), "--store", str(store), "--storey", "Level 0", "--initial-pose", *pose]
    p = run(*args, "--out-bag", str(tmp_path / "run.mcap"), "--run-id", "outbag")
    assert p.returncode == 0, p.stderr
    got = read_outputs(tmp_path / "run.mcap")
    with BagReplay(bag) as b:
        assert len(got["pose"]) == len(got["scan"]) == b.count
    assert got["map"] and got["associations"] and got["path"]
    bad = run(*args, "--out-bag", str(tmp_path / "x"), "--format", "png", "--run-id", "bad")
    assert bad.returncode == 2 and "unknown --format 'png'" in one_line_error(bad)
