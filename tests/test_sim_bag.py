"""The bag writers: three formats that read back identically, standard md5sums / hashes, a
latched /tf_static, the TUM file and the companion JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from bimloc.core.errors import BimlocError
from bimloc.core.tum import read_tum
from bimloc.sim import SimConfig, simulate
from bimloc.sim.bag import FORMATS, write_bag
from bimloc.sim.config import Displacement, TrajectoryConfig, WorldConfig
from bimloc.sim.synthetic import ring_corridor
from bimloc.sim.truth import companion_path, write_companion, write_tum

# ROS1 md5sums of the message definitions, as rosbag/rosmsg compute them (from ROS Noetic).
ROS1_MD5 = {
    "sensor_msgs/msg/LaserScan": "90c7ef2dc6895d81024acba2ac42f369",
    "nav_msgs/msg/Odometry": "cd5e73d190d741a2f92e81eda573aca7",
    "tf2_msgs/msg/TFMessage": "94810edda583a504dfda3829e70d7eec",
}


@pytest.fixture(scope="module")
def run():
    cfg = SimConfig(
        trajectory=TrajectoryConfig(length=8.0),
        world=WorldConfig(displaced=(Displacement("I-E", 0.3),), glass_ids=("W-E",), people=1),
    )
    return simulate(ring_corridor(), cfg, seed=5)


@pytest.fixture(scope="module")
def bags(run, tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return {
        fmt: write_bag(run, root / ("run.bag" if fmt == "ros1" else f"run-{fmt}"), fmt) for fmt in FORMATS
    }


def _read(path):
    """Per topic: (timestamps, plain values of every message), format-independent."""
    out: dict[str, tuple[list[int], list]] = {}
    with AnyReader([path]) as r:
        conns = {c.topic: c for c in r.connections}
        for c, t, raw in r.messages():
            m = r.deserialize(raw, c.msgtype)
            stamp = m.header.stamp if hasattr(m, "header") else m.transforms[0].header.stamp
            if c.topic == "/scan":
                val = (
                    stamp.sec,
                    stamp.nanosec,
                    m.header.frame_id,
                    m.angle_min,
                    m.angle_increment,
                    m.ranges.copy(),
                )
            elif c.msgtype.endswith("Odometry"):
                p, q = m.pose.pose.position, m.pose.pose.orientation
                val = (stamp.sec, stamp.nanosec, m.header.frame_id, m.child_frame_id, p.x, p.y, q.z, q.w,
                       m.twist.twist.linear.x, m.twist.twist.angular.z)  # fmt: skip
            else:
                tf = m.transforms[0]
                tr, q = tf.transform.translation, tf.transform.rotation
                val = (
                    stamp.sec,
                    stamp.nanosec,
                    tf.header.frame_id,
                    tf.child_frame_id,
                    tr.x,
                    tr.y,
                    tr.z,
                    q.x,
                    q.y,
                    q.z,
                    q.w,
                )
            out.setdefault(c.topic, ([], []))
            out[c.topic][0].append(t)
            out[c.topic][1].append(val)
    return out, conns


def test_three_formats_read_back_identically(run, bags):
    ref, _ = _read(bags["ros1"])
    assert set(ref) == {"/scan", "/odom", "/tf", "/tf_static", "/ground_truth"}
    assert len(ref["/scan"][0]) == len(run.scan_times) and len(ref["/odom"][0]) == len(run.times)
    for fmt in ("ros2-sqlite3", "mcap"):
        other, _ = _read(bags[fmt])
        assert set(other) == set(ref)
        for topic, (times, vals) in ref.items():
            assert other[topic][0] == times, (fmt, topic)
            for a, b in zip(vals, other[topic][1], strict=True):
                assert len(a) == len(b)
                for x, y in zip(a, b, strict=True):
                    if isinstance(x, np.ndarray):
                        np.testing.assert_array_equal(x, y)  # NaN == NaN, inf == inf
                    else:
                        assert x == y, (fmt, topic)


def test_bag_content_matches_the_run(run, bags):
    ref, _ = _read(bags["mcap"])
    scans = ref["/scan"][1]
    np.testing.assert_array_equal(np.stack([s[5] for s in scans]), run.ranges)
    assert scans[0][2] == "laser"
    truth = np.array([v[4:6] for v in ref["/ground_truth"][1]])
    np.testing.assert_allclose(truth, run.truth[:, :2])
    odom = ref["/odom"][1]
    assert odom[0][2:4] == ("odom", "base_link")
    yaw = 2 * np.arctan2([v[6] for v in odom], [v[7] for v in odom])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - run.odom[:, 2]))), 0, atol=1e-9)
    (static,) = ref["/tf_static"][1]
    assert static[2:4] == ("base_link", "laser")
    assert static[7:11] == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-12)  # roll = pi: upside down


def test_standard_definitions_md5sums_and_latching(bags):
    _, conns = _read(bags["ros1"])
    for c in conns.values():
        assert c.digest == ROS1_MD5[c.msgtype]
        assert c.msgdef.data.strip()  # full definition text for rosbag play / rosmsg
    assert conns["/tf_static"].ext.latching == 1
    _, conns2 = _read(bags["ros2-sqlite3"])
    for c in conns2.values():
        assert c.digest.startswith("RIHS01_")
    qos = conns2["/tf_static"].ext.offered_qos_profiles
    assert qos and qos[0].durability.name == "TRANSIENT_LOCAL"


def test_existing_output_is_kept_unless_forced(run, bags):
    before = bags["ros1"].stat().st_size
    with pytest.raises(BimlocError, match="exists"):
        write_bag(run, bags["ros1"], "ros1")
    assert bags["ros1"].stat().st_size == before
    write_bag(run, bags["mcap"], "mcap", overwrite=True)
    assert len(_read(bags["mcap"])[0]["/scan"][0]) == len(run.scan_times)
    assert not [p for p in bags["ros1"].parent.iterdir() if p.name.startswith(".")]  # no leftovers
    with pytest.raises(BimlocError, match="format"):
        write_bag(run, bags["ros1"].parent / "x", "ros3")


def test_tum_and_companion(run, bags, tmp_path):
    tum = write_tum(run, tmp_path / "truth.tum")
    t, poses = read_tum(tum)
    np.testing.assert_allclose(t, run.times, atol=1e-9)
    np.testing.assert_allclose(poses[:, :2], run.truth[:, :2], atol=1e-6)
    np.testing.assert_allclose(np.angle(np.exp(1j * (poses[:, 2] - run.truth[:, 2]))), 0, atol=1e-6)
    side = companion_path(bags["ros1"])
    assert side.name == "run.bag.json"
    write_companion(run, side, storey="Level 1")
    doc = json.loads(side.read_text())
    assert doc["storey"] == "Level 1" and doc["seed"] == 5 and doc["scans"] == len(run.scan_times)
    by_kind = {(p["kind"], p.get("global_id", p.get("id"))): p for p in doc["perturbations"]}
    assert by_kind[("displaced", "I-E")]["offset"] == pytest.approx(0.3)
    assert ("glass", "W-E") in by_kind and ("person", "person:0") in by_kind
    assert doc["laser_mount"]["rpy"][0] == pytest.approx(np.pi)
    assert doc["config"]["world"]["displaced"][0]["global_id"] == "I-E"


def test_rosbags_convert_accepts_the_bags(bags, tmp_path):
    """rosbags' own converter (ROS1 <-> ROS2) reads our connection headers and definitions."""
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).with_name("rosbags-convert")
    if not exe.exists():
        pytest.skip("rosbags-convert not installed")
    for src, dst in ((bags["ros1"], tmp_path / "to-ros2"), (bags["mcap"], tmp_path / "to-ros1.bag")):
        res = subprocess.run(
            [str(exe), "--src", str(src), "--dst", str(dst)], capture_output=True, text=True, timeout=120
        )
        assert res.returncode == 0, res.stderr
        with AnyReader([dst]) as r:
            assert {c.topic: c.msgcount for c in r.connections}["/scan"] == len(_read(src)[0]["/scan"][0])
