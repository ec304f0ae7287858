"""Regenerate the bundled recordings, byte for byte: ``.venv/bin/python recordings/make_recordings.py``.

Every file comes from the simulator (``weldseam.sim``) with fixed seeds, fixed stamps
(from 2026-01-01T00:00:00Z) and no wall-clock time anywhere, so two runs write the same
bytes. What a recording holds:

* ``/camera/frame``: graph messages ``weldseam/frame``, depth as uint16 millimetres
  (``depth_scale`` 0.001, 0 = no return) the way a Kinect v2 delivers it, cut to a
  region of interest around the workpiece (the intrinsics' principal point is moved
  with the cut, so the cloud is exactly the one the full image would give there);
* ``/ground_truth``: the simulator's :class:`weldseam.sim.GroundTruth` of each frame as
  JSON (seam coordinates rounded to 10 micrometres, ``intrinsics`` of the cut image and
  its ``roi`` in the full one), ``/ground_truth/seam``, the true centre lines for
  Foxglove, and ``/ground_truth/tf``, the camera's pose in the ``world`` frame (table top
  at z = 0, z up);
* the Foxglove views of :mod:`weldseam.recording.views`;
* ``seam_results.mcap``: ``/seam/seam``, the seam pipeline's result for every frame of
  ``moving_curved.mcap`` (same stamps; open both files together in Foxglove).

Options: ``--out DIR`` (default: this folder), ``--only NAME ...``, ``--device``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
START_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z
CELL = "sim"
ROI_MARGIN_PX = 32
SIZE_LIMIT_BYTES = 20_000_000  # all bundled recordings together
FILE_LIMIT_BYTES = 5_000_000  # any one of them (a clone should not fetch a large binary)


@dataclasses.dataclass(frozen=True)
class Spec:
    name: str
    family: str
    seed: int
    n_frames: int
    fps: float
    speed_mm_s: float = 0.0
    angular_speed_deg_s: float = 0.0
    cloud_rate_hz: float | None = None   # Foxglove cloud views per second (None: every frame)
    depth_rate_hz: float | None = None   # Foxglove depth-image views per second (None: every frame)
    truth_every: int = 1                 # ground truth on every n-th frame
    description: str = ""


STATIC = tuple(Spec(f"{fam}.mcap", fam, seed, n_frames=6, fps=2.0,
                    description=f"the paper's {cut} cylinder cut, static, 3 s at 2 Hz (Kinect v2, ToF noise)")
               for fam, seed, cut in (("paper_straight", 11, "straight"), ("paper_inclined", 12, "inclined"),
                                      ("paper_curved", 13, "curved")))
MOVING = Spec("moving_curved.mcap", "paper_curved", 21, n_frames=150, fps=15.0, speed_mm_s=10.0,
              angular_speed_deg_s=1.0, cloud_rate_hz=1.0, depth_rate_hz=5.0, truth_every=3,
              description="a curved cut moving on the table at 10 mm/s and 1 deg/s, 10 s at 15 Hz "
                          "(ground truth on every 3rd frame)")
SEAM_RESULTS = "seam_results.mcap"
ALL = tuple(s.name for s in STATIC) + (MOVING.name, SEAM_RESULTS)


def depth_mm(frame) -> np.ndarray:
    """The frame's z channel as uint16 millimetres, 0 where there is no return."""
    z = frame.depth()
    return np.where(np.isfinite(z) & (z > 0), np.round(z * 1000.0), 0).astype(np.uint16)


def roi_of(label_images, shape, margin: int = ROI_MARGIN_PX) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1): the workpiece's pixels (labels 2 and 3) in any frame, plus a margin."""
    us, vs = [], []
    for labels in label_images:
        v, u = np.nonzero((labels == 2) | (labels == 3))
        if len(u):
            us += [u.min(), u.max()]
            vs += [v.min(), v.max()]
    h, w = shape
    if not us:
        return 0, 0, w, h
    return (int(max(0, min(us) - margin)), int(max(0, min(vs) - margin)), int(min(w, max(us) + margin + 1)),
            int(min(h, max(vs) + margin + 1)))


def cut_intrinsics(intr, roi):
    from weldseam.cloud import CameraIntrinsics

    u0, v0, u1, v1 = roi
    return CameraIntrinsics(u1 - u0, v1 - v0, intr.fx, intr.fy, intr.cx - u0, intr.cy - v0)


def frame_message(depth: np.ndarray, intr, stamp: int, seq: int):
    from weldseam.graph.message import Message

    return Message("weldseam/frame", stamp=stamp, seq=seq, frame_id="camera", arrays={"depth": depth},
                   meta={"intrinsics": intr.to_dict(), "depth_scale": 0.001})


