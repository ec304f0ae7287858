"""Depth-camera error models applied to an exact rendered depth image.

Each model is one frozen dataclass; lengths are metres, angles degrees,
disparities pixels, probabilities 0-1. :func:`apply_noise` turns the exact
depth (z) of a render into what the sensor would report, with NaN for pixels
the sensor gives no depth for. All randomness comes from the Generator passed
in, so a seed reproduces a frame exactly.

Symbols: ``r`` range along the pixel's ray, ``z`` depth, ``theta`` incidence
angle between the ray and the surface normal, ``rho`` the albedo
(near-infrared reflectivity, 0-1) of the surface hit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Union

import numpy as np

from weldseam.cloud import CameraIntrinsics
from weldseam.cloud.pixels import shift as _shift
from weldseam.errors import InputError


@dataclass(frozen=True)
class SystematicBias:
    """Deterministic range error of Kinect-class sensors, known for calibration work.

    ``bias(r, u, v) = offset_m + range_gain * r + corner_gain * r * c(u, v)^2
                      + wiggle_m * sin(2 pi r / wiggle_period_m)``

    with ``c`` the pixel's distance from the principal point divided by the
    distance of the farthest image corner (0 at the centre, 1 in a corner).
    The bias is added to the range along the pixel's ray (positive = the
    surface appears farther). Defaults are of the size reported for Kinect v2
    units (a few mm at 1 m, about 1 cm in the corners); they are a plausible
    sensor, not a calibration of a particular one.
    """

    offset_m: float = 0.002          # constant range offset, m
    range_gain: float = 0.004        # bias per metre of range (0.4 %), m/m
    corner_gain: float = 0.008       # extra bias per metre of range at an image corner, m/m
    wiggle_m: float = 0.001          # amplitude of the ToF "wiggling" error, m
    wiggle_period_m: float = 0.6     # its period in range, m

    def bias(self, range_m: np.ndarray, corner2: np.ndarray) -> np.ndarray:
        """Range bias in metres for ranges ``range_m`` and squared corner fractions ``corner2``."""
        r = np.asarray(range_m, dtype=np.float64)
        out = self.offset_m + self.range_gain * r + self.corner_gain * r * corner2
        if self.wiggle_m:
            out = out + self.wiggle_m * np.sin(2 * np.pi * r / self.wiggle_period_m)
        return out

    def bias_at(self, points_camera: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
        """Bias (m, along the ray) for camera-frame points ``N x 3`` seen by ``intrinsics``."""
        p = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        u = intrinsics.fx * p[:, 0] / p[:, 2] + intrinsics.cx
        v = intrinsics.fy * p[:, 1] / p[:, 2] + intrinsics.cy
        return self.bias(np.linalg.norm(p, axis=1), _corner2(u, v, intrinsics))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class NoNoise:
    """Exact depth: every ray that hits something gives its true z."""

    name: str = "none"


@dataclass(frozen=True)
class ToFNoise:
    """Continuous-wave time-of-flight camera (Kinect v2-like).

    Range noise (Gaussian, along the ray), after the axial model of Fankhauser
    et al. 2015 for the Kinect v2, scaled by signal strength:

    ``sigma(r, theta) = (a + b r + c r^2 + d r^1.5 theta^2 / (pi/2 - theta)^2)
                         * sqrt(albedo_ref / rho)``  (r in m, sigma in m)

    Flying pixels: a pixel whose neighbour differs in range by more than
    ``flying_jump_m`` mixes both returns with probability ``flying_probability``;
    its range moves a uniform fraction (up to ``flying_max_mix``) of the way to
    the neighbour's, on its own ray. Dropouts: rays beyond
    ``grazing_invalid_deg`` give nothing; between ``grazing_dropout_start_deg``
    and there the dropout probability ramps up to ``grazing_dropout``; on top
    of that ``dropout`` everywhere and up to ``dark_dropout`` more on black
    surfaces (``dark_dropout * (1 - rho)^8``). Multipath: pixels in concave corners (their
    neighbours facing them) read up to ``multipath_m`` too far.

    Multipath interference (``mpi_gain`` > 0, the ``tof_mpi`` model): the
    emitter lights every surface at once, so a pixel also receives light that
    bounced off *another* surface first. A continuous-wave sensor measures the
    phase of the sum of the returns, so the indirect light, which travelled
    farther, pulls the range long. Per pixel P (range ``r``, normal ``n_p``,
    incidence ``cos_p0``), every surface patch Q within ``mpi_radius_m``
    (sampled on the image, ``mpi_samples`` per side; range ``r_q``, albedo
    ``rho_q``, normal ``n_q``, incidence ``cos_q0``, projected area ``a_q`` =
    (pixel pitch z_q / f)^2) facing P adds a return of relative amplitude

    ``w_q = mpi_gain * rho_q a_q cos_q cos_p r^2 / (pi r_q^2 cos_q0 |PQ|^2 cos_p0)``

    (Lambertian second bounce; ``cos_q``, ``cos_p`` the angles of the normals
    to the line PQ) with path excess ``e_q = (r_q + |PQ| - r) / 2`` in range.
    The measured range is ``r + atan2(sum w_q sin(k e_q), 1 + sum w_q cos(k e_q)) / k``,
    ``k = 4 pi f_mod / c`` (``mpi_frequency_hz``). Unlike ``multipath_m``
    (a fixed few-mm bump one 3-px ring from a crease), this error comes from
    the scene: it grows with the albedo and size of the facing surface, peaks a
    centimetre or two out from a concave crease (T joint, cylinder on the
    table, clutter against the workpiece) and fades over ``mpi_radius_m``; flat
    or convex surroundings add nothing. Shadowing between Q and P is ignored
    (image-space approximation, as in real-time ToF simulators).
    """

    name: str = "tof"
    sigma_a_m: float = 1.5e-3
    sigma_b: float = -0.5e-3           # m per m
    sigma_c: float = 0.3e-3            # m per m^2
    sigma_angle_m: float = 0.1e-3      # m per m^1.5
    albedo_ref: float = 0.5
    flying_jump_m: float = 0.03
    flying_probability: float = 0.5
    flying_max_mix: float = 0.6
    grazing_invalid_deg: float = 82.0
    grazing_dropout_start_deg: float = 70.0
    grazing_dropout: float = 0.6
    dropout: float = 0.003
    dark_dropout: float = 0.25
    multipath_m: float = 0.002
    min_range_m: float = 0.5
    max_range_m: float = 4.5
    quantization_m: float = 0.001      # the depth stream is whole millimetres
    mpi_gain: float = 0.0              # multipath interference: 0 off, 1 Lambertian second bounce
    mpi_radius_m: float = 0.05         # surfaces farther than this from a pixel do not feed it
    mpi_samples: int = 4               # image samples per half-side of the window (9 x 9)
    mpi_frequency_hz: float = 80e6     # modulation frequency (Kinect v2's highest of three)


@dataclass(frozen=True)
class StereoNoise:
    """Active stereo camera (OAK-D Pro-like), errors in disparity.

    ``d = f B / z``; the matcher's error is Gaussian in disparity,
    ``sigma_d = sigma_disparity_px * (1 + grazing_gain * tan(theta)) * sqrt(albedo_ref / rho)``,
    so depth error grows as ``sigma_z = z^2 sigma_d / (f B)``. Disparity is
    reported in steps of ``1 / 2^subpixel_bits`` px (3 fractional bits on OAK),
    hence depth steps of ``z^2 / (f B 2^bits)``. Pixels the second imager
    cannot see (the occlusion shadow beside foreground edges, offset
    ``baseline_m`` along +x) have no depth. Block matching widens foreground
    edges by up to ``edge_fattening_px`` columns. Holes come in blobs
    (``hole_fraction`` of the image, blobs about ``hole_size_px`` wide), plus
    ``dropout`` scattered single pixels. With the defaults texture-less
    surfaces are *not* modelled (the dot projector of the Pro is assumed on).

    The ``stereo_filtered`` model adds what the device's matcher and its
    post-processing do, errors of another kind than Gaussian disparity noise:

    - *Texture-dependent matching failures* (``texture_threshold`` > 0): the
      matcher needs contrast in its window; on an untextured part that comes
      from the projector's dots, whose image brightness falls as
      ``T = rho cos(theta) (1 m / z)^2``. A pixel fails with probability
      ``1 / (1 + (T / texture_threshold)^4)``, decided per cell of
      ``texture_cell_px`` pixels (a failed window loses a clump, not a pixel):
      dark, far and slanted surfaces lose their depth, bright near ones keep it.
    - *Median filter* (``median_px`` = 3, 5, 7: the on-device kernel size):
      each disparity becomes the median of the valid ones in its window (none
      where fewer than half are valid). Structures narrower than half a
      window (a tight gap, a thin rim) are filled in with the surface around
      them; corners round off.
    - *Speckle filter* (``speckle_range_px`` > 0): a disparity with fewer than
      ``speckle_min_fraction`` of its ``speckle_window_px`` window agreeing
      within ``speckle_range_px`` is a speckle and is removed, which eats
      small isolated patches and the frayed borders of holes.
    """

    # StructuredLightNoise repeats the disparity rows (baseline, disparity sigma, albedo,
    # sub-pixel bits, fattened edges): both are disparity cameras, but with other
    # defaults and other effects, and a shared base class would have to restate every
    # default and tie the field order (positional construction) of both.
    name: str = "stereo"
    baseline_m: float = 0.075
    sigma_disparity_px: float = 0.08
    grazing_gain: float = 0.15
    albedo_ref: float = 0.5
    subpixel_bits: int = 3
    max_disparity_px: float = 190.0    # extended disparity on
    min_disparity_px: float = 1.0
    grazing_invalid_deg: float = 80.0
    edge_fattening_px: int = 1
    edge_fattening_probability: float = 0.5
    hole_fraction: float = 0.02
    hole_size_px: int = 12
    dropout: float = 0.005
    texture_threshold: float = 0.0     # projector-texture level where half the matches fail (0: off)
    texture_cell_px: int = 4
    median_px: int = 0                 # median filter kernel (0: off; 3, 5 or 7)
    speckle_range_px: float = 0.0      # disparities within this agree (0: speckle filter off)
    speckle_window_px: int = 5
    speckle_min_fraction: float = 0.3


@dataclass(frozen=True)
class StructuredLightNoise:
    """Structured-light camera (Kinect v1-like): projector at ``baseline_m``.

    Disparity noise ``sigma_disparity_px`` (Gaussian) then quantisation to
    ``1 / 2^subpixel_bits`` px (Kinect v1: 1/8 px), giving the typical depth
    steps ``z^2 / (f B 8)`` (about 2.9 mm at 1 m for f = 580 px, B = 75 mm).
    Projector shadows have no depth; grazing and dark surfaces drop out;
    correlation windows fatten edges by ``edge_fattening_px``.
    """

    name: str = "structured_light"
    baseline_m: float = 0.075
    sigma_disparity_px: float = 0.05
    albedo_ref: float = 0.5
    subpixel_bits: int = 3
    min_range_m: float = 0.5
    max_range_m: float = 4.0
    grazing_invalid_deg: float = 75.0
    grazing_dropout_start_deg: float = 60.0
    grazing_dropout: float = 0.5
    edge_fattening_px: int = 2
    edge_fattening_probability: float = 0.6
    dropout: float = 0.01
    dark_dropout: float = 0.3


NoiseModel = Union[NoNoise, ToFNoise, StereoNoise, StructuredLightNoise]

NOISE_MODELS: dict[str, NoiseModel] = {m.name: m for m in (
    ToFNoise(), StereoNoise(), StructuredLightNoise(), NoNoise(),
    # the wide scene profile's models: effects of other kinds (issue 13)
    ToFNoise(name="tof_mpi", multipath_m=0.0, mpi_gain=1.0),
    StereoNoise(name="stereo_filtered", texture_threshold=0.08, median_px=5, speckle_range_px=1.0),
)}
NOISE_DESCRIPTIONS = {
    "tof": "Kinect v2-like ToF: range noise by range/angle/albedo, flying pixels, grazing and dark dropouts, multipath",
    "stereo": "OAK-like active stereo: disparity noise, 1/8 px steps, occlusion shadows, fattened edges, holes",
    "structured_light": "Kinect v1-like: disparity quantisation steps, projector shadows, dropouts",
    "none": "exact depth (for tests)",
    "tof_mpi": "tof with multipath interference: second-bounce returns from facing surfaces pull ranges long",
    "stereo_filtered": "stereo with texture-dependent matching failures, the on-device median and speckle filters",
}


def noise_model(name_or_model: str | NoiseModel) -> NoiseModel:
    if not isinstance(name_or_model, str):
        return name_or_model
    try:
        return NOISE_MODELS[name_or_model]
    except KeyError:
        raise InputError(f"unknown noise model {name_or_model!r} (valid: {', '.join(NOISE_MODELS)})") from None


def needs_shadow(model: NoiseModel) -> float:
    """The offset (m, along camera +x) of the second viewpoint the model needs, 0 if none."""
    return float(getattr(model, "baseline_m", 0.0))


# --------------------------------------------------------------------------- helpers

def _corner2(u: np.ndarray, v: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    corners = np.array([[0, 0], [intr.width - 1, 0], [0, intr.height - 1], [intr.width - 1, intr.height - 1]], float)
    far2 = float(((corners - [intr.cx, intr.cy]) ** 2).sum(axis=1).max())
    return ((u - intr.cx) ** 2 + (v - intr.cy) ** 2) / far2


_RAY_CACHE: dict[CameraIntrinsics, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def ray_geometry(intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel: unit ray (H x W x 3), range-per-depth factor |ray/z| (H x W), corner fraction^2."""
    cached = _RAY_CACHE.get(intr)
    if cached is None:
        u = (np.arange(intr.width) - intr.cx) / intr.fx
        v = (np.arange(intr.height) - intr.cy) / intr.fy
        ray = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((intr.height, intr.width))), -1)
        scale = np.linalg.norm(ray, axis=-1)
        uu, vv = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
        cached = ((ray / scale[..., None]).astype(np.float32), scale.astype(np.float32),
                  _corner2(uu, vv, intr).astype(np.float32))
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[intr] = cached
    return cached


