"""``bimloc live``: the localizer as a ROS 2 node over Zenoh, no ROS installation needed.

It subscribes to the scan, odometry, ``/tf_static`` and ``/initialpose`` topics of an rmw_zenoh
system (:mod:`bimloc.localizer.ros.rmw`), runs the same per-scan step as a replay
(:class:`bimloc.localizer.pipeline.Localizer`), writes every association to the run graph as a
replay does (:class:`bimloc.localizer.writeback.RunWriter`), and publishes what ``--out-bag``
writes (:class:`bimloc.localizer.ros.outputs.RosOutputs`), stamped with the scan's time.

A scan waits for the first odometry sample at or after its stamp, so its odometry is
interpolated exactly as replay interpolates it (``bimloc.core.bag.odom_at``), and, before
the first, for the laser mount on ``/tf_static``; after ``odom_wait`` seconds (once everything
that arrived is handled) it goes on with the last odometry held. A topic that stays
silent, carries another type, or does not deserialise is reported in one warning line, once,
and the node keeps running.
"""

from __future__ import annotations

import bisect
import dataclasses
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bimloc.core.bag import Scan, Sensor, beam_angles, mount_from_transforms, odom_at, stamp, yaw
from bimloc.core.errors import BimlocError
from bimloc.core.rosbag import Messages, typestore
from bimloc.localizer.config import LocalizerConfig
from bimloc.localizer.pipeline import Localizer, MapSource
from bimloc.localizer.ros import rmw
from bimloc.localizer.ros.outputs import TOPICS, Frames, RosOutputs
from bimloc.query.features import MapFeature

INPUTS = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
    "initialpose": ("/initialpose", "geometry_msgs/msg/PoseWithCovarianceStamped"),
}


@dataclass(frozen=True)
class LiveConfig:
    """The live node's ROS 2 side (``bimloc live``'s options): the Zenoh domain and endpoints,
    topic names over the defaults, the TF frame names, and how long it waits for odometry or
    warns of silence."""

    domain: int = 0
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)  # rmw_zenoh's router
    topics: dict[str, str] = field(default_factory=dict)  # stream -> topic, over the defaults
    frames: Frames = field(default_factory=Frames)
    odom_wait: float = 0.5  # s (wall clock) a scan waits for the odometry after its stamp
    # s of odometry kept before the newest scan handled: a scan stamped further back than this
    # (stamps going back) is held at the oldest sample kept instead of interpolated
    odom_keep: float = 10.0
    # detections the published Path shows (the last ones; about 0.15 m apart when driving)
    path_poses: int = 1000
    warn_after: float = 5.0  # s of silence on a needed input before a warning
    node_name: str = "bimloc"

    def topic(self, stream: str) -> str:
        return self.topics.get(stream) or (INPUTS.get(stream) or TOPICS[stream])[0]


class Quantiles:
    """Counts of positive values (s) in bins of a fixed relative width, for percentiles over a
    run of any length in fixed memory: a percentile is within half a bin (``resolution / 2``
    relative) of the exact one; values outside ``lo`` .. ``hi`` count in the end bins."""

    def __init__(self, lo: float = 1e-6, hi: float = 1e3, resolution: float = 0.005) -> None:
        self.lo, self._step = lo, float(np.log1p(resolution))
        self.counts = np.zeros(int(np.ceil(np.log(hi / lo) / self._step)) + 1, np.int64)
        self.n = 0

    def add(self, value: float) -> None:
        x = max(value, self.lo)
        self.counts[min(int(np.log(x / self.lo) / self._step), len(self.counts) - 1)] += 1
        self.n += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0-100) as ``np.percentile`` interpolates it, each order
        statistic taken at its bin's geometric centre; nan with no value."""
        if not self.n:
            return float("nan")
        rank = q / 100 * (self.n - 1)
        k = int(np.floor(rank))
        cum = np.cumsum(self.counts)
        at = lambda i: self.lo * np.exp((int(np.searchsorted(cum, i + 1)) + 0.5) * self._step)  # noqa: E731
        a = at(k)
        return float(a + (rank - k) * (at(min(k + 1, self.n - 1)) - a))


