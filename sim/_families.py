"""Workpiece families: two halves as closed meshes plus their true seams.

A builder draws the dimensions from a numpy Generator and returns a
:class:`Workpiece` in its own *workpiece frame*: table top at z = 0, z up,
footprint centred on the origin. Nothing lies below z = 0 and every half rests
on the table or on the other half (the top cone half and the fillet's upright
plate rest on the parts below them).

Seams are sampled at 1 mm along the centre line. ``edge_a`` / ``edge_b`` are
the interface edges on half A / half B with matching samples, the centre line
is their midpoint, and ``torch_dir`` is the unit bisector of the two surfaces'
outward normals at the joint (pointing out of the material).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from weldseam.errors import InputError
from weldseam.sim._mesh import (TriMesh, box, extrude_between, frustum, grid_surface, segments_for,
                                solid)
from weldseam.sim._profiles import PROFILES, CylinderRanges

SEAM_SPACING_M = 1e-3
WIDE_GAP_M = (0.010, 0.020)
TIGHT_GAP_M = (0.001, 0.004)


@dataclass(frozen=True)
class SeamCurve:
    """One seam, ``N`` samples, arrays ``N x 3`` in metres (frame of the owner)."""

    centerline: np.ndarray
    edge_a: np.ndarray
    edge_b: np.ndarray
    torch_dir: np.ndarray
    gap_m: float
    closed: bool = False

    def transformed(self, transform: np.ndarray) -> "SeamCurve":
        r, t = transform[:3, :3], transform[:3, 3]
        return SeamCurve(self.centerline @ r.T + t, self.edge_a @ r.T + t, self.edge_b @ r.T + t,
                         self.torch_dir @ r.T, self.gap_m, self.closed)


@dataclass(frozen=True)
class Workpiece:
    family: str
    joint: str                     # "butt" | "fillet" | "lap"
    gap_m: float
    half_a: TriMesh
    half_b: TriMesh
    seams: tuple[SeamCurve, ...]
    params: dict = field(default_factory=dict)
    axis: tuple[float, float, float] | None = None  # horizontal axis of a body of revolution (workpiece frame)

    def footprint(self) -> tuple[np.ndarray, np.ndarray]:
        """Plan bounding box (xy min, xy max) in the workpiece frame."""
        v = np.concatenate([self.half_a.vertices, self.half_b.vertices])
        return v[:, :2].min(axis=0), v[:, :2].max(axis=0)

    def height(self) -> float:
        return float(max(self.half_a.vertices[:, 2].max(), self.half_b.vertices[:, 2].max()))


# --------------------------------------------------------------------------- seams

def sample_seam(fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
                s0: float, s1: float, closed: bool, gap: float,
                spacing: float = SEAM_SPACING_M) -> SeamCurve:
    """Resample a parametric seam ``fn(s) -> (edge_a, edge_b, torch)`` at ``spacing``.

    The centre line's arc length is tabulated on a dense grid of ``s`` and the
    samples are placed at equal arc length (``spacing`` within 0.1 %).
    """
    dense = np.linspace(s0, s1, 8193)
    a, b, _ = fn(dense)
    c = 0.5 * (a + b)
    seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(arc[-1])
    n = max(2, int(round(total / spacing)))
    target = np.arange(n) * (total / n) if closed else np.linspace(0.0, total, n + 1)
    s = np.interp(target, arc, dense)
    a, b, t = fn(s)
    t = t / np.linalg.norm(t, axis=1, keepdims=True)
    return SeamCurve(0.5 * (a + b), a, b, t, float(gap), closed)


def _draw_gap(rng: np.random.Generator, tight: bool, gap: float | None) -> float:
    if gap is not None:
        return float(gap)
    lo, hi = TIGHT_GAP_M if tight else WIDE_GAP_M
    return float(rng.uniform(lo, hi))


def _recentred(wp: Workpiece) -> Workpiece:
    lo, hi = wp.footprint()
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, 0.0])
    t = np.eye(4)
    t[:3, 3] = shift
    return Workpiece(wp.family, wp.joint, wp.gap_m, wp.half_a.translated(shift), wp.half_b.translated(shift),
                     tuple(s.transformed(t) for s in wp.seams), wp.params, wp.axis)


# --------------------------------------------------------------------------- cylinders

# canonical cylinder frame: axis z_c; workpiece frame: axis along x, lying on the table
_CYL_TO_WP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # columns: images of x_c, y_c, z_c


def _cut_cylinder(radius: float, length: float, gap: float, cut: Callable[[np.ndarray, np.ndarray], np.ndarray],
                  n: int) -> tuple[TriMesh, TriMesh]:
    """Two halves of a solid cylinder (axis z, z in [-L/2, L/2]) cut along ``z = cut(r, theta)``.

    Half A keeps ``z < cut - gap/2``, half B ``z > cut + gap/2``; their cut faces
    are the ruled surfaces ``{(r cos t, r sin t, cut(r, t) -/+ gap/2)}``.
    """
    theta = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    rim = cut(np.full_like(theta, radius), theta)
    halves = []
    for sign, end in ((-1.0, -length / 2), (1.0, length / 2)):
        z_cut = rim + sign * gap / 2
        side = np.stack([np.stack([radius * np.cos(theta)] * 2), np.stack([radius * np.sin(theta)] * 2),
                         np.stack([np.full_like(theta, end), z_cut])], axis=-1)
        r = np.array([0.0, radius])[:, None]
        cap = np.stack([r * np.cos(theta), r * np.sin(theta), np.full((2, n), end)], axis=-1)
        face = np.stack([r * np.cos(theta), r * np.sin(theta), cut(r * np.ones((2, n)), theta[None, :] * np.ones((2, n)))
                         + sign * gap / 2], axis=-1)
        interior = (0.0, 0.0, 0.5 * (end + (sign * gap / 2)))
        halves.append(solid([grid_surface(side, wrap=True), grid_surface(cap, wrap=True),
                             grid_surface(face, wrap=True)], interior))
    return halves[0], halves[1]


def _cylinder_family(name: str, kind: str, tight: bool) -> Callable:
    def build(rng: np.random.Generator, gap: float | None = None, ranges: CylinderRanges | None = None) -> Workpiece:
        # the draws keep their order whatever the ranges, so a classic seed gives its old scene
        rg = ranges or PROFILES["classic"].cylinder
        radius = float(rng.uniform(*rg.radius_m))
        g = _draw_gap(rng, tight, gap)
        params: dict = {"radius_m": radius}
        n = segments_for(radius)
        if kind == "straight":
            def cut(r, t):
                return np.zeros(np.broadcast(r, t).shape)
            reach = 0.0
        elif kind == "inclined":
            tilt = float(np.deg2rad(rng.uniform(*rg.tilt_deg)))
            psi = float(rng.uniform(0, 2 * np.pi))
            params.update(tilt_deg=float(np.rad2deg(tilt)), tilt_azimuth_deg=float(np.rad2deg(psi)))

            def cut(r, t):
                return np.tan(tilt) * r * np.cos(t - psi)
            reach = radius * np.tan(tilt)
        elif rg.wave_periods is None:  # curved (classic): first and second harmonic mixed
            c2 = float(rng.uniform(0.5, 1.0))
            phi1, phi2 = rng.uniform(0, 2 * np.pi, 2)
            t_dense = np.linspace(0, 2 * np.pi, 4096, endpoint=False)

            def unit(t):
                return (1 - c2) * np.sin(t + phi1) + c2 * np.sin(2 * t + phi2)
            u = unit(t_dense)
            norm = float(np.abs(u).max())
            slope = float(np.abs(np.gradient(u, t_dense)).max()) / norm
            amp = float(rng.uniform(*rg.wave_amplitude_m))
            if rg.max_rim_slope is not None:
                amp = min(amp, rg.max_rim_slope * radius / slope)  # rim slope capped: a cut a saw could make
            params.update(amplitude_m=amp, second_harmonic=c2)

            def cut(r, t):
                return amp * unit(t) / norm + 0.0 * r
            reach = amp
        else:  # curved (wide): a wave of k whole periods round the circumference
            k = int(rng.integers(rg.wave_periods[0], rg.wave_periods[1] + 1))
            phase = float(rng.uniform(0, 2 * np.pi))
            amp = float(rng.uniform(*rg.wave_amplitude_m))
            params.update(amplitude_m=amp, periods=k, rim_slope=amp * k / radius)
            # 48 segments a period keep the polygon within 0.2 % of the amplitude of the true wave
            n = max(n, 8 * int(np.ceil(48 * k / 8)))

            def cut(r, t):
                return amp * np.sin(k * t + phase) + 0.0 * r
            reach = amp
        length = float(rng.uniform(0.150, 0.300))
        length = max(length, 2 * (reach + g / 2 + 0.030))
        params["length_m"] = length
        a, b = _cut_cylinder(radius, length, g, cut, n)

        def seam(s):
            ct, st = np.cos(s), np.sin(s)
            z = cut(np.full_like(s, radius), s)
            ea = np.stack([radius * ct, radius * st, z - g / 2], -1)
            eb = np.stack([radius * ct, radius * st, z + g / 2], -1)
            return ea, eb, np.stack([ct, st, np.zeros_like(s)], -1)

        curve = sample_seam(seam, 0.0, 2 * np.pi, True, g)
        to_wp = np.eye(4)
        to_wp[:3, :3] = _CYL_TO_WP
        to_wp[2, 3] = radius
        wp = Workpiece(name, "butt", g, a.transformed(to_wp), b.transformed(to_wp), (curve.transformed(to_wp),),
                       params, axis=(1.0, 0.0, 0.0))
        return _recentred(wp)
    return build


# --------------------------------------------------------------------------- sphere, cone

def _sphere(rng: np.random.Generator, gap: float | None = None) -> Workpiece:
    radius = float(rng.uniform(0.040, 0.080))
    g = _draw_gap(rng, False, gap)
    n = segments_for(radius)
    theta = np.linspace(0, 2 * np.pi, n, endpoint=False)
    phi = np.linspace(0, np.pi / 2, n // 4 + 1)[:, None]
    halves = []
    for sign in (-1.0, 1.0):
        c = np.array([sign * g / 2, 0.0, radius])
        # polar angle phi from the pole on this half's side, the cut plane at phi = pi/2
        cap = c + radius * np.stack([sign * np.cos(phi) * np.ones_like(theta), np.sin(phi) * np.cos(theta),
                                     np.sin(phi) * np.sin(theta)], axis=-1)
        r = np.array([0.0, radius])[:, None]
        disk = c + np.stack([np.zeros((2, n)), r * np.cos(theta), r * np.sin(theta)], axis=-1)
        halves.append(solid([grid_surface(cap, wrap=True), grid_surface(disk, wrap=True)],
                            c + np.array([sign * radius / 3, 0, 0])))

    def seam(s):
        ct, st = np.cos(s), np.sin(s)
        ea = np.stack([np.full_like(s, -g / 2), radius * ct, radius + radius * st], -1)
        eb = ea + np.array([g, 0.0, 0.0])
        return ea, eb, np.stack([np.zeros_like(s), ct, st], -1)

    curve = sample_seam(seam, 0.0, 2 * np.pi, True, g)
    return _recentred(Workpiece("sphere", "butt", g, halves[0], halves[1], (curve,), {"radius_m": radius},
                                axis=(1.0, 0.0, 0.0)))


def _cone(rng: np.random.Generator, gap: float | None = None) -> Workpiece:
    r_base = float(rng.uniform(0.050, 0.090))
    r_top = float(rng.uniform(0.015, 0.035))
    height = float(rng.uniform(0.100, 0.200))
    inverted = bool(rng.random() < 0.35)  # stands on its narrow end
    if inverted:
        r_base, r_top = r_top, r_base
    g = _draw_gap(rng, False, gap)
    cut = float(rng.uniform(0.40, 0.60)) * height

    def radius_at(z):
        return r_base + (r_top - r_base) * z / height
    rc = radius_at(cut)
    n = segments_for(max(r_base, r_top))
    a = frustum(r_base, rc, 0.0, cut, n)
    b = frustum(rc, r_top, cut + g, height + g, n)
    slope = (r_base - r_top) / height  # outward normal ~ (cos t, sin t, slope)

    def seam(s):
        ct, st = np.cos(s), np.sin(s)
        ea = np.stack([rc * ct, rc * st, np.full_like(s, cut)], -1)
        eb = ea + np.array([0.0, 0.0, g])
        return ea, eb, np.stack([ct, st, np.full_like(s, slope)], -1)

    curve = sample_seam(seam, 0.0, 2 * np.pi, True, g)
    return _recentred(Workpiece("cone", "butt", g, a, b, (curve,),
                                {"base_radius_m": r_base, "top_radius_m": r_top, "height_m": height,
                                 "cut_height_m": cut, "inverted": inverted, "pose": "standing"}))


# --------------------------------------------------------------------------- plates

def _plates_family(name: str, curved: bool, tight: bool) -> Callable:
    def build(rng: np.random.Generator, gap: float | None = None) -> Workpiece:
        length = float(rng.uniform(0.180, 0.300))
        width_a, width_b = (float(w) for w in rng.uniform(0.070, 0.150, 2))
        thick = float(rng.uniform(0.004, 0.012))
        g = _draw_gap(rng, tight, gap)
        params = {"length_m": length, "thickness_m": thick, "width_a_m": width_a, "width_b_m": width_b}
        if curved:
            periods = float(rng.uniform(0.5, 1.0))
            omega = 2 * np.pi * periods / length
            amp = float(rng.uniform(0.010, 0.025))
            # offset curve stays smooth: radius of curvature >= 4 x the largest gap
            amp = min(amp, 1.0 / (4 * max(WIDE_GAP_M[1], g) * omega ** 2))
            phase = float(rng.uniform(0, 2 * np.pi))
            params.update(amplitude_m=amp, periods=periods)
        else:
            omega, amp, phase = 0.0, 0.0, 0.0

        def edge(x):
            y = amp * np.sin(omega * x + phase)
            dy = amp * omega * np.cos(omega * x + phase)
            normal = np.stack([-dy, np.ones_like(x)], -1) / np.sqrt(1 + dy ** 2)[:, None]
            return np.stack([x, y], -1), normal

        n = 2 + int(np.ceil(length / 0.002)) if curved else 2
        xs = np.linspace(-length / 2, length / 2, n)
        ea2, nrm = edge(xs)
        eb2 = ea2 + g * nrm
        lo_a = np.stack([xs, np.full_like(xs, -width_a)], -1)
        hi_b = np.stack([eb2[:, 0], np.full_like(xs, g + width_b)], -1)
        a = extrude_between(lo_a, ea2, 0.0, thick)
        b = extrude_between(eb2, hi_b, 0.0, thick)

        def seam(s):
            p, nm = edge(s)
            ea = np.concatenate([p, np.full((len(s), 1), thick)], -1)
            eb = ea.copy()
            eb[:, :2] += g * nm
            return ea, eb, np.tile([0.0, 0.0, 1.0], (len(s), 1))

        curve = sample_seam(seam, -length / 2, length / 2, False, g)
        return _recentred(Workpiece(name, "butt", g, a, b, (curve,), params))
    return build


def _fillet(rng: np.random.Generator, gap: float | None = None) -> Workpiece:
    _touching_gap("fillet", gap)
    length = float(rng.uniform(0.150, 0.300))
    width = float(rng.uniform(0.100, 0.200))
    t_base = float(rng.uniform(0.006, 0.012))
    t_web = float(rng.uniform(0.006, 0.012))
    web_h = float(rng.uniform(0.050, 0.110))
    web_len = length * float(rng.uniform(0.8, 1.0))
    web_y = float(rng.uniform(-0.2, 0.2)) * width  # upright plate off the base's middle
    base = box((length, width, t_base), (0.0, 0.0, t_base / 2))
    web = box((web_len, t_web, web_h), (0.0, web_y, t_base + web_h / 2))
    seams = []
    for side in (-1.0, 1.0):
        y = web_y + side * t_web / 2
        torch = np.array([0.0, side, 1.0]) / np.sqrt(2.0)

        def seam(s, y=y, torch=torch):
            p = np.stack([s, np.full_like(s, y), np.full_like(s, t_base)], -1)
            return p, p.copy(), np.tile(torch, (len(s), 1))
        seams.append(sample_seam(seam, -web_len / 2, web_len / 2, False, 0.0))
    return _recentred(Workpiece("fillet", "fillet", 0.0, base, web, tuple(seams),
                                {"length_m": length, "base_thickness_m": t_base, "web_thickness_m": t_web,
                                 "web_height_m": web_h}))


def _lap(rng: np.random.Generator, gap: float | None = None) -> Workpiece:
    _touching_gap("lap", gap)
    length = float(rng.uniform(0.150, 0.300))
    w_bottom, w_top = (float(w) for w in rng.uniform(0.080, 0.150, 2))
    t_bottom, t_top = (float(t) for t in rng.uniform(0.004, 0.010, 2))
    overlap = float(rng.uniform(0.030, 0.060))
    shift = float(rng.uniform(-0.1, 0.1)) * length  # plates not flush at the ends
    bottom = box((length, w_bottom, t_bottom), (0.0, -w_bottom / 2, t_bottom / 2))
    top = box((length, w_top, t_top), (shift, -overlap + w_top / 2, t_bottom + t_top / 2))
    x0, x1 = max(-length / 2, shift - length / 2), min(length / 2, shift + length / 2)
    torch = np.array([0.0, -1.0, 1.0]) / np.sqrt(2.0)

    def seam(s):
        p = np.stack([s, np.full_like(s, -overlap), np.full_like(s, t_bottom)], -1)
        return p, p.copy(), np.tile(torch, (len(s), 1))

    curve = sample_seam(seam, x0, x1, False, 0.0)
    return _recentred(Workpiece("lap", "lap", 0.0, bottom, top, (curve,),
                                {"length_m": length, "overlap_m": overlap, "bottom_thickness_m": t_bottom,
                                 "top_thickness_m": t_top}))


def _touching_gap(family: str, gap: float | None) -> None:
    if gap not in (None, 0.0):
        raise InputError(f"family {family!r} is a touching joint (gap 0); --gap {gap} does not apply")


# --------------------------------------------------------------------------- registry

@dataclass(frozen=True)
class Family:
    name: str
    description: str
    build: Callable[..., Workpiece]
    group: str
    cylinder: bool = False  # built from a profile's cylinder ranges: ``build(rng, gap, ranges=...)``


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("paper_straight", "cylinder lying on the table, cut square to its axis, wide gap 10-20 mm",
           _cylinder_family("paper_straight", "straight", False), "paper", cylinder=True),
    Family("paper_inclined", "cylinder lying on the table, cut on a plane tilted 15-40 deg, wide gap",
           _cylinder_family("paper_inclined", "inclined", False), "paper", cylinder=True),
    Family("paper_curved", "cylinder lying on the table, wavy (non-planar) cut, wide gap",
           _cylinder_family("paper_curved", "curved", False), "paper", cylinder=True),
    Family("sphere", "sphere (radius 40-80 mm) cut through its centre by a vertical plane, wide gap",
           _sphere, "shapes"),
    Family("cone", "standing truncated cone cut square to its axis, upper part lifted by the gap",
           _cone, "shapes"),
    Family("plates_straight", "two flat plates 4-12 mm thick, butt joint along a straight edge, wide gap",
           _plates_family("plates_straight", False, False), "shapes"),
    Family("plates_curved", "two flat plates, butt joint along a curved (sinusoidal) edge, wide gap",
           _plates_family("plates_curved", True, False), "shapes"),
    Family("tight_straight", "as paper_straight with a tight gap of 1-4 mm",
           _cylinder_family("tight_straight", "straight", True), "tight", cylinder=True),
    Family("tight_curved", "as paper_curved with a tight gap of 1-4 mm",
           _cylinder_family("tight_curved", "curved", True), "tight", cylinder=True),
    Family("tight_plates", "as plates_straight with a tight gap of 1-4 mm",
           _plates_family("tight_plates", False, True), "tight"),
    Family("fillet", "T joint: upright plate on a base plate, gap 0, seams along both inside corners",
           _fillet, "touching"),
    Family("lap", "lap joint: a plate lying over another, gap 0, seam along the top plate's edge",
           _lap, "touching"),
)}

GROUPS: dict[str, tuple[str, ...]] = {
    group: tuple(f.name for f in FAMILIES.values() if f.group == group)
    for group in ("paper", "shapes", "tight", "touching")
}


def family(name: str) -> Family:
    try:
        return FAMILIES[name]
    except KeyError:
        raise InputError(f"unknown family {name!r} (valid: {', '.join(FAMILIES)})") from None
