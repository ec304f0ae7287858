"""Calibration datasets: pairs of (camera xyz, robot XYZ) and how they were taken.

A dataset file is JSON::

    {"format": "weldseam/calib-data", "version": 1, "created": ISO-8601, "source": "sim" | ...,
     "units": "m",
     "samples": [{"camera_xyz": [x, y, z],        # target centre in the camera frame
                  "robot_xyz": [X, Y, Z],         # robot TCP as the controller reports it
                  "tool_dir": [dx, dy, dz],       # optional
                  "quality": {...},               # optional, from target detection
                  "truth": {"camera_xyz": ..., "robot_xyz": ...}},   # simulation only
                 ...],
     "rejected": [{"robot_xyz": ..., "reason": "..."}, ...],        # optional
     "meta": {...}}                                                  # optional

A hand-written file may instead hold two columns, ``"camera_xyz": [[...], ...]``
and ``"robot_xyz": [[...], ...]``. ``truth.robot_xyz`` is where the target really
was (without the controller's repeatability error), ``truth.camera_xyz`` the same
point in the true camera frame: with them, errors can be scored against truth.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from weldseam.errors import InputError
from weldseam.fileio import read_bytes

FORMAT = "weldseam/calib-data"
VERSION = 1

# Thresholds of the degenerate-data checks (why: see check_pairs).
DUPLICATE_DISTANCE_M = 1e-3     # two poses closer than this are the same pose
MIN_SPREAD_RATIO = 0.02         # smallest/largest principal spread below this: flat or a line


@dataclass(frozen=True)
class CalibrationData:
    """N calibration pairs. ``camera_xyz``, ``robot_xyz``: (N,3) float64 metres.

    ``true_camera_xyz``/``true_robot_xyz`` (N,3) exist for simulated data only.
    ``quality`` holds per-sample detection figures, ``meta`` free-form provenance.
    """

    camera_xyz: np.ndarray
    robot_xyz: np.ndarray
    quality: tuple[dict[str, Any], ...] = ()
    tool_dir: np.ndarray | None = None
    true_camera_xyz: np.ndarray | None = None
    true_robot_xyz: np.ndarray | None = None
    rejected: tuple[dict[str, Any], ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = "unknown"
    created: str = ""
    path: str | None = None

    def __len__(self) -> int:
        return int(self.camera_xyz.shape[0])

    @property
    def has_truth(self) -> bool:
        return self.true_robot_xyz is not None

    def hash(self) -> str:
        """SHA-256 of the pairs themselves (float64 bytes), not of the file's formatting."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.camera_xyz, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.robot_xyz, dtype="<f8").tobytes())
        return "sha256:" + h.hexdigest()

    def to_json(self) -> dict[str, Any]:
        samples = []
        for i in range(len(self)):
            s: dict[str, Any] = {"camera_xyz": self.camera_xyz[i].tolist(),
                                 "robot_xyz": self.robot_xyz[i].tolist()}
            if self.tool_dir is not None:
                s["tool_dir"] = self.tool_dir[i].tolist()
            if self.quality:
                s["quality"] = self.quality[i]
            if self.has_truth:
                s["truth"] = {"camera_xyz": self.true_camera_xyz[i].tolist(),
                              "robot_xyz": self.true_robot_xyz[i].tolist()}
            samples.append(s)
        return {"format": FORMAT, "version": VERSION,
                "created": self.created or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                "source": self.source, "units": "m", "samples": samples,
                "rejected": list(self.rejected), "meta": self.meta}


def write_data(path: str | os.PathLike, data: CalibrationData) -> None:
    from weldseam.fileio import write_json_atomic

    write_json_atomic(path, data.to_json())


def read_data(path: str | os.PathLike) -> CalibrationData:
    """Read a dataset file; malformed content is an InputError naming the file."""
    path = os.fspath(path)
    raw = read_bytes(path)
    try:
        doc = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a JSON file ({exc})", path) from None
    if not isinstance(doc, dict):
        raise InputError("expected a JSON object with calibration samples", path)
    if doc.get("format") not in (None, FORMAT):
        raise InputError(f"format is {doc.get('format')!r}, expected {FORMAT!r}", path)
    if doc.get("units", "m") != "m":
        raise InputError(f"units is {doc.get('units')!r}: datasets hold metres (\"units\": \"m\"); "
                         "convert the coordinates rather than the label", path)
    try:
        data = _from_json(doc)
    except InputError as exc:
        raise InputError(exc.message, path) from None
    for name, a in (("camera_xyz", data.camera_xyz), ("robot_xyz", data.robot_xyz)):
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if bad.size:
            raise InputError(f"sample {bad[0]}: {name} is not finite ({a[bad[0]].tolist()}); "
                             f"{bad.size} sample(s) affected", path)
    return CalibrationData(**{**data.__dict__, "path": path})


