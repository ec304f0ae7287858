"""Ground truth beside a simulated cloud: ``<stem>.gt.json`` and ``<stem>.labels.png``.

All coordinates are in the camera frame of the cloud (x right, y down,
z forward), metres. JSON schema (keys beyond these may be added)::

    {"family", "seed", "camera", "noise", "joint": "butt"|"fillet"|"lap",
     "gap_m", "intrinsics": {"width","height","fx","fy","cx","cy"},
     "camera_to_world": 4x4, "pixel_footprint_m",
     "seams": [{"centerline", "visible", "torch_dir", "edge_a", "edge_b", "gap_m", "closed"}],
     "labels_file", "label_names", "stamp_ns", "seq", "workpiece_to_world",
     "systematic", "noise_params", "camera_pose", "family_params", "description", "profile"}
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from weldseam.cloud import CameraIntrinsics
from weldseam.errors import InputError
from weldseam.fileio import write_json_atomic

LABEL_NONE, LABEL_TABLE, LABEL_HALF_A, LABEL_HALF_B, LABEL_CLUTTER = 0, 1, 2, 3, 4
LABEL_NAMES = {0: "background", 1: "table", 2: "half_a", 3: "half_b", 4: "clutter (4, 5, ...)"}
_DIGITS = 8  # 10 nm: far below any sensor, keeps the files small


@dataclass
class SeamTruth:
    """One seam, ``N`` samples 1 mm apart along ``centerline`` (``N x 3`` arrays, camera frame)."""

    centerline: np.ndarray
    visible: np.ndarray           # N bool: seen by the camera, not occluded, not grazing
    torch_dir: np.ndarray         # N x 3 unit vectors out of the material
    edge_a: np.ndarray            # N x 3 interface edge on half A
    edge_b: np.ndarray            # N x 3 interface edge on half B (= edge_a for touching joints)
    gap_m: float
    closed: bool = False

    def to_dict(self) -> dict[str, Any]:
        r = lambda a: np.round(np.asarray(a, dtype=np.float64), _DIGITS).tolist()  # noqa: E731
        return {"centerline": r(self.centerline), "visible": [bool(v) for v in self.visible],
                "torch_dir": r(self.torch_dir), "edge_a": r(self.edge_a), "edge_b": r(self.edge_b),
                "gap_m": float(self.gap_m), "closed": bool(self.closed)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SeamTruth":
        arr = lambda k: np.asarray(d[k], dtype=np.float64).reshape(-1, 3)  # noqa: E731
        return cls(arr("centerline"), np.asarray(d["visible"], dtype=bool), arr("torch_dir"), arr("edge_a"),
                   arr("edge_b"), float(d["gap_m"]), bool(d.get("closed", False)))


@dataclass
class GroundTruth:
    family: str
    seed: int
    camera: str
    noise: str
    joint: str
    gap_m: float
    intrinsics: CameraIntrinsics
    camera_to_world: np.ndarray
    pixel_footprint_m: float
    seams: list[SeamTruth]
    labels_file: str = "scene.labels.png"
    stamp_ns: int = 0
    seq: int = 0
    workpiece_to_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    systematic: dict | None = None
    noise_params: dict = field(default_factory=dict)
    camera_pose: dict = field(default_factory=dict)
    family_params: dict = field(default_factory=dict)
    description: str = ""
    profile: str = "classic"          # scene profile the draws came from (weldseam.sim._profiles)
    labels: np.ndarray | None = None  # H x W uint8 when loaded beside its PNG; not in the JSON

    # ------------------------------------------------------------------ convenience
    def visible_centerline(self) -> np.ndarray:
        """All visible centre-line samples of all seams, ``M x 3``."""
        parts = [s.centerline[s.visible] for s in self.seams]
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        return {
            "family": self.family, "seed": int(self.seed), "camera": self.camera, "noise": self.noise,
            "joint": self.joint, "gap_m": float(self.gap_m), "intrinsics": self.intrinsics.to_dict(),
            "camera_to_world": np.asarray(self.camera_to_world, dtype=float).tolist(),
            "pixel_footprint_m": float(self.pixel_footprint_m),
            "seams": [s.to_dict() for s in self.seams],
            "labels_file": self.labels_file,
            "label_names": {str(k): v for k, v in LABEL_NAMES.items()},
            "stamp_ns": int(self.stamp_ns), "seq": int(self.seq),
            "workpiece_to_world": np.asarray(self.workpiece_to_world, dtype=float).tolist(),
            "systematic": self.systematic, "noise_params": self.noise_params, "camera_pose": self.camera_pose,
            "family_params": self.family_params, "description": self.description, "profile": self.profile,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: str | None = None) -> "GroundTruth":
        try:
            return cls(
                family=str(d["family"]), seed=int(d["seed"]), camera=str(d["camera"]), noise=str(d["noise"]),
                joint=str(d["joint"]), gap_m=float(d["gap_m"]),
                intrinsics=CameraIntrinsics.from_dict(d["intrinsics"]),
                camera_to_world=np.asarray(d["camera_to_world"], dtype=np.float64).reshape(4, 4),
                pixel_footprint_m=float(d["pixel_footprint_m"]),
                seams=[SeamTruth.from_dict(s) for s in d["seams"]],
                labels_file=str(d.get("labels_file", "")), stamp_ns=int(d.get("stamp_ns", 0)),
                seq=int(d.get("seq", 0)),
                workpiece_to_world=np.asarray(d.get("workpiece_to_world", np.eye(4)), dtype=np.float64).reshape(4, 4),
                systematic=d.get("systematic"), noise_params=dict(d.get("noise_params") or {}),
                camera_pose=dict(d.get("camera_pose") or {}), family_params=dict(d.get("family_params") or {}),
                description=str(d.get("description", "")), profile=str(d.get("profile", "classic")))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"not a weldseam ground-truth file ({type(exc).__name__}: {exc})", path) from None

    def to_json(self, path: str | os.PathLike) -> None:
        write_json_atomic(path, self.to_dict(), indent=None)

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> "GroundTruth":
        p = os.fspath(path)
        try:
            with open(p, encoding="utf-8") as f:
                d = json.load(f)
        except OSError as exc:
            raise InputError(exc.strerror or str(exc), p) from None
        except json.JSONDecodeError as exc:
            raise InputError(f"not JSON ({exc.msg} at line {exc.lineno})", p) from None
        if not isinstance(d, dict):
            raise InputError("not a weldseam ground-truth file (top level is not an object)", p)
        return cls.from_dict(d, p)


def truth_paths(cloud_path: str | os.PathLike) -> tuple[Path, Path]:
    """``(<stem>.gt.json, <stem>.labels.png)`` beside a cloud file."""
    p = Path(cloud_path)
    stem = p.name[: -len(p.suffix)] if p.suffix else p.name
    return p.with_name(stem + ".gt.json"), p.with_name(stem + ".labels.png")


def load_truth(cloud_path: str | os.PathLike, labels: bool = True) -> GroundTruth:
    """The ground truth saved beside ``cloud_path`` (``<stem>.gt.json``), with its label image."""
    from weldseam.png import read_png

    gt_path, _ = truth_paths(cloud_path)
    if not gt_path.exists():
        raise InputError(f"no ground truth beside the cloud (looked for {gt_path.name})", os.fspath(cloud_path))
    truth = GroundTruth.from_json(gt_path)
    if labels and truth.labels_file:
        png = gt_path.with_name(truth.labels_file)
        if png.exists():
            truth.labels = read_png(png)
    return truth
