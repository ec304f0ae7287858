"""The cell's topics as ROS 2 sees them over rmw_zenoh: a second Zenoh session that knows only
rmw_zenoh's published mapping finds them by liveliness and decodes them; ROS 2 commands come back."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest

from _recording_helpers import free_port, wait_for, zenoh_config
from _ros2_helpers import string, typestore
from weldseam.graph import Message
from weldseam.graph.testing import NodeHarness
from weldseam.nodes.ros2_topics import Ros2Topics

# From rmw_zenoh's design document: the key and the type hash of std_msgs/msg/String.
STRING_KEY_TAIL = "std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_keys_and_tokens_match_the_design_documents_examples_and_zenoh_ros2_sdk():
    from zenoh_ros2_sdk.entity import EndpointEntity, EntityKind, NodeEntity
    from zenoh_ros2_sdk.keyexpr import endpoint_liveliness_keyexpr, node_liveliness_keyexpr, topic_keyexpr
    from zenoh_ros2_sdk.qos import QosDurability, QosProfile, QosReliability

    from weldseam.recording import rmw_zenoh as rz

    zid = "aac3178e146ba6f1fc6e6a4085e77f21"
    assert rz.topic_key(0, "/chatter", "std_msgs/msg/String") == f"0/chatter/{STRING_KEY_TAIL}"
    talker = rz.RosNode(0, zid, node_id=0, namespace="/", name="talker")
    assert talker.node_token() == f"@ros2_lv/0/{zid}/0/0/NN/%/%/talker"
    assert talker.entity_token(10, rz.PUBLISHER, "/chatter", "std_msgs/msg/String", rz.qos_string(depth=7)) == \
        f"@ros2_lv/0/{zid}/0/10/MP/%/%/talker/%chatter/{STRING_KEY_TAIL}/::,7:,:,:,,"

    # the same entities built by an independent implementation of the mapping
    ours = rz.RosNode(3, zid, node_id=2, namespace="/weldseam", name="weldseam")
    theirs = NodeEntity(domain_id=3, session_id=zid, node_id=2, node_name="weldseam", namespace="/weldseam")
    assert ours.node_token() == node_liveliness_keyexpr(theirs)
    dds, rihs = "nav_msgs::msg::dds_::Path_", typestore().hash_rihs01("nav_msgs/msg/Path")
    for kind, their_kind in ((rz.PUBLISHER, EntityKind.PUBLISHER), (rz.SUBSCRIPTION, EntityKind.SUBSCRIPTION)):
        ep = EndpointEntity(node=theirs, entity_id=5, kind=their_kind, name="/weldseam/seam/path", dds_type_name=dds,
                            type_hash=rihs, qos=QosProfile().encode())
        assert ours.entity_token(5, kind, "/weldseam/seam/path", "nav_msgs/msg/Path", rz.qos_string()) == \
            endpoint_liveliness_keyexpr(ep)
    assert rz.topic_key(3, "/weldseam/seam/path", "nav_msgs/msg/Path") == topic_keyexpr(3, "/weldseam/seam/path", dds,
                                                                                          rihs)
    latched = QosProfile.decode(rz.qos_string(durability=rz.TRANSIENT_LOCAL, depth=1))
    assert (latched.reliability, latched.durability, latched.history_depth) == \
        (QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)


def seam(i: int) -> Message:
    t = np.linspace(0, 1, 9)
    path = np.stack([0.3 + 0.1 * t, 0.02 * np.sin(3 * t), 0.2 + 0 * t], axis=1).astype(np.float32)
    torch = np.tile(np.array([0.0, 0.6, 0.8], dtype=np.float32), (9, 1))
    return Message("weldseam/seam", stamp=1_700_000_000_123_456_789 + i, seq=i, frame_id="robot_base",
                   arrays={"path": path, "torch_dir": torch, "seam_points": path + np.float32(0.001)},
                   meta={"status": "ok"})


def tokens(session, pattern="@ros2_lv/7/**") -> list[str]:
    return [str(r.ok.key_expr) for r in session.liveliness().get(pattern, timeout=5.0) if r.ok is not None]


def parse_token(key: str) -> dict:
    """Split a token by the design document's layout (names mangled with %)."""
    p = key.split("/")
    out = {"domain": p[1], "zid": p[2], "node_id": p[3], "entity_id": p[4], "kind": p[5],
           "enclave": p[6], "namespace": p[7].replace("%", "/"), "node": p[8]}
    if len(p) > 9:
        out.update(topic=p[9].replace("%", "/"), type=p[10], hash=p[11], qos=p[12])
    return out


