"""One capture of a depth camera: points, optional colour and intrinsics, header.

Conventions (PCL/OpenCV camera frame): x right, y down, z forward, metres.
An organized cloud is ``H x W x 3`` float32 with NaN marking invalid pixels; an
unorganized cloud is ``N x 3`` float32.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from weldseam.errors import InputError


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an undistorted (rectified) depth image.

    A pixel ``(u, v)`` (column, row) with depth ``z`` back-projects to
    ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"intrinsics: image size {self.width}x{self.height} must be positive")
        if not (np.isfinite(self.fx) and np.isfinite(self.fy) and self.fx > 0 and self.fy > 0):
            raise InputError(f"intrinsics: focal lengths fx={self.fx}, fy={self.fy} must be positive")

    def footprint(self, depth: float | np.ndarray) -> float | np.ndarray:
        """Metric size of one pixel at ``depth`` metres (the mean of both axes)."""
        return depth * 0.5 * (1.0 / self.fx + 1.0 / self.fy)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> "CameraIntrinsics":
        """Intrinsics of the same camera resampled by ``factor`` (0.5 = half size)."""
        return CameraIntrinsics(
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
        )

    def to_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CameraIntrinsics":
        try:
            return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                       float(d["cx"]), float(d["cy"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"intrinsics: {exc}") from None

    @classmethod
    def estimate(cls, points: np.ndarray) -> "CameraIntrinsics | None":
        """Recover intrinsics from an organized cloud by least squares.

        Each valid pixel obeys ``u = fx x/z + cx`` and ``v = fy y/z + cy``; two
        independent linear fits give the four numbers. Returns None when the
        cloud is not organized or the fit is poor (not a pinhole projection).
        """
        if points.ndim != 3:
            return None
        h, w = points.shape[:2]
        z = points[..., 2]
        valid = np.isfinite(z) & (z > 0)
        if valid.sum() < 100:
            return None
        v, u = np.nonzero(valid)
        step = max(1, len(u) // 20000)
        u, v = u[::step].astype(np.float64), v[::step].astype(np.float64)
        p = points[v.astype(int), u.astype(int)].astype(np.float64)
        a = p[:, 0] / p[:, 2]
        b = p[:, 1] / p[:, 2]
        fx, cx = np.polyfit(a, u, 1)
        fy, cy = np.polyfit(b, v, 1)
        res = np.sqrt(np.mean((fx * a + cx - u) ** 2 + (fy * b + cy - v) ** 2))
        if not (fx > 0 and fy > 0) or res > 0.75:
            return None
        return cls(w, h, float(fx), float(fy), float(cx), float(cy))


def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics, depth_scale: float = 1.0) -> np.ndarray:
    """Back-project a depth image into an organized ``H x W x 3`` float32 cloud.

    ``depth * depth_scale`` is the z distance in metres (``depth_scale=0.001``
    for millimetre ``uint16`` images). Zero, negative and non-finite depths
    become NaN points.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise InputError(f"depth image must be 2-D, got shape {depth.shape}")
    h, w = depth.shape
    if (w, h) != (intrinsics.width, intrinsics.height):
        raise InputError(
            f"depth image is {w}x{h} but the intrinsics are for {intrinsics.width}x{intrinsics.height}")
    z = depth.astype(np.float32) * np.float32(depth_scale)
    z = np.where(np.isfinite(z) & (z > 0), z, np.float32(np.nan))
    u = (np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    out = np.empty((h, w, 3), dtype=np.float32)
    out[..., 0] = z * u[None, :]
    out[..., 1] = z * v[:, None]
    out[..., 2] = z
    return out


def points_to_depth(points: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Depth image (z in metres, NaN where empty) of a cloud seen by ``intrinsics``.

    An organized cloud of the intrinsics' size gives its own z channel. Any other
    cloud is projected with a z-buffer (the nearest point wins each pixel).
    """
    points = np.asarray(points, dtype=np.float32)
    if points.ndim == 3 and points.shape[:2] == (intrinsics.height, intrinsics.width):
        return points[..., 2].copy()
    p = points.reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] > 0)]
    depth = np.full((intrinsics.height, intrinsics.width), np.inf, dtype=np.float32)
    u = np.round(intrinsics.fx * p[:, 0] / p[:, 2] + intrinsics.cx).astype(np.int64)
    v = np.round(intrinsics.fy * p[:, 1] / p[:, 2] + intrinsics.cy).astype(np.int64)
    inside = (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    np.minimum.at(depth, (v[inside], u[inside]), p[inside, 2])
    depth[~np.isfinite(depth)] = np.nan
    return depth


@dataclass
class Frame:
    """One capture. ``points`` is ``H x W x 3`` (organized) or ``N x 3``, float32.

    ``colors`` (uint8, same leading shape, RGB) and ``intrinsics`` are optional;
    ``stamp`` is the capture time in nanoseconds, ``seq`` the publisher's counter.
    """

    points: np.ndarray
    colors: np.ndarray | None = None
    intrinsics: CameraIntrinsics | None = None
    stamp: int = 0
    seq: int = 0
    frame_id: str = "camera"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points)
        if pts.dtype != np.float32:
            pts = pts.astype(np.float32)
        if pts.ndim not in (2, 3) or pts.shape[-1] != 3:
            raise InputError(f"points must be N x 3 or H x W x 3, got shape {pts.shape}")
        self.points = pts
        if self.colors is not None:
            col = np.asarray(self.colors)
            if col.shape != pts.shape:
                raise InputError(f"colors shape {col.shape} does not match points {pts.shape}")
            self.colors = col.astype(np.uint8, copy=False)

    @classmethod
    def from_depth(cls, depth: np.ndarray, intrinsics: CameraIntrinsics, depth_scale: float = 1.0,
                   **kw: Any) -> "Frame":
        return cls(points=depth_to_points(depth, intrinsics, depth_scale), intrinsics=intrinsics, **kw)

    @property
    def organized(self) -> bool:
        return self.points.ndim == 3

    @property
    def height(self) -> int:
        return self.points.shape[0] if self.organized else 1

    @property
    def width(self) -> int:
        return self.points.shape[1] if self.organized else self.points.shape[0]

    @property
    def n_points(self) -> int:
        return int(np.prod(self.points.shape[:-1]))

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask (``H x W`` or ``N``) of points with finite coordinates."""
        # Per channel, not ``isfinite(points).all(-1)``: a reduction over a length-3 last
        # axis is ~20x slower (6 ms on a 512 x 424 frame, a twentieth of the seam pipeline).
        p = self.points
        return np.isfinite(p[..., 0]) & np.isfinite(p[..., 1]) & np.isfinite(p[..., 2])

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())

    def valid_points(self) -> np.ndarray:
        """The finite points as ``M x 3``, in row-major pixel order."""
        return self.points[self.valid]

    def flat_points(self) -> np.ndarray:
        return self.points.reshape(-1, 3)

    def depth(self) -> np.ndarray:
        """z channel as an ``H x W`` image (organized frames only)."""
        if not self.organized:
            if self.intrinsics is None:
                raise InputError("an unorganized cloud without intrinsics has no depth image")
            return points_to_depth(self.points, self.intrinsics)
        return self.points[..., 2].copy()

    def with_points(self, points: np.ndarray, **kw: Any) -> "Frame":
        return replace(self, points=points, **kw)

    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        pts = self.valid_points()
        if len(pts) == 0:
            return None
        return pts.min(axis=0), pts.max(axis=0)
