"""Branch 1, step 2c: the workpiece's pixel rectangle, where the later stages run.

After the support plane and the object mask, nothing beyond the objects on the
table matters: normals, edges, parts and the interface tests run on the
objects' bounding rectangle plus a margin. A workpiece that covers a tenth of a
512 x 424 frame then costs about what a 160 x 140 frame does.

The margin is wide enough that every stencil reaching an object pixel (the
normal window, the edge detector's Gaussian, Sobel and non-maximum suppression,
the depth-jump steps) sees the same pixels as on the whole frame, so the
results on the objects do not depend on the crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Roi:
    """Rows ``y0:y1`` and columns ``x0:x1`` of a frame of ``shape (H, W)``."""

    y0: int
    y1: int
    x0: int
    x1: int
    shape: tuple[int, int]

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def fraction(self) -> float:
        """Share of the frame's pixels inside the rectangle."""
        return self.height * self.width / float(self.shape[0] * self.shape[1])

    def crop(self, image: np.ndarray) -> np.ndarray:
        """The rectangle of ``image (H, W, ...)`` as a contiguous array (kernels want dense rows)."""
        return np.ascontiguousarray(image[self.y0:self.y1, self.x0:self.x1])

    def to_frame(self, pixels: np.ndarray) -> np.ndarray:
        """Flat indices into the crop -> flat indices into the whole frame."""
        pixels = np.asarray(pixels, dtype=np.int64)
        y, x = np.divmod(pixels, self.width)
        return (y + self.y0) * self.shape[1] + (x + self.x0)

    def paste(self, crop_mask: np.ndarray) -> np.ndarray:
        """A crop-sized mask as a whole-frame mask (False outside)."""
        out = np.zeros(self.shape, dtype=crop_mask.dtype)
        out[self.y0:self.y1, self.x0:self.x1] = crop_mask
        return out


def workpiece_roi(object_mask: np.ndarray, margin: int) -> Roi | None:
    """Bounding rectangle of ``object_mask (H, W)`` grown by ``margin`` pixels, clipped to
    the frame; None when the mask is empty."""
    rows = np.flatnonzero(object_mask.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(object_mask.any(axis=0))
    h, w = object_mask.shape
    return Roi(y0=max(0, int(rows[0]) - margin), y1=min(h, int(rows[-1]) + 1 + margin),
               x0=max(0, int(cols[0]) - margin), x1=min(w, int(cols[-1]) + 1 + margin), shape=(h, w))
