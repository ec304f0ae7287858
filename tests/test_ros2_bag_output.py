"""``weldseam record --profile ros2`` over real Zenoh; the bag checked by two readers we did not write
(rosbags and Foxglove's mcap-ros2-support); and a bag written by rosbags fed to ``extract``."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from _recording_helpers import free_port, read_line_starting, wait_for, zenoh_config
from _ros2_helpers import pointcloud2, typestore, write_bag
from helpers import REPO, run_cli
from weldseam.graph.message import Message, encode

CELL = "ros2out"
CALIBRATION = REPO / "graph" / "cells" / "sim_calibration.json"


def frame_message(i: int) -> Message:
    rng = np.random.default_rng(i)
    pts = (rng.random((6, 8, 3)) + [0, 0, 0.5]).astype(np.float32)
    pts[0, 1] = np.nan
    return Message("weldseam/frame", stamp=10**18 + i * 10**8, seq=i, frame_id="camera", arrays={"points": pts},
                   meta={"intrinsics": {"width": 8, "height": 6, "fx": 9.0, "fy": 9.5, "cx": 3.5, "cy": 2.5}})


def seam_message(i: int) -> Message:
    t = np.linspace(0, 1, 7)
    path = np.stack([t * 0.1, np.sin(t + i) * 0.01, 0.5 + 0 * t], axis=1).astype(np.float32)
    torch = np.stack([0 * t, -np.sin(t), -np.cos(t)], axis=1).astype(np.float32)
    return Message("weldseam/seam", stamp=10**18 + i * 10**8, seq=i, frame_id="camera",
                   arrays={"path": path, "torch_dir": torch, "seam_points": path[::2] + np.float32(0.001)},
                   meta={"status": "ok"})


def state_message(i: int) -> Message:
    return Message("weldseam/robot_state", stamp=10**18 + i * 10**8, seq=i, frame_id="robot_base",
                   arrays={"position": np.array([0.4, 0.01 * i, 0.3]), "tool_dir": np.array([0.0, 0.0, -1.0]),
                           "joints": np.array([0.1, 0.2, 0.3, 0.4, 0.5 + i])}, meta={"phase": "idle"})


def rotate_x_axis(q) -> np.ndarray:
    """Where a unit quaternion (x, y, z, w) takes the x axis (the rotation matrix's first column)."""
    x, y, z, w = q
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])


def cloud_xyz(msg) -> np.ndarray:
    """x y z of a decoded PointCloud2 from its fields (either reader's message object)."""
    off = {f.name: f.offset for f in msg.fields}
    dtype = np.dtype({"names": list("xyz"), "formats": ["<f4"] * 3, "offsets": [off[a] for a in "xyz"],
                      "itemsize": msg.point_step})
    cells = np.frombuffer(bytes(msg.data), dtype=dtype).reshape(msg.height, msg.width)
    return np.stack([cells[a] for a in "xyz"], axis=-1)


def readable_messages(folder) -> int:
    """Messages in the closed chunks of a bag still being written (the recorder closes one a second)."""
    from weldseam.recording.reader import Recording

    try:
        with Recording(next(folder.glob("*.mcap"))) as rec:
            return sum(1 for _ in rec.messages())
    except Exception:
        return 0