@dataclass
class LiveStats:
    """The live node's latencies (scan arrival -> pose published) and compute times, wall and CPU,
    for the figures ``bimloc live`` writes at its end; held as :class:`Quantiles`, so an
    hours-long run keeps the same few kB."""

    latencies: Quantiles = field(default_factory=Quantiles)  # s, scan arrival -> pose published
    compute: Quantiles = field(default_factory=Quantiles)  # s, processing start -> pose published
    compute_cpu: Quantiles = field(default_factory=Quantiles)  # s of this thread's CPU for the same
    scans: int = 0
    cpu_ready: float = 0.0  # process CPU s when the node was ready (start-up)
    cpu_end: float = 0.0  # process CPU s at close (all threads: Zenoh's too)

    def summary(self) -> dict:
        ms = lambda a, q: a.percentile(q) * 1e3  # noqa: E731
        return {
            "scans": self.scans,
            "latency_ms_p50": ms(self.latencies, 50),
            "latency_ms_p99": ms(self.latencies, 99),
            "compute_ms_p50": ms(self.compute, 50),
            "compute_ms_p99": ms(self.compute, 99),
            "compute_cpu_ms_p50": ms(self.compute_cpu, 50),
            "compute_cpu_ms_p99": ms(self.compute_cpu, 99),
            "cpu_s_startup": self.cpu_ready,
            "cpu_s_running": self.cpu_end - self.cpu_ready,
        }


