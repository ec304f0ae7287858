"""How sure the pipeline is of a seam: evidence terms and one confidence in [0, 1].

Nothing here looks at ground truth: every term is a property a true joint has
and a chance alignment of two unrelated surfaces (a person and a wall, a mug and
a box) mostly lacks. With ``P`` the weld path (K, 3), ``t_k`` its unit tangents,
``f`` the pixel footprint at the workpiece (m) and ``r = max(3 mm, 1.5 f)``:

- ``supported``: fraction of path samples with a centre sample within ``r``
  (the path is drawn through data, not bridged over nothing);
- ``gap_spread``: median over pairs of ``|g_i - g_loc(i)|`` divided by
  ``max(median g, f)``, with ``g_loc`` the local gap along the path: the two rims
  of a joint run parallel, so the gap varies slowly; unrelated edges do not;
- ``crossing``: median over pairs of ``|u_i . t_k(i)|`` with ``u_i`` the unit
  vector from rim A to rim B: the gap is crossed at right angles to the seam;
- ``open``: fraction of path samples with, within ``r``, the centre of a pair
  whose image midpoint (between the two rim pixels) sees past the surface: an
  invalid pixel, or one deeper than the pair's centre by more than 3 noise sigmas
  (``sigma = k z^2``). A gap is open to the camera; an occlusion step (one surface
  in front of another, image-adjacent) or a crease is not. This is the term that
  says "both rims seen, with the joint between them". In a merged scan's virtual view
  a measured midpoint must also lie lower over the support plane than both rims;
- ``inliers``: fraction of centre samples within ``path.outlier_distance`` of
  the path (among those within ``4 r``);
- ``density``: rim points per pixel of path length (``(|A| + |B|) f / L``);
- ``share``: the two halves' pixels over those of the largest object on the table
  (``min(1, (|A| + |B|) / max |O|)``): the camera is set up to see the workpiece,
  and the largest thing in view is it, not two specks of noise or offcuts beside it,
  nor two islands of valid depth on a piece of clutter (a textureless or dark box or
  ball that the stereo matcher or the ToF sensor sees only in patches). No evidence at
  ``confidence.min_share`` (a quarter), full at twice that;
- ``contrast``: the fraction of pairs whose midpoint sees past the surface (``open``'s
  test) minus the fraction of *control* pixels that do not lie on their own half, a
  control being the pixel as far beyond each rim, away from the gap, as the midpoint
  is in front of it. A gap is seen past more often than the surface beside it; where
  the surface itself is riddled with dropouts (dark material, ToF low returns,
  texture failures) an invalid midpoint is chance, and the "gap" may be nothing but a
  row of holes between two patches of one surface. No evidence at
  ``confidence.min_contrast``, full at twice that;
- ``span``: the seam's length over the size of the smaller half, ``L / (f sqrt(n_min))`` with
  ``n_min`` the smaller half's pixel count: the halves of a workpiece meet along their whole
  width, so the seam is about as long as the smaller half is wide (0.75-8 on every true
  two-part seam of the development scenes, a cylinder's visible arc, a plate's width); two
  unrelated objects that happen to face each other across a gap do so along a short stretch
  of their outline (a ball and a box beside a workpiece: 21 mm of seam between parts 60-80 mm
  across, 0.37). No evidence at 0.4, full at 0.7;
- ``expected_error``: the path error to expect, over ``confidence.path_tolerance``
  (the weld's tolerance): ``sqrt(sigma^2 + f^2 / 3) / paired``, with ``sigma = k z^2``
  the frame's own depth noise at the seam's median depth ``z`` (``k`` measured on the
  support plane's residual, ``support.noise_k``, not a sensor model), ``f / sqrt(3)``
  the RMS error of a rim placed at its pixel (the edge lies anywhere within the
  footprint ``f`` beyond it), and ``paired`` the fraction of path samples with a centre
  of a *pair* within ``r``. One rim point is known to about ``sqrt(sigma^2 + f^2 / 3)``;
  where both rims are seen their midpoint fixes the centre, where one is the centre is
  that rim offset by a borrowed half gap, and whatever the sensor did to the rims (a
  median or speckle filter eating into or bleeding over the gap, the disparity step)
  is checked by no opposite rim. The bound grows as the path rests on fewer pairs. Where
  the frame's noise widened the rim band ``b`` beyond a pixel (``interface.noise_slack``:
  the rims were taken from a row ``b`` wide), a rim point is known no better than
  ``b / sqrt(3)``: the larger of the two is the point's error. No evidence at the
  tolerance, full at half of it.

Each term maps to a score in [0, 1] by a linear ramp between a value that is no
evidence at all and one that is full evidence (``_ramp``). The confidence is
``sqrt(s_open * G) * s_expected_error * s_span``, with ``G`` the geometric mean of the other
scores: an open gap seen from both rims is the one necessary sign of a joint, so it
carries half the weight; among the rest one failed test pulls the confidence down
hard (a zero score makes it zero), while no single borderline one decides. The
expected error multiplies the whole: a path the sensor cannot place within the
weld's tolerance at this range is not to be welded however clearly the joint is
seen, and one it places only just within it is worth less. The span multiplies it too: a "seam"
far shorter than the parts it joins is no joint of theirs, however clearly its gap is seen. The ramps' ends are properties of joints, in pixels and
ratios (not millimetres of one camera), listed in ``RAMPS``, or parameters (``confidence.min_share``,
``confidence.min_contrast``, ``confidence.path_tolerance``: :func:`_param_ramps`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from weldseam.kernels import nearest_neighbor
from weldseam.seam._path import unit_tangents
from weldseam.seam.params import ConfidenceStage, GrooveStage

# term: (value of no evidence, value of full evidence). A ramp may fall (first > second).
RAMPS: dict[str, tuple[float, float]] = {
    "supported": (0.4, 0.8),
    "gap_spread": (0.5, 0.15),
    "crossing": (0.7, 0.3),
    "open": (0.1, 0.4),
    "inliers": (0.4, 0.8),
    "density": (0.25, 1.0),
    "span": (0.4, 0.7),
}
# Terms whose ramp ends are parameters (``confidence.*``): see :func:`_param_ramps`.


def _param_ramps(params) -> dict[str, tuple[float, float]]:
    """Ramps of the terms set by ``confidence.*`` parameters (``params`` None: the defaults)."""
    c = params.confidence if params is not None else ConfidenceStage()
    return {"share": (c.min_share, 2.0 * c.min_share),
            "contrast": (c.min_contrast, 2.0 * c.min_contrast),
            "expected_error": (1.0, 0.5)}  # in units of the tolerance: none at it, full at half


@dataclass(frozen=True)
class Evidence:
    supported: float
    gap_spread: float
    crossing: float
    open: float
    inliers: float
    density: float
    share: float
    contrast: float = 1.0
    expected_error: float = 0.0
    span: float = 1.0
    params: object = field(default=None, repr=False, compare=False)

    def values(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "params"}

    def scores(self) -> dict[str, float]:
        ramps = RAMPS | _param_ramps(self.params)
        return {k: _ramp(v, *ramps[k]) for k, v in self.values().items()}

    def confidence(self, placed: bool = True) -> float:
        """The confidence; ``placed`` False leaves out the expected error (how sure the joint is
        there at all, whether or not the sensor can place its path within the tolerance)."""
        scores = self.scores()
        key = scores.pop("open")
        precise = scores.pop("expected_error")
        span = scores.pop("span")
        if not placed:
            precise = 1.0
        rest = np.array(list(scores.values()))
        if key <= 0 or precise <= 0 or span <= 0 or np.any(rest <= 0):
            return 0.0
        return float(np.sqrt(key * np.exp(np.mean(np.log(rest)))) * precise * span)

    def to_dict(self) -> dict[str, float]:
        return {k: round(float(v), 4) for k, v in self.values().items()}


def _ramp(value: float, none: float, full: float) -> float:
    if not np.isfinite(value):
        return 0.0
    return float(np.clip((value - none) / (full - none), 0.0, 1.0))


def _open_pairs(points: np.ndarray, valid: np.ndarray, pix_a: np.ndarray, pix_b: np.ndarray,
                centres: np.ndarray, noise_k: float, merged_plane: np.ndarray | None = None) -> np.ndarray:
    """Which pairs (flat pixels ``pix_a``, ``pix_b`` of the organized ``points (H, W, 3)``) have
    a midpoint pixel that is invalid or deeper than their centre by 3 sigma (the module doc); (n,) bool.

    ``merged_plane`` (a, b, c, d), the support plane of a merged scan's virtual view: there the
    midpoint must also lie lower over that plane than both rims, by 2 sigma. The view's depth is
    not the sensor's (a side view looks at 45 deg), and a lap's step (the top plate's edge over
    the lower plate) puts the midpoint on the lower plate: deeper than the pair's centre, but at
    the lower rim's height; a gap shows what lies below both rims (the table, a cut face). (On a
    sensor's own frames the height test would refuse what a gap shows there by its depth alone.)"""
    if len(pix_a) == 0:
        return np.zeros(0, dtype=bool)
    h, w = valid.shape
    ya, xa = np.divmod(pix_a, w)
    yb, xb = np.divmod(pix_b, w)
    apart = np.hypot(ya - yb, xa - xb) >= 1.5  # a pixel in between at all
    ym = np.clip(np.rint(0.5 * (ya + yb)).astype(np.int64), 0, h - 1)
    xm = np.clip(np.rint(0.5 * (xa + xb)).astype(np.int64), 0, w - 1)
    z_mid = points[ym, xm, 2].astype(np.float64)
    z_c = centres[:, 2]
    sigma = noise_k * z_c ** 2
    with np.errstate(invalid="ignore"):  # NaN midpoints compare False
        deeper = z_mid > z_c + 3.0 * sigma
        if merged_plane is not None:
            n, d = np.asarray(merged_plane[:3], np.float64), float(merged_plane[3])

            def height(y, x):
                return points[y, x].astype(np.float64) @ n + d

            deeper &= height(ym, xm) < np.minimum(height(ya, xa), height(yb, xb)) - 2.0 * sigma
    return apart & (~valid[ym, xm] | ~np.isfinite(z_mid) | deeper)