@pytest.fixture(scope="module")
def recorded_bag(tmp_path_factory):
    import zenoh

    out = tmp_path_factory.mktemp("rec") / "cell_bag"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sent = {"frame": [frame_message(i) for i in range(3)], "seam": [seam_message(i) for i in range(2)],
            "state": [state_message(i) for i in range(2)]}
    with zenoh.open(zenoh_config(listen=endpoint)) as session:
        proc = subprocess.Popen([sys.executable, "-m", "weldseam", "record", str(out), "--profile", "ros2",
                                 "--calibration", str(CALIBRATION), "--cell", CELL, "--connect", endpoint],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        read_line_starting(proc.stderr, "recording ")
        keys = {"frame": "camera/frame", "seam": "seam/seam", "state": "robot/state"}
        pubs = {k: session.declare_publisher(f"weldseam/{CELL}/{v}", congestion_control=zenoh.CongestionControl.BLOCK)
                for k, v in keys.items()}
        wait_for(lambda: all(p.matching_status.matching for p in pubs.values()), what="the recorder")
        for k, msgs in sent.items():
            for m in msgs:
                pubs[k].put(encode(m))
        wait_for(lambda: readable_messages(out) == 3 * 2 + 2 * 2 + 2 * 2 + 1, what="every message in the bag")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
    return out, sent


def test_rosbags_reads_the_recorded_bag_as_ros2_bag_info_would(recorded_bag):
    out, sent = recorded_bag
    ts = typestore()
    with Reader(out) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        got: dict[str, list] = {}
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic, []).append(ts.deserialize_cdr(raw, conn.msgtype))
        counts = {t: info.msgcount for t, info in reader.topics.items()}
    assert types == {
        "/camera/frame/points": "sensor_msgs/msg/PointCloud2", "/camera/frame/camera_info": "sensor_msgs/msg/CameraInfo",
        "/seam/seam/path": "nav_msgs/msg/Path", "/seam/seam/seam_points": "sensor_msgs/msg/PointCloud2",
        "/robot/state/pose": "geometry_msgs/msg/PoseStamped", "/robot/state/joints": "sensor_msgs/msg/JointState",
        "/tf_static": "tf2_msgs/msg/TFMessage"}
    assert counts["/camera/frame/points"] == 3 and counts["/seam/seam/path"] == 2 and counts["/tf_static"] == 1
    for m, ros in zip(sent["frame"], got["/camera/frame/points"]):
        assert (ros.height, ros.width) == (6, 8) and not ros.is_dense
        np.testing.assert_array_equal(cloud_xyz(ros), m.arrays["points"])
        assert ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec == m.stamp
    info = got["/camera/frame/camera_info"][0]
    assert list(info.k) == [9.0, 0, 3.5, 0, 9.5, 2.5, 0, 0, 1]
    for m, ros in zip(sent["seam"], got["/seam/seam/path"]):
        xyz = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in ros.poses])
        np.testing.assert_array_equal(xyz.astype(np.float32), m.arrays["path"])
        np.testing.assert_array_equal(xyz, m.arrays["path"].astype(np.float64))
        for p, d in zip(ros.poses, m.arrays["torch_dir"]):
            o = p.pose.orientation
            np.testing.assert_allclose(rotate_x_axis((o.x, o.y, o.z, o.w)), d / np.linalg.norm(d), atol=1e-6)
    for m, ros in zip(sent["seam"], got["/seam/seam/seam_points"]):
        np.testing.assert_array_equal(cloud_xyz(ros).reshape(-1, 3), m.arrays["seam_points"])
    for m, ros in zip(sent["state"], got["/robot/state/joints"]):
        np.testing.assert_array_equal(ros.position, m.arrays["joints"])
        assert list(ros.name) == [f"joint_{i}" for i in range(1, 6)]
    pose = got["/robot/state/pose"][1].pose
    assert (pose.position.x, pose.position.y, pose.position.z) == (0.4, 0.01, 0.3)
    o = pose.orientation
    np.testing.assert_allclose(rotate_x_axis((o.x, o.y, o.z, o.w)), [0, 0, -1], atol=1e-9)

    # the static transform maps camera points where the calibration model does (up to its non-rigid part)
    from weldseam.calib import load_model

    tf = got["/tf_static"][0].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("robot_base", "camera")
    q = tf.transform.rotation
    x, y, z, w = q.x, q.y, q.z, q.w
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    trans = np.array([tf.transform.translation.x, tf.transform.translation.y, tf.transform.translation.z])
    cam = np.array([[0.0, 0.0, 0.9], [0.1, -0.05, 1.0], [-0.1, 0.05, 1.1]])
    np.testing.assert_allclose(cam @ rot.T + trans, load_model(CALIBRATION).apply(cam), atol=0.005)


def test_mcap_ros2_support_decodes_the_same_arrays(recorded_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, sent = recorded_bag
    (mcap_file,) = out.glob("*.mcap")
    got: dict[str, list] = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _, ros_msg in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            got.setdefault(channel.topic, []).append(ros_msg)
    for m, ros in zip(sent["frame"], got["/camera/frame/points"], strict=True):
        np.testing.assert_array_equal(cloud_xyz(ros), m.arrays["points"])
    for m, ros in zip(sent["seam"], got["/seam/seam/path"], strict=True):
        xyz = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in ros.poses])
        np.testing.assert_array_equal(xyz, m.arrays["path"].astype(np.float64))
    assert len(got["/tf_static"]) == 1


