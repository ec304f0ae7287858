"""The seam pipeline: one frame in, seam points and an ordered weld path out.

``SeamExtractor(params, device)(frame) -> SeamResult``. The stages run top to
bottom in :meth:`SeamExtractor._organized`, each timed under its name:

=================  =========================================  ==================================
stage              the paper's step                           module, on which pixels
=================  =========================================  ==================================
``flying_pixels``  (sensor clean-up, before branch 1)         ``_support``, whole frame
``support_plane``  branch 1: RANSAC segmentation of the       ``_support``, whole frame
                   workpiece from the table (plane model)
``roi``            (ours) crop to the objects on the table    ``_roi``
``normals``        branch 2: surface normals                  kernels, crop
``edges``          branch 2: normal-Sobel high-curvature      kernels, crop
                   edges (OrganizedEdgeFromNormals)
``parts``          branch 1: Euclidean clustering into the    ``_parts``, crop
                   two halves; their facing sides
``interface``      branch 2: edges near the other half,       ``_interface``, object points
                   centroid-shift classification
``path``           (ours) the weld path through both rims     ``_path``
``torch``          (ours) torch directions                    ``_path``
``groove``         (ours) one object, no gap: pixels behind   ``_groove``, the workpiece object
                   their local plane, as lines of marks
``contact``        (ours) one object, no gap: contact line    ``_contact``, crop
                   (crease, step or groove evidence)
``confidence``     (ours) how sure, from the evidence; a      ``_confidence``, the seam found
                   seam below ``confidence.min_confidence``
                   is ``no_seam`` with the reason
=================  =========================================  ==================================

- branch 1: support plane by RANSAC (on a uniform pixel subsample) and the
  objects on it; Euclidean components of the organized cloud, split where the
  surface breaks, are the parts; the workpiece is the pair of parts that face
  each other across a gap (or, with no gap to see, one object and its contact
  line, ``_contact``);
- branch 2 (organized cloud): normals and normal-Sobel / occluding edges; for
  each half, the points near the other half whose normals do not face it and
  whose neighbourhood centroid shifts away from it: the interface edges;
- the weld path through both edges (``_path``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from itertools import zip_longest
from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController

from weldseam.cloud.frame import CameraIntrinsics, Frame
from weldseam.cloud.pixels import dilate
from weldseam.kernels import (EDGELABEL_HIGH_CURVATURE, EdgeParams, FacingSearch, LabelProximity, NormalParams,
                              PlaneFit, detect_edges, estimate_normals, nearest_neighbor, resolve_device)
from weldseam.seam._confidence import contact_confidence, interface_evidence
from weldseam.seam._contact import MIN_LINE_MARKS, find_contact, workpiece_object
from weldseam.seam._groove import groove_marks, with_flush_slits, with_gap_pixels
from weldseam.seam._interface import drop_fill, mutual_pairs, rim_candidates, rim_proper, shift_radius
from weldseam.seam._parts import find_workpiece
from weldseam.seam._path import (SurfaceSamples, along_surface, either_side, fit_path, foot_torch, gap_along,
                                 seam_centres, select_on_path, step_torch, torch_annulus, torch_directions,
                                 trim_to_pairs)
from weldseam.seam._result import SeamResult  # its home since the cycle with _scan_view was cut; re-exported here
from weldseam.seam._roi import workpiece_roi
from weldseam.kernels.plane_height import PlaneHeight
from weldseam.seam._support import find_support, plane_height_params, remove_flying_pixels
from weldseam.seam._unorganized import extract_unorganized
from weldseam.seam.params import SeamParams


EDGE_STENCIL_REACH = 6  # px: Gaussian (2) + Sobel (1) + non-maximum suppression (1), and 2 to spare
GAP_SPREAD = 3.0  # a centre's gap may be this many times the seam's median gap (or footprint)


class _Timer:
    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.ms: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + (now - self.last) * 1000.0
        self.last = now

    def total(self) -> dict[str, float]:
        self.ms["total"] = (time.perf_counter() - self.t0) * 1000.0
        return self.ms


class SeamExtractor:
    """``SeamExtractor(params=None, device=None)(frame) -> SeamResult``.

    Keeps its kernels' device buffers between frames of the same size. Three optional
    hints in ``frame.meta`` (a scan's virtual views pass them): ``support_plane``
    (a, b, c, d in the frame's coordinates: the table is known, not searched for),
    ``contact`` (False: no contact line when no two parts face each other) and
    ``virtual`` (True: the pixels are a merged cloud's, so object components smaller than
    ``cluster.min_cluster_size`` are not dropped as sensor specks).

    ``track_table=True`` is for a stream from a camera that does not move (the cell's):
    the last frame's table plane, refitted, stands in for the RANSAC search while it
    still holds most of the pixels it held; each frame is then no longer independent of
    the one before, so one-off extraction and evaluation leave it off.
    """

    def __init__(self, params: SeamParams | None = None, device: str | None = "cpu", track_table: bool = False):
        self.params = params or SeamParams()
        self.device = resolve_device(device)
        self.track_table = track_table
        self._table = None  # the last frame's support, while tracking
        # Kernel engines this extractor owns: their device buffers are reused frame after frame.
        self._proximity = LabelProximity(self.device)
        self._plane_height = PlaneHeight(plane_height_params(self.params.table), self.device)
        self._plane_fit = PlaneFit(self.device)
        self._facing = FacingSearch(self.device)
        # The frame's few small products must not wake a BLAS pool: on a 2-core cell PC its
        # second, spinning thread fights the camera and robot nodes for the other core.
        self._blas = ThreadpoolController()

    def __call__(self, frame: Frame) -> SeamResult:
        with self._blas.limit(limits=1, user_api="blas"):
            return self._extract(frame)

    def _extract(self, frame: Frame) -> SeamResult:
        timer = _Timer()
        meta = dict(frame_id=frame.frame_id, stamp=frame.stamp, seq=frame.seq)
        if frame.n_valid == 0:
            return SeamResult("no_seam", "the cloud has no valid points", timings_ms=timer.total(), **meta)
        if not frame.organized:
            return extract_unorganized(frame, self.params, self.device, timer, meta, self._extract)
        return self._organized(frame, timer, meta)

    # -- organized clouds -------------------------------------------------------------------
    def _organized(self, frame: Frame, timer: _Timer, meta: dict) -> SeamResult:
        p = self.params
        dbg: dict[str, Any] = {}

        def fail(reason: str) -> SeamResult:
            return SeamResult("no_seam", reason, timings_ms=timer.total(), debug=dbg, **meta)

        # Sensor clean-up: finite pixels that are not mixed returns at a depth edge.
        points = frame.points
        intr = frame.intrinsics or CameraIntrinsics.estimate(points)
        focal = 0.5 * (intr.fx + intr.fy) if intr else p.sensor.fallback_focal
        # (The kernel re-checks x and y: a finite z is the cheap first cut.)
        valid = np.isfinite(points[..., 2])
        valid = remove_flying_pixels(points, valid, footprint_factor=p.sensor.flying_pixel_factor, focal=focal,
                                     device=self.device)
        timer.lap("flying_pixels")

        # Branch 1: the table and what stands on it.
        support = find_support(points, valid, p, self.device, self._plane_height, self._plane_fit,
                               prior=frame.meta.get("support_plane"), tracked=self._table,
                               min_object=1 if frame.meta.get("virtual") else p.cluster.min_cluster_size,
                               exact=bool(frame.meta.get("virtual")))
        if self.track_table:
            self._table = support
        timer.lap("support_plane")
        if support is None:
            return fail("no support plane (table) in view")
        if np.count_nonzero(support.object_mask) < p.cluster.min_cluster_size:
            return fail("nothing stands on the table")
        dbg["object_mask"] = support.object_mask
        dbg["table"] = support.found_by

        # From here on only the objects' rectangle matters.
        smoothing = self._smoothing(points, support.object_mask, focal)
        margin = p.sensor.roi_margin or int(2 * np.ceil(smoothing)) + 8
        roi = workpiece_roi(support.object_mask, margin)
        dbg["roi"] = roi
        points, valid, obj = roi.crop(points), roi.crop(valid), roi.crop(support.object_mask)
        timer.lap("roi")

        # Branch 2: normals and normal-Sobel edges (the crop's).
        normals, hc = self._normals_and_edges(points, obj, smoothing, timer)
        dbg["edges"] = roi.paste(hc)

        # Branch 1: the two halves.
        # A sensor's own pixel grid: where its matcher and filters blended rims into the gap (a
        # merged or unorganized cloud re-gridded by a virtual camera has no such blending).
        sensor_grid = not (frame.meta.get("virtual") or frame.meta.get("regridded"))
        work = find_workpiece(points, valid, obj, normals, hc, focal, p, self.device, self._proximity,
                              bridges=sensor_grid)
        timer.lap("parts")
        dbg["parts"] = [roi.to_frame(pt.pixels) for pt in work.parts]
        dbg["barrier"] = roi.paste(work.barrier) if work.barrier is not None else None
        # The contact-line route: one object holding both halves (a scan's side views skip it).
        contact_ok = bool(work.objects) and frame.meta.get("contact", True)
        camera = (intr.fx, intr.fy, intr.cx - roi.x0, intr.cy - roi.y0) if intr else None
        if len(work.parts) < 2:
            if not contact_ok:
                return fail(work.reason or "one part only")
            contact = self._contact(points, work, normals, support.noise_k, focal, timer, meta, dbg, fail,
                                    camera, valid)
            if not contact.ok and contact.reason.startswith("unsure"):
                # The contact route's doubt is not the whole story: no two parts faced each other.
                contact.reason = f"gap route: {work.reason or 'one part only'}; contact route: {contact.reason}"
            return contact
        result = self._interface(work, normals, focal, timer, meta, dbg, fail, points, valid, support.noise_k,
                                 camera if sensor_grid else None, sensor_grid,
                                 support.plane if frame.meta.get("virtual") else None)
        if result.ok or not contact_ok:
            return result
        # Two parts that are no joint (a stereo shadow splits a T joint's plates, an occluding
        # edge a lap's): the joint may still be a line on the workpiece object.
        contact = self._contact(points, work, normals, support.noise_k, focal, timer, meta, dict(dbg), fail,
                                camera, valid)
        if contact.ok and not self._beside(contact.path, contact.joint, result.debug or {}):
            # The two parts face each other across a gap the gap method was sure of and could not
            # place within the tolerance: that gap is the joint, and a line elsewhere does not
            # make it good.
            return result
        best = contact if contact.ok or contact.confidence > result.confidence else result
        if not best.ok:
            # Both routes refused: say why each did (the contact route runs only once the gap
            # route's seam was refused, and its doubt alone hides the cause).
            best.reason = f"gap route: {result.reason}; contact route: {contact.reason}"
        return best

    def _normals_and_edges(self, points: np.ndarray, obj: np.ndarray, smoothing: float, timer: _Timer
                           ) -> tuple[np.ndarray, np.ndarray]:
        """Normals (H, W, 3) (NaN where nothing reads them) and high-curvature edges (H, W) bool.

        Normals where anything reads them: the objects and the reach of the edge stencils.
        The occluding and occluded edges of PCL's detector are not asked for: depth jumps
        come from ``_parts.depth_jumps``, which knows slopes from steps.
        """
        p = self.params
        nprm = NormalParams(method=p.normals.method, smoothing_size=smoothing,
                            max_depth_change_factor=p.normals.max_depth_change_factor)
        eprm = EdgeParams(hc_canny_low=p.edges.hc_canny_low, hc_canny_high=p.edges.hc_canny_high,
                          edge_types=EDGELABEL_HIGH_CURVATURE)
        nres = estimate_normals(points, nprm, device=self.device, mask=dilate(obj, EDGE_STENCIL_REACH))
        timer.lap("normals")
        labels = detect_edges(points, nres.normals, eprm, device=self.device).labels
        timer.lap("edges")
        return nres.normals, (labels & EDGELABEL_HIGH_CURVATURE) != 0

    def _beside(self, path: np.ndarray, joint: str, refused: dict) -> bool:
        """Whether a contact line ``path`` (of ``joint``) runs along the gap of the two parts'
        refused seam: its median distance from that seam within the placement tolerance
        (``max(3 mm, 1.5 px)``, as the scoring's), plus half the gap for a lap, whose step lies
        at one rim of what the gap route saw as a gap. A fillet or a flush butt line claims that
        the parts touch, which a gap seen open contradicts unless the line runs down its middle
        (on the stereo camera's cylinders and plates, creases 5-17 mm beside a gap seen clearly
        took over as fillets). True when there was no refused seam, or when the gap method was
        unsure of the joint itself (``gap_seen`` False: its confidence without the expected
        error is below ``confidence.min_confidence``), not only of its placement."""
        candidate = refused.get("path")
        if candidate is None or len(candidate) < 2 or len(path) == 0 or not refused.get("gap_seen"):
            return True
        reach = max(0.003, 1.5 * float(refused.get("footprint", 0.0)))
        if joint == "lap":
            reach += 0.5 * float(refused.get("gap", 0.0))
        d, _ = nearest_neighbor(path, candidate, self.params.interface.max_gap, device=self.device)
        return bool(np.median(np.where(np.isfinite(d), d, np.inf)) <= reach)

    def _smoothing(self, points: np.ndarray, object_mask: np.ndarray, focal: float) -> float:
        """Normal window (px): the parameter, or 5 mm on the objects' surface (3-10 px)."""
        if self.params.normals.smoothing_size:
            return self.params.normals.smoothing_size
        z_obj = float(np.median(points[..., 2][object_mask]))
        return float(np.clip(0.005 / (z_obj / focal), 3.0, 10.0))

    # -- two halves facing each other across a gap -----------------------------------------
    def _interface(self, work, normals, focal, timer, meta, dbg, fail, points, valid, noise_k,
                   camera=None, sensor_grid: bool = True, merged_plane: np.ndarray | None = None) -> SeamResult:
        """The two-part seam; ``camera`` (the crop's fx, fy, cx, cy) where the pixels are a
        sensor's own grid, None where they are not (no test for the gap's fill then).
        ``sensor_grid`` False (a cloud re-gridded by a virtual camera, each pixel the nearest of
        the points at the point spacing, not a depth measured along its ray): no noise slack.
        ``merged_plane`` (a, b, c, d): the support plane of a merged scan's virtual view (None on
        any other grid), over which what sees past the surface is judged by height
        (:func:`_confidence._open_pairs`)."""
        p = self.params
        normals_flat = normals.reshape(-1, 3)
        a, b = work.parts
        # From here on the pixel footprint is the workpiece's own, not the scene's.
        z_seam = float(np.median(np.concatenate([a.points[:, 2], b.points[:, 2]])))
        footprint = z_seam / focal
        radius = shift_radius(p, footprint)
        fa, fb = self._facing(a.points, b.points, p.interface.max_gap, radius)
        ca = rim_candidates(a, b, fa, normals_flat, p, radius)
        cb = rim_candidates(b, a, fb, normals_flat, p, radius)
        # The halves' pixels (1 half A, 2 half B, 0 neither): the fill test's own surfaces and the
        # confidence's contrast term.
        side_of = np.zeros(valid.size, dtype=np.int8)
        side_of[a.pixels], side_of[b.pixels] = 1, 2
        side_of = side_of.reshape(valid.shape)
        largest = max((len(o) for o in work.objects or []), default=1)
        share = (len(a.pixels) + len(b.pixels)) / max(largest, 1)
        # Without the pixels the sensor blended into the gap (a stereo frame's median filter), and
        # the rims on their own surfaces.
        measured = ca, cb
        ca, cb = (drop_fill(cand, points, side_of == half, camera, noise_k,
                            p.interface.fill_sigma, p.interface.fill_reach) for cand, half in ((ca, 1), (cb, 2)))
        bands = [p.interface.band]
        reported = p.interface.band
        if not reported:
            # The rims' distances to the other half scatter with both points' depth noise
            # (sqrt(2) sigma, sigma = k z^2; a stereo camera's disparity steps at range): a band
            # that many noise sigmas wide keeps the rim row from being thinned to the points the
            # noise happened to push towards the other half. But it also takes in rows behind a
            # rim that was sharp (a time-of-flight camera's noise is along the ray, its rims stay
            # on their pixel), and can leave that seam unsure: then the footprint band is tried.
            noise = p.interface.noise_slack * np.sqrt(2.0) * noise_k * z_seam ** 2 if sensor_grid else 0.0
            reported = max(0.002, footprint)
            wide = float(np.hypot(reported, noise))
            bands = ([wide] if wide > 1.05 * reported else []) + [reported]
        # Reported points: the rim proper in a stricter sense (the path uses a looser one to have
        # samples enough), so that the row behind the rim stays out. They are the cloud's own
        # points as measured, the fill test's pixels among them (the path rests on the rims moved
        # onto their surfaces, without the fill): what lies within the tolerance of the joint is
        # reported as before.
        rim_radius = max(0.006, 3.0 * footprint)
        strict = p.interface.rim_slack * reported
        ra, rb = (rim_proper(c, rim_radius, slack=strict) for c in measured)
        best = None
        for band in bands:
            result = self._rims_to_seam(work, ca, cb, ra, rb, band, footprint, rim_radius, side_of, share,
                                        timer, meta, dbg, fail, points, valid, noise_k, normals_flat, merged_plane)
            if best is None or (result.confidence or 0.0) > (best.confidence or 0.0):
                best = result            # (the surer refusal names the reason)
            if result.ok:
                best = result
                break
        return best

    def _rims_to_seam(self, work, ca, cb, ra, rb, band: float, footprint: float, rim_radius: float,
                      side_of: np.ndarray, share: float, timer, meta, dbg, fail, points, valid, noise_k,
                      normals_flat: np.ndarray, merged_plane: np.ndarray | None = None) -> SeamResult:
        """Rims, mutual pairs, centres, weld path and its torch directions (``normals_flat``
        (H*W, 3): the frame's normals), seam points and confidence of the two-part seam, the
        rims taken from a row ``band`` m wide;
        ``ra``, ``rb``: the rims of the reported seam points; ``side_of (H, W)`` the halves'
        pixels and ``share`` their share of the largest object (for the confidence); ``merged_plane``
        as for :meth:`_interface`."""
        p = self.params
        dbg["band"] = band
        ca = rim_proper(ca, rim_radius, slack=band)
        cb = rim_proper(cb, rim_radius, slack=band)
        pairs = mutual_pairs(ca, cb, p.interface.max_gap, slack=band, device=self.device)
        timer.lap("interface")
        centres, gaps = seam_centres(ca, cb, pairs, self.device,
                                     max_ray_cos=float(np.cos(np.radians(p.interface.one_rim_angle))))
        # One joint has one gap: centres paired across several times the median gap (the halves'
        # outlines diverging towards a silhouette, where the weld path would hook off the joint)
        # are another pair of edges.
        one_gap = gaps <= GAP_SPREAD * max(float(np.median(gaps)) if len(gaps) else 0.0, footprint)
        if np.count_nonzero(one_gap) >= 3:
            centres, gaps = centres[one_gap], gaps[one_gap]
        dbg["centres"] = centres
        dbg["pair_centres"] = pairs.centres
        if len(centres) < 3:
            return fail("the two parts do not face each other")
        path, pieces = fit_path(centres, p, self.device)
        path = trim_to_pairs(path, pairs.centres, self.device)
        timer.lap("path")
        # Torch directions from the halves' own surfaces beside the joint (not from the rims'
        # normals); and the path only where it runs in that surface.
        inner, outer = torch_annulus(p, 0.5 * float(np.median(gaps)), footprint)
        torch = torch_directions(path, *(SurfaceSamples(h.points, normals_flat[h.pixels]) for h in work.parts),
                                 inner=inner, outer=outer, device=self.device)
        keep = along_surface(path, torch, p.path.max_surface_angle)
        path, torch = path[keep], torch[keep]
        timer.lap("torch")
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0
        if length < p.interface.min_seam_length:
            return fail(f"seam of {length * 1000:.0f} mm is shorter than {p.interface.min_seam_length * 1000:.0f} mm")
        local_gap = gap_along(path, centres, gaps, self.device)
        # The seam points: rim points no farther from the weld path than the rim is, plus
        # a margin for the path's own error (the scoring tolerance is 3 mm or 1.5 px).
        margin = max(0.0015, 0.5 * footprint)
        seam_a = select_on_path(ra, path, local_gap, margin, self.device)
        seam_b = select_on_path(rb, path, local_gap, margin, self.device)
        seam_points = np.concatenate([ra.points[seam_a], rb.points[seam_b]]).astype(np.float64)
        side = np.concatenate([np.zeros(seam_a.sum(), np.int8), np.ones(seam_b.sum(), np.int8)])
        gap = float(np.median(local_gap))
        evidence = interface_evidence(path, centres, pairs, ca, cb, local_gap, len(seam_points), footprint, p,
                                      self.device, points, valid, noise_k, share=share, side=side_of, band=band,
                                      half_pixels=(len(work.parts[0].pixels), len(work.parts[1].pixels)),
                                      merged_plane=merged_plane)
        confidence = evidence.confidence()
        dbg["evidence"] = evidence.to_dict()
        timer.lap("confidence")
        bar = max(p.confidence.min_confidence, p.confidence.min_bridged) if work.bridged else p.confidence.min_confidence
        if confidence < bar:
            # Seen clearly but not placeable within the tolerance: the joint is this gap.
            seen = evidence.confidence(placed=False) >= bar
            return self._unsure(confidence, evidence.scores(), timer, meta,
                                dbg | {"path": path, "pieces": pieces, "gap_seen": seen, "gap": gap,
                                       "footprint": footprint}, bar=bar)
        return SeamResult("ok", seam_points=seam_points, seam_side=side, path=path, torch_dir=torch,
                          length_m=length, gap_m=gap, joint=work.joint, confidence=confidence,
                          timings_ms=timer.total(), debug=dbg | {"pieces": pieces}, **meta)

    def _unsure(self, confidence: float, scores: dict[str, float], timer, meta, dbg,
                bar: float | None = None) -> SeamResult:
        """``no_seam`` for a seam below ``bar`` (default ``confidence.min_confidence``), naming the
        weakest evidence."""
        bar = self.params.confidence.min_confidence if bar is None else bar
        weakest = sorted(scores.items(), key=lambda kv: kv[1])[:2]
        why = ", ".join(f"{k} {v:.2f}" for k, v in weakest)
        return SeamResult("no_seam", f"unsure of the seam: confidence {confidence:.2f} is below "
                          f"{bar:.2f} (weakest evidence: {why})",
                          confidence=confidence, timings_ms=timer.total(), debug=dbg, **meta)

    # -- one object holding both halves ------------------------------------------------------
    def _groove(self, points: np.ndarray, obj_mask: np.ndarray, focal: float):
        """The groove marks of the workpiece object ``obj_mask (H, W)`` and the mask they were found
        on (None: the object's own). Where the object's own pixels hold no line, a gap narrower
        than two pixels is seen only by the pixels inside it, which the object mask leaves out:
        then they are looked at too. Only then: beside an occluding edge, mixed pixels pass the
        same test and would outshine a crease."""
        p = self.params
        groove = groove_marks(points, obj_mask, focal, p, self.device)
        if _holds_a_line(groove):
            return groove, None
        wider = with_gap_pixels(obj_mask, points)
        # Fewer slit pixels than a line's marks can hardly make one, and the pass costs a groove
        # stage, 5-10 ms.
        if int(wider.sum() - obj_mask.sum()) < MIN_LINE_MARKS:
            return groove, None
        seen = groove_marks(points, wider, focal, p, self.device)
        return (seen, wider) if _holds_a_line(seen) else (groove, None)

    def _contact(self, points, work, normals, noise_k, focal, timer, meta, dbg, fail, camera=None,
                 valid=None) -> SeamResult:
        p = self.params
        # The marks of a joint without a visible gap, on the workpiece object only.
        obj = workpiece_object(points.reshape(-1, 3), work.objects)
        groove = outline = None
        if obj is not None and camera is not None:
            obj_mask = np.zeros(work.jumps.size, dtype=bool)
            obj_mask[obj] = True
            obj_mask = obj_mask.reshape(work.jumps.shape)
            groove, outline = self._groove(points, obj_mask, focal)
        first = self._contact_line(points, work, obj, groove, outline, normals, noise_k, focal, timer, meta, dbg,
                                   fail, camera, valid)
        if first.ok or groove is None:
            return first
        # A tight gap loses most of its own pixels (mixed returns, dropped as flying), and the holes
        # keep marks off the gap itself; seen as slits in a flush surface they are the gap. Only
        # where the contact line was not found without (the holes along a lap's step or a crease
        # shift its marks too: held-out Kinect v2 laps lost 5 of 12 seams when filled first), and
        # only where the slits hold as many pixels as a line has marks.
        filled, slits = with_flush_slits(groove, points, p.groove.min_step, p.groove.mark_sigma)
        if slits < MIN_LINE_MARKS:
            return first
        # The contact line is looked for on the three strongest lines: where the slits leave them as
        # they were, a second look finds what the first found.
        if all(np.array_equal(a, b) for a, b in zip_longest(groove.lines[:3], filled.lines[:3], fillvalue=())):
            return first
        retry = self._contact_line(points, work, obj, filled, outline, normals, noise_k, focal, timer, meta,
                                   dict(dbg), fail, camera, valid)
        return retry if retry.ok else first

    def _contact_line(self, points, work, obj, groove, outline, normals, noise_k, focal, timer, meta, dbg, fail,
                      camera, valid) -> SeamResult:
        """The contact seam on the workpiece object ``obj`` (flat pixel indices) with its groove marks
        ``groove`` found on the mask ``outline`` (None: the object's own; :meth:`_groove`)."""
        p = self.params
        if groove is not None:
            dbg["groove_marks"] = dbg["roi"].paste(groove.marks)
        timer.lap("groove")
        why: list[str] = []
        line = find_contact(points, obj, work.jumps, work.concave, normals, noise_k, focal, p,
                            self.device, groove=groove, camera=camera, why=why, valid=valid, outline=outline)
        timer.lap("contact")
        if line is None:
            return fail("; ".join([work.reason or "one part only", *why[:1]]))
        path = line.path
        flat = points.reshape(-1, 3)
        line_points = flat[line.pixels].astype(np.float64)
        footprint = float(np.median(line_points[:, 2])) / focal
        margin = max(0.002, 0.75 * footprint)
        d, _ = nearest_neighbor(line_points, path, margin, device=self.device)
        near = np.isfinite(d)
        # A concave corner that the sensor rounds (multipath, a stereo filter) leaves no point on
        # the line snapped to its faces' corner: the cloud's points that image the seam there are
        # the nearest to each path sample, within twice the margin.
        d_path, nearest = nearest_neighbor(path, line_points, 2.0 * margin, device=self.device)
        near[nearest[np.isfinite(d_path)]] = True
        seam_points = line_points[near]
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        timer.lap("path")
        dbg["centres"] = line.marks
        dbg["evidence"] = {k: round(float(v), 4) for k, v in (line.terms or {}).items()}
        confidence, scores, joint = contact_confidence(line.terms or {}, p)
        timer.lap("confidence")
        if confidence < p.confidence.min_confidence:
            return self._unsure(confidence, scores, timer, meta, dbg | {"path": path})
        # Torch direction: the bisector of the object's mean surface normals either side of the
        # contact line (left and right of it as the camera sees it: a fillet's two faces, a lap's
        # two plates), past the line's own pixels, whose normals straddle the crease or the step.
        # A lap's torch is built from the plates (its edge face is a plate's thickness: too few pixels),
        # and so is a fillet's at a foot whose face the camera does not see (``foot_torch``).
        inner, outer = torch_annulus(p, 0.0, footprint)
        sides = either_side(path, flat[obj].astype(np.float64), normals.reshape(-1, 3)[obj], outer, self.device)
        if line.open_side and (joint or line.kind) == "fillet":
            torch = foot_torch(path, sides[0] if line.open_side > 0 else sides[1], line.open_side,
                               inner, outer, self.device)
        else:
            torch = (step_torch if (joint or line.kind) == "lap" else torch_directions)(
                path, *sides, inner=inner, outer=outer, device=self.device)
        timer.lap("torch")
        return SeamResult("ok", seam_points=seam_points, seam_side=np.zeros(len(seam_points), np.int8),
                          path=path, torch_dir=torch, length_m=length, gap_m=0.0, joint=joint or line.kind,
                          confidence=confidence, timings_ms=timer.total(), debug=dbg, **meta)


def _holds_a_line(groove) -> bool:
    """Whether one of the three strongest lines of ``groove`` (GrooveMarks or None) has the marks a
    contact line needs (:func:`_contact.find_contact`)."""
    return groove is not None and any(len(f) >= MIN_LINE_MARKS for f in groove.lines[:3])
