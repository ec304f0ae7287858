"""Camera -> robot calibration, learned with Levenberg-Marquardt (optimistix).

The robot holds a hexagonal plate at its tool centre point; the camera finds
the plate's centre (:func:`detect_target`) at poses spread over the workspace
(:func:`collect_sim`, ``weldseam calib collect``); a model maps camera points to
robot points (:func:`calibrate`, ``weldseam calib fit``) and is scored on
held-out poses (:func:`evaluate`, ``weldseam calib eval``). At run time
:func:`load_model` gives a :class:`CalibrationModel` whose ``apply`` needs NumPy
only.

Model kinds (:data:`KINDS`): ``affine`` (what the paper's linear network
computes), ``rigid`` (similarity: rotation, translation, scale), ``mlp`` (the
paper's 3-9-3 tanh network), ``rigid+mlp`` (similarity plus a small regularised
residual network for the sensor's nonlinearity).
"""

from weldseam.calib._collect import PosePlan, SimCell, collect, collect_jog, collect_sim, plan_poses
from weldseam.calib._data import CalibrationData, check_pairs, read_data, write_data
from weldseam.calib._fit import FitOptions, calibrate, evaluate, fit, split_indices
from weldseam.calib._model import CalibrationModel, error_figures, load_model
from weldseam.calib._models import KINDS, Normalisation, n_params, params_from_json, umeyama
from weldseam.calib._target import DetectionParams, HexagonTarget, TargetDetection, detect_target

__all__ = [
    "KINDS",
    "CalibrationData",
    "CalibrationModel",
    "DetectionParams",
    "FitOptions",
    "HexagonTarget",
    "Normalisation",
    "PosePlan",
    "SimCell",
    "TargetDetection",
    "calibrate",
    "check_pairs",
    "collect",
    "collect_jog",
    "collect_sim",
    "detect_target",
    "error_figures",
    "evaluate",
    "fit",
    "load_model",
    "n_params",
    "params_from_json",
    "plan_poses",
    "read_data",
    "split_indices",
    "umeyama",
    "write_data",
]
