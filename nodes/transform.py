"""calib_transform: seam results from the camera frame into the robot base frame.

Graph file::

    [[node]]
    name = "calib"
    node = "calib_transform"
    params = { model = "cell/calibration.json" }

Input ``seam`` (reliable): a seam message in the camera frame with arrays
``path`` (K,3), optional ``torch_dir`` (K,3) and ``seam_points`` (M,3), metres.
Output ``seam_robot`` (reliable): the same message with points mapped by the
calibration model (:meth:`CalibrationModel.apply`), torch directions mapped
through its Jacobian at their path points, ``frame_id = "robot_base"`` and the
input's stamp. Arrays the node cannot place (other ``(.., 3)`` arrays: points or
directions?) are dropped and named in ``meta["dropped_arrays"]``; scalar
per-point arrays pass unchanged. ``meta["calibration"]`` says which model did
it and how many path points lay outside the volume it was calibrated in.

Without a valid model file the node refuses to start (one fatal line):
calibrating a welding robot by guess is not an option.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.graph import FatalNodeError, Message, Node, NodeIO

ROBOT_FRAME = "robot_base"
POINT_ARRAYS = ("path", "seam_points")
DIRECTION_ARRAYS = {"torch_dir": "path"}     # direction array -> the points it sits at


class CalibTransform(Node):
    """Apply a calibration model (param ``model``: path of a ``weldseam calib fit`` file)."""

    inputs = {"seam": "reliable"}
    outputs = {"seam_robot": "reliable"}

    @classmethod
    def check_params(cls, params):
        import json

        model = params.get("model")
        if not model:
            raise FatalNodeError("calib_transform: no calibration model given (param 'model' = MODEL.json "
                                 "from 'weldseam calib fit')")
        try:
            with open(model, encoding="utf-8") as f:
                doc = json.load(f)
        except OSError as exc:
            raise FatalNodeError(f"calib_transform: model {model}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise FatalNodeError(f"calib_transform: model {model}: not JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise FatalNodeError(f"calib_transform: model {model}: not a calibration model (weldseam calib fit)")

    def __init__(self, model: str | None = None, **params: Any):
        super().__init__(model=model, **params)
        from weldseam.calib import load_model
        from weldseam.errors import InputError

        if not model:
            raise FatalNodeError("calib_transform: no calibration model given (param 'model' = MODEL.json "
                                 "from 'weldseam calib fit')")
        try:
            self.model = load_model(model)
        except InputError as exc:
            raise FatalNodeError(f"calib_transform: no valid calibration model: {exc}") from None
        heldout = self.model.meta.get("heldout", {})
        self._info = {"model": self.model.kind, "file": str(model),
                      "data_hash": self.model.meta.get("data", {}).get("hash"),
                      "heldout_rms_mm": heldout.get("rms_mm"), "heldout_max_mm": heldout.get("max_mm")}
        self._warned_frame = False

    def on_input(self, port: str, msg: Message, io: NodeIO) -> None:
        if msg.frame_id == ROBOT_FRAME:
            if not self._warned_frame:
                io.log(f"dropping seam messages already in {ROBOT_FRAME!r} (is calib_transform wired twice?)")
                self._warned_frame = True
            return
        arrays: dict[str, np.ndarray] = {}
        dropped = []
        for name, a in msg.arrays.items():
            if name in POINT_ARRAYS:
                arrays[name] = self.model.apply(_rows(a))
            elif name in DIRECTION_ARRAYS:
                at = msg.arrays.get(DIRECTION_ARRAYS[name])
                if at is None or np.shape(at) != np.shape(a):
                    dropped.append(name)
                    continue
                arrays[name] = self.model.apply_directions(_rows(a), _rows(at))
            elif np.ndim(a) >= 1 and np.shape(a)[-1] == 3:
                dropped.append(name)
            else:
                arrays[name] = np.array(a)
        outside = int(self.model.outside_domain(_rows(msg.arrays["path"])).sum()) if "path" in msg.arrays else 0
        meta = {**msg.meta, "calibration": {**self._info, "outside_calibrated_volume": outside},
                "source_frame_id": msg.frame_id}
        if dropped:
            meta["dropped_arrays"] = dropped
        io.send("seam_robot", Message(msg.encoding, stamp=msg.stamp, frame_id=ROBOT_FRAME, arrays=arrays,
                                      meta=meta))


def _rows(a: Any) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).reshape(-1, 3)
