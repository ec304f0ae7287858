"""Oriented line means of an image: the strongest straight segment through each pixel.

For every pixel with a finite value (at least ``min_value``), and each of ``orientations`` directions
``theta_k = k pi / K`` (image x towards image y), the mean of the finite values
at the pixels ``round((x, y) + t (cos theta_k, sin theta_k))``, ``t = -L .. L``;
the pixel gets the largest mean over the directions and that direction's index.
A direction with fewer than ``min_fraction`` of its ``2L + 1`` taps finite gives
no mean; a pixel with none gets NaN (and index -1).

A faint line (a sub-pixel gap: a few pixels along it see a little deeper than
their neighbours) is a run of weak values; their mean along the line has
``sqrt(2L + 1)`` times the signal-to-noise ratio of one pixel, while noise
averages out in every direction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, to_device, to_host
from weldseam.kernels._funcs import chunk_span, finite1
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["LineFilter", "LineFilterParams", "line_means"]


@dataclass(frozen=True)
class LineFilterParams:
    """half_length: L (px, >= 1); orientations: K (>= 2); min_fraction: finite taps a mean needs (0-1];
    min_value: pixels whose own value is below this get no mean (NaN), though they still count as
    taps of their neighbours' segments (a caller that only wants lines through high pixels
    saves the rest of the work); -inf: every finite pixel."""

    half_length: int = 5
    orientations: int = 12
    min_fraction: float = 0.6
    min_value: float = float("-inf")

    def __post_init__(self) -> None:
        if not (isinstance(self.half_length, (int, np.integer)) and 1 <= self.half_length <= 64):
            raise InputError(f"line filter: half_length must be an integer 1-64 px, got {self.half_length}")
        if not (isinstance(self.orientations, (int, np.integer)) and 2 <= self.orientations <= 64):
            raise InputError(f"line filter: orientations must be an integer 2-64, got {self.orientations}")
        if not (0.0 < self.min_fraction <= 1.0):
            raise InputError(f"line filter: min_fraction must be in (0, 1], got {self.min_fraction}")


@wp.kernel(enable_backward=False)
def _lines(values: wp.array(dtype=float), width: int, height: int, taps: wp.array(dtype=wp.vec2i), n_taps: int,
           k_dirs: int, min_taps: int, min_value: float, best: wp.array(dtype=float), best_k: wp.array(dtype=wp.int32),
           n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        b = float(wp.nan)
        bk = int(-1)
        if finite1(values[i]) and values[i] >= min_value:
            y = i / width
            x = i - y * width
            k = int(0)
            while k < k_dirs:
                acc = float(0.0)
                cnt = int(0)
                j = k * n_taps
                j1 = j + n_taps
                while j < j1:
                    o = taps[j]
                    xx = x + o[0]
                    yy = y + o[1]
                    if xx >= 0 and xx < width and yy >= 0 and yy < height:
                        v = values[yy * width + xx]
                        if finite1(v):
                            acc += v
                            cnt += 1
                    j += 1
                if cnt >= min_taps:
                    m = acc / float(cnt)
                    if bk < 0 or m > b:
                        b = m
                        bk = k
                k += 1
        best[i] = b
        best_k[i] = wp.int32(bk)
        i += 1


def tap_offsets(params: LineFilterParams) -> np.ndarray:
    """``(K (2L + 1), 2)`` int32 pixel offsets (dx, dy) of every direction's taps, direction-major."""
    k = np.arange(params.orientations)
    t = np.arange(-params.half_length, params.half_length + 1)
    ang = np.pi * k / params.orientations
    dx = np.rint(t[None, :] * np.cos(ang)[:, None])
    dy = np.rint(t[None, :] * np.sin(ang)[:, None])
    return np.ascontiguousarray(np.stack([dx, dy], -1).reshape(-1, 2).astype(np.int32))


class LineFilter(ChunkedEngine):
    """``LineFilter(device)(values (H, W), params) -> (best mean (H, W) float32, direction (H, W) int32)``."""

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)

    def __call__(self, values: Any, params: LineFilterParams) -> tuple[np.ndarray, np.ndarray]:
        v = np.ascontiguousarray(np.asarray(values, dtype=np.float32))
        if v.ndim != 2:
            raise InputError(f"line filter: values must be an H x W image, got shape {v.shape}")
        h, w = v.shape
        n = h * w
        c = self.cache
        v_d = to_device(c, "values", v.reshape(-1), wp.float32)
        best = c.get("best", n, wp.float32)
        best_k = c.get("best_k", n, wp.int32)
        taps = 2 * params.half_length + 1
        min_taps = max(1, int(np.ceil(params.min_fraction * taps - 1e-9)))
        t_d = to_device(c, "taps", tap_offsets(params), wp.vec2i)
        lo = float(max(params.min_value, -3.0e38))
        self._launch(_lines, n, [v_d, w, h, t_d, taps, int(params.orientations), min_taps, lo, best, best_k])
        return to_host(best, n).reshape(h, w), to_host(best_k, n).reshape(h, w)


_ENGINES = ThreadEngines()  # per device and thread


def line_means(values: Any, params: LineFilterParams, device: str | None = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Best oriented line mean and its direction index per pixel (module docstring)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = LineFilter(dev)
    return eng(values, params)
