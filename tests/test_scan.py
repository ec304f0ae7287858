"""Merged scans in a world frame (issue 14): `sim scan`, `extract` over the support plane, formats, options.

Files are written here byte by byte (PCD ascii / binary with extra fields, PLY), as
other tools write them; the seam is checked against the simulator's ground truth
with scipy's KD-tree, not with the pipeline's own geometry.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from weldseam.cli import main

SMALL_SCAN = dict(views=5, crop=0.3, voxel=0.002, clutter=0)


@pytest.fixture(scope="module")
def plates_scan():
    from weldseam.sim import render_scan

    return render_scan("plates_straight", seed=3, **SMALL_SCAN)


def truth_samples(truth, visible_only: bool = True) -> np.ndarray:
    parts = [s.centerline[s.visible] if visible_only else s.centerline for s in truth.seams]
    return np.concatenate(parts)


def assert_seam_matches(path: np.ndarray, truth, max_median_mm: float = 3.0, min_cover: float = 0.8) -> None:
    """The path lies on the true centre line and follows most of its visible length."""
    line = truth_samples(truth, visible_only=False)
    d_path, _ = cKDTree(line).query(path)
    assert np.median(d_path) * 1000 <= max_median_mm, np.median(d_path)
    d_truth, _ = cKDTree(path).query(truth_samples(truth))
    assert (d_truth < 0.005).mean() >= min_cover, (d_truth < 0.005).mean()


def write_pcd_with_extras(path, points: np.ndarray, encoding: str, viewpoint: str = "0 0 0 1 0 0 0") -> None:
    """A PCD as PCL's PointXYZRGBNormal writes it: x y z rgb normal_x normal_y normal_z curvature."""
    n = len(points)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 2 ** 24, n).astype(np.uint32)
    normals = np.tile(np.float32([0.0, 0.0, 1.0]), (n, 1))
    curvature = rng.uniform(0, 0.05, n).astype(np.float32)
    head = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
            "FIELDS x y z rgb normal_x normal_y normal_z curvature\nSIZE 4 4 4 4 4 4 4 4\n"
            f"TYPE F F F {'U' if encoding == 'ascii' else 'F'} F F F F\nCOUNT 1 1 1 1 1 1 1 1\n"
            f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT {viewpoint}\nPOINTS {n}\nDATA {encoding}\n")
    if encoding == "ascii":
        rows = [f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {c} {q[0]:g} {q[1]:g} {q[2]:g} {k:.4f}"
                for p, c, q, k in zip(points, rgb, normals, curvature)]
        body = ("\n".join(rows) + "\n").encode()
    else:
        table = np.empty(n, dtype=[(f, "<f4") for f in ("x", "y", "z", "rgb", "nx", "ny", "nz", "curvature")])
        table["x"], table["y"], table["z"] = points[:, 0], points[:, 1], points[:, 2]
        table["rgb"] = rgb.view(np.float32)
        table["nx"], table["ny"], table["nz"] = normals.T
        table["curvature"] = curvature
        body = table.tobytes()
    with open(path, "wb") as f:
        f.write(head.encode() + body)


