"""rmw_zenoh's mapping of ROS 2 topics onto Zenoh, so ROS 2 (``RMW_IMPLEMENTATION=rmw_zenoh_cpp``)
sees weldseam's topics with no bridge process.

From rmw_zenoh's design document (``docs/design.md`` of ros2/rmw_zenoh):

* a topic's data key expression is ``<domain_id>/<topic name without the leading slash,
  slashes kept>/<DDS type name>/<type hash>``, e.g.
  ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74...``;
* the graph (``ros2 node list``, ``ros2 topic list``) is built from liveliness tokens
  ``@ros2_lv/<domain>/<session zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/
  <node name>[/<topic>/<type>/<hash>/<qos>]``, kind ``NN`` (node), ``MP`` (publisher),
  ``MS`` (subscription), with ``/`` inside names replaced by ``%`` and empty parts ``%``;
* payloads are CDR with its 4-byte encapsulation header (``00 01 00 00``: little-endian);
* every sample has an attachment: sequence number (int64), source timestamp (int64 ns) and
  source GID (16 bytes) in Zenoh's own serialization (zenoh-ext: integers little-endian, the
  GID as a byte sequence: a LEB128 length, 16, then the bytes): 33 bytes.

Checked (``tests/test_ros2_zenoh.py``): the RIHS01 hashes (rosbags' ``hash_rihs01``;
``std_msgs/msg/String`` gives the design document's ``RIHS01_df668c74...``); keys and tokens
against the design document's examples and against zenoh-ros2-sdk (ROBOTIS, PyPI), an
independent implementation of the same mapping, whose token builders, QoS codec,
attachment reader and ``ros2 topic list``-style discovery agree with ours. Not checked
against a running ROS 2 (none on this machine).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

LIVELINESS_PREFIX = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
EMPTY = "%"

# rmw QoS enum values (rmw/types.h)
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


def dds_type_name(ros_type: str) -> str:
    """``nav_msgs/msg/Path`` -> ``nav_msgs::msg::dds_::Path_`` (the name rmw_zenoh keys carry)."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def type_hash(ros_type: str) -> str:
    """``RIHS01_<64 hex>``: the ROS 2 type description hash (REP 2011) of a standard type."""
    from weldseam.recording.ros2_bag import typestore

    return typestore().hash_rihs01(ros_type)


def mangle(name: str) -> str:
    """A name inside a liveliness token: ``/`` -> ``%`` (so ``/a/b`` is ``%a%b``; empty is ``%``)."""
    return name.replace("/", "%") if name else EMPTY


def topic_key(domain_id: int, topic: str, ros_type: str) -> str:
    return f"{int(domain_id)}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash(ros_type)}"


def qos_string(*, reliability: int = RELIABLE, durability: int = VOLATILE, history: int = KEEP_LAST,
               depth: int = 10) -> str:
    """The QoS part of a token: ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:
    <lifespan s>,<ns>:<liveliness>,<lease s>,<ns>``, each value left empty where it is the
    rmw default (reliable, volatile, keep last, no deadline, lifespan or lease, automatic
    liveliness) except the depth of a keep-last history: default QoS is ``::,10:,:,:,,``,
    depth 7 ``::,7:,:,:,,`` (the design document's example)."""
    def given(value: int, default: int) -> str:
        return "" if value == default else str(int(value))

    depth_part = str(int(depth)) if history == KEEP_LAST else ""
    return f"{given(reliability, RELIABLE)}:{given(durability, VOLATILE)}:{given(history, KEEP_LAST)},{depth_part}:,:,:,,"


@dataclass(frozen=True)
class RosNode:
    """Who publishes: a Zenoh session (its zid) and the ROS node we present."""

    domain_id: int
    zid: str
    node_id: int = 0
    namespace: str = "/"
    name: str = "weldseam"
    enclave: str = "/"

    def _head(self, entity_id: int, kind: str) -> str:
        return "/".join([LIVELINESS_PREFIX, str(self.domain_id), self.zid, str(self.node_id), str(entity_id), kind,
                         mangle("" if self.enclave == "/" else self.enclave),
                         mangle("" if self.namespace == "/" else self.namespace), self.name])

    def node_token(self) -> str:
        return self._head(self.node_id, NODE)

    def entity_token(self, entity_id: int, kind: str, topic: str, ros_type: str, qos: str) -> str:
        fq = topic if topic.startswith("/") else "/" + topic
        return "/".join([self._head(entity_id, kind), mangle(fq), dds_type_name(ros_type), type_hash(ros_type), qos])

    def gid(self, entity_id: int) -> bytes:
        """16 bytes unique to this entity (rmw_zenoh hashes the entity's identity the same way)."""
        return hashlib.sha256(f"{self.zid}/{self.node_id}/{entity_id}".encode()).digest()[:16]


def _leb128(n: int) -> bytes:
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def attachment(sequence_number: int, source_timestamp_ns: int, source_gid: bytes) -> bytes:
    """The attachment rmw_zenoh reads from every sample (see the module notes)."""
    if len(source_gid) != 16:
        raise ValueError("source_gid must be 16 bytes")
    return (struct.pack("<q", int(sequence_number)) + struct.pack("<q", int(source_timestamp_ns))
            + _leb128(len(source_gid)) + bytes(source_gid))