def _albedo(albedo: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    if albedo is None:
        return np.full(shape, 0.5, dtype=np.float32)
    return np.clip(np.asarray(albedo, dtype=np.float32), 0.02, 1.0)


def _ramp(x: np.ndarray, x0: float, x1: float) -> np.ndarray:
    return np.clip((x - x0) / max(x1 - x0, 1e-9), 0.0, 1.0)


def _blob_holes(rng: np.random.Generator, shape: tuple[int, int], fraction: float, size: int) -> np.ndarray:
    """A mask covering about ``fraction`` of the image in round blobs about ``size`` px across."""
    h, w = shape
    if fraction <= 0:
        return np.zeros(shape, dtype=bool)
    n = max(1, int(round(fraction * h * w / (np.pi * (size / 2) ** 2))))
    centres = rng.uniform([0, 0], [h, w], (n, 2))
    radii = size / 2 * rng.uniform(0.4, 1.4, n)
    stretch = rng.uniform(0.6, 1.6, n)  # elongated a little, as matching holes are
    mask = np.zeros(shape, dtype=bool)
    for (cv, cu), rad, st in zip(centres, radii, stretch):
        v0, v1 = int(max(0, cv - rad * 1.7)), int(min(h, cv + rad * 1.7 + 1))
        u0, u1 = int(max(0, cu - rad * 1.7)), int(min(w, cu + rad * 1.7 + 1))
        if v1 <= v0 or u1 <= u0:
            continue
        vv, uu = np.ogrid[v0:v1, u0:u1]
        mask[v0:v1, u0:u1] |= ((vv - cv) * st) ** 2 + ((uu - cu) / st) ** 2 < rad * rad
    return mask


def _fatten_edges(z: np.ndarray, px: int, probability: float, rng: np.random.Generator) -> np.ndarray:
    """Block matching spreads foreground depth over background pixels next to it (along rows)."""
    out = z.copy()
    zf = np.where(np.isfinite(z), z, np.inf)
    for k in range(1, px + 1):
        for du in (-k, k):
            n = _shift(zf, 0, du, np.inf)
            with np.errstate(invalid="ignore"):
                closer = (n < zf - np.maximum(0.02, 0.03 * zf)) & np.isfinite(n)
            take = closer & (rng.random(z.shape) < probability / k)
            out = np.where(take & ~(out < n), n, out)
    return out


_TOF_KERNELS = None


def _tof_kernels():
    """The ToF model as two Warp kernels, one thread per pixel each.

    ``static``: what the exact scene decides, the same on every frame of a still scene:
    the range after the short-range multipath of concave corners, the flying-pixel
    partner (the 4-neighbour whose range differs most, where the jump is one), the
    albedo, the grazing term of the noise, the dropout probability and whether the
    incidence is too grazing to measure. ``noisy``: the sensor's random errors on top
    (inputs ``gauss`` N(0, 1) and ``uniform`` 3 x U(0, 1) per pixel, drawn by numpy
    faster than per-thread generators on the CPU). The arithmetic is the one-pass
    model's, in the same order. ``sigma`` (a, b, c, d) of the range-noise model;
    ``flying`` (jump, probability, max mix); ``grazing`` (invalid angle, ramp start
    [rad], ramp dropout); ``dropout`` (everywhere, on black).
    """
    global _TOF_KERNELS
    if _TOF_KERNELS is not None:
        return _TOF_KERNELS
    from weldseam.kernels.device import warp

    wp = warp()

    @wp.func
    def unit_ray(u: int, v: int, fx: float, fy: float, cx: float, cy: float) -> wp.vec3:
        return wp.vec3((float(u) - cx) / fx, (float(v) - cy) / fy, 1.0)

    @wp.func
    def farther_apart(rq: float, r: float, best: wp.vec2) -> wp.vec2:
        # best = (largest |range difference| so far, that neighbour's range); NaN neighbours never win
        d = wp.abs(rq - r)
        if d > best[0]:
            return wp.vec2(d, rq)
        return best

    @wp.func
    def facing(p: wp.vec3, n: wp.vec3, rq: float, nq: wp.vec3, uu: int, vv: int,
               fx: float, fy: float, cx: float, cy: float) -> float:
        # how much the surface at pixel (uu, vv) and this one face each other (0-1); only where the
        # normals turn, so that flat ground (the bulk of an image) costs one dot product
        if not (wp.dot(n, nq) < 0.98):
            return 0.0
        d = wp.normalize(unit_ray(uu, vv, fx, fy, cx, cy)) * rq - p
        dist = wp.length(d)
        if not (dist > 0.0 and dist < 0.05):
            return 0.0
        d = d / dist
        return wp.clamp(wp.dot(n, d) * -wp.dot(nq, d), 0.0, 1.0)

    @wp.kernel
    def static(rng_img: wp.array2d(dtype=float), normals: wp.array2d(dtype=wp.vec3),
               albedo: wp.array2d(dtype=float), fx: float, fy: float, cx: float, cy: float,
               flying: wp.vec3, grazing: wp.vec3, dropout: wp.vec2, multipath_m: float, radius: int,
               base: wp.array2d(dtype=float), partner: wp.array2d(dtype=float),
               rho_out: wp.array2d(dtype=float), grazing_out: wp.array2d(dtype=float),
               drop_out: wp.array2d(dtype=float)):
        v, u = wp.tid()
        h = rng_img.shape[0]
        w = rng_img.shape[1]
        r = rng_img[v, u]
        base[v, u] = wp.nan
        if not wp.isfinite(r):
            return
        ray = unit_ray(u, v, fx, fy, cx, cy)
        direction = wp.normalize(ray)
        n = normals[v, u]
        # flying pixel: the 4-neighbour whose range differs most (clamped at the border: itself, no jump)
        ul = wp.max(u - 1, 0)
        ur = wp.min(u + 1, w - 1)
        vu = wp.max(v - 1, 0)
        vd = wp.min(v + 1, h - 1)
        best = wp.vec2(0.0, r)
        best = farther_apart(rng_img[v, ul], r, best)
        best = farther_apart(rng_img[v, ur], r, best)
        best = farther_apart(rng_img[vu, u], r, best)
        best = farther_apart(rng_img[vd, u], r, best)
        if multipath_m > 0.0:
            p = direction * r
            ul = wp.max(u - radius, 0)
            ur = wp.min(u + radius, w - 1)
            vu = wp.max(v - radius, 0)
            vd = wp.min(v + radius, h - 1)
            concave = facing(p, n, rng_img[v, ul], normals[v, ul], ul, v, fx, fy, cx, cy)
            concave += facing(p, n, rng_img[v, ur], normals[v, ur], ur, v, fx, fy, cx, cy)
            concave += facing(p, n, rng_img[vu, u], normals[vu, u], u, vu, fx, fy, cx, cy)
            concave += facing(p, n, rng_img[vd, u], normals[vd, u], u, vd, fx, fy, cx, cy)
            r = r + multipath_m * wp.min(concave * 0.5, 1.0)
        partner[v, u] = wp.nan
        if best[0] > wp.max(flying[0], 0.03 * r):
            partner[v, u] = best[1]
        rho = wp.clamp(albedo[v, u], 0.02, 1.0)
        cos_t = wp.clamp(wp.abs(wp.dot(n, direction)), 0.0, 1.0)
        theta = float(0.0)
        grazing_term = float(0.0)
        if cos_t < 0.866:  # below 30 deg the angle term is under a fortieth of a millimetre
            theta = wp.acos(cos_t)
            th = wp.min(theta, 1.5533)  # 89 deg
            grazing_term = th * th / ((1.5707963 - th) * (1.5707963 - th))
        ramp = wp.clamp((theta - grazing[1]) / wp.max(grazing[0] - grazing[1], 1.0e-6), 0.0, 1.0)
        dark = (1.0 - rho) * (1.0 - rho)
        dark = dark * dark
        drop = dropout[0] + dropout[1] * dark * dark + grazing[2] * ramp
        if theta > grazing[0]:
            drop = 2.0  # too grazing to measure: always dropped (uniform draws are below 1)
        base[v, u] = r
        rho_out[v, u] = rho
        grazing_out[v, u] = grazing_term
        drop_out[v, u] = drop

    @wp.kernel
    def noisy(base: wp.array2d(dtype=float), partner: wp.array2d(dtype=float), rho_in: wp.array2d(dtype=float),
              grazing_in: wp.array2d(dtype=float), drop_in: wp.array2d(dtype=float),
              fx: float, fy: float, cx: float, cy: float, sigma: wp.vec4, albedo_ref: float, flying: wp.vec3,
              quantization: float, gauss: wp.array2d(dtype=float), uniform: wp.array2d(dtype=wp.vec3),
              out: wp.array2d(dtype=float)):
        v, u = wp.tid()
        r = base[v, u]
        out[v, u] = wp.nan
        if not wp.isfinite(r):
            return
        rand = uniform[v, u]
        target = partner[v, u]
        if wp.isfinite(target) and rand[0] < flying[1]:
            r = r + rand[1] * flying[2] * (target - r)
        rho = rho_in[v, u]
        grazing_term = grazing_in[v, u]
        s = sigma[0] + sigma[1] * r + sigma[2] * r * r + sigma[3] * r * wp.sqrt(r) * grazing_term
        s = wp.max(s, 1.0e-4) * wp.sqrt(albedo_ref / rho)
        r = r + s * gauss[v, u]
        if rand[2] < drop_in[v, u]:
            return
        zz = r / wp.length(unit_ray(u, v, fx, fy, cx, cy))
        if quantization > 0.0:
            zz = wp.round(zz / quantization) * quantization
        out[v, u] = zz

    _TOF_KERNELS = (static, noisy)
    return _TOF_KERNELS


_MPI_KERNEL = None


def _mpi_kernel():
    """Multipath interference (see :class:`ToFNoise`): one thread per pixel sums its neighbours' returns."""
    global _MPI_KERNEL
    if _MPI_KERNEL is not None:
        return _MPI_KERNEL
    from weldseam.kernels.device import warp

    wp = warp()

    @wp.kernel
    def mpi(rng_img: wp.array2d(dtype=float), normals: wp.array2d(dtype=wp.vec3), albedo: wp.array2d(dtype=float),
            fx: float, fy: float, cx: float, cy: float, radius_m: float, samples: int, max_px: int,
            gain: float, k_phase: float, out: wp.array2d(dtype=float)):
        v, u = wp.tid()
        h = rng_img.shape[0]
        w = rng_img.shape[1]
        r = rng_img[v, u]
        out[v, u] = r
        if not wp.isfinite(r):
            return
        ray = wp.normalize(wp.vec3((float(u) - cx) / fx, (float(v) - cy) / fy, 1.0))
        p = ray * r
        n = normals[v, u]
        cos_p0 = wp.abs(wp.dot(n, ray))
        if cos_p0 < 0.05:
            return
        reach = wp.min(int(radius_m * fx / p[2]), max_px)
        if reach < 1:
            return
        step = wp.max(1, reach / samples)
        count = reach / step
        cell = float(step) / fx
        sum_c = float(0.0)
        sum_s = float(0.0)
        for j in range(-count, count + 1):
            vv = v + j * step
            if vv < 0 or vv >= h:
                continue
            for i in range(-count, count + 1):
                uu = u + i * step
                if uu < 0 or uu >= w or (i == 0 and j == 0):
                    continue
                rq = rng_img[vv, uu]
                if not wp.isfinite(rq):
                    continue
                nq = normals[vv, uu]
                if wp.dot(n, nq) > 0.995:  # (nearly) coplanar: the two patches exchange no light
                    continue
                rayq = wp.normalize(wp.vec3((float(uu) - cx) / fx, (float(vv) - cy) / fy, 1.0))
                q = rayq * rq
                d = p - q
                dist = wp.length(d)
                if dist < 1.0e-4 or dist > radius_m:
                    continue
                d = d / dist
                cq = wp.dot(nq, d)
                cp = -wp.dot(n, d)
                if cq <= 0.0 or cp <= 0.0:
                    continue
                cos_q0 = wp.max(wp.abs(wp.dot(nq, rayq)), 0.1)
                area = (cell * q[2]) * (cell * q[2])
                wq = gain * wp.clamp(albedo[vv, uu], 0.02, 1.0) * area * cq * cp * r * r \
                    / (3.14159265 * rq * rq * cos_q0 * dist * dist * cos_p0)
                phase = k_phase * 0.5 * (rq + dist - r)
                sum_c += wq * wp.cos(phase)
                sum_s += wq * wp.sin(phase)
        out[v, u] = r + wp.atan2(sum_s, 1.0 + sum_c) / k_phase

    _MPI_KERNEL = mpi
    return mpi


class _Buffers:
    """Device arrays by name and shape, allocated once and reused frame after frame."""

    def __init__(self):
        self._arrays: dict = {}

    def get(self, name: str, shape: tuple, dtype, device: str):
        from weldseam.kernels.device import warp

        key = (name, shape, device)
        arr = self._arrays.get(key)
        if arr is None:
            if len(self._arrays) > 32:
                self._arrays.clear()
            arr = self._arrays[key] = warp().empty(shape, dtype=dtype, device=device)
        return arr

    def upload(self, name: str, host: np.ndarray, dtype, device: str):
        """``host`` as a Warp array on ``device``: a view on the CPU, a copy into a kept buffer elsewhere."""
        from weldseam.kernels.device import warp

        wp = warp()
        host = np.ascontiguousarray(host)
        if device == "cpu":
            return wp.array(host, dtype=dtype, device="cpu", copy=False)
        arr = self.get(name, host.shape[:2], dtype, device)
        wp.copy(arr, wp.array(host, dtype=dtype, device="cpu"))
        return arr


_BUFFERS = _Buffers()


def _tof(m: ToFNoise, r: np.ndarray, normals: np.ndarray, rho: np.ndarray, intr: CameraIntrinsics,
         rng: np.random.Generator, device: str, memo: dict | None = None) -> np.ndarray:
    from weldseam.kernels.device import warp

    wp = warp()
    h, w = r.shape
    static, noisy = _tof_kernels()
    scene = None if memo is None else memo.get("tof")
    if scene is None:
        r = np.where((r >= m.min_range_m) & (r <= m.max_range_m), r, np.float32(np.nan)).astype(np.float32)
        bufs = [_BUFFERS.upload("range", r, float, device),
                _BUFFERS.upload("normals", normals.astype(np.float32, copy=False), wp.vec3, device),
                _BUFFERS.upload("albedo", rho.astype(np.float32), float, device)]
        if m.mpi_gain > 0:  # the second bounce first: the sensor's random errors act on the mixed return
            mixed = _BUFFERS.get("mpi", (h, w), float, device)
            wp.launch(_mpi_kernel(), dim=(h, w), inputs=[
                *bufs, intr.fx, intr.fy, intr.cx, intr.cy, m.mpi_radius_m, int(m.mpi_samples), 48,
                m.mpi_gain, 4 * np.pi * m.mpi_frequency_hz / 299792458.0], outputs=[mixed], device=device)
            bufs[0] = mixed
        # A still scene's memo keeps its own arrays (``memo["buffers"]``, reused by the next scene
        # of its sequence): the module's buffers serve every render in the process.
        own = None if memo is None else memo.setdefault("buffers", {})

        def get(name):
            if own is None:
                return _BUFFERS.get(name, (h, w), float, device)
            arr = own.get(name)
            if arr is None or arr.shape != (h, w) or str(arr.device) != str(wp.get_device(device)):
                arr = own[name] = wp.empty((h, w), dtype=float, device=device)
            return arr

        scene = [get(name) for name in ("tof.base", "tof.partner", "tof.rho", "tof.grazing", "tof.drop")]
        wp.launch(static, dim=(h, w), inputs=[
            *bufs, intr.fx, intr.fy, intr.cx, intr.cy,
            wp.vec3(m.flying_jump_m, m.flying_probability, m.flying_max_mix),
            wp.vec3(np.deg2rad(m.grazing_invalid_deg), np.deg2rad(m.grazing_dropout_start_deg), m.grazing_dropout),
            wp.vec2(m.dropout, m.dark_dropout), m.multipath_m, 3], outputs=scene, device=device)
        if memo is not None:
            memo["tof"] = scene
    gauss = rng.standard_normal((h, w), dtype=np.float32)
    uniform = rng.random((h, w, 3), dtype=np.float32)
    rand = [_BUFFERS.upload("gauss", gauss, float, device), _BUFFERS.upload("uniform", uniform, wp.vec3, device)]
    out = _BUFFERS.get("out", (h, w), float, device)
    wp.launch(noisy, dim=(h, w), inputs=[
        *scene, intr.fx, intr.fy, intr.cx, intr.cy,
        wp.vec4(m.sigma_a_m, m.sigma_b, m.sigma_c, m.sigma_angle_m), m.albedo_ref,
        wp.vec3(m.flying_jump_m, m.flying_probability, m.flying_max_mix), m.quantization_m, *rand],
        outputs=[out], device=device)
    return out.numpy().copy()


# --------------------------------------------------------------------------- the models

def apply_noise(depth: np.ndarray, normals: np.ndarray, intrinsics: CameraIntrinsics,
                model: str | NoiseModel, rng: np.random.Generator, *, albedo: np.ndarray | None = None,
                shadow: np.ndarray | None = None, systematic: SystematicBias | None = None,
                device: str = "cpu", memo: dict | None = None) -> np.ndarray:
    """What the sensor reports for exact ``depth`` (z, ``H x W``, NaN = no surface).

    ``normals`` (``H x W x 3``, camera frame) give incidence angles; ``albedo``
    (``H x W``, 0-1) the surface reflectivity (0.5 where None); ``shadow``
    (``H x W`` bool) marks pixels the second viewpoint of a stereo or
    structured-light model cannot see (from :meth:`Renderer.shadow_mask`);
    ``systematic`` adds a known range bias; ``device`` runs the ToF kernel. ``memo``
    (a dict the caller keeps while ``depth``, ``normals``, ``albedo``, ``intrinsics``, the
    model and ``systematic`` stay the same: a still scene's frames) keeps what does not
    depend on the random draws: the exact range with its systematic bias and the ToF
    model's per-pixel scene terms (``memo["buffers"]`` may outlive the rest for reuse).
    Returns z in metres, NaN where the sensor gives no depth; the point stays
    on the pixel's ray.
    """
    model = noise_model(model)
    depth = np.asarray(depth, dtype=np.float32)
    rays, range_per_z, corner2 = ray_geometry(intrinsics)
    r = None if memo is None else memo.get("range")
    if r is None:
        r = depth * range_per_z
        if systematic is not None:
            r = r + systematic.bias(r, corner2).astype(np.float32)
        if memo is not None:
            r.setflags(write=False)
            memo["range"] = r
    if isinstance(model, NoNoise):
        return (r / range_per_z).astype(np.float32)
    rho = _albedo(albedo, depth.shape)
    normals = np.asarray(normals, dtype=np.float32)
    if isinstance(model, ToFNoise):
        return _tof(model, r, normals, rho, intrinsics, rng, device, memo)
    cos_t = np.clip(np.abs(np.einsum("hwk,hwk->hw", np.nan_to_num(normals), rays)), 0.0, 1.0)
    theta = np.arccos(cos_t)
    if isinstance(model, (StereoNoise, StructuredLightNoise)):
        return _triangulating(model, r / range_per_z, theta, rho, shadow, intrinsics, rng).astype(np.float32)
    raise InputError(f"noise model {model!r} is not supported")


def _triangulating(m: StereoNoise | StructuredLightNoise, z: np.ndarray, theta: np.ndarray, rho: np.ndarray,
                   shadow: np.ndarray | None, intr: CameraIntrinsics, rng: np.random.Generator) -> np.ndarray:
    fb = 0.5 * (intr.fx + intr.fy) * m.baseline_m
    valid = np.isfinite(z) & (z > 0)
    if shadow is not None:
        valid &= ~np.asarray(shadow, dtype=bool)
    z = np.where(valid, z, np.nan)
    if m.edge_fattening_px > 0:
        z = _fatten_edges(z, m.edge_fattening_px, m.edge_fattening_probability, rng)
        valid = np.isfinite(z)
    deg = np.rad2deg(theta)
    disparity = fb / np.where(valid, z, 1.0)
    gain = np.sqrt(m.albedo_ref / rho)
    if isinstance(m, StereoNoise):
        gain = gain * (1.0 + m.grazing_gain * np.tan(np.minimum(theta, np.deg2rad(85.0))))
    disparity = disparity + m.sigma_disparity_px * gain * rng.standard_normal(z.shape, dtype=np.float32)
    step = 1.0 / (1 << m.subpixel_bits)
    disparity = np.round(disparity / step) * step
    drop = deg > m.grazing_invalid_deg
    drop |= rng.random(z.shape) < m.dropout
    if isinstance(m, StereoNoise):
        drop |= _blob_holes(rng, z.shape, m.hole_fraction, m.hole_size_px)
        drop |= (disparity > m.max_disparity_px) | (disparity < m.min_disparity_px)
        if m.texture_threshold > 0:
            drop |= _texture_failures(rng, z, theta, rho, m.texture_threshold, m.texture_cell_px)
        if m.median_px > 1 or m.speckle_range_px > 0:
            disparity = np.where(valid & ~drop, disparity, np.nan)
            if m.median_px > 1:
                disparity = _median(disparity, m.median_px)
            if m.speckle_range_px > 0:
                disparity = _despeckle(disparity, m.speckle_window_px, m.speckle_range_px, m.speckle_min_fraction)
            valid = np.isfinite(disparity)
            drop = ~valid
        out = fb / np.maximum(np.nan_to_num(disparity, nan=step), step)
    else:
        p = m.dark_dropout * (1.0 - rho) ** 8 + m.grazing_dropout * _ramp(deg, m.grazing_dropout_start_deg,
                                                                           m.grazing_invalid_deg)
        drop |= rng.random(z.shape) < p
        out = fb / np.maximum(disparity, step)
        drop |= (out < m.min_range_m) | (out > m.max_range_m)
    return np.where(valid & ~drop, out, np.nan)


def _windows(a: np.ndarray, size: int, fill: float = np.nan) -> np.ndarray:
    """``H x W x size^2`` views of each pixel's ``size x size`` window (``fill`` past the border)."""
    k = size // 2
    padded = np.pad(a, k, constant_values=fill)
    win = np.lib.stride_tricks.sliding_window_view(padded, (size, size))
    return win.reshape(a.shape[0], a.shape[1], size * size)


def _median(disparity: np.ndarray, size: int) -> np.ndarray:
    """Median of the valid disparities in each window; NaN where fewer than half of it are valid."""
    win = np.sort(_windows(disparity.astype(np.float32), size), axis=-1)  # NaNs sort last
    n = np.count_nonzero(np.isfinite(win), axis=-1)
    lo = np.take_along_axis(win, np.maximum((n - 1) // 2, 0)[..., None], axis=-1)[..., 0]
    hi = np.take_along_axis(win, np.maximum(n // 2, 0)[..., None], axis=-1)[..., 0]
    with np.errstate(invalid="ignore"):
        out = 0.5 * (lo + hi)
    return np.where(n * 2 >= size * size, out, np.nan).astype(np.float32)


def _despeckle(disparity: np.ndarray, size: int, agree_px: float, min_fraction: float) -> np.ndarray:
    """Remove disparities that too few of their window's neighbours agree with (speckles)."""
    win = _windows(disparity, size)
    with np.errstate(invalid="ignore"):
        agree = np.count_nonzero(np.abs(win - disparity[..., None]) <= agree_px, axis=-1) - 1
    keep = agree >= min_fraction * (size * size - 1)
    return np.where(keep, disparity, np.nan)


def _texture_failures(rng: np.random.Generator, z: np.ndarray, theta: np.ndarray, rho: np.ndarray,
                      threshold: float, cell: int) -> np.ndarray:
    """Pixels whose matching window lacks the projector's texture (see :class:`StereoNoise`)."""
    h, w = z.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        texture = rho * np.cos(theta) / np.where(np.isfinite(z) & (z > 0), z, np.inf) ** 2
        p_fail = 1.0 / (1.0 + (texture / threshold) ** 4)
    cell = max(1, int(cell))
    ov, ou = (int(x) for x in rng.integers(0, cell, 2))
    draws = rng.random(((h + ov) // cell + 1, (w + ou) // cell + 1), dtype=np.float32)
    vv = (np.arange(h) + ov) // cell
    uu = (np.arange(w) + ou) // cell
    return draws[vv[:, None], uu[None, :]] < p_fail
