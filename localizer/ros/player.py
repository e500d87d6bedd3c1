"""Playing a bag onto a ROS 2 Zenoh system in real time, in rmw_zenoh's format: what a robot's
drivers would publish, for trying ``bimloc live`` (and measuring it) without a robot or ROS.

Every message of the chosen topics goes out at its bag time (scaled by ``rate``), converted to
ROS 2 Jazzy types (a ROS 1 bag plays too), CDR-serialised with an rmw_zenoh attachment; topics
that ROS makes transient-local (``/tf_static``) go through an advanced publisher with a cache,
so a node that subscribes later still gets them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from bimloc.core.errors import BimlocError
from bimloc.core.rosbag import Messages, typestore
from bimloc.localizer.ros import rmw

LATCHED = ("/tf_static",)


def play(
    bag: str | Path,
    connect: list[str],
    topics: tuple[str, ...] = ("/scan", "/odom", "/tf_static"),
    *,
    domain: int = 0,
    rate: float = 1.0,
    settle: float = 1.0,
    on_sent: Callable[[str, int, float], None] | None = None,
) -> float:
    """Publish ``topics`` of ``bag`` to the Zenoh peers at ``connect``; returns the seconds
    spent playing. ``settle`` s pass between declaring and the first message (declarations
    travel first); ``on_sent(topic, stamp ns, perf_counter)`` is called after each put."""
    import zenoh
    from rosbags.highlevel import AnyReader
    from zenoh import ext

    ts = typestore("ros2")
    m = Messages(ts, False)
    session = zenoh.open(rmw.loopback_config([], connect))
    node = rmw.Node(domain, str(session.zid()), "bimloc_player")
    live = session.liveliness()
    tokens = [live.declare_token(node.token())]
    try:
        with AnyReader([Path(bag)]) as reader:
            conns = [c for c in reader.connections if c.topic in topics]
            if not conns:
                raise BimlocError(f"none of {', '.join(topics)} in the bag", bag)
            pubs = {}
            for i, c in enumerate(conns, start=1):
                h = ts.hash_rihs01(c.msgtype)
                key = rmw.topic_key(domain, c.topic, c.msgtype, h)
                latched = c.topic in LATCHED
                qos = rmw.qos_key(
                    durability=rmw.TRANSIENT_LOCAL if latched else rmw.VOLATILE, depth=1 if latched else 10
                )
                token = node.endpoint_token(i, "MP", c.topic, c.msgtype, h, qos)
                tokens.append(live.declare_token(token))
                pub = (
                    ext.declare_advanced_publisher(
                        session, key, cache=ext.CacheConfig(max_samples=1), publisher_detection=True
                    )
                    if latched
                    else session.declare_publisher(key)
                )
                pubs[c.topic] = (pub, rmw.gid(token), [0])
            time.sleep(settle)
            first, start = None, time.perf_counter()
            for conn, t, raw in reader.messages(connections=conns):
                first = t if first is None else first
                wait = start + (t - first) * 1e-9 / rate - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                msg = m.convert(reader.deserialize(raw, conn.msgtype), conn.msgtype)
                pub, gid, seq = pubs[conn.topic]
                seq[0] += 1
                pub.put(
                    bytes(ts.serialize_cdr(msg, conn.msgtype)),
                    attachment=rmw.attachment(seq[0], time.time_ns(), gid),
                )
                if on_sent is not None:
                    st = getattr(msg, "header", None)
                    stamp_ns = st.stamp.sec * 1_000_000_000 + st.stamp.nanosec if st is not None else t
                    on_sent(conn.topic, stamp_ns, time.perf_counter())
            seconds = time.perf_counter() - start
            time.sleep(0.5)  # the last puts leave before the session closes
            return seconds
    finally:
        for tok in tokens:
            tok.undeclare()
        session.close()
