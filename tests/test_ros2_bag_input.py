"""ROS 2 bags as input: bags written by rosbags (not weldseam) read by info, extract and replay."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from _recording_helpers import cli, free_port, wait_for, zenoh_config
from _ros2_helpers import (FLOAT32, UINT8, UINT32, back_project, camera_info, depth_image, pointcloud2, string,
                           write_bag)
from weldseam.cloud import read_cloud


def grid_points(h: int, w: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = np.stack(np.meshgrid(np.linspace(-0.2, 0.2, w), np.linspace(-0.1, 0.1, h)), axis=-1)
    pts = np.concatenate([pts, 0.8 + 0.01 * rng.random((h, w, 1))], axis=-1).astype(np.float32)
    pts[rng.random((h, w)) < 0.1] = np.nan  # is_dense false: invalid pixels
    return pts


LAYOUTS = {
    # x y z, an intensity between them and padding to 32 bytes (what many lidar drivers send)
    "padded little-endian": dict(offsets=(0, 4, 8), point_step=32, extra_fields=(("intensity", 16, FLOAT32, 7.5),)),
    # fields out of order, PCL's packed rgb, row padding, big-endian data
    "big-endian with row padding": dict(offsets=(8, 0, 4), point_step=20, row_pad=12, big_endian=True,
                                        extra_fields=(("rgb", 12, UINT32, 0x00A01020),)),
    "uint8 ring field": dict(offsets=(4, 8, 12), point_step=17, extra_fields=(("ring", 16, UINT8, 3),)),
}


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("organized", [True, False], ids=["organized", "unorganized"])
def test_pointcloud2_layouts_read_back_to_the_same_points(tmp_path, layout, organized):
    pts = grid_points(6, 9)
    sent = pts if organized else pts.reshape(-1, 3)
    write_bag(tmp_path / "bag", [("/camera/points", 10, pointcloud2(sent, **LAYOUTS[layout]))])
    frame = read_cloud(tmp_path / "bag")
    assert frame.points.shape == sent.shape
    np.testing.assert_array_equal(frame.points, sent)  # NaN where NaN, bit-exact elsewhere
    if "rgb" in layout:
        assert frame.colors is not None and tuple(frame.colors.reshape(-1, 3)[0]) == (0xA0, 0x10, 0x20)


@pytest.mark.parametrize("encoding,big_endian", [("16UC1", False), ("32FC1", True)])
def test_depth_image_with_row_padding_is_back_projected_with_its_camera_info(tmp_path, encoding, big_endian):
    h, w, fx, fy, cx, cy = 5, 7, 50.0, 52.0, 3.2, 2.1
    mm = np.arange(h * w, dtype=np.uint16).reshape(h, w) * 3 + 600
    mm[1, 2] = 0  # no return
    depth = mm if encoding == "16UC1" else (mm / 1000.0).astype(np.float32)
    write_bag(tmp_path / "bag", [
        # another camera's info first: the image must use the one in its own namespace
        ("/other/camera_info", 1, camera_info(w, h, 10.0, 10.0, 0.0, 0.0)),
        ("/cam/depth/camera_info", 2, camera_info(w, h, fx, fy, cx, cy)),
        ("/cam/depth/image_rect_raw", 3, depth_image(depth, encoding, row_pad=6, big_endian=big_endian)),
    ])
    frame = read_cloud(tmp_path / "bag")
    expected = back_project(mm / 1000.0, fx, fy, cx, cy)
    np.testing.assert_allclose(frame.points, expected, rtol=1e-6, atol=1e-7)
    assert (frame.intrinsics.fx, frame.intrinsics.fy, frame.intrinsics.cx, frame.intrinsics.cy) == (fx, fy, cx, cy)


def test_topic_chooses_among_several_and_no_frame_topic_is_one_line(tmp_path):
    a, b = grid_points(4, 5, seed=1), grid_points(4, 5, seed=2)
    write_bag(tmp_path / "two", [("/left/points", 1, pointcloud2(a)), ("/right/points", 2, pointcloud2(b))])
    res = cli("info", tmp_path / "two")
    assert res.returncode == 0 and "/left/points" in res.stdout and "/right/points" in res.stdout
    np.testing.assert_array_equal(read_cloud(tmp_path / "two", topic="/right/points").points, b)
    res = cli("extract", tmp_path / "two", "--out", tmp_path / "r.json")
    assert res.returncode == 2 and "--topic" in res.stderr and "/left/points" in res.stderr
    write_bag(tmp_path / "chat", [("/chatter", 1, string("hello")), ("/rosout_like", 2, string("x"))])
    res = cli("extract", tmp_path / "chat", "--out", tmp_path / "r.json")
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:")
    assert "/chatter" in lines[0] and "/rosout_like" in lines[0] and "std_msgs/msg/String" in lines[0]
    assert not (tmp_path / "r.json").exists()


def test_a_truncated_bag_gives_what_is_readable_and_says_where_it_stops(tmp_path):
    from mcap.reader import make_reader

    frames = [grid_points(120, 160, seed=i) for i in range(5)]  # 307 kB each: two 1 MiB chunks
    write_bag(tmp_path / "bag", [("/camera/points", (i + 1) * 10**8, pointcloud2(p, point_step=16))
                                 for i, p in enumerate(frames)])
    mcap_file = tmp_path / "bag" / "bag.mcap"
    with open(mcap_file, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) == 2
    last = chunks[-1]
    os.truncate(mcap_file, last.chunk_start_offset + last.chunk_length // 2)

    res = cli("info", tmp_path / "bag", "--json", tmp_path / "info.json")
    assert res.returncode == 0 and "readable only in part" in res.stdout
    assert json.loads((tmp_path / "info.json").read_text())["complete"] is False
    np.testing.assert_array_equal(read_cloud(tmp_path / "bag", frame=3).points, frames[3])
    res = cli("extract", tmp_path / "bag", "--frame", "4", "--out", tmp_path / "r.json")
    assert res.returncode == 2 and "holds 4 frames" in res.stderr and "readable only in part" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_replay_publishes_the_bags_frames_into_the_graph(tmp_path):
    import zenoh

    from weldseam.graph.message import decode

    frames = [grid_points(8, 10, seed=i) for i in range(3)]
    write_bag(tmp_path / "bag", [("/cam/points", 10**9 + i * 10**7, pointcloud2(p, stamp_ns=5 + i))
                                 for i, p in enumerate(frames)] + [("/chatter", 10**9, string("not a frame"))])
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got = []
    with zenoh.open(zenoh_config(listen=endpoint)) as session:
        sub = session.declare_subscriber("weldseam/r2/camera/frame", lambda s: got.append(s.payload.to_bytes()))
        res = cli("replay", tmp_path / "bag", "--cell", "r2", "--connect", endpoint, "--wait", "30", "--rate", "0")
        assert res.returncode == 0, res.stderr
        wait_for(lambda: len(got) == 3, what="three replayed frames")
        sub.undeclare()
    msgs = [decode(b, copy=True) for b in got]
    assert [m.stamp for m in msgs] == [5, 6, 7]
    for m, p in zip(msgs, frames):
        assert m.encoding == "weldseam/frame"
        np.testing.assert_array_equal(m.arrays["points"], p)


def test_the_replay_node_is_a_camera_playing_a_ros2_bag(tmp_path):
    from weldseam.graph.testing import NodeHarness
    from weldseam.nodes.replay import Replay

    frames = [grid_points(8, 10, seed=i) for i in range(2)]
    write_bag(tmp_path / "bag", [("/cam/points", 10**9 + i * 10**7, pointcloud2(p, stamp_ns=40 + i))
                                 for i, p in enumerate(frames)])
    with NodeHarness(Replay, params={"path": str(tmp_path / "bag"), "rate": 0, "start_delay_s": 0}) as h:
        got = [h.recv("frame", timeout=30) for _ in frames]
    assert [m.stamp for m in got] == [40, 41]
    for m, p in zip(got, frames):
        np.testing.assert_array_equal(m.arrays["points"], p)


def test_a_sqlite3_bag_folder_is_read_too(tmp_path):
    from rosbags.rosbag2 import Writer

    from _ros2_helpers import typestore

    pts = grid_points(4, 6, seed=3)
    ts = typestore()
    with Writer(tmp_path / "bag", version=8) as w:  # rosbags' default storage: sqlite3, as Humble records
        c = w.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        w.write(c, 5, ts.serialize_cdr(pointcloud2(pts), "sensor_msgs/msg/PointCloud2"))
    assert (tmp_path / "bag" / "bag.db3").exists()
    np.testing.assert_array_equal(read_cloud(tmp_path / "bag").points, pts)
