"""The benchmark behind ``weldseam bench`` (CONTRACTS.md section 2).

Each (stage, cloud, device) is run once to warm up (kernel compilation, buffer
allocation), then ``repeat`` times; the figures are the median, minimum and
maximum wall-clock milliseconds of those runs. A run includes the transfers
to and from the device that a caller needing the result on the host pays.
Inputs of the ``cluster`` and ``centroid_shift`` stages are the voxelized
cloud (leaf 0.005 m), prepared outside the timing.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from weldseam.errors import InputError, UsageError

ORGANIZED_ONLY = {"normals", "edges"}
ORGANIZED_SIZES = ((512, 424), (640, 480), (1280, 800))
UNORGANIZED_SIZES = (1_000_000, 4_000_000)

# Fixed benchmark parameters (CONTRACTS.md section 2).
LEAF = 0.005
RANSAC_DISTANCE = 0.005
RANSAC_ITERATIONS = 1000
CLUSTER_TOLERANCE = 0.008
CLUSTER_MIN_SIZE = 50
DEPTH_CHANGE = 0.02
SMOOTHING = 10.0
SHIFT_RADIUS = 0.01


@dataclass
class Cloud:
    name: str
    points: np.ndarray          # (H, W, 3) or (N, 3) float32
    frame: Any = None           # weldseam.cloud.Frame, the extract stage's input

    @property
    def organized(self) -> bool:
        return self.points.ndim == 3

    @property
    def n_points(self) -> int:
        return int(np.prod(self.points.shape[:-1]))


def builtin_clouds() -> list[Cloud]:
    from weldseam.cloud.frame import Frame
    from weldseam.kernels.synthetic import camera, tabletop, tabletop_unorganized

    out = []
    for w, h in ORGANIZED_SIZES:
        pts = tabletop(w, h)
        out.append(Cloud(f"synthetic_{w}x{h}", pts, Frame(points=pts, intrinsics=camera(w, h))))
    for n in UNORGANIZED_SIZES:
        pts = tabletop_unorganized(n)
        out.append(Cloud(f"synthetic_{n // 1_000_000}M", pts, Frame(points=pts)))
    return out


def file_clouds(paths: list[str]) -> list[Cloud]:
    from weldseam.cloud.io import read_cloud

    out = []
    for path in paths:
        frame = read_cloud(path)
        out.append(Cloud(path, frame.points, frame))
    return out


class Stages:
    """Prepares each stage's input once per cloud and returns ``run() -> out_size``."""

    def __init__(self, device: str):
        from weldseam import kernels as K

        self.K = K
        self.device = device
        self.voxel = K.VoxelGrid(K.VoxelGridParams(LEAF), device)
        self.normals = K.NormalEstimation(K.NormalParams(smoothing_size=SMOOTHING,
                                                         max_depth_change_factor=DEPTH_CHANGE), device)
        self.edges = K.OrganizedEdgeDetection(K.EdgeParams(), device)
        self.cluster = K.EuclideanClusterExtraction(K.ClusterParams(CLUSTER_TOLERANCE, CLUSTER_MIN_SIZE), device)
        self.shift = K.CentroidShift(K.CentroidShiftParams(SHIFT_RADIUS), device)
        self.ransac = K.RansacParams(distance_threshold=RANSAC_DISTANCE, max_iterations=RANSAC_ITERATIONS)
        self._voxelized: dict[str, np.ndarray] = {}
        self._normals: dict[str, np.ndarray] = {}

    def voxelized(self, cloud: Cloud) -> np.ndarray:
        if cloud.name not in self._voxelized:
            self._voxelized[cloud.name] = self.voxel(cloud.points).centroids
        return self._voxelized[cloud.name]

    def prepare(self, stage: str, cloud: Cloud) -> Callable[[], int] | str:
        """The timed callable, or a string saying why the stage is skipped."""
        K = self.K
        if stage in ORGANIZED_ONLY and not cloud.organized:
            return "organized-only stage, cloud is unorganized"
        if stage == "voxel":
            return lambda: len(self.voxel(cloud.points))
        if stage == "ransac_plane":
            flat = cloud.points.reshape(-1, 3)
            return lambda: K.fit_plane(flat, self.ransac, device=self.device).n_inliers
        if stage == "cluster":
            v = self.voxelized(cloud)
            return lambda: self.cluster(v).n_clusters
        if stage == "centroid_shift":
            v = self.voxelized(cloud)
            return lambda: int(len(self.shift(v).count))
        if stage == "normals":
            return lambda: int(np.isfinite(self.normals(cloud.points).normals[..., 0]).sum())
        if stage == "edges":
            if cloud.name not in self._normals:
                self._normals[cloud.name] = self.normals(cloud.points).normals
            nrm = self._normals[cloud.name]
            return lambda: int(np.count_nonzero(self.edges(cloud.points, nrm).labels))
        raise UsageError(f"unknown stage {stage!r}")


