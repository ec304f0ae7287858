"""A fitted calibration: apply it with NumPy, save and load it as JSON.

The model file (JSON, written atomically, never pickled)::

    {"format": "weldseam/calib-model", "version": 1,
     "model": "rigid+mlp", "hidden": 8,
     "params": {...},                 # exported parameters, see weldseam.calib._models
     "normalisation": {...},
     "domain": {"camera_min": [...], "camera_max": [...]},    # training data's box, metres
     "data": {"hash": "sha256:...", "path": "...", "n_samples": 50},
     "created": ISO-8601,
     "split": {"seed": 0, "train": [...], "val": [...], "test": [...]},
     "heldout": {"n_test", "rms_mm", "median_mm", "max_mm", ...},
     "solver": {...},                 # the LM solve: result code, stop reason, steps, seconds
     "comparison": {"params": {...}, "solver": {...}, "heldout": {...}}}    # first-order fit

Applying needs NumPy only: the graph's transform node runs it on every frame.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from weldseam.calib._models import (KINDS, Normalisation, forward, jacobian, params_from_json,
                                    params_to_json)
from weldseam.errors import InputError
from weldseam.fileio import read_bytes

FORMAT = "weldseam/calib-model"
VERSION = 1


def error_figures(predicted: np.ndarray, actual: np.ndarray) -> dict[str, Any]:
    """RMS, median and max of the point distances in mm, plus per-axis RMS."""
    e = predicted - actual
    d = np.sqrt(np.sum(e * e, axis=1)) * 1e3
    if d.size == 0:
        return {"n": 0, "rms_mm": None, "median_mm": None, "max_mm": None}
    return {"n": int(d.size), "rms_mm": float(np.sqrt(np.mean(d * d))), "median_mm": float(np.median(d)),
            "max_mm": float(d.max()), "rms_xyz_mm": (np.sqrt(np.mean(e * e, axis=0)) * 1e3).tolist()}


@dataclass(frozen=True)
class CalibrationModel:
    """A camera -> robot-base mapping of one ``kind`` (see ``weldseam.calib.KINDS``).

    ``apply`` maps camera points (N,3) metres to robot points (N,3) metres;
    ``apply_directions`` maps direction vectors through the model's Jacobian.
    ``meta`` holds the rest of the model file (data hash, split, errors, solver).
    """

    kind: str
    params: dict[str, Any]
    norm: Normalisation
    hidden: int | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def is_linear(self) -> bool:
        """True where one Jacobian holds everywhere (directions need no base point)."""
        return self.kind in ("affine", "rigid")

    def apply(self, points_cam: Any) -> np.ndarray:
        """Robot-frame points for camera-frame points, (N,3) or (3,) -> same shape, float64.

        Rows with non-finite values or ``z <= 0`` (not in front of the camera) come
        out as NaN rows rather than raising: a stream keeps flowing.
        """
        x, single = _rows(points_cam, "points")
        valid = np.isfinite(x).all(axis=1) & (x[:, 2] > 0)
        out = np.full_like(x, np.nan)
        if valid.any():
            out[valid] = forward(self.kind, self.params, x[valid], self.norm, np)
        return out[0] if single else out

    def jacobian(self, at_points: Any) -> np.ndarray:
        """``d robot / d camera`` at each point, (N,3,3)."""
        x, _ = _rows(at_points, "at_points")
        return jacobian(self.kind, self.params, x, self.norm)

    def apply_directions(self, dirs: Any, at_points: Any | None = None) -> np.ndarray:
        """Unit robot-frame directions ``J(p) d / |J(p) d|`` for camera directions ``d``.

        ``dirs`` (N,3); ``at_points`` (N,3) are where the directions sit (needed by
        the nonlinear models, ignored by affine and rigid). Use this for tangents
        and torch axes; surface normals transform with :meth:`apply_normals`.
        """
        d, single = _rows(dirs, "dirs")
        J = self._jacobian_for(d, at_points)
        out = np.einsum("nij,nj->ni", J, d)
        return _unit(out[0] if single else out)

    def apply_normals(self, normals: Any, at_points: Any | None = None) -> np.ndarray:
        """Unit surface normals ``J^-T n`` (equal to ``apply_directions`` for rigid)."""
        n, single = _rows(normals, "normals")
        J = self._jacobian_for(n, at_points)
        out = np.linalg.solve(np.transpose(J, (0, 2, 1)), n[..., None])[..., 0]
        return _unit(out[0] if single else out)

    def _jacobian_for(self, d: np.ndarray, at_points: Any | None) -> np.ndarray:
        if at_points is None:
            if not self.is_linear:
                raise InputError(f"the {self.kind} model needs at_points to map directions")
            return jacobian(self.kind, self.params, np.zeros((len(d), 3)) + [0.0, 0.0, 1.0], self.norm)
        p, _ = _rows(at_points, "at_points")
        if p.shape != d.shape:
            raise InputError(f"at_points has shape {p.shape} but the directions {d.shape}")
        J = np.full((len(p), 3, 3), np.nan)
        valid = np.isfinite(p).all(axis=1) & (p[:, 2] > 0)
        if valid.any():
            J[valid] = jacobian(self.kind, self.params, p[valid], self.norm)
        return J

    def outside_domain(self, points_cam: Any) -> np.ndarray:
        """Boolean (N,): points outside the box the training data spanned."""
        x, _ = _rows(points_cam, "points")
        dom = self.meta.get("domain")
        if not dom:
            return np.zeros(len(x), dtype=bool)
        lo, hi = np.asarray(dom["camera_min"]), np.asarray(dom["camera_max"])
        return ~np.all((x >= lo) & (x <= hi), axis=1)

    def errors(self, camera_xyz: Any, robot_xyz: Any) -> dict[str, Any]:
        """Error figures (mm) of this model on pairs."""
        cam, _ = _rows(camera_xyz, "camera_xyz")
        rob, _ = _rows(robot_xyz, "robot_xyz")
        return error_figures(self.apply(cam), rob)

    # --- file -----------------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "model": self.kind, "hidden": self.hidden,
                "params": params_to_json(self.params), "normalisation": self.norm.to_dict(), **self.meta}

    def save(self, path: str | os.PathLike) -> None:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(path, self.to_json())

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> "CalibrationModel":
        if not isinstance(doc, Mapping):
            raise InputError("expected a JSON object")
        if doc.get("format") != FORMAT:
            raise InputError(f"not a calibration model (format {doc.get('format')!r}, expected {FORMAT!r})")
        if doc.get("version") != VERSION:
            raise InputError(f"model file version {doc.get('version')!r} is not supported (expected {VERSION})")
        kind = doc.get("model")
        if kind not in KINDS:
            raise InputError(f"unknown model kind {kind!r} (use {', '.join(KINDS)})")
        hidden = doc.get("hidden")
        if hidden is not None and (not isinstance(hidden, int) or hidden < 1):
            raise InputError(f"hidden must be a positive integer, got {hidden!r}")
        params = params_from_json(kind, doc.get("params"), hidden)
        norm = Normalisation.from_dict(doc.get("normalisation") or {})
        meta = {k: v for k, v in doc.items()
                if k not in ("format", "version", "model", "hidden", "params", "normalisation")}
        return cls(kind=kind, params=params, norm=norm, hidden=hidden, meta=meta)


def load_model(path: str | os.PathLike) -> CalibrationModel:
    """Read a model file; anything wrong with it is an InputError naming the file."""
    path = os.fspath(path)
    try:
        doc = json.loads(read_bytes(path))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a JSON file ({exc})", path) from None
    try:
        return CalibrationModel.from_json(doc)
    except InputError as exc:
        raise InputError(exc.message, path) from None


def _rows(a: Any, name: str) -> tuple[np.ndarray, bool]:
    x = np.asarray(a, dtype=np.float64)
    if x.shape == (3,):
        return x[None, :], True
    if x.ndim != 2 or x.shape[1] != 3:
        raise InputError(f"{name} must be N x 3, got shape {x.shape}")
    return x, False


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n
