"""Neighbourhood operations on images of an organized cloud (H x W [x C] arrays)."""

from __future__ import annotations

import numpy as np

NEIGHBOURS_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def shift(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """``b[y, x] = a[y + dy, x + dx]``, ``fill`` where that falls outside the image."""
    h, w = a.shape[:2]
    b = np.full_like(a, fill)
    ys, yd = slice(max(dy, 0), h + min(dy, 0)), slice(max(-dy, 0), h + min(-dy, 0))
    xs, xd = slice(max(dx, 0), w + min(dx, 0)), slice(max(-dx, 0), w + min(-dx, 0))
    b[yd, xd] = a[ys, xs]
    return b


def dilate(mask: np.ndarray, r: int) -> np.ndarray:
    """Boolean mask grown by ``r`` pixels (8-connected)."""
    return _morph(mask, r, np.logical_or)


def erode(mask: np.ndarray, r: int) -> np.ndarray:
    """Boolean mask shrunk by ``r`` pixels (8-connected; the image border counts as outside)."""
    return _morph(mask, r, np.logical_and)


def _morph(mask: np.ndarray, r: int, combine) -> np.ndarray:
    """``r`` rounds of combining each pixel with its 8 neighbours (or: dilate, and: erode)."""
    out = mask.copy()
    for _ in range(r):
        step = out.copy()
        for dy, dx in NEIGHBOURS_8:
            combine(step, shift(out, dy, dx, False), out=step)
        out = step
    return out