def write_binary_ply(path, points: np.ndarray) -> None:
    """A PLY as scanner software exports it: float xyz, normals, uchar colour, a float quality."""
    n = len(points)
    table = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"),
                               ("nz", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"), ("quality", "<f4")])
    table["x"], table["y"], table["z"] = points[:, 0], points[:, 1], points[:, 2]
    table["nz"], table["red"], table["quality"] = 1.0, 128, 0.5
    props = "".join(f"property {'uchar' if t == 'u1' else 'float'} {name}\n"
                    for name, (t, _) in ((k, (table.dtype[k].str[1:], 0)) for k in table.dtype.names))
    header = f"ply\nformat binary_little_endian 1.0\ncomment scanner export\nelement vertex {n}\n{props}end_header\n"
    with open(path, "wb") as f:
        f.write(header.encode() + table.tobytes())


def write_ascii_ply(path, points: np.ndarray) -> None:
    """An ASCII PLY as mesh tools export a point cloud: double xyz, uchar colour, an empty face element."""
    n = len(points)
    header = (f"ply\nformat ascii 1.0\ncomment exported point cloud\nelement vertex {n}\n"
              "property double x\nproperty double y\nproperty double z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\n"
              "element face 0\nproperty list uchar int vertex_indices\nend_header\n")
    rows = "\n".join(f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} 200 120 40" for p in points)
    with open(path, "w") as f:
        f.write(header + rows + "\n")


def extract(cloud, tmp_path, *options) -> dict:
    out = tmp_path / "result.json"
    assert main(["extract", str(cloud), "--out", str(out), *options]) == 0
    return json.loads(out.read_text())


def test_sim_scan_writes_an_unorganized_world_frame_cloud_and_its_truth(tmp_path):
    from pypcd4 import PointCloud

    out = tmp_path / "scan.pcd"
    assert main(["sim", "scan", "--family", "plates_curved", "--seed", "2", "--views", "2", "--crop", "0.25",
                 "--voxel", "0.003", "--clutter", "0", "--out", str(out)]) == 0
    header = out.read_bytes().split(b"DATA")[0].decode()
    assert "VIEWPOINT 0.0 0.0 0.0 1.0 0.0 0.0 0.0" in header or "VIEWPOINT 0 0 0 1 0 0 0" in header
    assert "HEIGHT 1\n" in header and "FIELDS x y z label" in header
    table = PointCloud.from_path(out).pc_data
    xyz = np.stack([table["x"], table["y"], table["z"]], axis=1).astype(np.float64)
    label = np.asarray(table["label"])
    # World frame: the table top is z = 0, the plates stand above it, nothing beyond the crop.
    assert np.abs(np.median(xyz[label == 1, 2])) < 0.002
    assert np.median(xyz[np.isin(label, (2, 3)), 2]) > 0.003
    truth = json.loads((tmp_path / "scan.gt.json").read_text())
    assert truth["camera_pose"]["frame"] == "world" and len(truth["camera_pose"]["views"]) == 2
    line = np.concatenate([np.asarray(s["centerline"])[np.asarray(s["visible"])] for s in truth["seams"]])
    assert len(line) > 100
    # The true seam runs between the two halves' points: both lie within the gap's reach of it.
    for half in (2, 3):
        d, _ = cKDTree(xyz[label == half]).query(line)
        assert np.median(d) < truth["gap_m"] / 2 + 0.006


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_extract_finds_the_seam_of_a_merged_scan_with_extra_pcd_fields(plates_scan, tmp_path, encoding):
    cloud = tmp_path / f"scan_{encoding}.pcd"
    write_pcd_with_extras(cloud, plates_scan.points, encoding)
    r = extract(cloud, tmp_path)
    assert r["status"] == "ok", r.get("reason")
    assert r["frame_id"] == "world" and r["view"]["kind"] == "support_plane"
    # The view's own confidence comes through (as a camera frame's result does).
    assert 0.4 <= r["confidence"] <= 1.0
    assert np.degrees(np.arccos(np.clip(np.asarray(r["view"]["up"]) @ [0, 0, 1], -1, 1))) < 2.0
    assert_seam_matches(np.asarray(r["path"]), plates_scan.truth)
    # Seam points are points of the scan, never invented ones (ascii keeps 6 decimals).
    d, _ = cKDTree(plates_scan.points).query(np.asarray(r["seam_points"]))
    assert d.max() < 2e-6


def test_extract_reads_a_ply_scan_and_returns_the_camera_frame_on_request(plates_scan, tmp_path):
    cloud = tmp_path / "scan.ply"
    write_binary_ply(cloud, plates_scan.points)
    world = extract(cloud, tmp_path)
    assert world["status"] == "ok" and world["view"]["kind"] == "support_plane"
    assert_seam_matches(np.asarray(world["path"]), plates_scan.truth)
    camera = extract(cloud, tmp_path, "--frame", "camera")
    assert camera["frame_id"] == "virtual_camera"
    pose = np.asarray(camera["view"]["camera_to_input"])
    back = np.asarray(camera["path"]) @ pose[:3, :3].T + pose[:3, 3]
    np.testing.assert_allclose(back, np.asarray(world["path"]), atol=1e-4)
    # In the virtual camera's frame the workpiece lies ahead (z forward), about half a metre away.
    assert 0.2 < np.median(np.asarray(camera["path"])[:, 2]) < 1.0


def test_extract_reads_an_ascii_ply_scan(plates_scan, tmp_path):
    cloud = tmp_path / "scan_ascii.ply"
    write_ascii_ply(cloud, plates_scan.points)
    r = extract(cloud, tmp_path)
    assert r["status"] == "ok" and r["view"]["kind"] == "support_plane" and r["frame_id"] == "world"
    assert_seam_matches(np.asarray(r["path"]), plates_scan.truth)
    d, _ = cKDTree(plates_scan.points).query(np.asarray(r["seam_points"]))
    assert d.max() < 2e-6


def test_a_tilted_robot_base_gives_the_table_normal_as_up(tmp_path):
    from weldseam.sim import render_scan

    tilt = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    base_to_world = np.eye(4)
    base_to_world[:3, :3] = tilt
    scan = render_scan("plates_curved", seed=5, base_to_world=base_to_world, **SMALL_SCAN)
    cloud = tmp_path / "tilted.pcd"
    write_pcd_with_extras(cloud, scan.points, "binary")
    r = extract(cloud, tmp_path)
    assert r["status"] == "ok", r.get("reason")
    table_normal_in_base = tilt.T @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(np.clip(np.asarray(r["view"]["up"]) @ table_normal_in_base, -1, 1))) < 2.0
    assert_seam_matches(np.asarray(r["path"]), scan.truth, min_cover=0.6)