class LiveNode:
    """One live localization run; :meth:`spin` until stopped, then :meth:`close`."""

    def __init__(
        self,
        map_source: MapSource,
        features: list[MapFeature],
        min_face: float,
        cfg: LocalizerConfig,
        live: LiveConfig,
        *,
        initial_pose: np.ndarray | None = None,
        mount: np.ndarray | None = None,
        on_keyframe_done: Callable | None = None,
        on_pose: Callable[[float, np.ndarray, np.ndarray | None], None] | None = None,
        warn: Callable[[str], None] = print,
    ) -> None:
        """``on_pose(t, pose, cov)`` is handed every scan's pose as it is published (the node
        keeps only the last), e.g. to write the trajectory as the run goes."""
        self.map_source, self.features, self.min_face, self.cfg, self.live = (
            map_source, features, min_face, cfg, live,
        )  # fmt: skip
        self.initial_pose, self.mount, self.on_keyframe_done, self.on_pose, self.warn = (
            initial_pose, mount, on_keyframe_done, on_pose, warn,
        )  # fmt: skip
        self.ts = typestore("ros2")
        self.m = Messages(self.ts, False)
        self.outputs = RosOutputs(
            self.m, features, live.frames, cfg.noise.offset_flag, path_poses=live.path_poses
        )
        self.loc: Localizer | None = None
        self.inbox: queue.Queue = queue.Queue()
        self.stats = LiveStats()
        self.last: tuple[float, np.ndarray] | None = None  # the last scan's (stamp s, pose)
        self._newest = -np.inf  # s, the latest stamp of a scan handled
        self._odom_t: list[float] = []
        self._odom_p: list[tuple[float, float, float]] = []
        self._raw_yaw: float | None = None
        self._unwrap = 0.0
        self._pending: list[tuple[float, object]] = []  # (arrival, LaserScan) waiting for odometry
        self._transforms: list = []
        self._angles: dict = {}
        self._index = 0
        self._seen: dict[str, float] = {}
        self._warned: set[str] = set()
        self._stop = threading.Event()
        self._started = time.monotonic()
        self._pubs: dict[str, tuple] = {}
        self._expected = {k: (rmw.dds_type(t), self.ts.hash_rihs01(t)) for k, (_, t) in INPUTS.items()}

    # -- Zenoh -------------------------------------------------------------------------------
    def open(self) -> None:
        import zenoh
        from zenoh import ext

        lc = self.live
        try:
            self.session = zenoh.open(rmw.loopback_config(list(lc.listen), list(lc.connect)))
        except zenoh.ZError as exc:
            raise BimlocError(f"cannot open the Zenoh session on {', '.join(lc.listen)}: {exc}") from None
        self.node = rmw.Node(lc.domain, str(self.session.zid()), lc.node_name)
        live = self.session.liveliness()
        self._tokens = [live.declare_token(self.node.token())]
        self._subs = []
        for i, (stream, (_, typ)) in enumerate(INPUTS.items(), start=1):
            topic = lc.topic(stream)
            latched = stream == "tf_static"
            qos = rmw.qos_key(
                durability=rmw.TRANSIENT_LOCAL if latched else rmw.VOLATILE, depth=1 if latched else 10
            )
            h = self.ts.hash_rihs01(typ)
            self._tokens.append(live.declare_token(self.node.endpoint_token(i, "MS", topic, typ, h, qos)))
            key = f"{lc.domain}/{topic.strip('/')}/*/*"
            cb = self._callback(stream)
            if latched:  # rmw_zenoh's transient-local: ask the publishers' caches for history
                hist = ext.HistoryConfig(detect_late_publishers=True)
                self._subs.append(ext.declare_advanced_subscriber(self.session, key, cb, history=hist))
            else:
                self._subs.append(self.session.declare_subscriber(key, cb))
        for j, (stream, (_, typ)) in enumerate(TOPICS.items(), start=len(INPUTS) + 1):
            topic = lc.topic(stream)
            h = self.ts.hash_rihs01(typ)
            key = rmw.topic_key(lc.domain, topic, typ, h)
            latched = stream == "map"
            qos = rmw.qos_key(
                durability=rmw.TRANSIENT_LOCAL if latched else rmw.VOLATILE, depth=1 if latched else 10
            )
            token = self.node.endpoint_token(j, "MP", topic, typ, h, qos)
            self._tokens.append(live.declare_token(token))
            if latched:
                pub = ext.declare_advanced_publisher(
                    self.session, key, cache=ext.CacheConfig(max_samples=1), publisher_detection=True
                )
            else:
                pub = self.session.declare_publisher(key)
            self._pubs[stream] = (pub, typ, rmw.gid(token), [0])
        self._publish("map", 0, self.outputs.map_markers(0))
        self.stats.cpu_ready = time.process_time()

    def _callback(self, stream: str):
        def on_sample(sample) -> None:
            self.inbox.put((stream, time.perf_counter(), str(sample.key_expr), sample.payload.to_bytes()))

        return on_sample

    def _publish(self, stream: str, t_ns: int, msg) -> None:
        pub, typ, gid, seq = self._pubs[stream]
        seq[0] += 1
        payload = bytes(self.ts.serialize_cdr(msg, typ))
        pub.put(payload, attachment=rmw.attachment(seq[0], time.time_ns(), gid))

    def stop(self) -> None:
        self._stop.set()

    # -- the loop ----------------------------------------------------------------------------
    def spin(self, idle_exit: float | None = None) -> None:
        """Handle messages until :meth:`stop` (or ``idle_exit`` s without a scan, once one came)."""
        while not self._stop.is_set():
            try:
                item = self.inbox.get(timeout=0.05)
            except queue.Empty:
                item = None
            if item is not None:
                self._handle(*item)
            self._process(time.perf_counter())
            self._watch()
            last = self._seen.get("scan")
            if idle_exit is not None and last is not None and time.monotonic() - last > idle_exit:
                break

    def _handle(self, stream: str, arrival: float, key: str, payload: bytes) -> None:
        want = INPUTS[stream][1]
        topic = self.live.topic(stream)
        parts = key.split("/")
        got_type, got_hash = parts[-2], parts[-1]
        if (got_type, got_hash) != self._expected[stream]:
            self._warn_once(
                f"type:{topic}:{got_type}",
                f"topic {topic} carries {got_type} ({got_hash[:14]}...), expected {want}: ignored",
            )
            return
        try:
            msg = self.ts.deserialize_cdr(payload, want)
        except Exception as exc:  # a malformed payload must not stop the node
            self._warn_once(f"cdr:{topic}", f"topic {topic}: cannot deserialise a {want} ({exc}): ignored")
            return
        self._seen[stream] = time.monotonic()
        getattr(self, f"_on_{stream}")(msg, arrival)

    def _on_odom(self, msg, arrival: float) -> None:
        t, p = stamp(msg.header), msg.pose.pose
        raw = yaw(p.orientation)
        if self._raw_yaw is not None:  # np.unwrap's arithmetic, one sample at a time
            dd = raw - self._raw_yaw
            ddmod = (dd + np.pi) % (2 * np.pi) - np.pi
            if ddmod == -np.pi and dd > 0:
                ddmod = np.pi
            if abs(dd) >= np.pi:
                self._unwrap += ddmod - dd
        self._raw_yaw = raw
        self._odom_t.append(t)
        self._odom_p.append((p.position.x, p.position.y, raw + self._unwrap))
        if self.live.frames.odom != msg.header.frame_id.lstrip("/") and msg.header.frame_id:
            self.live = dataclasses.replace(
                self.live, frames=dataclasses.replace(self.live.frames, odom=msg.header.frame_id.lstrip("/"))
            )
            self.outputs.frames = self.live.frames
        if msg.child_frame_id and self.live.frames.base != msg.child_frame_id.lstrip("/"):
            self.live = dataclasses.replace(
                self.live, frames=dataclasses.replace(self.live.frames, base=msg.child_frame_id.lstrip("/"))
            )
            self.outputs.frames = self.live.frames

    def _on_scan(self, msg, arrival: float) -> None:
        self._pending.append((arrival, msg))

    def _on_tf_static(self, msg, arrival: float) -> None:
        self._transforms += list(msg.transforms)

    def _on_initialpose(self, msg, arrival: float) -> None:
        p = msg.pose.pose
        self.initial_pose = np.array([p.position.x, p.position.y, yaw(p.orientation)])
        if self.loc is not None:  # start over from the given pose at the next scan
            self.loc.finish()
            self.loc = None
        self.warn(
            f"initial pose set to x={self.initial_pose[0]:.2f} y={self.initial_pose[1]:.2f} yaw={self.initial_pose[2]:.3f}"
        )

    def _process(self, now: float) -> None:
        while self._pending:
            arrival, msg = self._pending[0]
            t = stamp(msg.header)
            ready = self._odom_t and self._odom_t[-1] >= t and self._mount_known(msg)
            # the wait is over only once everything that has arrived is handled: a busy node
            # must not give up on odometry that is already in its inbox
            if not ready and (now - arrival < self.live.odom_wait or not self.inbox.empty()):
                return
            if not self._odom_t:
                self._warn_once(
                    "no-odom", f"scans arrive but no odometry on {self.live.topic('odom')} yet: waiting"
                )
                return
            self._pending.pop(0)
            self._step(msg, t, arrival)

    def _mount_known(self, msg) -> bool:
        """The laser mount is given or on /tf_static (a scan and /tf_static may come together)."""
        if self.mount is not None or self.loc is not None:
            return True
        return mount_from_transforms(self._transforms, msg.header.frame_id, self.live.frames.base) is not None

    def _sensor(self, msg) -> Sensor | None:
        mount = self.mount
        if mount is None:
            mount = mount_from_transforms(self._transforms, msg.header.frame_id, self.live.frames.base)
        if mount is None:
            self._warn_once(
                "mount",
                f"no transform {msg.header.frame_id!r} -> {self.live.frames.base!r} on "
                f"{self.live.topic('tf_static')} yet (or pass --laser-pose): scans skipped",
            )
            return None
        self.mount = mount
        return Sensor(
            mount, float(msg.angle_min), float(msg.angle_max), float(msg.range_min), float(msg.range_max)
        )

    def _step(self, msg, t: float, arrival: float) -> None:
        start, start_cpu = time.perf_counter(), time.thread_time()
        self._forget_odometry(t)
        # the samples around t are all np.interp uses: the same pose as from the whole track
        j = bisect.bisect_left(self._odom_t, t)
        lo, hi = max(j - 1, 0), j + 2
        odom = odom_at(np.asarray(self._odom_t[lo:hi]), np.asarray(self._odom_p[lo:hi]), t)
        if self.loc is None:
            if self.initial_pose is None:
                self._warn_once(
                    "initial",
                    f"no initial pose (--initial-pose or {self.live.topic('initialpose')}): scans skipped",
                )
                return
            sensor = self._sensor(msg)
            if sensor is None:
                return
            self.loc = Localizer(
                self.map_source,
                sensor,
                np.asarray(self.initial_pose, float),
                self.min_face,
                self.cfg,
                self._done,
                keep_detections=1,
            )
        scan = Scan(self._index, t, np.asarray(msg.ranges, dtype=float), beam_angles(msg, self._angles), odom)
        self._index += 1
        dets = self.loc.detections
        before = dets[-1] if dets else None
        pose = self.loc.step(scan)
        det = dets[-1] if dets and dets[-1] is not before else None
        cov = (
            self.loc.covariance(odom) if hasattr(self.loc, "covariance") else None
        )  # where the localizer has one
        for stream, t_ns, out in self.outputs.scan(t, pose, cov, odom, det):
            self._publish(stream, t_ns, out)
            if stream == "pose":
                done = time.perf_counter()
                self.stats.latencies.add(done - arrival)
                self.stats.compute.add(done - start)
                self.stats.compute_cpu.add(time.thread_time() - start_cpu)
        self.stats.scans += 1
        self.last = (t, pose)
        if self.on_pose is not None:
            self.on_pose(t, pose, cov)

    def _forget_odometry(self, t: float) -> None:
        """Drop the odometry samples no scan stamped within ``odom_keep`` of the newest can
        interpolate from: all but the last before that time (np.interp reads only the samples
        around a stamp)."""
        self._newest = max(self._newest, t)
        cut = bisect.bisect_left(self._odom_t, self._newest - self.live.odom_keep) - 1
        if cut > 0:
            del self._odom_t[:cut], self._odom_p[:cut]

    def _done(self, kf) -> None:
        self.outputs.keyframe_done(kf)
        if self.on_keyframe_done is not None:
            self.on_keyframe_done(kf)

    def _watch(self) -> None:
        quiet = time.monotonic() - self._started > self.live.warn_after
        for stream in ("scan", "odom"):
            if quiet and stream not in self._seen:
                topic = self.live.topic(stream)
                self._warn_once(f"silent:{stream}", f"no messages on {topic} ({INPUTS[stream][1]}) yet")

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.warn(text)

    def close(self) -> None:
        """Process what is pending (odometry held), hand the horizon to the writer, publish the
        last Path and flagged walls, and leave the ROS graph."""
        while not self.inbox.empty():
            self._handle(*self.inbox.get())
        self._process(float("inf"))
        if self.loc is not None:
            self.loc.finish()
            if self.last is not None:
                for stream, t_ns, out in self.outputs.finish(*self.last):
                    self._publish(stream, t_ns, out)
        self.stats.cpu_end = time.process_time()
        for tok in getattr(self, "_tokens", []):
            tok.undeclare()
        if hasattr(self, "session"):
            self.session.close()