def time_stage(run: Callable[[], int], repeat: int) -> tuple[list[float], int]:
    out_size = run()  # warm-up: compilation, allocation
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out_size = run()
        times.append((time.perf_counter() - t0) * 1e3)
    return times, out_size


#: the kernels' own stages; the application adds the others (``extract``: weldseam.seam.bench)
KERNEL_STAGES = ("voxel", "ransac_plane", "cluster", "normals", "edges", "centroid_shift")


def main(args: argparse.Namespace, extra_stages: dict[str, Callable[..., list[dict[str, Any]]]] | None = None) -> int:
    """``extra_stages``: stage name -> rows(frames or None, device, repeat), timed before the kernels'
    stages; ``frames`` are the ``--cloud`` files as (name, frame), None for the stage's own inputs."""
    from weldseam.kernels.device import resolve_device

    extra_stages = extra_stages or {}

    if args.repeat < 1:
        raise UsageError("--repeat must be at least 1")
    if args.json:
        from pathlib import Path

        if not Path(args.json).resolve().parent.is_dir():
            raise InputError("output folder does not exist", Path(args.json).resolve().parent)
    device = resolve_device(args.device)
    stages = list(dict.fromkeys(args.stage or (*KERNEL_STAGES, *extra_stages)))
    kernel_stages = [s for s in stages if s not in extra_stages]
    # The synthetic tabletops (up to 4 M points) are built only for the kernel stages:
    # the pipeline's own built-in inputs are simulated camera frames.
    clouds = file_clouds(args.cloud) if args.cloud else (builtin_clouds() if kernel_stages else [])
    bench = Stages(device)
    rows: list[dict[str, Any]] = []
    skipped: list[str] = []
    for stage in (s for s in stages if s in extra_stages):
        rows += extra_stages[stage]([(c.name, c.frame) for c in clouds] if args.cloud else None, device, args.repeat)
    for cloud in clouds:
        for stage in kernel_stages:
            prepared = bench.prepare(stage, cloud)
            if isinstance(prepared, str):
                msg = f"{stage} on {cloud.name}: skipped ({prepared})"
                skipped.append(msg)
                sys.stderr.write(f"bench: {msg}\n")
                continue
            sys.stderr.write(f"bench: {stage} on {cloud.name} ({cloud.n_points} points, {device}) ...\n")
            sys.stderr.flush()
            times, out_size = time_stage(prepared, args.repeat)
            med = statistics.median(times)
            n_in = len(bench.voxelized(cloud)) if stage in ("cluster", "centroid_shift") else cloud.n_points
            rows.append({
                "stage": stage, "cloud": cloud.name, "n_points": int(n_in), "device": device,
                "repeat": int(args.repeat), "ms_median": round(med, 4), "ms_min": round(min(times), 4),
                "ms_max": round(max(times), 4), "out_size": int(out_size),
                "mpts_per_s": round(n_in / med / 1e3, 3) if med > 0 else None,
            })
    print(format_table(rows))
    for msg in skipped:
        print(f"skipped: {msg}")
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, rows)
    return 0


def format_table(rows: list[dict[str, Any]]) -> str:
    head = ("stage", "cloud", "n_points", "device", "median ms", "min ms", "max ms", "out_size", "Mpts/s")
    body = [(r["stage"], r["cloud"], str(r["n_points"]), r["device"], f"{r['ms_median']:.3f}",
             f"{r['ms_min']:.3f}", f"{r['ms_max']:.3f}", str(r["out_size"]),
             "" if r["mpts_per_s"] is None else f"{r['mpts_per_s']:.2f}") for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)
