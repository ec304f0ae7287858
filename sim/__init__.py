"""Ground-truth scene simulator: depth-camera clouds of weld joints with known seams.

Ray casting with Warp (``wp.Mesh`` / ``wp.mesh_query_ray``) on the CPU or a CUDA
device, sensor error models (ToF, stereo, structured light), exact ground truth
(seam centre lines, interface edges, torch directions, visibility, labels).

The names below load on first use (PEP 562): ``weldseam --help`` imports
``weldseam.sim.cli`` and with it this package, and must not pay for Warp.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from weldseam.lazy import lazy_exports

_EXPORTS = {
    "weldseam.sim._cameras": ("CAMERAS", "CameraModel", "camera", "look_at"),
    "weldseam.sim._families": ("FAMILIES", "GROUPS", "Family", "SeamCurve", "Workpiece"),
    "weldseam.sim._mesh": ("TriMesh", "box", "cylinder", "frustum", "sphere"),
    "weldseam.sim._noise": ("NOISE_MODELS", "NoNoise", "StereoNoise", "StructuredLightNoise", "SystematicBias",
                            "ToFNoise", "apply_noise"),
    "weldseam.sim._profiles": ("PROFILES", "SceneProfile", "profile"),
    "weldseam.sim._render": ("Renderer", "RenderOutput", "SceneMesh"),
    "weldseam.sim._scene": ("SimScene", "render_scene", "render_sequence", "save_scene"),
    "weldseam.sim._scan": ("SimScan", "render_scan", "save_scan"),
    "weldseam.sim._truth": ("GroundTruth", "SeamTruth", "load_truth", "truth_paths"),
    "weldseam.sim._preview": ("preview_image", "write_preview"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)


if TYPE_CHECKING:  # for type checkers and IDEs
    from weldseam.sim._cameras import CAMERAS, CameraModel, camera, look_at  # noqa: F401
    from weldseam.sim._families import FAMILIES, GROUPS, Family, SeamCurve, Workpiece  # noqa: F401
    from weldseam.sim._mesh import TriMesh, box, cylinder, frustum, sphere  # noqa: F401
    from weldseam.sim._noise import (NOISE_MODELS, NoNoise, StereoNoise, StructuredLightNoise,  # noqa: F401
                                     SystematicBias, ToFNoise, apply_noise)
    from weldseam.sim._preview import preview_image, write_preview  # noqa: F401
    from weldseam.sim._profiles import PROFILES, SceneProfile, profile  # noqa: F401
    from weldseam.sim._render import Renderer, RenderOutput, SceneMesh  # noqa: F401
    from weldseam.sim._scan import SimScan, render_scan, save_scan  # noqa: F401
    from weldseam.sim._scene import SimScene, render_scene, render_sequence, save_scene  # noqa: F401
    from weldseam.sim._truth import GroundTruth, SeamTruth, load_truth, truth_paths  # noqa: F401