def truth_json(truth, intr, roi) -> dict:
    d = truth.to_dict()
    for seam in d["seams"]:
        for key in ("centerline", "edge_a", "edge_b"):
            seam[key] = np.round(np.asarray(seam[key]), 5).tolist()
        seam["torch_dir"] = np.round(np.asarray(seam["torch_dir"]), 4).tolist()
    u0, v0, u1, v1 = roi
    d["intrinsics"] = intr.to_dict()
    d["roi"] = {"u0": u0, "v0": v0, "width": u1 - u0, "height": v1 - v0}
    return d


def truth_view(truth, stamp: int, step: int = 2):
    """The true centre lines as one SceneUpdate (green, every ``step``-th 1 mm sample), for Foxglove."""
    import foxglove.messages as fm

    from weldseam.recording.views import View, timestamp

    lines = [fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.0015,
                              points=[fm.Point3(x=float(x), y=float(y), z=float(z))
                                      for x, y, z in np.vstack([s.centerline[::step], s.centerline[-1:]])],
                              color=fm.Color(r=0.1, g=0.9, b=0.2, a=1.0))
             for s in truth.seams]
    entity = fm.SceneEntity(timestamp=timestamp(stamp), frame_id="camera", id="true_seam", lines=lines)
    return View("/ground_truth/seam", fm.SceneUpdate(entities=[entity]))


def camera_transform(truth, stamp: int):
    """``world`` -> ``camera`` (the simulator's camera pose; world: table top at z = 0, z up),
    so Foxglove can show the scene upright with ``world`` as its display frame."""
    import foxglove.messages as fm

    from weldseam.recording.views import View, quaternion_from_matrix, timestamp

    t = np.asarray(truth.camera_to_world, dtype=np.float64)
    q = quaternion_from_matrix(t[:3, :3])
    return View("/ground_truth/tf", fm.FrameTransform(
        timestamp=timestamp(stamp), parent_frame_id="world", child_frame_id="camera",
        translation=fm.Vector3(x=float(t[0, 3]), y=float(t[1, 3]), z=float(t[2, 3])),
        rotation=fm.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))


def render(spec: Spec, device: str):
    """Yield (depth uint16 full image, labels, truth, intrinsics, stamp, seq) for each frame."""
    from weldseam.sim import render_sequence

    for scene in render_sequence(spec.family, seed=spec.seed, n_frames=spec.n_frames, fps=spec.fps,
                                 speed_mm_s=spec.speed_mm_s, angular_speed_deg_s=spec.angular_speed_deg_s,
                                 device=device, start_stamp_ns=START_NS):
        yield depth_mm(scene.frame), scene.labels, scene.truth, scene.frame.intrinsics, scene.frame.stamp, scene.frame.seq


def write_recording(spec: Spec, out: Path, device: str = "cpu", progress=None) -> list:
    """Render ``spec`` and write it to ``out`` atomically; returns the frame messages written."""
    from weldseam.fileio import atomic_path
    from weldseam.recording.views import ViewOptions
    from weldseam.recording.writer import RecordingWriter

    frames = list(render(spec, device))
    roi = roi_of([f[1] for f in frames], frames[0][0].shape)
    intr = cut_intrinsics(frames[0][3], roi)
    u0, v0, u1, v1 = roi
    sent = []
    meta = {"cell": CELL, "tool": "recordings/make_recordings.py", "family": spec.family, "seed": spec.seed,
            "camera": frames[0][2].camera, "noise": frames[0][2].noise, "fps": spec.fps,
            "speed_mm_s": spec.speed_mm_s, "roi": f"{u0},{v0},{u1 - u0},{v1 - v0}", "description": spec.description}
    with atomic_path(out) as tmp:
        with RecordingWriter(tmp, flush_interval_s=None, metadata=meta,
                             views=ViewOptions(cloud_stride=2, cloud_max_rate_hz=spec.cloud_rate_hz,
                                               depth_max_rate_hz=spec.depth_rate_hz)) as w:
            for i, (depth, _labels, truth, _, stamp, seq) in enumerate(frames):
                msg = frame_message(np.ascontiguousarray(depth[v0:v1, u0:u1]), intr, stamp, seq)
                w.write_graph_message("/camera/frame", msg, channel_metadata={"weldseam.key": "camera/frame"})
                if i % spec.truth_every == 0:
                    w.write_json("/ground_truth", truth_json(truth, intr, roi), stamp,
                                 schema_name="weldseam.GroundTruth")
                    w.write_view(truth_view(truth, stamp), stamp, view_of="/ground_truth")
                    w.write_view(camera_transform(truth, stamp), stamp, view_of="/ground_truth")
                sent.append(msg)
                if progress:
                    progress(spec.name, i + 1, len(frames))
    return sent


