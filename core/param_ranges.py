"""Allowed ranges of the seam pipeline's parameters, checked when a parameter file is loaded.

``weldseam.seam.params`` checks names and types; this adds what a value may
sensibly be, so that ``path.spacing = 1e-9`` (unbounded memory), an angle of
720 deg or a part fraction of 7 fail at load time with the file and the key named,
before any frame is processed or any process starts. ``0`` stays "derive from the
sensor" where the parameter is marked *auto* (the README's parameter table).

Lengths in metres, angles in degrees, as in the parameter files.
"""

from __future__ import annotations

import os
import tomllib
from typing import Any

from weldseam.errors import InputError

__all__ = ["SEAM_RANGES", "check_seam_params", "load_checked_seam_params"]

#: dotted key -> (lowest, highest, 0 means auto); every numeric parameter of the pipeline
SEAM_RANGES: dict[str, tuple[float, float, bool]] = {
    "sensor.flying_pixel_factor": (1.0, 20.0, False),
    "sensor.fallback_focal": (50.0, 10_000.0, False),
    "sensor.roi_margin": (1, 500, True),
    "table.distance_threshold": (0.0005, 0.05, True),
    "table.max_iterations": (10, 100_000, False),
    "table.seed_sigma": (0.5, 50.0, False),
    "table.grow_sigma": (0.1, 50.0, False),
    "table.min_height": (0.0001, 0.1, False),
    "table.max_object_height": (0.01, 3.0, False),
    "table.rival_fraction": (0.01, 1.0, False),
    "table.max_planes": (1, 20, False),
    "cluster.min_cluster_size": (1, 1_000_000, False),
    "cluster.min_part_fraction": (0.001, 1.0, False),
    "cluster.jump_factor": (1.0, 20.0, False),
    "cluster.facing_stride": (1, 64, False),
    "groove.fit_radius": (0.002, 0.05, False),
    "groove.line_half_length": (0.004, 0.1, False),
    "groove.orientations": (4, 64, False),
    "groove.mark_sigma": (1.0, 50.0, False),
    "groove.min_groove_sigma": (1.0, 100.0, False),
    "groove.min_step": (0.0005, 0.05, False),
    "groove.max_step": (0.002, 0.2, False),
    "groove.max_corner_px": (0.5, 100.0, False),
    "groove.foot_reach": (1, 30, False),
    "groove.max_foot_offset": (0.25, 20.0, False),
    "normals.smoothing_size": (1.0, 50.0, True),
    "normals.max_depth_change_factor": (0.001, 1.0, False),
    "edges.hc_canny_low": (0.01, 10.0, False),
    "edges.hc_canny_high": (0.01, 10.0, False),
    "interface.max_gap": (0.0005, 0.2, False),
    "interface.band": (0.0002, 0.05, True),
    "interface.search_radius": (0.001, 0.1, True),
    "interface.max_normal_angle": (1.0, 90.0, False),
    "interface.min_seam_length": (0.001, 2.0, False),
    "interface.rim_slack": (0.05, 1.0, False),
    "interface.fill_sigma": (0.5, 20.0, True),
    "interface.noise_slack": (0.0, 10.0, False),
    "interface.fill_reach": (5, 20, False),
    "interface.occlusion_angle": (1.0, 89.0, False),
    "interface.one_rim_angle": (1.0, 89.0, False),
    "path.spacing": (0.0002, 0.05, False),
    "path.smoothing": (0.0005, 0.2, False),
    "path.max_bridge": (0.001, 0.5, False),
    "path.outlier_distance": (0.0005, 0.1, False),
    "path.torch_skip_px": (0.0, 20.0, False),
    "path.torch_ring": (0.001, 0.1, False),
    "path.max_surface_angle": (5.0, 90.0, False),
    "confidence.min_confidence": (0.0, 1.0, False),
    "confidence.min_bridged": (0.0, 1.0, False),
    "confidence.path_tolerance": (0.0002, 0.05, False),
    "confidence.min_share": (0.01, 0.5, False),
    "confidence.min_contrast": (0.01, 0.5, False),
}


def check_seam_params(params, source: str = "parameters") -> None:
    """Raise InputError (naming ``source`` and the key) for a value outside its range."""
    values = params.to_dict()
    for key, (lo, hi, auto) in SEAM_RANGES.items():
        section, name = key.split(".")
        v = values[section][name]
        if auto and v == 0:
            continue
        if not lo <= v <= hi:
            what = f"{lo:g}..{hi:g}" + (" (or 0: auto)" if auto else "")
            raise InputError(f"{key} = {v:g} is outside its range {what}", source)
    if values["edges"]["hc_canny_low"] > values["edges"]["hc_canny_high"]:
        raise InputError("edges.hc_canny_low must not exceed edges.hc_canny_high", source)
    if values["table"]["grow_sigma"] > values["table"]["seed_sigma"]:
        raise InputError("table.grow_sigma must not exceed table.seed_sigma (it is the lower hysteresis level)",
                         source)


def _read_toml(path: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except IsADirectoryError:
        raise InputError("is a folder, not a parameter file", path) from None
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), path) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text (TOML) file: byte {exc.start} is not UTF-8", path) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", path) from None


def load_checked_seam_params(path: str | os.PathLike | None):
    """:func:`weldseam.seam.load_params` with the file read defensively and the ranges checked."""
    from weldseam.seam import load_params

    if path is None:
        return load_params(None)
    path = os.fspath(path)
    _read_toml(path)                 # binary or broken files: one clear line, before the loader sees them
    params = load_params(path)
    check_seam_params(params, path)
    return params
