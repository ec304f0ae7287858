"""A picture of a seam result: the cloud shaded by depth, the seam points and the weld path.

``weldseam extract CLOUD --out R.json --preview R.png`` writes it; people check a
result by looking, not by reading coordinates.
"""

from __future__ import annotations

import os

import numpy as np

from weldseam.cloud.frame import CameraIntrinsics, Frame

SIDE_COLOURS = ((0, 220, 255), (255, 200, 0))   # half A cyan, half B amber
PATH_COLOUR = (255, 40, 40)


def _project(points: np.ndarray, k: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.round(k.fx * p[:, 0] / p[:, 2] + k.cx)
        v = np.round(k.fy * p[:, 1] / p[:, 2] + k.cy)
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    return v[ok].astype(int), u[ok].astype(int), ok


def preview_image(frame: Frame, result, scale: int = 0, margin: int = 60) -> np.ndarray:
    """RGB uint8 image of ``frame`` with ``result`` drawn on it.

    Around a found seam the image is cropped to ``margin`` pixels beyond it and
    enlarged (``scale`` 0 = to about 600 pixels); without a seam it is the whole view.
    """
    k = frame.intrinsics or CameraIntrinsics.estimate(frame.points)
    view = getattr(result, "view", None) or {}
    if not frame.organized and "camera_to_input" in view and "intrinsics" in view:
        # Drawn as the virtual camera that found the seam saw the cloud (a scan has no sensor of its own).
        from weldseam.cloud.frame import points_to_depth

        pose = np.asarray(view["camera_to_input"], dtype=np.float64)
        k = CameraIntrinsics.from_dict(view["intrinsics"])
        to_cam = (lambda p: (np.asarray(p, np.float64).reshape(-1, 3) - pose[:3, 3]) @ pose[:3, :3])
        in_camera = view.get("output_frame") == "camera"
        frame = Frame(points=to_cam(frame.valid_points()).astype(np.float32))
        depth = points_to_depth(frame.points, k)
        if not in_camera:
            import copy

            result = copy.copy(result)
            result.seam_points, result.path = to_cam(result.seam_points), to_cam(result.path)
    elif frame.organized and k is not None:
        depth = frame.points[..., 2]
    else:
        from weldseam.cloud.frame import points_to_depth
        from weldseam.seam._unorganized import virtual_camera

        pts = frame.valid_points()
        k = k or virtual_camera(pts, 0.003)
        depth = points_to_depth(pts, k)
    valid = np.isfinite(depth)
    lo, hi = (np.percentile(depth[valid], [2, 98]) if valid.any() else (0.0, 1.0))
    shade = np.clip((hi - depth) / max(hi - lo, 1e-6), 0.0, 1.0)
    gray = np.where(valid, 40 + 180 * shade, 0).astype(np.uint8)
    img = np.repeat(gray[..., None], 3, axis=2)
    side = np.asarray(getattr(result, "seam_side", np.zeros(len(result.seam_points))), dtype=int)
    for s, colour in enumerate(SIDE_COLOURS):
        v, u, _ = _project(result.seam_points[side == s], k)
        img[v, u] = colour
    v, u, _ = _project(result.path, k)
    img[v, u] = PATH_COLOUR
    y0, x0 = 0, 0
    if len(v):
        vs, us, _ = _project(np.concatenate([result.path, result.seam_points]), k)
        y0, y1 = max(int(vs.min()) - margin, 0), min(int(vs.max()) + margin + 1, img.shape[0])
        x0, x1 = max(int(us.min()) - margin, 0), min(int(us.max()) + margin + 1, img.shape[1])
        img = img[y0:y1, x0:x1]
        v, u = v - y0, u - x0
    if scale <= 0:
        scale = max(1, int(round(600 / max(img.shape[:2]))))
    img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    if len(v) > 1:  # a thicker path line at the output scale
        for dy in range(scale):
            for dx in range(scale):
                img[np.clip(v * scale + dy, 0, img.shape[0] - 1), np.clip(u * scale + dx, 0, img.shape[1] - 1)] = PATH_COLOUR
    return img


def write_preview(path: str | os.PathLike, frame: Frame, result, scale: int = 0) -> None:
    from weldseam.fileio import write_bytes_atomic
    from weldseam.png import encode_png

    write_bytes_atomic(path, encode_png(preview_image(frame, result, scale)))
