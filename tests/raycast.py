"""Analytic ray casting for tests that build their own scenes (planes and boxes), not the simulator's."""

from __future__ import annotations

import numpy as np


def look_at_origin(distance: float, elevation_deg: float, azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """World-from-camera rotation (columns: camera x, y, z) and the position of a camera
    ``distance`` m from the world origin at that elevation and azimuth, looking at the origin."""
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    eye = distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1), eye


def hit_plane(origin: np.ndarray, dirs: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Ray parameter where ``normal . x = offset`` (inf where the ray runs away from it)."""
    den = dirs @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offset - origin @ normal) / den
    return np.where(t > 1e-6, t, np.inf)


def hit_box(origin: np.ndarray, dirs: np.ndarray, lo, hi) -> np.ndarray:
    """Ray parameter of the first hit on an axis-aligned box (slab method), inf if none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.asarray(lo) - origin) / dirs
        t2 = (np.asarray(hi) - origin) / dirs
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((far >= near) & (near > 1e-6), near, np.inf)
