"""The ``extract`` stage of ``weldseam bench``: the whole seam pipeline, frame in, result out.

Besides wall-clock times it counts, per frame, what the frame costs the device
(CONTRACTS.md section 2):

- ``launches``: kernel launches (``wp.launch`` and Warp's own scans and sorts);
- ``host_syncs``: device -> host readbacks (``wp.array.numpy()`` of a device array;
  on the CPU device these are free views, but each one is a synchronisation on a GPU);
- ``allocations_after_warmup``: device arrays allocated while the frame runs, once
  the extractor has seen a frame of that size (its buffers are then all in place);
- ``stages_ms``: the median of each stage's time (``SeamResult.timings_ms``; the
  stages read their results back, so on CUDA these are device times too).

The counters hook Warp's public entry points for the duration of the timed
frames only (a :class:`FrameProbe` context), so nothing is counted elsewhere.

Built-in frames: simulated Kinect v2 (512 x 424) and OAK-D (640 x 400, 1280 x 800)
views of the paper's families, the shapes and the touching joints, fixed seeds.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# (camera, family, seed): the frames `weldseam bench --stage extract` times without --cloud.
BUILTIN_SCENES = (
    ("kinect_v2", "paper_straight", 100), ("kinect_v2", "paper_inclined", 100),
    ("kinect_v2", "paper_curved", 100), ("kinect_v2", "plates_curved", 100), ("kinect_v2", "fillet", 100),
    ("oak_d", "paper_curved", 100), ("oak_d", "sphere", 100), ("oak_d", "lap", 100),
    ("oak_d_800p", "paper_curved", 100),
)


@dataclass
class FrameCounts:
    launches: int = 0
    host_syncs: int = 0
    allocations: int = 0


@dataclass
class FrameProbe:
    """Counts launches, readbacks and allocations on ``device`` while active (a context manager)."""

    device: str
    counts: FrameCounts = field(default_factory=FrameCounts)

    def __enter__(self) -> "FrameProbe":
        from weldseam.kernels.device import warp

        wp = warp()
        self._wp = wp
        array = wp.array
        self._saved = (wp.launch, array.numpy, array._init_new, wp.utils.array_scan, wp.utils.radix_sort_pairs,
                       wp.Launch.launch)
        launch, numpy, init_new, scan, radix, replay = self._saved
        counts, device = self.counts, self.device

        def on_device(arr) -> bool:
            return str(getattr(arr, "device", "")) == device

        def counted_launch(*a, **k):
            if not k.get("record_cmd"):      # a recorded launch counts when it is replayed
                counts.launches += 1
            return launch(*a, **k)

        def counted_replay(cmd, *a, **k):
            counts.launches += 1
            return replay(cmd, *a, **k)

        def counted_numpy(arr, *a, **k):
            if on_device(arr):
                counts.host_syncs += 1
            return numpy(arr, *a, **k)

        def counted_init_new(arr, dtype, shape, strides, device_, *a, **k):
            result = init_new(arr, dtype, shape, strides, device_, *a, **k)
            if on_device(arr):
                counts.allocations += 1
            return result

        def counted_scan(*a, **k):
            counts.launches += 1
            return scan(*a, **k)

        def counted_radix(*a, **k):
            counts.launches += 1
            return radix(*a, **k)

        wp.launch = counted_launch
        array.numpy = counted_numpy
        array._init_new = counted_init_new
        wp.utils.array_scan = counted_scan
        wp.utils.radix_sort_pairs = counted_radix
        wp.Launch.launch = counted_replay
        return self

    def __exit__(self, *exc: Any) -> None:
        wp = self._wp
        (wp.launch, wp.array.numpy, wp.array._init_new, wp.utils.array_scan, wp.utils.radix_sort_pairs,
         wp.Launch.launch) = self._saved


def builtin_frames() -> list[tuple[str, Any]]:
    """``(name, Frame)`` of :data:`BUILTIN_SCENES`, rendered on the CPU."""
    from weldseam.sim import render_scene

    out = []
    for camera, family, seed in BUILTIN_SCENES:
        scene = render_scene(family, seed=seed, camera=camera)
        out.append((f"sim_{camera}_{family}_{seed}", scene.frame))
    return out


def measure_extract(extractor: Any, frame: Any, repeat: int) -> dict[str, Any]:
    """Warm up once, then time ``repeat`` frames; the figures of CONTRACTS.md section 2."""
    extractor(frame)  # compilation, buffers of this frame size
    extractor(frame)
    times: list[float] = []
    stages: dict[str, list[float]] = {}
    per_frame: list[FrameCounts] = []
    result = None
    for _ in range(repeat):
        with FrameProbe(extractor.device) as probe:
            t0 = time.perf_counter()
            result = extractor(frame)
            times.append((time.perf_counter() - t0) * 1e3)
        per_frame.append(probe.counts)
        for name, ms in result.timings_ms.items():
            if name != "total":
                stages.setdefault(name, []).append(ms)
    return {
        "ms_median": statistics.median(times), "ms_min": min(times), "ms_max": max(times),
        "ms_p90": float(np.percentile(times, 90)),
        "stages_ms": {k: round(statistics.median(v), 3) for k, v in stages.items()},
        "host_syncs": int(statistics.median(c.host_syncs for c in per_frame)),
        "allocations_after_warmup": int(max(c.allocations for c in per_frame)),
        "launches": int(statistics.median(c.launches for c in per_frame)),
        "status": result.status if result is not None else "",
        "out_size": int(len(result.seam_points)) if result is not None else 0,
    }


def extract_rows(frames: list[tuple[str, Any]] | None, device: str, repeat: int) -> list[dict[str, Any]]:
    """``weldseam bench --stage extract``: the seam pipeline on the given (name, frame) pairs, or on
    the built-in simulated frames; one row each (CONTRACTS.md section 2)."""
    import sys

    from weldseam.seam import SeamExtractor

    frames = frames if frames is not None else builtin_frames()
    extractor = SeamExtractor(params=None, device=device)
    rows = []
    for name, frame in frames:
        n = int(np.prod(frame.points.shape[:-1]))
        sys.stderr.write(f"bench: extract on {name} ({n} points, {device}) ...\n")
        sys.stderr.flush()
        m = measure_extract(extractor, frame, repeat)
        rows.append({
            "stage": "extract", "cloud": name, "n_points": n, "device": device, "repeat": int(repeat),
            "ms_median": round(m["ms_median"], 4), "ms_min": round(m["ms_min"], 4), "ms_max": round(m["ms_max"], 4),
            "out_size": m["out_size"], "mpts_per_s": round(n / m["ms_median"] / 1e3, 3) if m["ms_median"] > 0 else None,
            "ms_p90": round(m["ms_p90"], 4), "stages_ms": m["stages_ms"], "host_syncs": m["host_syncs"],
            "allocations_after_warmup": m["allocations_after_warmup"], "launches": m["launches"],
            "status": m["status"],
        })
    return rows
