"""Simulated depth cameras and where they stand.

Intrinsics are those of the depth image each camera delivers (rectified, no
distortion left). Sources:

- ``kinect_v2``: 512 x 424 ToF depth image; fx = fy = 365.5, cx = 254.9,
  cy = 205.4 px are the factory values libfreenect2 and the Kinect SDK report
  for typical units (FOV about 70.6 x 60 deg). Range 0.5-4.5 m.
- ``oak_d`` / ``oak_d_800p``: OAK-D Pro / OAK-D S2 stereo pair, OV9282 global
  shutter sensors, 1280 x 800, effective focal length 2.35 mm with 3 um pixels
  (Luxonis OAK-FFC-OV9282 specification) -> f = 2.35 / 0.003 = 783 px at
  1280 x 800, 392 px at the 640 x 400 stream (Luxonis quotes HFOV 80 deg, i.e.
  763 px; calibrated units read 780-800 px). Baseline 75 mm.
- ``kinect_v1``: 640 x 480 structured-light depth, fx = fy = 580 px (the
  values the ROS openni driver and most Kinect v1 calibrations report).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weldseam.cloud import CameraIntrinsics
from weldseam.errors import InputError


@dataclass(frozen=True)
class CameraModel:
    """A depth camera: its image, default noise model and default working distance."""

    name: str
    description: str
    intrinsics: CameraIntrinsics
    noise: str                 # default noise model name (see NOISE_MODELS)
    distance_m: float          # default distance from the workpiece centre, metres
    baseline_m: float = 0.0    # stereo baseline or projector offset along +x (0 for ToF)


CAMERAS: dict[str, CameraModel] = {c.name: c for c in (
    CameraModel("kinect_v2", "Microsoft Kinect v2 (ToF), 512x424, 70.6 x 60 deg, 0.5-4.5 m",
                CameraIntrinsics(512, 424, 365.5, 365.5, 254.9, 205.4), "tof", 1.0),
    CameraModel("oak_d", "Luxonis OAK-D Pro/S2 stereo depth, 640x400, baseline 75 mm",
                CameraIntrinsics(640, 400, 391.7, 391.7, 319.5, 199.5), "stereo", 0.6, 0.075),
    CameraModel("oak_d_800p", "Luxonis OAK-D Pro/S2 stereo depth, 1280x800 (same FOV), baseline 75 mm",
                CameraIntrinsics(1280, 800, 783.3, 783.3, 639.5, 399.5), "stereo", 0.6, 0.075),
    CameraModel("kinect_v1", "Microsoft Kinect v1 (structured light), 640x480, 57 x 45 deg",
                CameraIntrinsics(640, 480, 580.0, 580.0, 319.5, 239.5), "structured_light", 1.0, 0.075),
)}

DISTANCE_RANGE_M = (0.5, 1.2)
ELEVATION_RANGE_DEG = (30.0, 70.0)


def camera(name: str) -> CameraModel:
    try:
        return CAMERAS[name]
    except KeyError:
        raise InputError(f"unknown camera {name!r} (valid: {', '.join(CAMERAS)})") from None


def look_at(position: np.ndarray, target: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """Camera-to-world 4 x 4 of a camera at ``position`` looking at ``target``.

    Camera axes (OpenCV): x right, y down, z forward; world z is up, so an
    unrolled camera keeps its x axis horizontal.
    """
    forward = np.asarray(target, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:  # looking straight down
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    right, down = c * right + s * down, -s * right + c * down
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, position
    return pose


def place_camera(rng: np.random.Generator, centre: np.ndarray, default_distance: float,
                 distance: float | None = None, elevation_deg: float | None = None,
                 azimuth_deg: float | None = None, *, distance_range_m: tuple[float, float] | None = None,
                 elevation_range_deg: tuple[float, float] = ELEVATION_RANGE_DEG, roll_max_deg: float = 3.0,
                 axis_azimuth_deg: float | None = None,
                 off_perpendicular_deg: float | None = None) -> tuple[np.ndarray, dict]:
    """Draw a camera pose around ``centre`` (world); overrides fix single values.

    Distance (from ``centre``) defaults to the camera's working distance +-10 %
    within 0.5-1.2 m, or uniform in ``distance_range_m``; elevation 30-70 deg
    above the table; azimuth uniform, or, for a body of revolution whose axis
    lies along ``axis_azimuth_deg``, within ``off_perpendicular_deg`` of
    perpendicular to it on either side; the aim point is off ``centre`` by up
    to 2 cm and the roll is within +-``roll_max_deg``.
    """
    if distance_range_m is None:
        d_draw = float(np.clip(default_distance * rng.uniform(0.9, 1.1), *DISTANCE_RANGE_M))
    else:
        d_draw = float(rng.uniform(*distance_range_m))
    el_draw = float(rng.uniform(*elevation_range_deg))
    if axis_azimuth_deg is None or off_perpendicular_deg is None:
        az_draw = float(rng.uniform(0.0, 360.0))
    else:
        side = 90.0 + 180.0 * float(rng.integers(0, 2))
        az_draw = float(axis_azimuth_deg + side + rng.uniform(-off_perpendicular_deg, off_perpendicular_deg))
    aim = rng.uniform(-0.02, 0.02, 3)
    roll = float(np.deg2rad(rng.uniform(-roll_max_deg, roll_max_deg)))
    d = d_draw if distance is None else float(distance)
    el = el_draw if elevation_deg is None else float(elevation_deg)
    az = az_draw if azimuth_deg is None else float(azimuth_deg)
    if not (0.1 <= d <= 10.0):
        raise InputError(f"camera distance {d} m is outside 0.1-10 m")
    if not (5.0 <= el <= 90.0):
        raise InputError(f"camera elevation {el} deg is outside 5-90 deg")
    e, a = np.deg2rad(el), np.deg2rad(az)
    position = np.asarray(centre, float) + d * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    pose = look_at(position, np.asarray(centre, float) + aim, roll)
    info = {"distance_m": d, "elevation_deg": el, "azimuth_deg": az % 360.0,
            "aim_offset_m": aim.tolist(), "roll_deg": float(np.rad2deg(roll))}
    if axis_azimuth_deg is not None and off_perpendicular_deg is not None:
        info["off_perpendicular_deg"] = float((az - axis_azimuth_deg - 90.0 + 90.0) % 180.0 - 90.0)
    return pose, info
