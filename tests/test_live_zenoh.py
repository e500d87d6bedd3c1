"""``bimloc live`` against a ROS 2 client bimloc did not write: zenoh-ros2-sdk (its own key
expressions, RIHS01 hashes from the .msg files in ``tests/ros2_msgs``, attachments, liveliness)
plays a bag of the example building in real time and decodes ``/bimloc/pose`` and ``/tf``.
The live trajectory must equal the offline replay of the same bag within 1 mm, and the run
graph must hold the same associations. Everything stays on 127.0.0.1 (no router, no scouting).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bimloc.core import se2
from bimloc.core.bag import BagReplay
from bimloc.core.rosbag import Messages
from bimloc.core.tum import read_tum

pytest_plugins = ("hardening_util",)  # example_run: the example building's store + a 20 s bag
MSGS = Path(__file__).parent / "ros2_msgs"
TYPES = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/odom": "nav_msgs/msg/Odometry",
    "/tf_static": "tf2_msgs/msg/TFMessage",
}


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def sdk(monkeypatch, tmp_path):
    """zenoh-ros2-sdk, kept off the network: message definitions from tests/ros2_msgs only, its
    session listening on 127.0.0.1 (it connects where it is told)."""
    sdk = pytest.importorskip("zenoh_ros2_sdk")
    import zenoh_ros2_sdk._cache as cache
    import zenoh_ros2_sdk.message_registry as registry

    def offline(*_a, **_k):
        raise RuntimeError("tests never fetch message definitions")

    monkeypatch.setattr(cache, "clone_to_cache", offline)
    monkeypatch.setattr(registry, "clone_to_cache", offline)
    monkeypatch.setattr(registry, "get_message_file_path", offline)
    monkeypatch.setenv("ZENOH_ROS2_SDK_CACHE", str(tmp_path / "sdk-cache"))
    monkeypatch.setenv(
        "ZENOH_CONFIG_OVERRIDE",
        'listen/endpoints=["tcp/127.0.0.1:0"];scouting/multicast/enabled=false;scouting/gossip/enabled=false',
    )
    registry._registry = None
    registry.get_registry(str(MSGS))
    yield sdk
    from zenoh_ros2_sdk.session import ZenohSession

    if ZenohSession._instance is not None:
        ZenohSession._instance.close()
        ZenohSession._instance = None


def _start_live(*args: str) -> tuple[subprocess.Popen, list[str]]:
    """``bimloc live ARGS`` in a subprocess, returned once it says it is ready; its stderr lines
    keep arriving in the list."""
    live = subprocess.Popen(
        [str(Path(os.sys.executable).parent / "bimloc"), "live", *args], stderr=subprocess.PIPE, text=True
    )
    lines: list[str] = []
    ready = threading.Event()

    def read_stderr() -> None:
        for line in live.stderr:
            lines.append(line)
            if "ready" in line:
                ready.set()

    threading.Thread(target=read_stderr, daemon=True).start()
    t0 = time.perf_counter()
    while not ready.wait(0.2):
        if live.poll() is not None or time.perf_counter() - t0 > 60:
            live.kill()
            raise AssertionError("bimloc live did not start: " + "".join(lines))
    return live, lines


def _bag_messages(bag: Path) -> list[tuple[float, str, object]]:
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic in TYPES]
        for c, t, raw in r.messages(connections=conns):
            out.append((t * 1e-9, c.topic, r.deserialize(raw, c.msgtype)))
    return out


def test_live_equals_offline_through_an_independent_client(example_run, sdk, tmp_path):
    from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber

    store_dir, bag, pose = example_run
    off_store, live_store = tmp_path / "off", tmp_path / "live"
    shutil.copytree(store_dir, off_store)
    shutil.copytree(store_dir, live_store)
    from hardening_util import run

    common = ["--storey", "Level 0", "--initial-pose", *pose]
    p = run(
        "localize",
        str(bag),
        "--store",
        str(off_store),
        *common,
        "--run-id",
        "r",
        "--trajectory",
        str(tmp_path / "off.tum"),
    )
    assert p.returncode == 0, p.stderr

    port = _port()
    live, lines = _start_live(
        "--store", str(live_store), *common, "--run-id", "r", "--listen", f"tcp/127.0.0.1:{port}",
        "--connect", "", "--idle-exit", "4", "--trajectory", str(tmp_path / "live.tum"),
        "--stats", str(tmp_path / "stats.json"),
    )  # fmt: skip
    try:
        got_pose: dict[int, tuple] = {}
        got_tf: dict[int, tuple] = {}

        def on_pose(msg) -> None:
            s = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            q = msg.pose.pose.orientation
            got_pose[s] = (
                msg.pose.pose.position.x,
                msg.pose.pose.position.y,
                2 * np.arctan2(q.z, q.w),
                time.perf_counter(),
                np.array(msg.pose.covariance).reshape(6, 6)[np.ix_((0, 1, 5), (0, 1, 5))],
            )

        def on_tf(msg) -> None:
            for tr in msg.transforms:
                if tr.header.frame_id == "map" and tr.child_frame_id == "odom":
                    s = tr.header.stamp.sec * 1_000_000_000 + tr.header.stamp.nanosec
                    r = tr.transform.rotation
                    got_tf[s] = (
                        tr.transform.translation.x,
                        tr.transform.translation.y,
                        2 * np.arctan2(r.z, r.w),
                    )

        opts = {"router_ip": "127.0.0.1", "router_port": port}
        subs = [
            ROS2Subscriber("/bimloc/pose", "geometry_msgs/msg/PoseWithCovarianceStamped", on_pose, **opts),
            ROS2Subscriber("/tf", "tf2_msgs/msg/TFMessage", on_tf, **opts),
        ]
        pubs = {t: ROS2Publisher(t, typ, **opts) for t, typ in TYPES.items()}
        conv = Messages(pubs["/scan"].session_mgr.store, False)
        time.sleep(2.0)  # declarations travel both ways before the first message
        msgs = _bag_messages(bag)
        first = msgs[0][0]
        sent: dict[int, float] = {}
        start = time.perf_counter()
        for t, topic, msg in sorted(msgs, key=lambda m: (m[0], m[1] != "/tf_static")):
            wait = start + (t - first) - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            out = conv.convert(msg, TYPES[topic])
            pubs[topic].publish(
                **{f: getattr(out, f) for f in out.__dataclass_fields__ if f != "__msgtype__"}
            )
            if topic == "/scan":
                sent[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = time.perf_counter()
        played = time.perf_counter() - start
        live.wait(timeout=60)
    finally:
        if live.poll() is None:
            live.kill()
    for s in [*subs, *pubs.values()]:
        s.close()
    assert live.returncode == 0, "".join(lines)

    t_off, p_off = read_tum(tmp_path / "off.tum")
    stamps = np.round(t_off * 1e9).astype(np.int64)
    # every scan's pose reached the independent subscriber, equal to the offline replay
    missing = [s for s in stamps if int(s) not in got_pose]
    assert not missing, f"{len(missing)} of {len(stamps)} poses not received"
    live_p = np.array([got_pose[int(s)][:3] for s in stamps])
    err = np.hypot(*(live_p[:, :2] - p_off[:, :2]).T)
    assert err.max() < 1e-3, err.max()
    assert np.abs(se2.wrap(live_p[:, 2] - p_off[:, 2])).max() < 1e-3
    # the same per-pose marginal covariance as the replay wrote beside its trajectory
    from bimloc.localizer.covariance import read_covariances

    _, c_off = read_covariances(tmp_path / "off.cov")
    c_live = np.array([got_pose[int(s)][4] for s in stamps])
    ok = np.isfinite(c_off).all(axis=(1, 2))
    assert ok.mean() > 0.9 and np.allclose(c_live[ok], c_off[ok], rtol=1e-5, atol=1e-12)
    # REP-105: map -> odom (as the client decoded it) composed with the odometry gives the pose
    with BagReplay(bag) as b:
        for s in stamps[:: max(1, len(stamps) // 20)]:
            est = se2.compose(np.array(got_tf[int(s)]), b.odom_at(s * 1e-9))
            assert np.hypot(*(est[:2] - got_pose[int(s)][:2])) < 1e-6
    # the run graph holds the same associations as the replay's
    explain = [
        run("explain", "--store", str(d), "--run", "r", "--format", "json") for d in (off_store, live_store)
    ]
    assert all(e.returncode == 0 for e in explain), explain
    off_report, live_report = (json.loads(e.stdout) for e in explain)
    assert live_report["complete"] and live_report["elements"] == off_report["elements"]
    # latency: the node's own (scan arrival -> pose published) and end to end through the client
    stats = json.loads((tmp_path / "stats.json").read_text())
    e2e = np.array([got_pose[s][3] - sent[s] for s in sent if s in got_pose]) * 1e3
    print(
        f"\nlive over Zenoh: {len(stamps)} scans in {played:.1f} s real time; max |live - offline| "
        f"{err.max() * 1e3:.4f} mm; node latency p50 {stats['latency_ms_p50']:.1f} ms p99 "
        f"{stats['latency_ms_p99']:.1f} ms; player -> node -> client p50 {np.percentile(e2e, 50):.1f} ms "
        f"p99 {np.percentile(e2e, 99):.1f} ms"
    )


def test_wrong_type_garbage_silence_and_initialpose(example_run, tmp_path):
    import signal

    import zenoh

    from bimloc.core.rosbag import typestore
    from bimloc.localizer.ros import rmw

    store = tmp_path / "store"
    shutil.copytree(example_run[0], store)
    port = _port()
    live, lines = _start_live(
        "--store", str(store), "--storey", "Level 0", "--listen", f"tcp/127.0.0.1:{port}", "--connect", "",
        "--warn-after", "1", "--run-id", "w",
    )  # fmt: skip
    try:
        ts = typestore("ros2")
        s = zenoh.open(rmw.loopback_config([], [f"tcp/127.0.0.1:{port}"]))
        odom = rmw.topic_key(0, "/scan", "nav_msgs/msg/Odometry", ts.hash_rihs01("nav_msgs/msg/Odometry"))
        scan = rmw.topic_key(
            0, "/scan", "sensor_msgs/msg/LaserScan", ts.hash_rihs01("sensor_msgs/msg/LaserScan")
        )
        time.sleep(1.0)
        for _ in range(3):
            s.put(
                odom,
                b"\x00\x01\x00\x00" + bytes(300),
                attachment=rmw.attachment(1, time.time_ns(), bytes(16)),
            )
            s.put(scan, b"\x00\x01\x00\x00\x07", attachment=rmw.attachment(2, time.time_ns(), bytes(16)))
            time.sleep(0.3)
        m = Messages(ts, False)
        typ = "geometry_msgs/msg/PoseWithCovarianceStamped"
        initial = m.make(
            typ,
            header=m.header(0, "map", "p"),
            pose=m.make("geometry_msgs/msg/PoseWithCovariance", pose=m.pose2d(np.array([1.0, 2.0, 0.5]))),
        )
        s.put(rmw.topic_key(0, "/initialpose", typ, ts.hash_rihs01(typ)), bytes(ts.serialize_cdr(initial, typ)),
              attachment=rmw.attachment(1, time.time_ns(), bytes(16)))  # fmt: skip
        time.sleep(1.5)
        assert live.poll() is None  # still running
        s.close()
    finally:
        live.send_signal(signal.SIGTERM)
        live.wait(timeout=30)
    time.sleep(0.2)  # the reader thread takes the last lines
    err = "".join(lines)
    assert live.returncode == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("bimloc: warning:")]
    assert "Traceback" not in err
    want = [
        "topic /scan carries nav_msgs::msg::dds_::Odometry_",
        "topic /scan: cannot deserialise a sensor_msgs/msg/LaserScan",
        "no messages on /odom (nav_msgs/msg/Odometry) yet",
        "initial pose set to x=1.00 y=2.00 yaw=0.500",
    ]
    for w in want:
        assert sum(w in line for line in warnings) == 1, (w, err)  # once each, one line each