def box_surface(lo, hi, step: float = 0.002) -> np.ndarray:
    """Points on the six faces of an axis-aligned box, ``step`` apart."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    faces = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        u = np.arange(lo[others[0]], hi[others[0]] + 1e-9, step)
        v = np.arange(lo[others[1]], hi[others[1]] + 1e-9, step)
        uu, vv = np.meshgrid(u, v)
        for value in (lo[axis], hi[axis]):
            f = np.empty((uu.size, 3))
            f[:, axis], f[:, others[0]], f[:, others[1]] = value, uu.ravel(), vv.ravel()
            faces.append(f)
    return np.concatenate(faces)


def test_a_part_in_a_fixture_without_a_table_is_found_with_up(plates_scan, tmp_path):
    """Only the plates and the two clamping jaws at their ends: no table in view."""
    halves = plates_scan.points[np.isin(plates_scan.labels, (2, 3))].astype(np.float64)
    lo, hi = halves.min(axis=0), halves.max(axis=0)
    centre = 0.5 * (lo + hi)
    # Jaws standing beyond the plates' ends along their longest horizontal extent.
    axis = int(np.argmax((hi - lo)[:2]))
    jaws = []
    for end in (lo[axis] - 0.03, hi[axis] + 0.005):
        jlo, jhi = centre - [0.04, 0.04, 0.0], centre + [0.04, 0.04, 0.0]
        jlo[axis], jhi[axis] = end, end + 0.025
        jlo[2], jhi[2] = -0.08, hi[2] + 0.015
        jaws.append(box_surface(jlo, jhi))
    noise = np.random.default_rng(1).normal(0, 5e-4, (sum(len(j) for j in jaws), 3))
    cloud_points = np.concatenate([halves, np.concatenate(jaws) + noise]).astype(np.float32)
    cloud = tmp_path / "fixture.pcd"
    write_pcd_with_extras(cloud, cloud_points, "binary")
    r = extract(cloud, tmp_path, "--up", "0,0,1")
    assert r["status"] == "ok", r.get("reason")
    assert r["view"]["up_source"] == "option"
    assert_seam_matches(np.asarray(r["path"]), plates_scan.truth, min_cover=0.6)


def test_two_separate_workpieces_are_both_reported(plates_scan, tmp_path):
    from weldseam.sim import render_scan

    other = render_scan("plates_curved", seed=4, **SMALL_SCAN)
    shift = np.array([0.65, 0.0, 0.0])
    points = np.concatenate([plates_scan.points, other.points + shift.astype(np.float32)])
    cloud = tmp_path / "two.pcd"
    write_pcd_with_extras(cloud, points, "binary")
    r = extract(cloud, tmp_path)
    assert r["status"] == "ok", r.get("reason")
    found = [w for w in r["workpieces"] if w["status"] == "ok"]
    assert len(found) >= 2 and sum(w["selected"] for w in r["workpieces"]) == 1
    lines = [truth_samples(plates_scan.truth, False), truth_samples(other.truth, False) + shift]
    matched = set()
    for w in found:
        medians = [np.median(cKDTree(line).query(np.asarray(w["path"]))[0]) for line in lines]
        if min(medians) < 0.003:
            matched.add(int(np.argmin(medians)))
    assert matched == {0, 1}
    selected = next(w for w in r["workpieces"] if w["selected"])
    assert selected["path"] == r["path"]


def test_a_pcd_viewpoint_puts_the_virtual_camera_at_the_sensor(tmp_path):
    from weldseam.sim import render_scene

    scene = render_scene("plates_straight", seed=6)
    pose = scene.truth.camera_to_world
    world = scene.frame.valid_points().astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
    x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
    t = pose[:3, 3]
    cloud = tmp_path / "sensor.pcd"
    write_pcd_with_extras(cloud, world.astype(np.float32), "binary",
                          viewpoint=f"{t[0]:.9f} {t[1]:.9f} {t[2]:.9f} {w:.12f} {x:.12f} {y:.12f} {z:.12f}")
    r = extract(cloud, tmp_path)
    assert r["status"] == "ok", r.get("reason")
    assert r["view"]["kind"] == "sensor" and r["confidence"] >= 0.4
    np.testing.assert_allclose(np.asarray(r["view"]["camera_to_input"]), pose, atol=1e-5)
    line = np.concatenate([s.centerline for s in scene.truth.seams]) @ pose[:3, :3].T + pose[:3, 3]
    assert np.median(cKDTree(line).query(np.asarray(r["path"]))[0]) < 0.004


def test_bad_scan_options_are_one_line_errors(plates_scan, tmp_path, capsys):
    cloud = tmp_path / "scan.pcd"
    write_pcd_with_extras(cloud, plates_scan.points[:5000], "binary")
    out = tmp_path / "r.json"
    for options in (["--up", "1,2"], ["--up", "0,0,0"], ["--view", "sensor"], ["--frame", "banana"]):
        capsys.readouterr()
        assert main(["extract", str(cloud), "--out", str(out), *options]) == 2, options
        err = capsys.readouterr().err.strip()
        assert err.startswith("error:") and "\n" not in err and "Traceback" not in err, err
        assert not out.exists()


def test_eval_and_bench_run_on_scans(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval", "--input", "scan", "--family", "plates_straight", "--count", "1", "--seed", "7",
                 "--views", "3", "--crop", "0.3", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["families"][0]
    assert row["scenes"] == 1 and row["f1"] > 0.8 and row["path_rms_mm"] < 4.0
    cloud = tmp_path / "scan.pcd"
    assert main(["sim", "scan", "--family", "plates_straight", "--seed", "7", "--views", "2", "--crop", "0.3",
                 "--voxel", "0.002", "--out", str(cloud)]) == 0
    bench = tmp_path / "bench.json"
    assert main(["bench", "--stage", "extract", "--cloud", str(cloud), "--repeat", "1", "--json", str(bench)]) == 0
    (entry,) = json.loads(bench.read_text())
    assert entry["stage"] == "extract" and entry["n_points"] > 10_000 and entry["ms_median"] > 0


def test_clouds_without_a_workpiece_are_no_seam_with_a_reason():
    from weldseam.cloud import Frame
    from weldseam.seam import SeamExtractor

    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.3, 0.3, (20_000, 2))
    table_only = np.c_[xy, rng.normal(0, 0.001, len(xy))]
    fog = rng.uniform(-0.5, 0.5, (20_000, 3))
    few = rng.uniform(-0.1, 0.1, (50, 3))
    extractor = SeamExtractor(device="cpu")
    for name, pts in (("table only", table_only), ("fog", fog), ("fifty points", few)):
        r = extractor(Frame(points=pts.astype(np.float32)))
        assert r.status == "no_seam" and r.reason, name
        assert r.to_json()["view"]["kind"] == "support_plane", name


def test_scan_line_stripes_do_not_cut_the_part_into_strips(tmp_path):
    """A line scanner's cloud: dense along its lines, 12 mm between them (every point within 6 mm of a
    line moved onto it). A pixel at the point density would leave empty stripes between the lines."""
    from weldseam.sim import render_scan

    scan = render_scan("plates_straight", seed=21, views=5, crop=0.3, clutter=0)
    period, band = 0.012, 0.006
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    offset = (scan.points[:, :2] @ direction) % period
    keep = offset < band
    lines = scan.points[keep].astype(np.float64)
    lines[:, :2] -= np.outer(offset[keep], direction)
    cloud = tmp_path / "lines.pcd"
    write_pcd_with_extras(cloud, lines.astype(np.float32), "binary")
    r = extract(cloud, tmp_path)
    assert r["status"] == "ok", r.get("reason")
    assert r["view"]["pixel_m"] > 0.5 * period   # the pixel grew towards the line spacing
    assert_seam_matches(np.asarray(r["path"]), scan.truth)


def test_side_views_find_the_flanks_of_a_loop_seam():
    """A cut cylinder's seam runs down its flanks, which the view from above sees badly or not
    at all: the views from either side add the seam points there."""
    from weldseam.cloud import Frame
    from weldseam.seam import SeamExtractor
    from weldseam.sim import render_scan

    extractor = SeamExtractor()
    pipe = render_scan("paper_straight", seed=2, **SMALL_SCAN)
    looped = extractor(Frame(points=pipe.points))
    assert looped.ok and len(looped.to_json()["view"]["views_fused"]) >= 2
    from_above = extractor(Frame(points=pipe.points, meta={"scan": {"side_views": False}}))
    # The flanks: visible true seam samples 2 cm or more below the top of the cylinder.
    line = truth_samples(pipe.truth)
    flank = line[line[:, 2] < line[:, 2].max() - 0.02]
    assert len(flank) > 10
    tol = pipe.truth.gap_m / 2 + 0.003  # seam points lie on the rims, half the gap off the centre line

    def found(result) -> float:
        d, _ = cKDTree(result.seam_points).query(flank)
        return float((d < tol).mean())

    assert found(looped) >= 0.6 and found(looped) > found(from_above) + 0.2


def test_the_weld_path_runs_on_where_a_side_view_saw_the_loop_seam():
    """The path of a cut tube's loop seam: the chosen view's, continued by the side views' paths
    past its ends (less their own last 10 mm), so that the robot is given the flanks too."""
    from weldseam.cloud import Frame
    from weldseam.seam import SeamExtractor
    from weldseam.sim import render_scan

    pipe = render_scan("paper_straight", seed=1002, views=5, voxel=0.002, crop=0.4)
    result = SeamExtractor()(Frame(points=pipe.points, frame_id="world"))
    assert result.ok and result.to_json()["view"]["path_extended"]
    line = truth_samples(pipe.truth)
    reach = pipe.truth.gap_m / 2 + 0.003
    covered = float((cKDTree(result.path).query(line)[0] < reach).mean())
    off = cKDTree(line).query(result.path)[0]
    assert covered >= 0.97, covered  # 0.90 with the chosen view's path alone
    assert np.sqrt(np.mean(off ** 2)) < 0.005 and len(result.torch_dir) == len(result.path)


def test_a_path_is_continued_only_past_its_ends():
    from weldseam.seam._scan_view import _extension

    t = np.radians(np.arange(0.0, 90.0, 0.5))  # a quarter circle of radius 0.1 m, 0.87 mm steps
    arc = lambda a: np.stack([0.1 * np.cos(a), 0.1 * np.sin(a), np.zeros_like(a)], axis=1)
    reference = arc(t)
    up = np.tile([0.0, 0.0, 1.0], (400, 1))
    # another view's path over 45-180 deg of the same circle: it continues the reference past 90 deg
    other = arc(np.radians(np.arange(45.0, 180.0, 0.5)))
    before, after = _extension(other, up[:len(other)], reference, "cpu")
    assert before is None and after is not None
    angles = np.degrees(np.arctan2(after[0][:, 1], after[0][:, 0]))
    assert angles[0] > 90.0 and np.all(np.diff(angles) > 0)  # ordered away from the reference's end
    assert 175.0 > angles[-1] > 172.5  # its own last 10 mm (5.7 deg at 0.1 m) left out
    # the same path reversed continues the same end; a path through the reference's middle does not
    assert _extension(other[::-1], up[:len(other)], reference, "cpu")[1] is not None
    across = np.stack([np.full(100, 0.0707), np.full(100, 0.0707), np.linspace(-0.05, 0.05, 100)], axis=1)
    assert _extension(across, up[:100], reference, "cpu") == (None, None)
