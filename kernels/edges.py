"""Edges of an organized cloud (PCL's ``OrganizedEdgeFromNormals``).

Two detectors write bits of one label image:

Depth discontinuities (PCL ``OrganizedEdgeBase``), for every valid pixel with
depth ``z`` not on the image border:

* all 8 neighbours valid: ``d_i = |z| - |z_i|``, ``d`` = the one of ``min d_i``,
  ``max d_i`` with the larger magnitude; ``|d| > depth_discontinuity * |z|``
  labels OCCLUDED (``d > 0``, the pixel lies behind its neighbour) or OCCLUDING;
* some neighbours NaN: walk up to ``max_search_neighbors`` pixels along the mean
  direction of the NaN neighbours; the first valid depth found is compared as
  above, none found labels NAN_BOUNDARY.

High curvature (PCL ``Edge::canny`` on the normal's x and y images): a 3x3
Gaussian (sigma 1 px) on ``n_x`` and ``n_y``, ``g_x = Sobel_x * n_x``,
``g_y = Sobel_y * n_y``, magnitude ``sqrt(g_x^2 + g_y^2)`` and direction
``atan2(g_y, g_x)`` binned to 0/45/90/135 degrees, non-maximum suppression along
the direction, then hysteresis: maxima ``>= hc_canny_low`` 8-connected to a
maximum ``>= hc_canny_high`` are HIGH_CURVATURE.

Deviations from PCL, on purpose: the Gaussian averages only the finite normals
of its window (PCL lets one NaN spoil the whole window, which erases edges next
to every hole); a NaN centre stays NaN, and Sobel still needs all nine smoothed
values. RGB_CANNY is not implemented.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_organized, to_device, to_host
from weldseam.kernels._components import iota
from weldseam.kernels._funcs import FLT_MAX, chunk_span, finite1, uf_find, uf_union
from weldseam.kernels.device import resolve_device, warp

wp = warp()

# PCL's 3 x 3 Gaussian (sigma 1) as kernel.hpp computes it in float32: weights of the
# centre, an edge neighbour and a corner, exp(-d^2 / 2) normalised to sum 1.
_G = [float(np.float32(np.exp(np.float32(-d2 / 2.0)))) for d2 in (0.0, 1.0, 2.0)]
_G_SUM = float(np.float32(np.float32(_G[0]) + np.float32(4.0) * np.float32(_G[1]) + np.float32(4.0) * np.float32(_G[2])))
GAUSSIAN_WEIGHTS = tuple(float(np.float32(g) / np.float32(_G_SUM)) for g in _G)
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["EdgeParams", "EdgeResult", "OrganizedEdgeDetection", "detect_edges", "EDGELABEL_NAN_BOUNDARY",
           "EDGELABEL_OCCLUDING", "EDGELABEL_OCCLUDED", "EDGELABEL_HIGH_CURVATURE", "EDGELABEL_RGB_CANNY"]

EDGELABEL_NAN_BOUNDARY = 1
EDGELABEL_OCCLUDING = 2
EDGELABEL_OCCLUDED = 4
EDGELABEL_HIGH_CURVATURE = 8
EDGELABEL_RGB_CANNY = 16  # PCL's bit; not detected here
_SUPPORTED = EDGELABEL_NAN_BOUNDARY | EDGELABEL_OCCLUDING | EDGELABEL_OCCLUDED | EDGELABEL_HIGH_CURVATURE


@dataclass(frozen=True)
class EdgeParams:
    """Parameters of :class:`OrganizedEdgeDetection` (PCL names and defaults).

    hc_canny_low, hc_canny_high: hysteresis thresholds on the normal-Sobel magnitude
        (raw units of the Sobel response of unit-normal components), defaults 0.4 and 1.1.
    depth_discontinuity: relative depth jump, dimensionless (PCL ``setDepthDisconThreshold``),
        default 0.02 (2 cm at 1 m).
    max_search_neighbors: pixels searched across a NaN hole (PCL ``setMaxSearchNeighbors``), default 50.
    edge_types: bitmask of the EDGELABEL_* kinds to detect, default all but RGB_CANNY (15).
    """

    hc_canny_low: float = 0.4
    hc_canny_high: float = 1.1
    depth_discontinuity: float = 0.02
    max_search_neighbors: int = 50
    edge_types: int = _SUPPORTED

    def __post_init__(self) -> None:
        if not (0 <= self.hc_canny_low <= self.hc_canny_high):
            raise InputError(f"edges: need 0 <= hc_canny_low <= hc_canny_high, got {self.hc_canny_low}, "
                             f"{self.hc_canny_high}")
        if not (np.isfinite(self.depth_discontinuity) and self.depth_discontinuity > 0):
            raise InputError(f"edges: depth_discontinuity must be positive, got {self.depth_discontinuity}")
        if int(self.max_search_neighbors) < 1:
            raise InputError(f"edges: max_search_neighbors must be >= 1, got {self.max_search_neighbors}")
        if int(self.edge_types) & ~(_SUPPORTED | EDGELABEL_RGB_CANNY):
            raise InputError(f"edges: unknown bits in edge_types {self.edge_types}")
        if int(self.edge_types) & EDGELABEL_RGB_CANNY:
            raise InputError("edges: RGB_CANNY is not implemented")


@dataclass(frozen=True)
class EdgeResult:
    """labels (H, W) uint8 bitmask of EDGELABEL_* bits; magnitude (H, W) float32 normal-Sobel
    magnitude before suppression (NaN where undefined), for callers who threshold themselves."""

    labels: np.ndarray
    magnitude: np.ndarray

    def mask(self, label: int) -> np.ndarray:
        """Boolean (H, W) of pixels carrying ``label`` (one EDGELABEL_* bit or several)."""
        return (self.labels & np.uint8(label)) != 0


# ----------------------------------------------------------------------------- kernels

TAN_22_5 = 0.41421356237309503
_NDX = wp.constant(wp.types.vector(8, wp.int32)(-1, -1, 0, 1, 1, 1, 0, -1))
_NDY = wp.constant(wp.types.vector(8, wp.int32)(0, -1, -1, -1, 0, 1, 1, 1))


@wp.kernel(enable_backward=False)
def _depth_edges(points: wp.array(dtype=wp.vec3), width: int, height: int, th: float, max_search: int,
                 types: int, labels: wp.array(dtype=wp.uint8), n: int, chunk: int):
    # PCL's OrganizedEdgeBase::extractEdges, pixel by pixel (neighbours 1 2 3 / 0 x 4 / 7 6 5).
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        x = i % width
        y = i / width
        lab = int(0)
        z = points[i][2]
        if x >= 1 and x < width - 1 and y >= 1 and y < height - 1 and finite1(z):
            curr = wp.abs(z)
            dmin = float(FLT_MAX)
            dmax = float(-FLT_MAX)
            n_inv = int(0)
            sdx = int(0)
            sdy = int(0)
            for k in range(8):
                # PCL's order 0..7: (-1,0) (-1,-1) (0,-1) (1,-1) (1,0) (1,1) (0,1) (-1,1)
                dx = _NDX[k]
                dy = _NDY[k]
                zn = points[i + dy * width + dx][2]
                if finite1(zn):
                    d = curr - wp.abs(zn)
                    dmin = wp.min(dmin, d)
                    dmax = wp.max(dmax, d)
                else:
                    n_inv += 1
                    sdx += dx
                    sdy += dy
            found = bool(False)
            dist = float(0.0)
            if n_inv == 0:
                found = True
                dist = dmax
                if wp.abs(dmin) > wp.abs(dmax):
                    dist = dmin
            else:
                fdx = float(sdx) / float(n_inv)
                fdy = float(sdy) / float(n_inv)
                s = int(1)
                while s < max_search:
                    sr = y + int(wp.floor(fdy * float(s)))
                    sc = x + int(wp.floor(fdx * float(s)))
                    if sr < 0 or sr >= height or sc < 0 or sc >= width:
                        break
                    zc = points[sr * width + sc][2]
                    if finite1(zc):
                        found = True
                        dist = curr - wp.abs(zc)
                        break
                    s += 1
            if found:
                if wp.abs(dist) > th * curr:
                    if dist > 0.0:
                        lab = lab | (types & 4)
                    else:
                        lab = lab | (types & 2)
            else:
                lab = lab | (types & 1)
        labels[i] = wp.uint8(lab)
        i += 1


@wp.func
def _clamp_index(x: int, y: int, width: int, height: int) -> int:
    return wp.clamp(y, 0, height - 1) * width + wp.clamp(x, 0, width - 1)


@wp.kernel(enable_backward=False)
def _smooth(normals: wp.array(dtype=wp.vec3), width: int, height: int, w0: float, w1: float, w2: float,
            sx: wp.array(dtype=float), sy: wp.array(dtype=float), n: int, chunk: int):
    # 3x3 Gaussian (sigma 1; weights w0 centre, w1 edge, w2 corner, PCL's kernel)
    # of n_x and n_y over the finite normals, renormalised; the additions run in
    # the reference's order.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        x = i % width
        y = i / width
        ax = float(0.0)
        ay = float(0.0)
        ws = float(0.0)
        c = normals[i]
        if finite1(c[0]) and finite1(c[1]):
            interior = x >= 1 and x < width - 1 and y >= 1 and y < height - 1
            for di in range(3):
                for dj in range(3):
                    w = w0
                    m = (di - 1) * (di - 1) + (dj - 1) * (dj - 1)
                    if m == 1:
                        w = w1
                    if m == 2:
                        w = w2
                    j = i + (di - 1) * width + (dj - 1)
                    if not interior:
                        j = _clamp_index(x + dj - 1, y + di - 1, width, height)
                    v = normals[j]
                    if finite1(v[0]) and finite1(v[1]):
                        ax = ax + w * v[0]
                        ay = ay + w * v[1]
                        ws = ws + w
            sx[i] = ax / ws
            sy[i] = ay / ws
        else:
            sx[i] = wp.nan
            sy[i] = wp.nan
        i += 1


@wp.kernel(enable_backward=False)
def _sobel(sx: wp.array(dtype=float), sy: wp.array(dtype=float), width: int, height: int,
           mag: wp.array(dtype=float), direction: wp.array(dtype=wp.int8), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        x = i % width
        y = i / width
        l = i - 1
        r = i + 1
        u = i - width
        d = i + width
        ul = u - 1
        ur = u + 1
        dl = d - 1
        dr = d + 1
        if x == 0 or x == width - 1 or y == 0 or y == height - 1:
            l = _clamp_index(x - 1, y, width, height)
            r = _clamp_index(x + 1, y, width, height)
            u = _clamp_index(x, y - 1, width, height)
            d = _clamp_index(x, y + 1, width, height)
            ul = _clamp_index(x - 1, y - 1, width, height)
            ur = _clamp_index(x + 1, y - 1, width, height)
            dl = _clamp_index(x - 1, y + 1, width, height)
            dr = _clamp_index(x + 1, y + 1, width, height)
        # Sums in the reference's order (PCL's kernels, correlation, clamped border).
        gx = -sx[ul]
        gx = gx + sx[ur]
        gx = gx - 2.0 * sx[l]
        gx = gx + 2.0 * sx[r]
        gx = gx - sx[dl]
        gx = gx + sx[dr]
        gy = -sy[ul]
        gy = gy - 2.0 * sy[u]
        gy = gy - sy[ur]
        gy = gy + sy[dl]
        gy = gy + 2.0 * sy[d]
        gy = gy + sy[dr]
        m = wp.sqrt(gx * gx + gy * gy)
        mag[i] = m
        b = wp.int8(-1)
        if finite1(gx) and finite1(gy):
            axv = wp.abs(gx)
            ayv = wp.abs(gy)
            if ayv <= TAN_22_5 * axv:
                b = wp.int8(0)
            elif axv <= TAN_22_5 * ayv:
                b = wp.int8(2)
            elif (gx > 0.0) == (gy > 0.0):
                b = wp.int8(1)
            else:
                b = wp.int8(3)
        direction[i] = b
        i += 1


@wp.kernel(enable_backward=False)
def _nms(mag: wp.array(dtype=float), direction: wp.array(dtype=wp.int8), width: int, height: int, t_low: float,
         maxima: wp.array(dtype=float), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        x = i % width
        y = i / width
        out = float(0.0)
        if x >= 1 and x < width - 1 and y >= 1 and y < height - 1:
            m = mag[i]
            b = int(direction[i])
            if b >= 0 and m >= t_low:
                a = float(0.0)
                c = float(0.0)
                if b == 0:
                    a = mag[i - 1]
                    c = mag[i + 1]
                elif b == 1:
                    a = mag[i - width - 1]
                    c = mag[i + width + 1]
                elif b == 2:
                    a = mag[i - width]
                    c = mag[i + width]
                else:
                    a = mag[i - width + 1]
                    c = mag[i + width - 1]
                if m >= a and m >= c:
                    out = m
        maxima[i] = out
        i += 1


@wp.kernel(enable_backward=False)
def _weak_unions(maxima: wp.array(dtype=float), width: int, height: int, parent: wp.array(dtype=wp.int32),
                 n: int, chunk: int):
    # Hysteresis as connected components: 8-connected nonzero maxima.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if maxima[i] > 0.0:
            x = i % width
            y = i / width
            if x + 1 < width and maxima[i + 1] > 0.0:
                uf_union(parent, i, i + 1)
            if y + 1 < height:
                if maxima[i + width] > 0.0:
                    uf_union(parent, i, i + width)
                if x + 1 < width and maxima[i + width + 1] > 0.0:
                    uf_union(parent, i, i + width + 1)
                if x > 0 and maxima[i + width - 1] > 0.0:
                    uf_union(parent, i, i + width - 1)
        i += 1


@wp.kernel(enable_backward=False)
def _strong_roots(maxima: wp.array(dtype=float), t_high: float, parent: wp.array(dtype=wp.int32),
                  strong: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if maxima[i] >= t_high:
            strong[uf_find(parent, i)] = 1
        i += 1


@wp.kernel(enable_backward=False)
def _curvature_labels(maxima: wp.array(dtype=float), parent: wp.array(dtype=wp.int32),
                      strong: wp.array(dtype=wp.int32), labels: wp.array(dtype=wp.uint8), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if maxima[i] > 0.0:
            if strong[uf_find(parent, i)] == 1:
                labels[i] = labels[i] | wp.uint8(8)
        i += 1


class _Engine(ChunkedEngine):
    def run(self, points: Any, normals: Any, prm: EdgeParams) -> EdgeResult:
        c = self.cache
        p = as_organized(points)
        nr = as_organized(normals, "normals")
        if nr.shape != p.shape:
            raise InputError(f"edges: normals {nr.shape} do not match points {p.shape}")
        h, w = p.shape[:2]
        n = h * w
        p_d = to_device(c, "points", p.reshape(-1, 3), wp.vec3)
        n_d = to_device(c, "normals", nr.reshape(-1, 3), wp.vec3)
        labels = c.get("labels", n, wp.uint8)
        types = int(prm.edge_types)
        if types & (EDGELABEL_NAN_BOUNDARY | EDGELABEL_OCCLUDING | EDGELABEL_OCCLUDED):
            self._launch(_depth_edges, n, [p_d, w, h, float(prm.depth_discontinuity), int(prm.max_search_neighbors),
                                           types, labels])
        else:
            labels.zero_()
        sx = c.get("sx", n, wp.float32)
        sy = c.get("sy", n, wp.float32)
        self._launch(_smooth, n, [n_d, w, h, *GAUSSIAN_WEIGHTS, sx, sy])
        mag = c.get("mag", n, wp.float32)
        direction = c.get("dir", n, wp.int8)
        self._launch(_sobel, n, [sx, sy, w, h, mag, direction])
        if types & EDGELABEL_HIGH_CURVATURE:
            maxima = c.get("maxima", n, wp.float32)
            self._launch(_nms, n, [mag, direction, w, h, float(prm.hc_canny_low), maxima])
            parent = c.get("parent", n, wp.int32)
            wp.copy(parent, iota(c, n))
            self._launch(_weak_unions, n, [maxima, w, h, parent])
            strong = c.zeros("strong", n, wp.int32)
            self._launch(_strong_roots, n, [maxima, float(prm.hc_canny_high), parent, strong])
            self._launch(_curvature_labels, n, [maxima, parent, strong, labels])
        return EdgeResult(to_host(labels, n).reshape(h, w), to_host(mag, n).reshape(h, w))


_ENGINES = ThreadEngines()  # per device and thread


# ----------------------------------------------------------------------------- public API

class OrganizedEdgeDetection:
    """``OrganizedEdgeDetection(params, device)(points (H,W,3), normals (H,W,3)) -> EdgeResult``."""

    def __init__(self, params: EdgeParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        # The PCL-style front end of every kernel module (parameters, device, the module's engine);
        # kept in each class, 3 lines, so that its signature and docstring read on their own.
        self.params = params or EdgeParams()
        self.device = resolve_device(device)
        self._engine = _Engine(self.device, _parallel)

    def __call__(self, points: Any, normals: Any) -> EdgeResult:
        return self._engine.run(points, normals, self.params)


def detect_edges(points: Any, normals: Any, params: EdgeParams | None = None, device: str | None = None
                 ) -> EdgeResult:
    """One-shot :class:`OrganizedEdgeDetection` (buffers shared per device and thread)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = _Engine(dev)
    return eng.run(points, normals, params or EdgeParams())
