"""Beyond the paper, step 10: clouds without a pixel grid (PLY scans, unorganized PCD).

Which virtual camera re-creates the pixel grid (``view`` in the result):

- ``sensor``: the PCD has a VIEWPOINT other than identity, i.e. the sensor's
  pose in the cloud's frame: a virtual pinhole camera there;
- ``origin`` (asked for explicitly): a virtual pinhole camera at the cloud's
  origin looking along +z (a single-view cloud in its camera frame);
- ``support_plane`` (the default without a viewpoint: merged scans in a robot's
  base frame, PLY): a camera above the support plane, looking down its normal,
  over each workpiece candidate (:mod:`weldseam.seam._scan_view`).

For the two pinhole views the focal length makes one pixel about the cloud's
own median point spacing at its median depth; the grid holds the nearest point
per pixel and the organized pipeline runs on it. In every view seam points map
back to the input's own points (never invented ones) and the path to the
input's frame (or stays in the virtual camera's with ``output_frame="camera"``).
Points a virtual pinhole camera cannot see (merged views, seen from the origin)
are lost; that is why merged scans take the support-plane view.
"""

from __future__ import annotations

import numpy as np

from weldseam.cloud.frame import CameraIntrinsics, Frame
from weldseam.cloud.pcd import viewpoint_is_identity
from weldseam.errors import InputError
from weldseam.kernels import CentroidShift, CentroidShiftParams, nearest_neighbor
from weldseam.seam._scan_view import (ScanOptions, ScanResult, VirtualView, _map_back, _to_camera,
                                      extract_support_plane, quaternion_pose)

MAX_SIDE = 1280


def virtual_camera(points: np.ndarray, spacing: float) -> CameraIntrinsics | None:
    """Pinhole intrinsics at the origin that cover ``points`` at about one pixel per ``spacing``."""
    p = points[points[:, 2] > 1e-3]
    if len(p) < 100:
        return None
    a, b = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    (a0, a1), (b0, b1) = np.percentile(a, [0.1, 99.9]), np.percentile(b, [0.1, 99.9])
    z = float(np.median(p[:, 2]))
    f = z / spacing
    w, h = (a1 - a0) * f, (b1 - b0) * f
    scale = min(1.0, MAX_SIDE / max(w, h, 1.0))
    f *= scale
    w, h = int(np.ceil((a1 - a0) * f)) + 3, int(np.ceil((b1 - b0) * f)) + 3
    return CameraIntrinsics(width=w, height=h, fx=float(f), fy=float(f), cx=float(-a0 * f + 1.0),
                            cy=float(-b0 * f + 1.0))


