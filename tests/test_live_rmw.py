"""rmw_zenoh's wire format as bimloc writes it, checked against the examples in rmw_zenoh's
docs/design.md and against zenoh-ros2-sdk's own encoders and parsers."""

from __future__ import annotations

import pytest

from bimloc.core.errors import BimlocError
from bimloc.core.rosbag import typestore
from bimloc.localizer.ros import rmw

# docs/design.md's examples (demo_nodes_cpp's talker on `chatter`, ROS_DOMAIN_ID=2 for the tokens)
CHATTER_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
CHATTER_KEY = f"0/chatter/std_msgs::msg::dds_::String_/{CHATTER_HASH}"
TALKER_NODE = "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/0/NN/%/%/talker"
TALKER_PUB = (
    "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
    f"{CHATTER_HASH}/::,7:,:,:,,"
)


def test_design_doc_examples():
    ts = typestore("ros2")
    assert ts.hash_rihs01("std_msgs/msg/String") == CHATTER_HASH  # rosbags' hashes are ROS's
    assert rmw.topic_key(0, "/chatter", "std_msgs/msg/String", CHATTER_HASH) == CHATTER_KEY
    assert rmw.topic_key(0, "/robot1/chatter", "std_msgs/msg/String", CHATTER_HASH) == CHATTER_KEY.replace(
        "0/chatter", "0/robot1/chatter"
    )
    node = rmw.Node(2, "8b20917502ee955ac4476e0266340d5c", "talker")
    assert node.token() == TALKER_NODE
    qos = rmw.qos_key(depth=7)
    assert node.endpoint_token(10, "MP", "chatter", "std_msgs/msg/String", CHATTER_HASH, qos) == TALKER_PUB
    assert rmw.ros_type(rmw.dds_type("geometry_msgs/msg/PoseWithCovarianceStamped")) == (
        "geometry_msgs/msg/PoseWithCovarianceStamped"
    )


def test_attachment_and_keys_agree_with_zenoh_ros2_sdk():
    pytest.importorskip("zenoh_ros2_sdk")
    from zenoh_ros2_sdk.attachment import Attachment
    from zenoh_ros2_sdk.keyexpr import topic_keyexpr
    from zenoh_ros2_sdk.qos import QosDurability, QosProfile
    from zenoh_ros2_sdk.utils import ros2_to_dds_type

    gid = rmw.gid("some entity")
    ours = rmw.attachment(41, 1_700_000_000_123_456_789, gid)
    assert len(ours) == 33
    theirs = Attachment.from_bytes(ours)
    assert (theirs.sequence_id, theirs.timestamp_ns, theirs.gid) == (41, 1_700_000_000_123_456_789, gid)
    assert rmw.parse_attachment(Attachment(7, 99, gid).to_bytes()) == (7, 99, gid)
    typ = "geometry_msgs/msg/PoseWithCovarianceStamped"
    h = typestore("ros2").hash_rihs01(typ)
    assert rmw.topic_key(3, "/bimloc/pose", typ, h) == topic_keyexpr(
        3, "/bimloc/pose", ros2_to_dds_type(typ), h
    )
    latched = QosProfile.decode(rmw.qos_key(durability=rmw.TRANSIENT_LOCAL, depth=1))
    assert latched.durability == QosDurability.TRANSIENT_LOCAL and latched.history_depth == 1


def test_sessions_stay_on_loopback():
    with pytest.raises(BimlocError, match="only loopback"):
        rmw.loopback_config(["tcp/0.0.0.0:7447"], [])
    with pytest.raises(BimlocError, match="only loopback"):
        rmw.loopback_config([], ["tcp/192.168.1.2:7447"])
    with pytest.raises(ValueError):
        rmw.parse_attachment(b"short")
