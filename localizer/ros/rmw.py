"""ROS 2 over Zenoh in ``rmw_zenoh``'s wire format (its docs/design.md), without ROS.

- A topic is the key ``<domain_id>/<fully qualified name without the leading />/<DDS type
  name>/<RIHS01 type hash>``, the DDS type name being ``pkg::msg::dds_::Type_``; the payload is
  the CDR-serialised message (rosbags' serde, ROS 2 Jazzy typestore, whose RIHS01 hashes rosbags
  computes).
- Each put carries an attachment: int64 sequence number and int64 source timestamp (ns since
  the UNIX epoch), both little-endian, then one byte with the length of the publisher GID (16)
  and the 16 GID bytes.
- Entities announce themselves with liveliness tokens under ``@ros2_lv/<domain_id>/...``: ``NN``
  for the node, ``MP`` / ``MS`` for publishers and subscriptions, names mangled (``/`` -> ``%``),
  the QoS in rmw_zenoh's compact form (``qos_key``), so ``ros2 node list`` and ``ros2 topic
  list`` on an rmw_zenoh system see the node.

The session is a peer that listens and connects on 127.0.0.1 only, with multicast and gossip
scouting off: it talks to exactly the endpoints it is given (an rmw_zenoh router is
``tcp/127.0.0.1:7447``).
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass

from bimloc.core.errors import BimlocError

ADMIN = "@ros2_lv"
GID_SIZE = 16
# rmw QoS enums (rmw/types.h) and rmw_zenoh's default profile, which the compact form leaves out
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST = 1
_DEFAULT_QOS = (RELIABLE, VOLATILE, KEEP_LAST, 42)


def dds_type(ros_type: str) -> str:
    """``geometry_msgs/msg/PoseStamped`` -> ``geometry_msgs::msg::dds_::PoseStamped_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type(dds: str) -> str:
    """The inverse of :func:`dds_type`."""
    pkg, kind, _dds, name = dds.split("::")
    return f"{pkg}/{kind}/{name.removesuffix('_')}"


def topic_key(domain: int, topic: str, typename: str, type_hash: str) -> str:
    """rmw_zenoh's key expression of a topic: domain, name, DDS type name and type hash."""
    return f"{domain}/{topic.strip('/')}/{dds_type(typename)}/{type_hash}"


def mangle(name: str) -> str:
    """A ROS name as one key-expression chunk (rmw_zenoh writes ``/`` as ``%``)."""
    return name.replace("/", "%")


def qos_key(reliability: int = RELIABLE, durability: int = VOLATILE, depth: int = 10) -> str:
    """rmw_zenoh's compact QoS: fields equal to its default profile are left empty."""
    d_rel, d_dur, _hist, d_depth = _DEFAULT_QOS
    rel = "" if reliability == d_rel else str(reliability)
    dur = "" if durability == d_dur else str(durability)
    dep = "" if depth == d_depth else str(depth)
    return f"{rel}:{dur}:,{dep}:,:,:,,"


def gid(entity_key: str) -> bytes:
    """A 16-byte publisher GID, stable for the entity (rmw_zenoh hashes the entity too)."""
    return hashlib.sha256(entity_key.encode()).digest()[:GID_SIZE]


def attachment(seq: int, stamp_ns: int, source_gid: bytes) -> bytes:
    """The rmw_zenoh attachment of a published message: sequence number, source timestamp (ns)
    and the publisher's GID."""
    if len(source_gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(source_gid)}")
    return struct.pack("<qqB", seq, stamp_ns, GID_SIZE) + source_gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) of an rmw_zenoh attachment."""
    if len(data) < 17 or len(data) < 17 + data[16]:
        raise ValueError(f"an rmw_zenoh attachment has 17 + GID bytes, got {len(data)}")
    seq, stamp = struct.unpack_from("<qq", data)
    return seq, stamp, bytes(data[17 : 17 + data[16]])


@dataclass(frozen=True)
class Node:
    """The node's identity in the ROS graph."""

    domain: int
    zid: str  # the Zenoh session id
    name: str = "bimloc"
    namespace: str = "/"
    node_id: int = 0

    def token(self) -> str:
        ns = mangle(self.namespace) if self.namespace != "/" else "%"
        return f"{ADMIN}/{self.domain}/{self.zid}/{self.node_id}/{self.node_id}/NN/%/{ns}/{self.name}"

    def endpoint_token(
        self, entity_id: int, kind: str, topic: str, typename: str, type_hash: str, qos: str
    ) -> str:
        """``kind``: ``MP`` (publisher) or ``MS`` (subscription)."""
        ns = mangle(self.namespace) if self.namespace != "/" else "%"
        fq = mangle("/" + topic.strip("/"))
        return (
            f"{ADMIN}/{self.domain}/{self.zid}/{self.node_id}/{entity_id}/{kind}/%/{ns}/{self.name}/"
            f"{fq}/{dds_type(typename)}/{type_hash}/{qos}"
        )


def loopback_config(listen: list[str], connect: list[str]):
    """A Zenoh peer configuration that only listens and connects on 127.0.0.1 endpoints."""
    import zenoh

    for e in [*listen, *connect]:
        if not e.startswith(("tcp/127.0.0.1:", "udp/127.0.0.1:")):
            raise BimlocError(f"endpoint {e!r}: only loopback endpoints (tcp/127.0.0.1:PORT) are allowed")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    # rmw_zenoh's transient-local publishers are AdvancedPublishers with a cache, which need it
    conf.insert_json5("timestamping/enabled", json.dumps({"router": True, "peer": True, "client": True}))
    return conf
