"""Stream compaction through a prefix sum, shared by the kernel modules.

A kernel writes 0/1 flags; their inclusive prefix sum gives every flagged element
its output slot (``incl[i] - 1``) and the last entry the number kept, which is the
one value the host reads back. RANSAC's candidate points, the grid's cell starts,
the voxel grid's runs and voxels and the ranked components are all compacted so.
"""

from __future__ import annotations

from typing import Any

from weldseam.kernels._arrays import BufferCache
from weldseam.kernels._funcs import chunk_span
from weldseam.kernels.device import warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile


def inclusive_scan(cache: BufferCache, name: str, flags: Any, n: int) -> tuple[Any, int]:
    """``(incl, total)``: the inclusive prefix sum of ``flags[:n]`` (int32, ``n >= 1``) in the
    cached buffer ``name``, and its last entry (one synchronisation on a GPU)."""
    out = cache.get(name, n, wp.int32)
    wp.utils.array_scan(flags, out, inclusive=True)
    return out, int(out[n - 1:n].numpy()[0])


@wp.kernel(enable_backward=False)
def flagged_positions(flag: wp.array(dtype=wp.int32), incl: wp.array(dtype=wp.int32),
                      positions: wp.array(dtype=wp.int32), n: int, chunk: int):
    """``positions[:total]``: the indices ``i`` with ``flag[i] == 1``, ascending; a
    ``positions`` one longer also gets ``n`` after them (where the last run ends)."""
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if flag[i] == 1:
            positions[incl[i] - 1] = i
        if i == n - 1 and positions.shape[0] > incl[i]:
            positions[incl[i]] = n
        i += 1