def test_weldseam_reads_its_own_ros2_bag_back(recorded_bag):
    from weldseam.cloud import read_cloud

    out, sent = recorded_bag
    res = run_cli("info", out)
    assert res.returncode == 0 and "/camera/frame/points" in res.stdout
    # seam points are PointCloud2 too; the bag says which topic holds the camera's frames
    (mcap_file,) = out.glob("*.mcap")
    for bag in (out, mcap_file):
        np.testing.assert_array_equal(read_cloud(bag, frame=2).points, sent["frame"][2].arrays["points"])


def test_a_bag_written_by_rosbags_gives_the_same_seam_as_the_pcd_of_the_frame(tmp_path):
    import json

    from pypcd4 import PointCloud

    assert run_cli("sim", "scene", "--family", "paper_straight", "--seed", "1", "--out", tmp_path / "x.pcd").returncode == 0
    pc = PointCloud.from_path(tmp_path / "x.pcd")
    xyz = pc.numpy(("x", "y", "z")).astype(np.float32).reshape(pc.metadata.height, pc.metadata.width, 3)
    write_bag(tmp_path / "bag", [("/kinect/points", 10**9, pointcloud2(xyz, offsets=(0, 4, 8), point_step=16,
                                                                     big_endian=True))])
    for src, out in ((tmp_path / "x.pcd", "pcd.json"), (tmp_path / "bag", "bag.json")):
        res = run_cli("extract", src, "--out", tmp_path / out)
        assert res.returncode == 0, res.stderr
    pcd, bag = (json.loads((tmp_path / n).read_text()) for n in ("pcd.json", "bag.json"))
    assert pcd["status"] == "ok" and len(pcd["path"]) > 10
    assert bag["path"] == pcd["path"] and bag["seam_points"] == pcd["seam_points"]


def test_the_recorder_node_writes_a_ros2_bag_too(tmp_path):
    from weldseam.graph.testing import NodeHarness
    from weldseam.nodes.recorder import Recorder

    frames = [frame_message(i) for i in range(3)]
    with NodeHarness(Recorder, name="rec", params={"path": str(tmp_path / "bag-{time}"), "profile": "ros2"}) as h:
        for f in frames:
            h.send("frame", f)
        wait_for(lambda: h.io.stats(drain=False)["inputs"]["frame"]["consumed"] == 3, what="the frames")
    (bag,) = tmp_path.glob("bag-*")
    ts = typestore()
    with Reader(bag) as reader:
        clouds = [ts.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/test/rec/in/frame/points"]
    assert len(clouds) == 3
    for f, ros in zip(frames, clouds):
        np.testing.assert_array_equal(cloud_xyz(ros), f.arrays["points"])


def test_the_foxglove_layout_shows_topics_that_the_recordings_hold(recorded_bag, tmp_path):
    """Every topic the shipped layout names is written by one of the two profiles (a renamed
    topic would leave a panel empty), and every panel of the layout tree is configured."""
    import json

    from mcap.reader import make_reader

    from weldseam.recording.writer import RecordingWriter

    out, sent = recorded_bag
    layout = json.loads((REPO / "docs" / "foxglove" / "weldseam.json").read_text())
    with Reader(out) as reader:
        topics = {c.topic for c in reader.connections}
    with RecordingWriter(tmp_path / "fox.mcap") as w:
        for key, topic in (("frame", "/camera/frame"), ("seam", "/seam/seam"), ("state", "/robot/state")):
            for m in sent[key]:
                w.write_graph_message(topic, m)
    with open(tmp_path / "fox.mcap", "rb") as f:
        topics |= {c.topic for c in make_reader(f).get_summary().channels.values()}

    def panels(node):
        return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])

    assert set(panels(layout["layout"])) <= set(layout["configById"])
    cfg = layout["configById"]
    named = set(cfg["3D!weldseam"]["topics"]) | {cfg["Image!depth"]["imageMode"]["imageTopic"],
                                                  cfg["Image!depth"]["imageMode"]["calibrationTopic"],
                                                  cfg["RawMessages!joints"]["topicPath"]}
    named |= {p["value"].split(".")[0] for p in cfg["Plot!robot"]["paths"]}
    assert named <= topics, named - topics