def read_attachment(data: bytes) -> dict:
    """By hand: int64 sequence number, int64 timestamp, LEB128 length, the GID bytes."""
    seq, stamp = struct.unpack_from("<qq", data)
    n, pos, shift = 0, 16, 0
    while True:
        b = data[pos]
        pos += 1
        n |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            break
    assert pos + n == len(data)
    return {"sequence_number": seq, "source_timestamp": stamp, "source_gid": data[pos:]}


@pytest.fixture()
def ros_side():
    """The 'ROS 2' side: a Zenoh router on loopback, as rmw_zenohd is, which the node connects to."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = zenoh_config(listen=endpoint)
    config.insert_json5("mode", '"router"')
    with zenoh.open(config) as session:
        yield session, endpoint


def test_a_ros2_session_discovers_the_seam_by_liveliness_and_decodes_a_nav_msgs_path(ros_side):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    session, endpoint = ros_side
    params = {"connect": [endpoint], "domain_id": 7, "command_key": "weldseam/z/robot/command"}
    with NodeHarness(Ros2Topics, name="ros2", params=params) as h:
        h.send("seam", seam(0))
        h.send("frame", Message("weldseam/frame", stamp=5, arrays={"points": np.ones((4, 6, 3), np.float32)}))
        h.send("state", Message("weldseam/robot_state", stamp=6, frame_id="robot_base",
                                arrays={"position": np.array([0.4, 0.0, 0.3]), "joints": np.zeros(5)}))
        wanted = {("/weldseam/frame/points", "sensor_msgs::msg::dds_::PointCloud2_"),
                  ("/weldseam/seam/seam_points", "sensor_msgs::msg::dds_::PointCloud2_"),
                  ("/weldseam/state/pose", "geometry_msgs::msg::dds_::PoseStamped_"),
                  ("/weldseam/state/joints", "sensor_msgs::msg::dds_::JointState_")}
        wait_for(lambda: wanted <= {(t["topic"], t["type"]) for t in map(parse_token, tokens(session))
                                    if t["kind"] == "MP"}, what="the cell's topics in the ROS 2 graph")
        node = wait_for(lambda: [t for t in map(parse_token, tokens(session)) if t["kind"] == "NN"], what="node token")
        assert node[0]["node"] == "weldseam" and node[0]["namespace"] == "/weldseam"
        pub = wait_for(lambda: [t for t in map(parse_token, tokens(session))
                                if t["kind"] == "MP" and t["topic"] == "/weldseam/seam/path"], what="path token")[0]
        assert pub["type"] == "nav_msgs::msg::dds_::Path_" and pub["zid"] == node[0]["zid"]
        assert pub["hash"] == typestore().hash_rihs01("nav_msgs/msg/Path")
        # what `ros2 topic list --show-types` does, as zenoh-ros2-sdk implements it
        from zenoh_ros2_sdk.discovery import get_topic_names_and_types
        from zenoh_ros2_sdk.session import ZenohSession

        port = int(endpoint.rsplit(":", 1)[1])
        try:
            def topic_list():
                found = dict(get_topic_names_and_types(domain_id=7, router_port=port, timeout=2.0))
                return found if {"/weldseam/seam/path", "/weldseam/command", "/weldseam/frame/points"} <= set(found) \
                    else None

            listed = wait_for(topic_list, what="zenoh-ros2-sdk's topic list")
        finally:
            ZenohSession.get_instance("127.0.0.1", port).close()
        assert listed["/weldseam/seam/path"] == ["nav_msgs/msg/Path"]
        assert listed["/weldseam/command"] == ["std_msgs/msg/String"]
        assert listed["/weldseam/frame/points"] == ["sensor_msgs/msg/PointCloud2"]
        key = f"{pub['domain']}/{pub['topic'].lstrip('/')}/{pub['type']}/{pub['hash']}"
        got = []
        sub = session.declare_subscriber(key, lambda s: got.append((s.payload.to_bytes(), s.attachment.to_bytes())))
        i = 1
        while not got:  # latest-value topic: publish until our new subscription sees one
            h.send("seam", seam(i))
            i += 1
            time.sleep(0.05)
        sub.undeclare()
    payload, attachment = got[0]
    assert payload[:4] == b"\x00\x01\x00\x00"  # CDR, little-endian
    msgdef, _ = typestore().generate_msgdef("nav_msgs/msg/Path", ros_version=2)
    decoder = DecoderFactory().decoder_for("cdr", Schema(id=1, name="nav_msgs/msg/Path", encoding="ros2msg",
                                                         data=msgdef.encode()))
    path = decoder(payload)
    sent = seam(0)
    xyz = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses])
    np.testing.assert_array_equal(xyz, sent.arrays["path"].astype(np.float64))
    assert path.header.frame_id == "robot_base"
    att = read_attachment(attachment)
    assert att["sequence_number"] >= 1 and abs(att["source_timestamp"] - time.time_ns()) < 600e9
    assert len(att["source_gid"]) == 16
    # zenoh-ext's own deserializer, and zenoh-ros2-sdk's reader, read the same three values
    import zenoh
    from zenoh.ext import Int64, z_deserialize
    from zenoh_ros2_sdk.attachment import Attachment

    assert z_deserialize(tuple[Int64, Int64, bytes], zenoh.ZBytes(attachment)) == \
        (att["sequence_number"], att["source_timestamp"], att["source_gid"])
    theirs = Attachment.from_bytes(attachment)
    assert (theirs.sequence_id, theirs.timestamp_ns, theirs.gid) == \
        (att["sequence_number"], att["source_timestamp"], att["source_gid"])


def test_ros2_string_commands_reach_the_robot_command_key_and_others_are_dropped(ros_side):
    session, endpoint = ros_side
    params = {"connect": [endpoint], "domain_id": 7, "command_key": "weldseam/z/robot/command"}
    received = []
    sub = session.declare_subscriber("weldseam/z/robot/command", lambda s: received.append(s.payload.to_bytes()))
    from weldseam.graph.message import decode

    with NodeHarness(Ros2Topics, name="ros2", params=params) as h:
        ms = wait_for(lambda: [t for t in map(parse_token, tokens(session))
                               if t["kind"] == "MS" and t["topic"] == "/weldseam/command"], what="command token")[0]
        assert f"{ms['type']}/{ms['hash']}" == STRING_KEY_TAIL
        pub = session.declare_publisher(f"7/weldseam/command/{STRING_KEY_TAIL}")
        wait_for(lambda: pub.matching_status.matching, what="the node's command subscription")
        for text in ("stop", "launch the torch", "home"):
            pub.put(bytes(typestore().serialize_cdr(string(text), "std_msgs/msg/String")))
        wait_for(lambda: len(received) >= 2, what="two forwarded commands")
        assert any("launch the torch" in line for line in h.logs)
    sub.undeclare()
    assert [decode(b).meta["command"] for b in received] == ["stop", "home"]


def test_only_operators_command_the_robot_through_ros2_under_the_shipped_acl(tmp_path):
    import json

    from graph_support import secure_cell, secure_session, start_router, unique_prefix
    from weldseam.graph.message import decode

    port = free_port()
    prefix = unique_prefix("ros2acl")
    endpoint = f"tls/localhost:{port}"
    cell = secure_cell(tmp_path, prefix=prefix, connect=endpoint, san="DNS:localhost,IP:127.0.0.1")
    secure = cell["secure"]
    node_config = tmp_path / "ros2_node.json5"  # the node logs in as an operator, as the README says
    node_config.write_text(json.dumps({
        "mode": "client", "connect": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": {"root_ca_certificate": str(secure / "ca.pem")}},
                      "auth": {"usrpwd": {"user": "operator", "password": (secure / "operator.pw").read_text().strip()}}}}))
    router = start_router(port, config=str(cell["router"]), proto="tls")
    sessions = []
    try:
        robot = secure_session(endpoint, secure, "robot")
        vision = secure_session(endpoint, secure, "vision")
        operator = secure_session(endpoint, secure, "operator")
        sessions += [robot, vision, operator]
        received = []
        robot.declare_subscriber(f"{prefix}/robot/command", lambda s: received.append(s.payload.to_bytes()))
        params = {"config": str(node_config), "connect": [], "domain_id": 0, "command_key": f"{prefix}/robot/command"}
        with NodeHarness(Ros2Topics, name="ros2", params=params):
            key = f"0/weldseam/command/{STRING_KEY_TAIL}"
            op = operator.declare_publisher(key)
            wait_for(lambda: op.matching_status.matching, what="the node's command subscription, through the ACL")
            vision.put(key, bytes(typestore().serialize_cdr(string("start"), "std_msgs/msg/String")))
            op.put(bytes(typestore().serialize_cdr(string("stop"), "std_msgs/msg/String")))
            wait_for(lambda: received, what="the operator's command at the robot")
            vision.put(key, bytes(typestore().serialize_cdr(string("resume"), "std_msgs/msg/String")))
            op.put(bytes(typestore().serialize_cdr(string("home"), "std_msgs/msg/String")))
            wait_for(lambda: len(received) >= 2, what="the operator's second command")
    finally:
        for s in sessions:
            s.close()
        router.terminate()
    assert [decode(b).meta["command"] for b in received] == ["stop", "home"]
