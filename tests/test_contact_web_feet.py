"""A web standing on a plate, seen from above, has a foot on each side: two seams, not one between;
and the torch at a foot bisects the plate and the unseen face.

The foot marks are the plate's last pixels before a standing surface, each with the standing
surface's nearest point dropped onto the plate (its partner). Where the plate shows on both
sides of a web, the marks of both sides link into one line a web's thickness wide; a curve
through all of them runs between the two fillets or jumps from one to the other. Split by the
side their plate pixels lie on, each foot is a line of its own.
"""

from __future__ import annotations

import numpy as np

from helpers import extract_scene
from weldseam.seam._contact import _by_plane_side
from weldseam.seam._groove import FootMarks


def _web_feet(thickness: float = 0.008, length: float = 0.2, pixel: float = 0.0027) -> tuple[FootMarks, np.ndarray]:
    """Foot marks of a web along x (y in [-t/2, t/2]) on a plate z = 1 m in front of a camera:
    the plate's last pixels one pixel out from either face, and their partners on the faces."""
    x = np.arange(-length / 2, length / 2, pixel)
    sides = []
    for sign, n in ((-1.0, 40), (1.0, len(x))):  # one face seen along part of its length only
        xs = x[:n]
        partner = np.stack([xs, np.full(n, sign * thickness / 2), np.ones(n)], 1)
        base = partner + np.array([0.0, sign * pixel, 0.0])
        sides.append((partner, base))
    partner = np.concatenate([p for p, _ in sides])
    base = np.concatenate([b for _, b in sides])
    side = np.concatenate([np.full(len(p), k) for k, (p, _) in enumerate(sides)])
    m = len(partner)
    foot = FootMarks(lines=[np.arange(m)], pixels=np.arange(m), partner=partner, height=np.full(m, 0.05),
                     base=base, plane=(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])), sigma=0.001,
                     footprint=pixel)
    return foot, side


def test_the_feet_either_side_of_a_web_are_two_lines_the_longer_first():
    foot, side = _web_feet()
    parts = _by_plane_side(foot, foot.lines)
    assert len(parts) == 2
    assert [len(p) for p in parts] == sorted((int((side == 0).sum()), int((side == 1).sum())), reverse=True)
    for part in parts:
        assert len(np.unique(side[part])) == 1  # each part is one face's foot
    assert side[parts[0][0]] == 1


def test_a_foot_on_one_side_only_stays_one_line():
    foot, side = _web_feet()
    one = np.flatnonzero(side == 1)
    parts = _by_plane_side(foot, [one])
    assert len(parts) == 1 and len(parts[0]) == len(one)


def test_a_t_joint_seen_from_above_gets_its_fillet_on_the_oak_d():
    # The development OAK-D T joint (wide profile, seed 100): the curve through both feet' marks
    # was refused as unsure (confidence 0.38, below the 0.40 bar); one foot, it is the seam.
    _, result, s = extract_scene("fillet", 100, "oak_d", "wide")
    assert result.ok, result.reason
    assert result.joint == "fillet"
    assert s.path_rms_mm <= 3.0, s


def test_a_t_joint_scan_gets_a_torch_between_plate_and_web():
    # Seen from above, the web's face is unseen (it holds the view's rays); the torch was the
    # plate's normal alone, 42 deg off the fillet's bisector. The face holds the ray and the
    # line: its normal is across both, and the torch bisects it and the plate's.
    from weldseam.cloud import Frame
    from weldseam.seam import SeamExtractor
    from weldseam.seam.metrics import torch_error_deg
    from weldseam.sim import render_scan

    scan = render_scan("fillet", seed=1011, views=5, voxel=0.002, crop=0.4)
    result = SeamExtractor(device="cpu")(Frame(points=scan.points, frame_id="world"))
    assert result.ok and result.joint == "fillet", result.reason
    assert torch_error_deg(result.path, result.torch_dir, scan.truth) < 15.0


def test_the_foot_round_a_tube_is_not_cut_in_two():
    # A tube standing on the plate, 60 mm across, seen from above: one ring of feet, the plate
    # outside it all round. Its halves have their plane on opposite sides too, but lie a
    # diameter apart, not a web's thickness: one line.
    pixel, radius = 0.0027, 0.03
    t = np.linspace(0.0, 2.0 * np.pi, 70, endpoint=False)
    ring = np.stack([radius * np.cos(t), radius * np.sin(t), np.ones_like(t)], 1)
    base = ring + pixel * np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], 1)
    m = len(ring)
    foot = FootMarks(lines=[np.arange(m)], pixels=np.arange(m), partner=ring, height=np.full(m, 0.05),
                     base=base, plane=(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])), sigma=0.001,
                     footprint=pixel)
    parts = _by_plane_side(foot, foot.lines)
    assert len(parts) == 1 and len(parts[0]) == m
