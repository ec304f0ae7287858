"""ros2_topics: the cell's seam, frames and robot state as ROS 2 topics over rmw_zenoh, and an
operator's ``std_msgs/String`` command back to the robot. No bridge process: ROS 2 nodes
running ``rmw_zenoh_cpp`` on the same Zenoh network see these topics directly.

Graph file::

    [[nodes]]
    name = "ros2"
    node = "ros2_topics"
    params = { connect = ["tcp/127.0.0.1:7447"] }      # rmw_zenohd, the ROS 2 side's router
    inputs = { frame = "camera", seam = "seam", state = { from = "robot/state", qos = "latest" } }

Each input (all optional, ``latest``) is published under ``<namespace>/<port>`` with the
types of :mod:`weldseam.recording.ros2_encode`: ``/weldseam/seam/path`` (``nav_msgs/msg/Path``),
``/weldseam/seam/seam_points`` and ``/weldseam/frame/points`` (``sensor_msgs/msg/PointCloud2``),
``/weldseam/frame/camera_info``, ``/weldseam/state/pose`` (``geometry_msgs/msg/PoseStamped``),
``/weldseam/state/joints`` (``sensor_msgs/msg/JointState``). Keys, CDR payloads, attachments
and liveliness tokens follow rmw_zenoh's mapping (:mod:`weldseam.recording.rmw_zenoh`); a
topic appears in ``ros2 topic list`` with its first message.

Commands: a ``std_msgs/msg/String`` on ``<namespace>/command`` (``stop``, ``resume``, ``home``,
``start``; anything else is logged and dropped) is put as a ``weldseam/command`` message on
``command_key`` (default ``weldseam/<cell>/robot/command``, the robot's command input) by
this node's own Zenoh session, so the router's access-control list decides about both keys
in the same rule: the shipped ``graph/cells/secure/router.json5`` lets only the ``operator``
user put on either, and this node's session must log in as an operator (``config``) to
forward anything. ``commands = false`` declares no command subscription at all.

Parameters: ``connect`` (``["tcp/127.0.0.1:7447"]``: where ``rmw_zenohd`` listens by default),
``listen`` ([]), ``config`` (a Zenoh JSON5 file: TLS, user/password), ``domain_id``
(``$ROS_DOMAIN_ID`` or 0), ``namespace`` ("/weldseam"), ``node_name`` ("weldseam"),
``frame_rate_hz`` (5: clouds are megabytes; 0 = every frame), ``commands`` (true),
``command_key``.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

from weldseam.graph import FatalNodeError, Message, Node, NodeIO, undeclare_all
from weldseam.recording.schemas import TAP_PORTS

STRING = "std_msgs/msg/String"
COMMANDS = ("stop", "resume", "home", "start")


class Ros2Topics(Node):
    inputs = {port: "latest" for port in TAP_PORTS}
    optional_inputs = TAP_PORTS

    def __init__(self, connect: list[str] | None = None, listen: list[str] | None = None, config: str | None = None,
                 domain_id: int | None = None, namespace: str = "/weldseam", node_name: str = "weldseam",
                 frame_rate_hz: float = 5.0, commands: bool = True, command_key: str | None = None):
        super().__init__(namespace=namespace)
        self.connect = list(["tcp/127.0.0.1:7447"] if connect is None else connect)
        self.listen = list(listen or [])
        self.config = config
        try:
            self.domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0") if domain_id is None else domain_id)
        except ValueError:
            raise FatalNodeError(f"ros2_topics: ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID')!r} is not a number") \
                from None
        if not 0 <= self.domain_id <= 232:
            raise FatalNodeError(f"ros2_topics: domain_id {self.domain_id} must be 0..232")
        if not namespace.startswith("/") or "//" in namespace or (len(namespace) > 1 and namespace.endswith("/")):
            raise FatalNodeError(f"ros2_topics: namespace {namespace!r} must be absolute, like /weldseam")
        self.namespace = namespace
        self.node_name = node_name
        self.min_frame_gap_ns = int(1e9 / frame_rate_hz) if frame_rate_hz and frame_rate_hz > 0 else 0
        self.commands = bool(commands)
        self.command_key = command_key
        self.session = None
        self._lock = threading.Lock()
        self._publishers: dict[str, tuple[Any, Any, int]] = {}   # ros topic -> (publisher, token, entity id)
        self._seq: dict[str, int] = {}
        self._tokens: list[Any] = []
        self._last_frame_ns: dict[str, int] = {}
        self._next_entity = 1
        self._io: NodeIO | None = None
        self.forwarded = 0

    def start(self, io: NodeIO) -> None:
        from weldseam.errors import InputError
        from weldseam.recording import open_session
        from weldseam.recording.rmw_zenoh import RosNode

        self._io = io
        keys = [v["key"] for v in io.stats(drain=False)["inputs"].values()]
        cells = sorted({k.split("/")[1] for k in keys if k.startswith("weldseam/") and k.count("/") >= 2})
        if self.commands and self.command_key is None:
            if len(cells) != 1:
                raise FatalNodeError("ros2_topics: cannot tell the cell from the inputs; set command_key "
                                     "(e.g. weldseam/<cell>/robot/command) or commands = false")
            self.command_key = f"weldseam/{cells[0]}/robot/command"
        try:
            self.session = open_session(self.config, connect=self.connect, listen=self.listen)
        except InputError as exc:
            raise FatalNodeError(f"ros2_topics: {exc}") from None
        self.ros = RosNode(self.domain_id, str(self.session.info.zid()), namespace=self.namespace, name=self.node_name)
        liveliness = self.session.liveliness()
        self._tokens.append(liveliness.declare_token(self.ros.node_token()))
        if self.commands:
            self._declare_command_subscription()
        io.log(f"ROS 2 node {self.namespace.rstrip('/')}/{self.node_name} on domain {self.domain_id} "
               f"(rmw_zenoh mapping) via {', '.join(self.connect + self.listen) or 'the Zenoh config'}")

    # -- cell -> ROS 2 ----------------------------------------------------------------

    def _publisher(self, topic: str, ros_type: str):
        from weldseam.recording import rmw_zenoh as rz

        with self._lock:
            entry = self._publishers.get(topic)
            if entry is None:
                eid, self._next_entity = self._next_entity, self._next_entity + 1
                pub = self.session.declare_publisher(rz.topic_key(self.domain_id, topic, ros_type))
                token = self.session.liveliness().declare_token(
                    self.ros.entity_token(eid, rz.PUBLISHER, topic, ros_type, rz.qos_string()))
                entry = self._publishers[topic] = (pub, token, eid)
            return entry

    def on_input(self, port: str, msg: Message, io: NodeIO) -> None:
        from weldseam.recording import rmw_zenoh as rz
        from weldseam.recording.ros2_bag import typestore
        from weldseam.recording.ros2_encode import message_to_ros

        if port == "frame" and self.min_frame_gap_ns:
            now = time.monotonic_ns()
            if now - self._last_frame_ns.get(port, -self.min_frame_gap_ns) < self.min_frame_gap_ns:
                return
            self._last_frame_ns[port] = now
        for topic, ros_type, ros_msg in message_to_ros(f"{self.namespace.rstrip('/')}/{port}", msg):
            pub, _, eid = self._publisher(topic, ros_type)
            seq = self._seq[topic] = self._seq.get(topic, 0) + 1
            payload = bytes(typestore().serialize_cdr(ros_msg, ros_type))
            pub.put(payload, attachment=rz.attachment(seq, time.time_ns(), self.ros.gid(eid)))

    # -- ROS 2 -> cell ----------------------------------------------------------------

    def _declare_command_subscription(self) -> None:
        import zenoh

        from weldseam.recording import rmw_zenoh as rz

        topic = f"{self.namespace.rstrip('/')}/command"
        eid, self._next_entity = self._next_entity, self._next_entity + 1
        self._command_pub = self.session.declare_publisher(self.command_key,
                                                           congestion_control=zenoh.CongestionControl.BLOCK)
        self._command_sub = self.session.declare_subscriber(rz.topic_key(self.domain_id, topic, STRING),
                                                            self._on_command)
        self._tokens.append(self.session.liveliness().declare_token(
            self.ros.entity_token(eid, rz.SUBSCRIPTION, topic, STRING, rz.qos_string())))

    def _on_command(self, sample: Any) -> None:
        from weldseam.errors import InputError
        from weldseam.graph.message import encode
        from weldseam.recording.ros2_bag import BagMessage

        try:
            text = BagMessage("command", STRING, 0, sample.payload.to_bytes()).decode().data.strip()
        except InputError as exc:
            self._io.log(f"dropped a command that is not a std_msgs/String ({exc})")
            return
        if text not in COMMANDS:
            self._io.log(f"dropped ROS 2 command {text[:40]!r} (not one of {', '.join(COMMANDS)})")
            return
        self._command_pub.put(encode(Message("weldseam/command", stamp=time.time_ns(), frame_id="",
                                             meta={"command": text, "source": "ros2"})))
        self.forwarded += 1
        self._io.log(f"ROS 2 command {text!r} -> {self.command_key}")

    def stop(self) -> None:
        undeclare_all(self._tokens + [t for _, t, _ in self._publishers.values()])
        if self.session is not None:
            self.session.close()
            self.session = None
