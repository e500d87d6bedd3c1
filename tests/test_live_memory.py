"""A long ``bimloc live`` run keeps what it holds bounded: the live node is fed a simulated drive
in-process (no Zenoh: its publishers are stand-ins that take the serialised bytes), and nothing
it, its localizer, its outputs or its latency figures hold grows with the scans, while every pose
stays the offline replay's, and the trajectory it writes as it goes is the replay's file."""

from __future__ import annotations

import collections
import time

import numpy as np
import pytest
from test_localizer_replay import _source

from bimloc.core.bag import BagReplay
from bimloc.core.tum import write_tum
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.covariance import TrajectoryStream, covariance_path, write_covariances
from bimloc.localizer.replay import replay
from bimloc.localizer.ros import rmw
from bimloc.localizer.ros.live import LiveConfig, LiveNode, Quantiles
from bimloc.localizer.ros.outputs import TOPICS
from bimloc.sim import scenario as sim
from bimloc.sim.bag import write_bag
from bimloc.sim.config import SimConfig, TrajectoryConfig
from bimloc.sim.synthetic import ring_corridor

SIZED = (list, dict, set, collections.deque, np.ndarray)


class _Sink:
    def put(self, payload: bytes, attachment: bytes) -> None:
        assert payload


def _lengths(node: LiveNode) -> dict[str, int]:
    """Entries of every container the node, its localizer, outputs and stats hold (the
    horizon, whose tables test_localizer_horizon bounds, left out)."""
    owners = {"node": node, "loc": node.loc, "outputs": node.outputs, "stats": node.stats}
    return {
        f"{who}.{name}": len(v)
        for who, obj in owners.items()
        if obj is not None
        for name, v in vars(obj).items()
        if isinstance(v, SIZED)
    }


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    cfg = SimConfig(trajectory=TrajectoryConfig(length=40.0, start=(15.0, 1.5)))
    run = sim.simulate(ring_corridor(), cfg, seed=3)
    return run, write_bag(run, tmp_path_factory.mktemp("live-memory") / "r.bag", "ros1")


def test_a_long_live_run_keeps_its_memory_bounded_and_its_poses(drive, tmp_path) -> None:
    from rosbags.highlevel import AnyReader

    run, bag = drive
    cfg = LocalizerConfig(query_radius=15.0)
    with BagReplay(bag) as b:
        offline = replay(b, _source(ring_corridor()), run.scan_truth[0], 1.2, cfg)
        mount, odom_rate = b.sensor.mount, (len(b.odom_times) - 1) / (b.odom_times[-1] - b.odom_times[0])
    live = LiveConfig(odom_keep=2.0, path_poses=20)
    out = TrajectoryStream(tmp_path / "live.tum")
    node = LiveNode(
        _source(ring_corridor()), ring_corridor(), 1.2, cfg, live,
        initial_pose=run.scan_truth[0], mount=mount, on_pose=out.add,
    )  # fmt: skip
    node._pubs = {s: (_Sink(), typ, rmw.gid(s), [0]) for s, (_, typ) in TOPICS.items()}
    handlers = {"/scan": node._on_scan, "/odom": node._on_odom, "/tf_static": node._on_tf_static}
    samples, at = [], [len(offline.poses) // 2, len(offline.poses) - 1]
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in handlers]
        for conn, _t, raw in reader.messages(connections=conns):
            handlers[conn.topic](reader.deserialize(raw, conn.msgtype), time.perf_counter())
            node._process(time.perf_counter())
            if at and node.stats.scans >= at[0]:
                samples.append((node.stats.scans, _lengths(node)))
                at.pop(0)
    node.close()
    out.close()

    (n_mid, mid), (n_end, end) = samples[0], samples[-1]
    assert n_end - n_mid > 1000, "the drive must be long enough to show growth"
    assert end["loc.detections"] == 1
    assert end["outputs._path"] == live.path_poses
    assert end["node._odom_t"] <= live.odom_keep * odom_rate + 3
    # nothing grows with the scans, nor with the detections (one about every 15 scans)
    grown = {k: (mid.get(k, 0), v) for k, v in end.items() if v - mid.get(k, 0) > (n_end - n_mid) / 50}
    assert not grown, grown

    # every pose as the offline replay gave it, and the file it wrote is the replay's
    assert node.stats.scans == len(offline.poses)
    write_tum(tmp_path / "off.tum", offline.times, offline.poses)
    write_covariances(covariance_path(tmp_path / "off.tum"), offline.times, offline.covariances)
    for a, b in (
        (tmp_path / "live.tum", tmp_path / "off.tum"),
        (tmp_path / "live.cov", tmp_path / "off.cov"),
    ):
        assert a.read_text() == b.read_text()
    assert not list(tmp_path.glob(".*.partial"))


def test_quantiles_are_within_half_a_bin_of_the_exact_percentiles() -> None:
    rng = np.random.default_rng(0)
    for values in (rng.lognormal(-5.0, 1.0, 5000), rng.uniform(1e-3, 1e-2, 7), np.array([2e-3])):
        q = Quantiles(resolution=0.005)
        for v in values:
            q.add(float(v))
        for p in (0, 50, 99, 100):
            assert q.percentile(p) == pytest.approx(np.percentile(values, p), rel=0.0026)
    assert np.isnan(Quantiles().percentile(50))


def test_an_empty_trajectory_stream_leaves_no_file(tmp_path) -> None:
    TrajectoryStream(tmp_path / "t.tum").close()
    assert not list(tmp_path.iterdir())
