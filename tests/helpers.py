"""Helpers shared by the tests (importable as ``helpers``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
KINECT_DIR = Path(os.environ.get("WELDSEAM_KINECT_DIR", REPO.parent / "shared" / "data" / "kinect"))
KINECT_CLOUDS = sorted(KINECT_DIR.glob("*.pcd"))


def run_cli(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """Run ``weldseam ARGS`` as a user would, in a separate process."""
    return subprocess.run([sys.executable, "-m", "weldseam", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, **kw)


def extract_scene(family: str, seed: int, camera: str, profile: str = "wide"):
    """``(scene, result, score)``: a simulated scene, the seam pipeline's result on it (CPU) and
    its score against the scene's truth (``score`` None where the result is no seam)."""
    from weldseam.seam import SeamExtractor, score_seam
    from weldseam.sim import render_scene

    scene = render_scene(family, seed=seed, camera=camera, profile=profile)
    result = SeamExtractor(device="cpu")(scene.frame)
    k = scene.frame.intrinsics
    score = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy)) if result.ok else None
    return scene, result, score