def _from_json(doc: Mapping[str, Any]) -> CalibrationData:
    truth_cam = truth_rob = tool_dir = None
    quality: tuple[dict[str, Any], ...] = ()
    if "samples" in doc:
        samples = doc["samples"]
        if not isinstance(samples, list) or not samples:
            raise InputError("'samples' must be a non-empty list")
        for i, s in enumerate(samples):
            if not isinstance(s, dict) or "camera_xyz" not in s or "robot_xyz" not in s:
                raise InputError(f"sample {i}: needs 'camera_xyz' and 'robot_xyz'")
        cam = _points([s["camera_xyz"] for s in samples], "camera_xyz")
        rob = _points([s["robot_xyz"] for s in samples], "robot_xyz")
        if all("truth" in s for s in samples):
            truth_cam = _points([s["truth"]["camera_xyz"] for s in samples], "truth.camera_xyz")
            truth_rob = _points([s["truth"]["robot_xyz"] for s in samples], "truth.robot_xyz")
        if all("tool_dir" in s for s in samples):
            tool_dir = _points([s["tool_dir"] for s in samples], "tool_dir")
        if all(isinstance(s.get("quality"), dict) for s in samples):
            quality = tuple(s["quality"] for s in samples)
    elif "camera_xyz" in doc and "robot_xyz" in doc:
        cam = _points(doc["camera_xyz"], "camera_xyz")
        rob = _points(doc["robot_xyz"], "robot_xyz")
    else:
        raise InputError("no calibration samples (expected 'samples', or 'camera_xyz' and 'robot_xyz')")
    rejected = doc.get("rejected") or []
    meta = doc.get("meta") or {}
    return CalibrationData(camera_xyz=cam, robot_xyz=rob, quality=quality, tool_dir=tool_dir,
                           true_camera_xyz=truth_cam, true_robot_xyz=truth_rob,
                           rejected=tuple(rejected) if isinstance(rejected, list) else (),
                           meta=meta if isinstance(meta, dict) else {},
                           source=str(doc.get("source", "unknown")), created=str(doc.get("created", "")))


def _points(value: Any, name: str) -> np.ndarray:
    """(N,3) float64 from JSON; non-numbers and NaN (JSON null) are named, not cast."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        if isinstance(value, list):
            for i, row in enumerate(value):
                try:
                    np.asarray(row, dtype=np.float64)
                except (TypeError, ValueError):
                    raise InputError(f"sample {i}: {name} is not three numbers (got {row!r})") from None
        raise InputError(f"{name} is not a list of [x, y, z] rows") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must be N x 3, got shape {a.shape}")
    return a


def check_pairs(camera_xyz: Any, robot_xyz: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate calibration pairs; return them as (N,3) float64 arrays.

    Refused, with the reason: shapes other than (N,3), unequal lengths,
    non-finite values, duplicate poses (closer than ``DUPLICATE_DISTANCE_M``:
    they add no information and, split across train and test, flatter the
    errors) and poses that lie on a line or in a plane (smallest principal
    spread below ``MIN_SPREAD_RATIO`` of the largest, on either side): then
    the rotation, or the direction out of that plane (for a camera looking at
    a level plane: the depth), is not observed and any model is a guess there.
    """
    cam = np.asarray(camera_xyz, dtype=np.float64)
    rob = np.asarray(robot_xyz, dtype=np.float64)
    for name, a in (("camera_xyz", cam), ("robot_xyz", rob)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise InputError(f"{name} must be N x 3, got shape {a.shape}")
    if len(cam) != len(rob):
        raise InputError(f"camera_xyz has {len(cam)} samples but robot_xyz has {len(rob)}: "
                         "every camera point needs its robot position")
    for name, a in (("camera_xyz", cam), ("robot_xyz", rob)):
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        if bad.size:
            raise InputError(f"sample {bad[0]}: {name} is not finite ({a[bad[0]].tolist()}); "
                             f"{bad.size} sample(s) affected")
    if len(cam) < 4:
        raise InputError(f"only {len(cam)} samples: a calibration needs at least 4 non-coplanar poses")
    for name, a in (("robot_xyz", rob), ("camera_xyz", cam)):
        pair = _closest_pair(a)
        if pair is not None and pair[2] < DUPLICATE_DISTANCE_M:
            i, j, dist = pair
            raise InputError(f"samples {i} and {j} are the same pose ({name} {dist * 1e3:.3f} mm "
                             f"apart, under {DUPLICATE_DISTANCE_M * 1e3:g} mm): remove duplicates")
    for name, a in (("robot_xyz", rob), ("camera_xyz", cam)):
        spread = np.linalg.svd(a - a.mean(axis=0), compute_uv=False) / np.sqrt(len(a))
        if spread[1] < MIN_SPREAD_RATIO * spread[0]:
            raise InputError(f"the poses lie on a line ({name} spread {spread[0] * 1e3:.1f} x "
                             f"{spread[1] * 1e3:.1f} x {spread[2] * 1e3:.1f} mm): "
                             "the rotation about it is not observed; collect poses across the workspace")
        if spread[2] < MIN_SPREAD_RATIO * spread[0]:
            raise InputError(f"the poses lie in a plane ({name} spread {spread[0] * 1e3:.1f} x "
                             f"{spread[1] * 1e3:.1f} x {spread[2] * 1e3:.1f} mm): the direction out "
                             "of it is not observed; collect poses at several heights")
    return cam, rob


def _closest_pair(a: np.ndarray, block: int = 512) -> tuple[int, int, float] | None:
    """``(i, j, distance)`` of the closest two rows, i < j (blocks of rows: memory O(block N))."""
    best = None
    for start in range(0, len(a) - 1, block):
        rows = a[start:start + block]
        d = np.sqrt(((rows[:, None, :] - a[None, :, :]) ** 2).sum(axis=-1))
        idx = np.arange(start, start + len(rows))
        d[np.arange(len(rows))[:, None] >= (np.arange(len(a))[None, :] - start)] = np.inf   # keep j > i
        k = int(np.argmin(d))
        r, j = divmod(k, d.shape[1])
        if np.isfinite(d[r, j]) and (best is None or d[r, j] < best[2]):
            best = (int(idx[r]), int(j), float(d[r, j]))
    return best
