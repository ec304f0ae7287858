"""Scene profiles: the ranges a scene's random draws come from, in one place.

``classic`` is the distribution the simulator had before issue 13 (every
seeded scene of it is unchanged, so fixed-seed tests, the bundled recordings
and the cell keep their scenes). ``wide`` is as wide as the real cells the
issue lists, for an evaluation whose figures carry over to scenes the
pipeline was never tuned on:

- camera 0.6-1.2 m from the workpiece (both cameras, not each one's working
  distance +-10 %), elevation 30-70 deg, roll +-5 deg; for bodies of revolution
  lying on the table (cylinders, the sphere) the azimuth is within +-65 deg of
  perpendicular to the axis (looking along the axis the seam is a hidden ring);
- cylinders of radius 40-80 mm, 150-300 mm long, lying on the table; inclined
  cuts tilted 20-35 deg; wavy cuts of amplitude 5-15 mm with 2-4 periods round
  the circumference;
- gaps 10-20 mm (wide), 1-4 mm (tight), 0 (touching) as in ``classic``;
- 1-3 clutter objects at least 3 cm clear of the workpiece;
- the workpiece anywhere on the table (not only near its middle), so a table
  edge and the floor past it are in view; a smaller room (3-4 m) turned at a
  random yaw round the table, so walls stand 1-3 m behind it;
- sensor models with the effects ``classic`` lacks: ToF multipath interference
  from a second bounce (``tof_mpi``), stereo texture-dependent matching
  failures, the matcher's median and speckle filters (``stereo_filtered``).

Lengths in metres, angles in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass

from weldseam.errors import InputError


@dataclass(frozen=True)
class CylinderRanges:
    radius_m: tuple[float, float]
    tilt_deg: tuple[float, float]
    wave_amplitude_m: tuple[float, float]
    wave_periods: tuple[int, int] | None    # None: classic first + second harmonic mix
    max_rim_slope: float | None              # classic caps the wavy rim's slope (None: no cap)


@dataclass(frozen=True)
class SceneProfile:
    name: str
    description: str
    cylinder: CylinderRanges
    distance_m: tuple[float, float] | None   # None: the camera's working distance +-10 %
    elevation_deg: tuple[float, float]
    roll_deg: float
    revolution_azimuth_deg: float | None     # max |azimuth - perpendicular to the axis|; None: any azimuth
    clutter: tuple[int, int]                 # inclusive count range
    anywhere_on_table: bool                  # False: within 10 cm of the table's middle
    table_margin_m: float                    # workpiece footprint to the table edge, at least
    room_m: tuple[float, float]
    room_offset_m: float
    room_yaw: bool
    noise: dict[str, str]                    # camera noise kind ("tof", "stereo", ...) -> model name


PROFILES: dict[str, SceneProfile] = {p.name: p for p in (
    SceneProfile("classic", "the distribution before issue 13 (fixed-seed tests, recordings, the cell)",
                 CylinderRanges((0.030, 0.060), (15.0, 40.0), (0.008, 0.020), None, 0.7),
                 None, (30.0, 70.0), 3.0, None, (0, 3), False, 0.0, (4.0, 6.0), 0.6, False, {}),
    SceneProfile("wide", "as wide as real cells (issue 13): camera 0.6-1.2 m, r 40-80 mm, tilt 20-35 deg, "
                         "waves 2-4 periods, 1-3 clutter, floor and walls in view, multipath and filtered stereo",
                 CylinderRanges((0.040, 0.080), (20.0, 35.0), (0.005, 0.015), (2, 4), None),
                 (0.6, 1.2), (30.0, 70.0), 5.0, 65.0, (1, 3), True, 0.03, (3.0, 4.0), 0.8, True,
                 {"tof": "tof_mpi", "stereo": "stereo_filtered"}),
)}

DEFAULT_PROFILE = "classic"


def profile(name: str | SceneProfile | None) -> SceneProfile:
    if isinstance(name, SceneProfile):
        return name
    try:
        return PROFILES[name or DEFAULT_PROFILE]
    except KeyError:
        raise InputError(f"unknown scene profile {name!r} (valid: {', '.join(PROFILES)})") from None
