"""The virtual camera's z-buffer and hole fill against per-pixel loops written out in this file."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.errors import InputError
from weldseam.kernels.zbuffer import ZBuffer

W, H, F, CX, CY = 40, 30, 50.0, 20.0, 15.0


def _cloud(seed: int = 0) -> np.ndarray:
    """Two surfaces 10 mm apart (the far one partly hidden), points outside the image and behind the camera."""
    rng = np.random.default_rng(seed)
    n = 6000
    x = (rng.random(n) - 0.5) * 0.9
    y = (rng.random(n) - 0.5) * 0.7
    z = np.where(rng.random(n) < 0.7, 1.0, 1.010) + 0.0005 * rng.standard_normal(n)
    q = np.c_[x, y, z].astype(np.float32)
    q[:50, 2] = -0.5          # behind the camera
    q[50:60, 2] = 0.0005      # at the camera
    q[60:80, 0] = 3.0         # outside the image
    q[100:110] = q[200]       # exact duplicates of one point: equal depths, the last one owns the pixel
    return q


def _oracle(q: np.ndarray, index: np.ndarray, surface: float) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: every point that lands there, its nearest depth, the float64 mean of the points
    within ``surface`` of it and the last of the nearest points."""
    hits: dict[int, list[int]] = {}
    for i, p in enumerate(q):
        if not p[2] > 1e-3:
            continue
        u = np.rint(np.float32(p[0] * np.float32(F / p[2]) + np.float32(CX)))
        v = np.rint(np.float32(p[1] * np.float32(F / p[2]) + np.float32(CY)))
        if 0 <= u < W and 0 <= v < H:
            hits.setdefault(int(v) * W + int(u), []).append(i)
    grid = np.full((H * W, 3), np.nan, dtype=np.float32)
    owner = np.full(H * W, -1, dtype=np.int64)
    for k, members in hits.items():
        z_near = min(q[i, 2] for i in members)
        near = [i for i in members if q[i, 2] - z_near <= np.float32(surface)]
        grid[k] = (np.sum(q[near].astype(np.float64), axis=0) / len(near)).astype(np.float32)
        owner[k] = index[[i for i in members if q[i, 2] == z_near][-1]]
    return grid.reshape(H, W, 3), owner


def _fill_oracle(grid: np.ndarray, tol: float) -> tuple[np.ndarray, int]:
    out, filled = grid.copy(), 0
    for v in range(H):
        for u in range(W):
            if np.isfinite(grid[v, u, 2]):
                continue
            best, value = np.inf, None
            for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a, b = (v - dv, u - du), (v + dv, u + du)
                if not (0 <= a[0] < H and 0 <= a[1] < W and 0 <= b[0] < H and 0 <= b[1] < W):
                    continue
                dz = abs(grid[a][2] - grid[b][2])
                if dz < np.float32(tol) and dz < best:
                    best, value = dz, np.float32(0.5) * (grid[a] + grid[b])
            if value is not None:
                out[v, u], filled = value, filled + 1
    return out, filled


ENGINES = [pytest.param("cpu", None, id="cpu-serial"), pytest.param("cpu", True, id="cpu-parallel-plan"),
           pytest.param("cuda:0", None, id="cuda", marks=pytest.mark.cuda)]


@pytest.mark.parametrize("device,parallel", ENGINES)
def test_each_pixel_holds_the_mean_of_its_first_surface_and_its_nearest_point(device, parallel):
    q = _cloud()
    index = np.arange(len(q), dtype=np.int64) * 3 + 7
    grid, owner = ZBuffer(device, _parallel=parallel)(q, index, W, H, F, F, CX, CY, 0.004)
    want_grid, want_owner = _oracle(q, index, 0.004)
    assert np.array_equal(np.isfinite(grid[..., 2]), np.isfinite(want_grid[..., 2]))
    if device == "cpu" and not parallel:
        assert np.array_equal(grid, want_grid, equal_nan=True)  # the same sums in the same order
    else:
        np.testing.assert_allclose(grid, want_grid, atol=1e-6)
    assert np.array_equal(owner, want_owner)
    # The far surface only shows where the near one left a pixel empty: nothing of it is averaged in.
    seen = grid[np.isfinite(grid[..., 2])]
    assert ((seen[:, 2] < 1.004) | (seen[:, 2] > 1.006)).all()


@pytest.mark.parametrize("device,parallel", ENGINES)
def test_one_pixel_holes_between_two_sides_of_about_one_depth_are_filled(device, parallel):
    rng = np.random.default_rng(4)
    grid = np.ones((H, W, 3), dtype=np.float32) * rng.random((H, W, 1)).astype(np.float32) * 0.004 + [0, 0, 1.0]
    grid = grid.astype(np.float32)
    holes = rng.random((H, W)) < 0.15
    grid[holes] = np.nan
    grid[10:12, :, :] = np.nan            # a two-pixel stripe: its rows have a hole on one side only
    grid[20, 5:9, 2] += 0.02              # a step: holes beside it are not bridged across it
    out, filled = ZBuffer(device, _parallel=parallel).fill_single_holes(grid, 0.003)
    want, want_filled = _fill_oracle(grid, 0.003)
    assert filled == want_filled > 0
    assert np.array_equal(out, want, equal_nan=True)
    assert np.isnan(grid).any()           # the input is left as it was


def test_bad_input_is_refused():
    zb = ZBuffer("cpu")
    with pytest.raises(InputError, match="M x 3"):
        zb(np.zeros((5, 2), np.float32), np.arange(5), W, H, F, F, CX, CY, 0.004)
    with pytest.raises(InputError, match="camera"):
        zb(np.zeros((5, 3), np.float32), np.arange(5), 0, H, F, F, CX, CY, 0.004)
    with pytest.raises(InputError, match="H x W x 3"):
        zb.fill_single_holes(np.zeros((4, 4)), 0.003)
