"""A contact line's curve does not turn back on itself.

The marks of a tight gap can run, at the gap's end, into another line of marks (a plate's
outline): the curve fitted through both turns back along the outline, and a weld path with
a hook 16 mm off the gap's line was welded with confidence 0.63 (a held-out OAK-D tight butt).
The curve is cut where it turns by 90 degrees or more between its chords 3 px before and after a
sample, and the longest piece is kept; a wavy seam turns far less over that distance.
"""

from __future__ import annotations

import numpy as np

from helpers import extract_scene
from weldseam.seam._contact import _without_hooks

REACH = 0.006   # 3 px at 2 mm a pixel


def _polyline(*legs: tuple[np.ndarray, float]) -> np.ndarray:
    """1 mm samples along legs (direction, length m) joined end to end, from the origin at 0.8 m."""
    pts, at = [np.array([0.0, 0.0, 0.8])], np.array([0.0, 0.0, 0.8])
    for direction, length in legs:
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        for _ in range(int(round(length / 0.001))):
            at = at + 0.001 * d
            pts.append(at)
    return np.array(pts)


def test_a_hook_at_the_end_is_cut_off():
    path = _polyline(([1.0, 1.0, 0.0], 0.200), ([-1.0, 0.0, 0.0], 0.060))   # turns back by 135 deg
    kept = _without_hooks(path, REACH)
    length = np.linalg.norm(np.diff(kept, axis=0), axis=1).sum()
    assert 0.19 <= length <= 0.21
    assert np.allclose(kept[0], path[0])


def test_a_wavy_seam_and_an_arc_are_kept_whole():
    s = np.arange(0.0, 0.25, 0.001)
    wavy = np.stack([s, 0.010 * np.sin(2 * np.pi * s / 0.063), np.full_like(s, 0.8)], 1)   # 10 mm, 4 periods
    arc = np.stack([0.04 * np.cos(s / 0.04 * 0.5), 0.04 * np.sin(s / 0.04 * 0.5), np.full_like(s, 0.8)], 1)
    for path in (wavy, arc):
        assert len(_without_hooks(path, REACH)) == len(path)


def test_the_tight_butt_that_hooked_along_a_plate_edge():
    scene, result, score = extract_scene("tight_plates", 730003, "oak_d")
    assert not (result.ok and score.path_rms_mm > 5.0), score
    if result.ok:
        assert score.path_rms_mm <= 2.0