def _off_surface(side: np.ndarray, pix_a: np.ndarray, pix_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Control pixels of the pairs (flat pixels ``pix_a`` on half 1, ``pix_b`` on half 2 of the
    label image ``side (H, W)``: 1 half A, 2 half B, 0 neither): the pixel as far beyond each
    rim, away from the other, as the pair's midpoint is in front of it. Whether each lies off
    its own half (n,) bool, for A's control and for B's."""
    h, w = side.shape
    ya, xa = np.divmod(pix_a, w)
    yb, xb = np.divmod(pix_b, w)
    out = []
    for y0, x0, y1, x1, label in ((ya, xa, yb, xb, 1), (yb, xb, ya, xa, 2)):
        yc = np.clip(np.rint(y0 + 0.5 * (y0 - y1)).astype(np.int64), 0, h - 1)
        xc = np.clip(np.rint(x0 + 0.5 * (x0 - x1)).astype(np.int64), 0, w - 1)
        out.append(side[yc, xc] != label)
    return out[0], out[1]


def interface_evidence(path: np.ndarray, centres: np.ndarray, pairs, ca, cb, local_gap: np.ndarray,
                       seam_count: int, footprint: float, params, device: str | None,
                       points: np.ndarray, valid: np.ndarray, noise_k: float, share: float,
                       side: np.ndarray | None = None, band: float | None = None,
                       half_pixels: tuple[int, int] | None = None, merged_plane: np.ndarray | None = None) -> Evidence:
    """Evidence terms of a two-part seam (see the module docstring).

    ``path (K, 3)``, ``centres (n, 3)``, ``pairs`` (:class:`_interface.Pairs`), ``ca``, ``cb``
    (:class:`_interface.RimCandidates`), ``local_gap (K,)``, ``seam_count`` reported rim points,
    ``points (H, W, 3)`` and ``valid (H, W)`` the organized cloud the pixels index, ``noise_k``
    the depth noise model (``sigma = k z^2``), ``share`` the halves' share of the largest object,
    ``side (H, W)`` the halves' pixels (1 half A, 2 half B, 0 neither; None: no contrast term),
    ``band`` the rim band (m) the rims were taken from (None: one ``footprint``),
    ``half_pixels`` the two halves' pixel counts (None: no span term), ``merged_plane`` the
    support plane where the pixels are a merged scan's virtual view (``_open_pairs``).
    """
    reach = max(0.003, 1.5 * footprint)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    d, _ = nearest_neighbor(path, centres, reach, device=device)
    supported = float(np.isfinite(d).mean())
    is_open = _open_pairs(points, valid, ca.pixels[pairs.a], cb.pixels[pairs.b], pairs.centres, noise_k,
                          merged_plane=merged_plane)
    open_ = 0.0
    if is_open.any():
        d, _ = nearest_neighbor(path, pairs.centres[is_open], reach, device=device)
        open_ = float(np.isfinite(d).mean())
    contrast = 1.0
    if side is not None:
        contrast = -1.0
        if len(pairs.a):
            off_a, off_b = _off_surface(side, ca.pixels[pairs.a], cb.pixels[pairs.b])
            contrast = float(is_open.mean() - 0.5 * (off_a.mean() + off_b.mean()))
    paired = 0.0
    if len(pairs.centres):
        d, _ = nearest_neighbor(path, pairs.centres, reach, device=device)
        paired = float(np.isfinite(d).mean())
    sigma = noise_k * float(np.median(path[:, 2])) ** 2
    tolerance = params.confidence.path_tolerance
    # A rim point lies anywhere within the band beyond the rim's nearest row (one pixel, or wider
    # where the frame's noise widened the band): that width is its placement error.
    width = max(footprint, band or 0.0)
    point = max(float(np.hypot(sigma, footprint / np.sqrt(3.0))), width / np.sqrt(3.0))
    expected = point / max(paired, 1e-3) / tolerance
    tangents = unit_tangents(path)
    gap_spread, crossing = np.inf, 1.0
    if len(pairs.centres) >= 3:
        dp, k = nearest_neighbor(pairs.centres, path, 4.0 * reach, device=device)
        on = k >= 0
        if on.sum() >= 3:
            g, kk = pairs.gaps[on], k[on]
            gap_spread = float(np.median(np.abs(g - local_gap[kk])) / max(float(np.median(g)), footprint))
            u = cb.points[pairs.b[on]] - ca.points[pairs.a[on]]
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
            crossing = float(np.median(np.abs((u * tangents[kk]).sum(1))))
    dc, _ = nearest_neighbor(centres, path, 4.0 * reach, device=device)
    near = np.isfinite(dc)
    inliers = float((dc[near] <= params.path.outlier_distance).mean()) if near.any() else 0.0
    density = seam_count * footprint / max(length, 1e-9)
    span = 1.0
    if half_pixels is not None:
        span = length / (footprint * np.sqrt(max(min(half_pixels), 1)))
    return Evidence(supported=supported, gap_spread=gap_spread, crossing=crossing,
                    open=open_, inliers=inliers, density=density,
                    share=float(min(1.0, share)), contrast=contrast, expected_error=expected, span=float(span),
                    params=params)


# Contact lines (one object, no gap): term -> (no evidence, full evidence). A table of its own,
# shaped like RAMPS: other terms with other units.
CONTACT_RAMPS: dict[str, tuple[float, float]] = {
    "side_angle": (30.0, 60.0),
    "residual_px": (2.0, 0.8),
    "marked": (0.6, 0.9),
    "marks_per_pixel": (0.3, 0.7),
    "balance": (0.2, 0.35),
}
FLAT_RAMP = (20.0, 10.0)  # side angle (deg): parallel sides (a tight gap's, a lap's) full below 10


def contact_confidence(terms: dict[str, float], params=None) -> tuple[float, dict[str, float], str]:
    """Confidence in [0, 1] of a contact line (``_contact``), its scores per term, and the joint
    the evidence says it is (``fillet``, ``lap``, ``butt``; ``""`` when none).

    Three kinds of key evidence, each a product of scores, the best one counting:

    - **crease** (T or corner fillet): ``side_angle``, the angle (deg) between the mean normals
      of the surfaces either side of the line (a T or corner fillet bends by 45-90 degrees; a
      line drawn across one smooth surface by a few at most), times the marks' spread about
      the line (below), ``behind`` (the line lies behind its
      flanks: a concave crease, not a convex edge; see the step) and ``corner``: the planes
      fitted to the surfaces 2-8 px either side meet, and where they meet is the line
      (``corner_px``, the path's median distance in pixels from the planes' corner line, or,
      where the planes are within 30 degrees of parallel (a crease the sensor rounded), the
      step between them: full evidence within half of ``groove.max_corner_px``, none beyond
      it). Mean normals that bend while the side planes do not meet at the line are no
      crease: on a wide gap that the sensor filled (a median filter bridging an occluding rim
      and the cut face behind it) the normals turn across the fill, but the surfaces either
      side are offset by the gap, not joined. The crease's marks spread over a band around it (multipath in the corner, depth noise),
      so this key scores their robust spread ``spread_px`` (1.4826 x median distance) on the
      ``residual_px`` ramp; the other keys keep the RMS;
    - **step** (lap): plates parallel 8-16 px out (the larger of ``side_angle_far``, between
      the mean normals, and ``plane_angle_far``, between the fitted planes, at most 10-20
      degrees: nearer the line the normals' window spans the step), a step apart (``lap_step_m``,
      one side's median distance to the other's plane, and no less 8-16 px out, ``lap_step_far_m``:
      a lap's step lies between two plates; ``groove.min_step`` to twice that is the ramp, above
      ``groove.max_step`` in either band no lap), the same step in both bands (the smaller
      over the larger: none at 0.6, full at 0.8), the line not in front of its flanks
      (``groove_sigma`` 0 to ``groove.min_groove_sigma``: a foot lies behind a plane fitted
      across the step by about half the step, which the step terms measure) and ``residual_px``;
    - **foot** (a web or plate standing on the workpiece plane, its face unseen: terms from
      ``_contact._foot_line``): the standing surface ``foot_height_m`` above the plane
      (``groove.min_step`` ramp), the plane's last pixels ``foot_offset_px`` across from its
      dropped points (none at ``groove.max_foot_offset``, full at half: an occluding surface
      lands short of them) and ``spread_px``; with ``marked`` and ``marks_per_pixel`` (a foot
      divides nothing of its plane: no ``balance``). Labelled fillet above ``groove.max_step``,
      else lap;
    - **groove** (tight butt joint): parallel sides with no step (``step_m`` below 0.35 of
      ``groove.min_step``, full at 0.15: flush plates, both 2-8 px and 8-16 px from the line
      (``step_far_m``; a median over hundreds of points, precise to a tenth of a millimetre);
      between flush and a lap's step the line is neither, and refused) and the line behind its flanks by
      ``groove.min_groove_sigma`` (none) to twice that (full), and ``residual_px``.

    With ``K`` the best key and ``G`` the geometric mean of the scores of ``marked``,
    ``marks_per_pixel`` and ``balance``, the confidence is ``sqrt(K G)``, times the score of
    ``expected_error`` as for a two-part seam (``sqrt(sigma^2 + f^2 / 3)`` at the line's depth
    over ``confidence.path_tolerance``: none at the tolerance, full at half; one line has no
    second rim to average with, so this is the least error it can have). Every threshold is a
    geometric property in physical units or in the frame's own noise sigmas, not a value of
    one simulated sensor.
    """
    g = params.groove if params is not None else GrooveStage()
    scores = {k: _ramp(float(terms.get(k, np.nan)), *r) for k, r in CONTACT_RAMPS.items()}
    angle = float(terms.get("side_angle", np.nan))
    step = float(terms.get("step_m", np.nan))
    flat = _ramp(angle, *FLAT_RAMP)
    # A lap's plates are parallel 8-16 px out, by their normals and by the planes fitted to their
    # points: 2-8 px out the normals' window still spans the step and bends over its edge (10-30
    # deg between a lap's parallel plates). A far band not seen is no evidence of parallel plates.
    flat_far = _ramp(float(np.fmax(terms.get("side_angle_far", np.nan), terms.get("plane_angle_far", np.nan))),
                     *FLAT_RAMP)
    groove_sigma = float(terms.get("groove_sigma", np.nan))
    behind = _ramp(groove_sigma, g.min_groove_sigma, 2.0 * g.min_groove_sigma)
    # A lap's foot lies behind a plane fitted across the step by about half the step, which the
    # step terms measure already: here the line need only not stand in front of its flanks.
    behind_step = _ramp(groove_sigma, 0.0, g.min_groove_sigma)
    # The far band (8-16 px) confirms flush sides where it is seen; unseen, the near band decides.
    # A near band not seen (NaN) is no evidence of flush sides.
    step_far = float(terms.get("step_far_m", np.nan))
    far = step if not np.isfinite(step_far) else max(step, step_far)
    # A lap's step lies between two plates, so it is as high 8-16 px from the line as 2-8 px
    # from it; a step in the near band only is a slope or an edge beside the line, not a lap.
    # (Measured from the plane that fits its own side best: ``_contact._two_surfaces``.)
    near_lap = float(terms.get("lap_step_m", np.nan))
    far_lap = float(terms.get("lap_step_far_m", np.nan))
    lap_height = float(np.fmin(near_lap, far_lap))
    # And no higher than a lap's step in either band: a curved surface's offset from the plane
    # fitted beside the line grows with the square of the distance (a tight gap's cylinder: 20 mm
    # near, 53 mm far), two plates' only with their tilt.
    lap_step = _ramp(lap_height, g.min_step, 2.0 * g.min_step) * float(np.fmax(near_lap, far_lap) <= g.max_step)
    # Two plates are a step apart by one step both 2-8 and 8-16 px out (5.8-8.9 mm against 6.0-8.9
    # on the simulated laps); a curved surface or a filled gap beside the line steps by two.
    low, high = sorted((near_lap, far_lap)) if np.isfinite(near_lap) and np.isfinite(far_lap) else (np.nan, np.nan)
    same_step = _ramp(low / high if high > 0 else np.nan, 0.6, 0.8)
    flush = _ramp(far, 0.35 * g.min_step, 0.15 * g.min_step)
    scores["behind"] = behind
    scores |= {"flat": flat, "flat_far": flat_far, "lap_step": lap_step, "same_step": same_step,
               "behind_step": behind_step}
    # The corner test needs the side planes (only measured with the groove marks and the camera):
    # where they were not fitted it is no evidence either way.
    corner = 1.0 if "corner_px" not in terms else _ramp(float(terms["corner_px"]), g.max_corner_px,
                                                        0.5 * g.max_corner_px)
    scores["corner"] = corner
    # A crease's marks spread over a band around it (multipath in the corner, depth noise): its
    # key asks their robust spread (``spread_px``, on the ``residual_px`` ramp) where measured, its
    # place being tested by the corner; a groove's or a step's marks must hug the line (RMS).
    spread = _ramp(float(terms.get("spread_px", terms.get("residual_px", np.nan))), *CONTACT_RAMPS["residual_px"])
    scores["spread_px"] = spread
    # A crease is continuous: the two faces meet there. A line along which the depth jumps all the
    # way is an occluding rim over a farther face (an inclined cut's near half over the far half's
    # cut face, 17 mm off its gap: a fresh OAK-D paper_inclined scene, confidence 0.999); the
    # creases of the held-out fillets lie beside jumps on at most 81 % of their length.
    continuous = 1.0 if "jump_fraction" not in terms else _ramp(float(terms["jump_fraction"]), 0.95, 0.9)
    scores["continuous"] = continuous
    keys = {"fillet": scores["side_angle"] * behind * corner * spread * continuous,
            "lap": flat_far * lap_step * same_step * behind_step * scores["residual_px"],
            "butt": flat * flush * behind * scores["residual_px"]}
    evidence = ("marked", "marks_per_pixel", "balance")
    if "foot_offset_px" in terms:
        # The foot of a surface standing on the plane (``_groove.foot_marks``): it stands a plate's
        # step at least above the plane, rises from it where the plane ends (its nearest point
        # dropped onto the plane lands on the plane's last pixel) and the marks hug the line. A
        # foot divides nothing of the plane (a lap's lower plate ends under the upper one).
        foot_step = _ramp(float(terms.get("foot_height_m", np.nan)), g.min_step, 2.0 * g.min_step)
        on_foot = _ramp(float(terms["foot_offset_px"]), g.max_foot_offset, 0.5 * g.max_foot_offset)
        scores["foot_step"], scores["foot_offset"] = foot_step, on_foot
        height = float(terms.get("foot_height_m", 0.0))
        keys = {("fillet" if height > g.max_step else "lap"): foot_step * on_foot * spread}
        evidence = ("marked", "marks_per_pixel")
    joint = max(keys, key=keys.get)
    key = keys[joint]
    scores["key"] = key
    rest = np.array([scores[k] for k in evidence])
    # Not measured (a caller without a noise model): no cost.
    precise = _ramp(float(terms.get("expected_error", 0.0)), 1.0, 0.5)
    scores["expected_error"] = precise
    if key <= 0 or precise <= 0 or np.any(rest <= 0):
        return 0.0, scores, ""
    return float(np.sqrt(key * np.exp(np.mean(np.log(rest)))) * precise), scores, joint
