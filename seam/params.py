"""Every parameter of the seam pipeline, in one place, with units and defaults.

Lengths are metres, angles degrees (TOML files are written by people). A value
of ``0`` for a length marked *auto* means "derive it from the sensor": the
pixel footprint ``z / f`` at the workpiece's depth, so that the same defaults
work for a Kinect v2 at 1 m (2.7 mm per pixel) and an OAK-D at 0.5 m (1.2 mm).

Load a TOML file with :func:`load_params`; unknown sections or keys are errors,
so a typo never silently falls back to a default::

    [table]
    seed_sigma = 4.0         # noise sigmas

    [interface]
    max_gap = 0.03           # m
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from typing import Any

from weldseam.errors import InputError


# The stages below read alike, row after row of ``name: type = default`` and its
# docstring (as calib's DetectionParams and every kernel's parameters do): each row is
# its own parameter with its own unit and default, so the likeness is the format, and
# there is no logic to share.


@dataclass(frozen=True)
class TableStage:
    distance_threshold: float = 0.0
    """RANSAC inlier distance (m) for the support plane. auto: 3 x depth noise, >= 3 mm."""
    max_iterations: int = 500
    """RANSAC hypotheses for the support plane."""
    seed_sigma: float = 3.5
    """A pixel seeds the object mask when it stands this many noise sigmas above the table."""
    grow_sigma: float = 1.5
    """Seeded regions grow over pixels at least this many sigmas above the table (hysteresis)."""
    min_height: float = 0.002
    """Floor (m) of the grow threshold, whatever the noise estimate says."""
    max_object_height: float = 0.6
    """Taller things (walls, people) are not on the table (m). A plane level with a larger one
    and raised over it by more than this is a platform (a table top over the floor), one less
    than this above it lies on it (a plate) and is no support."""
    rival_fraction: float = 0.4
    """The table is the first plane the camera's optical axis meets among those holding at least
    this fraction of the largest plane's pixels (a floor seen past the table and the walls behind
    it are farther along the axis; plates lying on the table are nearer but hold far fewer), and
    the platforms raised over those (``max_object_height``)."""
    max_planes: int = 6
    """Planes the sequential RANSAC may take out of the view before it picks the table among
    them: a room's floor and two walls can each be larger in the image than the table (a camera
    at 30 deg elevation, 1 m away, sees a corner of the room past it). The search stops earlier
    once the pixels left could not hold a rival of the largest plane."""


@dataclass(frozen=True)
class SensorStage:
    flying_pixel_factor: float = 4.0
    """A pixel with fewer than 3 of its 8 neighbours within this many pixel footprints in 3-D
    is a flying pixel (a mixed return at a depth edge) and is dropped."""
    fallback_focal: float = 525.0
    """Focal length (px) assumed when the frame carries no intrinsics and none can be estimated
    (a Kinect's, the most common sensor of recorded clouds)."""
    roi_margin: int = 0
    """Pixels kept around the objects on the table when the later stages crop the frame to them.
    auto: twice the normal window plus 8 px, so windows and edge stencils see the same pixels
    as on the whole frame."""


@dataclass(frozen=True)
class ClusterStage:
    min_cluster_size: int = 40
    """Parts of fewer pixels are noise."""
    min_part_fraction: float = 0.1
    """A workpiece half has at least this fraction of the larger half's points."""
    jump_factor: float = 2.5
    """Image neighbours farther apart in 3-D than this many pixel footprints are on two sides
    of a depth discontinuity: they neither join one part nor count as one surface."""
    facing_stride: int = 4
    """Every this-many-th point of a part asks how near the other part is when measuring how
    long two parts face each other (a length estimate, not an exact count)."""


@dataclass(frozen=True)
class NormalStage:
    method: str = "covariance"
    """'covariance' or 'average_3d_gradient' (PCL IntegralImageNormalEstimation)."""
    smoothing_size: float = 0.0
    """Normal window (px). auto: 5 mm on the surface, 3-10 px."""
    max_depth_change_factor: float = 0.02
    """Depth change (relative to depth) that stops smoothing (PCL's default)."""


@dataclass(frozen=True)
class EdgeStage:
    hc_canny_low: float = 0.4
    """Hysteresis low threshold on the normal-Sobel magnitude (PCL's default)."""
    hc_canny_high: float = 1.1
    """Hysteresis high threshold (PCL's default)."""


@dataclass(frozen=True)
class InterfaceStage:
    max_gap: float = 0.03
    """Largest gap (m) between the halves that still counts as a joint."""
    band: float = 0.0
    """Width (m) of the seam band beyond the measured gap. auto: max(2 mm, 1.0 x footprint),
    widened to ``noise_slack`` noise sigmas of a distance between two rim points where the
    frame's depth noise is larger (their root sum of squares)."""
    noise_slack: float = 2.0
    """A second auto ``band``, this many sigmas of the noise of a distance between two rim points
    (``sqrt(2) k z^2``, ``k`` the frame's measured depth noise) added in quadrature to the
    footprint band: the rim row and the mutual pairs across the gap allow for it, so that noise (a
    stereo camera's disparity steps at range) does not thin the rim to the points it pushed
    towards the other half. This band is tried first; where its seam is unsure, the footprint
    band is tried too: the wide band takes in rows behind a rim that was sharp (a time-of-flight
    camera's, whose noise is along the ray), which can leave a good seam unsure. A sensor's own pixel grid only (not a
    cloud re-gridded by a virtual camera). 0: footprint only."""
    search_radius: float = 0.0
    """Radius (m) of the centroid-shift neighbourhood. auto: 4 x footprint, 6-15 mm."""
    max_normal_angle: float = 50.0
    """Points whose normal is within this angle of the direction to the other half
    face it across the gap (cut faces) and are not on the interface edge (deg)."""
    min_seam_length: float = 0.02
    """A seam shorter than this (m) is no seam."""
    occlusion_angle: float = 18.0
    """A candidate whose nearest point of the other half lies within this angle (deg) of its
    camera ray (straight behind or in front of it) is an occlusion boundary, not a rim across
    the joint. Narrow, so that where one half hides the other's rim the occluding half's own
    rim stays (the hidden half is behind it at a slant): 37 degrees dropped many of those one-rim
    stretches and with them part of the visible seam on inclined cuts and cones."""
    one_rim_angle: float = 37.0
    """A rim candidate without a partner across the joint gives a centre sample (offset by half
    the local gap within its tangent plane) only when the other half is farther than this angle
    (deg) from its camera ray: nearer, the direction to the other half points mostly out of the
    surface and its projection into the surface does not say where across the joint is. Such
    candidates still pair, and count as seam points."""
    fill_sigma: float = 2.5
    """A rim candidate deeper than its own half's surface (extrapolated from the pixels inwards
    of it) by more than this many noise sigmas is the gap's fill, not the rim: a stereo camera's
    median filter and matching window blend the pixels just past a rim with what the gap shows
    behind it, and those pixels lie nearer the other half than the rim (``_interface.drop_fill``).
    The other candidates move along their rays towards that surface, by at most this many sigmas,
    for the weld path (the reported seam points stay as measured). 0: no test."""
    fill_reach: int = 6
    """Pixels inwards of a rim candidate (from 2 to this many) whose surface it is tested against
    (``fill_sigma``): past the median filter's reach into the half, short enough that a curved
    surface is nearly a line in inverse depth (a 40 mm radius at 2.5 mm per pixel: the line's
    extrapolation is about 1 mm off, the move is capped at ``fill_sigma`` sigmas)."""
    rim_slack: float = 0.75
    """Reported seam points lie at most this fraction of the band behind the locally closest
    row of the rim (the path uses the whole band, to have samples enough)."""


@dataclass(frozen=True)
class PathStage:
    spacing: float = 0.001
    """Resampling step of the weld path (m)."""
    smoothing: float = 0.006
    """Gaussian smoothing length along the path (m)."""
    max_bridge: float = 0.03
    """Gaps in the seam up to this length (m) are bridged; longer ones split it."""
    outlier_distance: float = 0.004
    """Centre samples farther than this from the smoothed path are outliers (m)."""
    torch_skip_px: float = 3.0
    """The torch direction's normals start this many pixel footprints beyond half the gap
    from the path: the rim rows' normals, whose windows straddle the gap's edge, stay out."""
    torch_ring: float = 0.008
    """...and reach this far beyond that (m): the surface of each half beside the joint."""
    max_surface_angle: float = 35.0
    """A weld path runs in the surface: an end whose tangent leaves the surface's tangent plane
    (the torch directions') by more than this (deg, median over 11 samples) is cut off."""


@dataclass(frozen=True)
class GrooveStage:
    fit_radius: float = 0.010
    """Half-width (m on the surface) of the local plane fit whose residual shows a joint
    without a visible gap (tight gaps, creases, step feet): wide enough to span a 4 mm gap
    and the pixels either side, narrow enough that a 30 mm cylinder is still a plane in it
    (sagitta 1.7 mm, seen as a constant offset); 2-12 px."""
    line_half_length: float = 0.020
    """Half-length (m) of the oriented segments along which the residual is averaged: a
    seam is straight over 40 mm (the tightest wavy cut curves less than a pixel off it),
    noise is not; 3-24 px."""
    orientations: int = 12
    """Directions of the oriented segments (15 degrees apart)."""
    mark_sigma: float = 3.0
    """A pixel marks a joint when the best segment through it lies this many sigmas
    (of the mean of its taps) behind the local surface."""
    min_groove_sigma: float = 3.0
    """A contact line without a crease or a step counts as a groove only when its pixels lie
    behind their flanks by this many sigmas over the whole line (``_groove.groove_strength``):
    no evidence below, full evidence at twice this."""
    min_step: float = 0.002
    """A lap joint's step (m) between two parallel surfaces is at least this high (thin sheet);
    full evidence at twice this."""
    max_step: float = 0.030
    """Steps higher than this (m) are not a lap of plates (a box on a box)."""
    foot_reach: int = 6
    """Pixels of nothing (dropouts, flying pixels removed) a workpiece plane's last pixel may be
    from a surface standing on it for the two to meet at a foot (``_groove.foot_marks``): a T
    joint's web or a lap's edge seen at grazing incidence has no valid pixels on its face."""
    max_foot_offset: float = 2.0
    """A standing surface's nearest point, dropped onto the workpiece plane, lands within this many
    pixels (3-D, on the plane) of the plane's last pixel at a foot: the surface rises from the
    plane there. A surface in front of the plane (occluding it) lands its height times the
    cotangent of the view's elevation short of it. Full foot evidence within half of this."""
    max_corner_px: float = 6.0
    """A crease (T or corner fillet) lies where the planes of the surfaces either side meet: a
    contact line farther than this (px, median) from their corner line (or, for side planes
    within 30 degrees of parallel, with a step this high between them) has no crease evidence;
    within half of it, full evidence."""


@dataclass(frozen=True)
class ConfidenceStage:
    min_confidence: float = 0.4
    """A seam whose confidence (0..1, ``seam/_confidence.py``: how much of the path rests on
    both rims with the gap open between them, gap consistency, residuals, rim density) is below
    this is reported as ``no_seam`` with the reason: a robot must not weld where the pipeline
    is unsure, and a missed seam costs a retake, a wrong one a workpiece. 0 reports every seam."""
    min_bridged: float = 0.5
    """The confidence bar of a two-part seam whose halves were told apart only once the object
    mask was shrunk by a pixel (a bridge across the gap, ``seam/_parts.py``): that split is itself
    an inference, so the seam needs more evidence than ``min_confidence``. Never below it."""
    path_tolerance: float = 0.005
    """The largest path error (m) the weld tolerates: a two-part seam whose expected path error
    (the frame's depth noise at the seam's range and the pixel footprint, over the fraction of
    the path that rests on both rims; ``seam/_confidence.py``, ``expected_error``) reaches this
    has no confidence; below half of it the term costs nothing, and in between it scales the
    confidence down."""
    min_share: float = 0.25
    """The two halves hold at least this fraction of the largest object's pixels (no evidence
    below; full evidence at twice this): the workpiece is the main thing in view, and two
    patches of valid depth on a piece of clutter are not its halves."""
    min_contrast: float = 0.1
    """The pairs' midpoints see past the surface more often than the pixels beside their rims
    fall off the rims' own halves by at least this (no evidence; full at twice this): on a
    surface riddled with dropouts an invalid midpoint is chance, not a gap."""


@dataclass(frozen=True)
class SeamParams:
    """The whole pipeline's parameters. Immutable; derive variants with ``replace``."""

    sensor: SensorStage = field(default_factory=SensorStage)
    table: TableStage = field(default_factory=TableStage)
    cluster: ClusterStage = field(default_factory=ClusterStage)
    normals: NormalStage = field(default_factory=NormalStage)
    edges: EdgeStage = field(default_factory=EdgeStage)
    interface: InterfaceStage = field(default_factory=InterfaceStage)
    path: PathStage = field(default_factory=PathStage)
    groove: GrooveStage = field(default_factory=GrooveStage)
    confidence: ConfidenceStage = field(default_factory=ConfidenceStage)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return dataclasses.asdict(self)

    def with_overrides(self, overrides: dict[str, dict[str, Any]], source: str = "parameters") -> "SeamParams":
        changes = {}
        known = {f.name: f for f in fields(self)}
        for section, values in overrides.items():
            if section not in known:
                raise InputError(f"unknown section [{section}] (known: {', '.join(known)})", source)
            if not isinstance(values, dict):
                raise InputError(f"[{section}] must be a table", source)
            stage = getattr(self, section)
            stage_fields = {f.name: f for f in fields(stage)}
            kw = {}
            for key, value in values.items():
                if key not in stage_fields:
                    raise InputError(f"unknown key {section}.{key} (known: {', '.join(stage_fields)})", source)
                default = getattr(stage, key)
                kw[key] = _coerce(value, default, f"{section}.{key}", source)
            changes[section] = replace(stage, **kw)
        return replace(self, **changes)


def _coerce(value: Any, default: Any, name: str, source: str) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{name} must be true or false", source)
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(f"{name} must be a non-negative integer", source)
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value >= 0) or value == float("inf"):
            raise InputError(f"{name} must be a non-negative finite number", source)
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{name} must be a string", source)
        return value
    return value  # pragma: no cover


def load_params(path: str | os.PathLike | None) -> SeamParams:
    """Defaults, overridden by the TOML file at ``path`` (if given)."""
    params = SeamParams()
    if path is None:
        return params
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), path) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML ({exc})", path) from None
    params = params.with_overrides(data, source=path)
    if params.normals.method not in ("covariance", "average_3d_gradient"):
        raise InputError("normals.method must be 'covariance' or 'average_3d_gradient'", path)
    return params