def organize(points: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer projection: the organized cloud (H, W, 3) and the input index per pixel (-1 none)."""
    ok = np.isfinite(points).all(1) & (points[:, 2] > 1e-3)
    idx = np.flatnonzero(ok)
    p = points[idx]
    u = np.round(intr.fx * p[:, 0] / p[:, 2] + intr.cx).astype(np.int64)
    v = np.round(intr.fy * p[:, 1] / p[:, 2] + intr.cy).astype(np.int64)
    inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    idx, p, u, v = idx[inside], p[inside], u[inside], v[inside]
    pix = v * intr.width + u
    order = np.lexsort((p[:, 2], pix))          # nearest first within each pixel
    pix, idx = pix[order], idx[order]
    first = np.r_[True, pix[1:] != pix[:-1]]
    owner = np.full(intr.width * intr.height, -1, dtype=np.int64)
    owner[pix[first]] = idx[first]
    grid = np.full((intr.height * intr.width, 3), np.nan, dtype=np.float32)
    grid[owner >= 0] = points[owner[owner >= 0]]
    return grid.reshape(intr.height, intr.width, 3), owner


def point_spacing(points: np.ndarray, device: str | None) -> float:
    """Median nearest-neighbour distance of a sample of the cloud (m)."""

    p = points[np.isfinite(points).all(1)]
    rng = np.random.default_rng(0)
    sample = p[rng.choice(len(p), size=min(len(p), 2000), replace=False)]
    d, _ = nearest_neighbor(sample, p, 0.05, device=device)
    # nearest_neighbor finds the sample itself at 0: take the nearest other point.

    others = d[np.isfinite(d) & (d > 0)]
    if len(others) > 100:
        return float(np.median(others))
    cnt = CentroidShift(CentroidShiftParams(radius=0.01), device=device)(sample, p).count
    density = max(float(np.median(cnt)), 1.0) / (np.pi * 0.01 ** 2)   # points per m^2 on a surface
    return float(1.0 / np.sqrt(density))


def _sensor_view(frame: Frame, pts: np.ndarray, camera_to_input: np.ndarray, kind: str, options, params,
                 device: str, timer, meta, organized):
    """The virtual pinhole camera at a known sensor pose (``camera_to_input``, 4 x 4)."""

    r, t = camera_to_input[:3, :3], camera_to_input[:3, 3]
    ok = np.isfinite(pts).all(1)
    local = ((pts[ok].astype(np.float64) - t) @ r).astype(np.float32)
    spacing = point_spacing(local, device)
    intr = virtual_camera(local, max(spacing, 5e-4))
    timer.lap("organize")
    view = {"kind": kind, "output_frame": options.output_frame,
            "camera_to_input": np.round(camera_to_input, 6).tolist()}
    if intr is None:
        return ScanResult("no_seam", "too few points in front of the sensor", timings_ms=timer.total(), view=view,
                          **meta)
    grid, owner = organize(local, intr)
    index = np.flatnonzero(ok)
    owner = np.where(owner >= 0, index[np.maximum(owner, 0)], -1)
    result = organized(Frame(points=grid, intrinsics=intr, stamp=frame.stamp, seq=frame.seq,
                             frame_id=frame.frame_id, meta={"regridded": True}))
    timer.lap("organized_pipeline")
    vv = VirtualView(camera_to_input, intr, grid, owner, 0, float(spacing), float(spacing))
    result = _map_back(result, vv, pts, device)
    result.debug.pop("seam_index", None)
    if options.output_frame == "camera":
        result.seam_points = _to_camera(camera_to_input, result.seam_points)
        result.path = _to_camera(camera_to_input, result.path)
        if len(result.torch_dir):
            result.torch_dir = result.torch_dir @ r
    view |= {"intrinsics": intr.to_dict(), "pixel_m": round(float(spacing), 6)}
    out = ScanResult(result.status, result.reason, seam_points=result.seam_points, seam_side=result.seam_side,
                     path=result.path, torch_dir=result.torch_dir, length_m=result.length_m, gap_m=result.gap_m,
                     joint=result.joint, confidence=result.confidence,
                     timings_ms=timer.total() | {f"organized.{k}": v for k, v in result.timings_ms.items()},
                     debug=result.debug | {"virtual_intrinsics": intr.to_dict()}, view=view, **meta)
    if options.output_frame == "camera":
        out.frame_id = "virtual_camera"
    return out


def extract_unorganized(frame: Frame, params, device: str, timer, meta, organized):
    """Route an unorganized cloud: a virtual camera at the sensor, at the origin or over the support plane.

    ``organized(frame) -> SeamResult`` runs the organized pipeline on each virtual view
    (the calling extractor's own, so that its kernel engines and buffers serve the views too).

    ``frame.meta["scan"]`` (a dict or :class:`~weldseam.seam._scan_view.ScanOptions`) picks the view,
    the up direction and the output frame; ``frame.meta["viewpoint"]`` is the PCD VIEWPOINT.
    """

    options = ScanOptions.from_meta(frame.meta)
    viewpoint = frame.meta.get("viewpoint")
    kind = options.view
    if kind == "auto":
        kind = "support_plane" if viewpoint_is_identity(viewpoint) else "sensor"
    pts = frame.points.reshape(-1, 3)
    if kind == "sensor":
        if viewpoint_is_identity(viewpoint):
            raise InputError("the sensor view needs a PCD VIEWPOINT other than 0 0 0 1 0 0 0",
                             frame.meta.get("path"))
        return _sensor_view(frame, pts, quaternion_pose(viewpoint), "sensor", options, params, device, timer, meta,
                            organized)
    if kind == "origin":
        return _sensor_view(frame, pts, np.eye(4), "origin", options, params, device, timer, meta, organized)
    finite = np.isfinite(pts[:, 0]) & np.isfinite(pts[:, 1]) & np.isfinite(pts[:, 2])
    valid = pts if finite.all() else pts.take(np.flatnonzero(finite), axis=0)
    if len(valid) < 500:

        return ScanResult("no_seam", "too few points for a support plane", timings_ms=timer.total(),
                          view={"kind": "support_plane"}, **meta)
    return extract_support_plane(valid.astype(np.float64), options, params, device, timer, meta, organized)