def seam_message(result, seq: int):
    """A seam result as the graph carries it (no timings: they differ run to run)."""
    from weldseam.graph.message import Message

    arrays = {"path": result.path.astype(np.float64), "seam_points": result.seam_points.astype(np.float64),
              "torch_dir": result.torch_dir.astype(np.float64), "seam_side": result.seam_side.astype(np.int8)}
    meta = {"status": result.status, "length_m": round(float(result.length_m), 6), "joint": result.joint,
            "gap_m": None if not np.isfinite(result.gap_m) else round(float(result.gap_m), 6)}
    if result.status != "ok":
        meta["reason"] = result.reason
    return Message("weldseam/seam", stamp=result.stamp, seq=seq, frame_id=result.frame_id, arrays=arrays, meta=meta)


def write_seam_results(frames_mcap: Path, out: Path, device: str = "cpu", progress=None) -> int:
    """Run the seam pipeline over every frame of ``frames_mcap``; write ``/seam/seam``."""
    from weldseam.fileio import atomic_path
    from weldseam.graph.message import message_to_frame
    from weldseam.recording.reader import iter_frames
    from weldseam.recording.writer import RecordingWriter
    from weldseam.seam import SeamExtractor

    extractor = SeamExtractor(device=device)
    frames = [(i, m.graph_message(copy=True)) for i, m in iter_frames(frames_mcap)]
    meta = {"cell": CELL, "tool": "recordings/make_recordings.py", "source": frames_mcap.name,
            "description": f"the seam pipeline's result for each frame of {frames_mcap.name}"}
    with atomic_path(out) as tmp:
        with RecordingWriter(tmp, flush_interval_s=None, metadata=meta) as w:
            for i, msg in frames:
                result = extractor(message_to_frame(msg))
                w.write_graph_message("/seam/seam", seam_message(result, i), msg.stamp,
                                      channel_metadata={"weldseam.key": "seam/seam"})
                if progress:
                    progress(out.name, i + 1, len(frames))
    return len(frames)


def readme(out_dir: Path) -> str:
    from weldseam.recording.info import describe_recording

    lines = ["# Bundled recordings", "",
             "Made by `recordings/make_recordings.py` from the simulator (fixed seeds, byte for byte",
             "reproducible). Open them in Foxglove, replay them with `weldseam replay FILE`, or take one",
             "frame with `weldseam extract FILE --frame N`. See `docs/recording.md` for the channels.", "",
             "| file | size | frames | duration | what |", "| --- | ---: | ---: | ---: | --- |"]
    total = 0
    for name in ALL:
        path = out_dir / name
        if not path.exists():
            continue
        info = describe_recording(path)
        total += info["size_bytes"]
        frames = next((c["messages"] for c in info["channels"] if c["topic"] == "/camera/frame"),
                      next((c["messages"] for c in info["channels"] if c["topic"] == "/seam/seam"), 0))
        what = info["metadata"].get("weldseam", {}).get("description", "")
        lines.append(f"| `{name}` | {info['size_bytes'] / 1e6:.2f} MB | {frames} | {info['duration_s']:.2f} s | {what} |")
    lines += ["", f"Total {total / 1e6:.2f} MB (limit {SIZE_LIMIT_BYTES / 1e6:.0f} MB)."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=HERE, help="folder to write to (default: this one)")
    p.add_argument("--only", nargs="+", choices=ALL, help="regenerate only these")
    p.add_argument("--device", default="cpu", help="Warp device for the simulator and the pipeline (default cpu)")
    args = p.parse_args(argv)
    wanted = set(args.only or ALL)
    args.out.mkdir(parents=True, exist_ok=True)

    def progress(name, i, n):
        if sys.stderr.isatty():
            sys.stderr.write(f"\r{name}: {i}/{n}")
            sys.stderr.flush()

    for spec in STATIC + (MOVING,):
        if spec.name in wanted:
            t = time.monotonic()
            write_recording(spec, args.out / spec.name, args.device, progress)
            print(f"{spec.name}: {os.path.getsize(args.out / spec.name) / 1e6:.2f} MB "
                  f"({time.monotonic() - t:.0f} s)", file=sys.stderr)
    if SEAM_RESULTS in wanted:
        t = time.monotonic()
        write_seam_results(args.out / MOVING.name, args.out / SEAM_RESULTS, args.device, progress)
        print(f"{SEAM_RESULTS}: {os.path.getsize(args.out / SEAM_RESULTS) / 1e6:.2f} MB "
              f"({time.monotonic() - t:.0f} s)", file=sys.stderr)
    from weldseam.fileio import write_bytes_atomic

    write_bytes_atomic(args.out / "README.md", readme(args.out).encode())
    total = sum(os.path.getsize(args.out / n) for n in ALL if (args.out / n).exists())
    print(f"total {total / 1e6:.2f} MB", file=sys.stderr)
    if total > SIZE_LIMIT_BYTES:
        print(f"error: the bundled recordings take {total / 1e6:.1f} MB, more than "
              f"{SIZE_LIMIT_BYTES / 1e6:.0f} MB", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
