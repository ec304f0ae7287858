"""``weldseam sim``: render simulated depth-camera scenes with ground truth.

    weldseam sim scene --family paper_curved --seed 3 --out scene.pcd [--preview scene.png]
    weldseam sim sequence --family paper_straight --seed 1 --frames 30 --out DIR
    weldseam sim scan --family plates_straight --views 5 --out scan.pcd [--voxel M] [--crop M]
    weldseam sim list

Nothing heavy is imported until a handler runs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def register(sub) -> None:
    sim = sub.add_parser("sim", help="render simulated depth-camera scenes of weld joints with ground truth",
                         description="Simulated depth-camera scenes of weld joints, with exact ground truth.")
    ssub = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", parser_class=type(sim))

    scene = ssub.add_parser("scene", help="render one scene: PCD + ground truth JSON + label PNG",
                            description="Render one scene. Writes OUT (PCD), <stem>.gt.json and <stem>.labels.png.")
    _common(scene)
    scene.add_argument("--preview", metavar="PNG", help="also write a shaded preview with the true seam drawn")
    scene.set_defaults(func=_scene)

    seq = ssub.add_parser("sequence", help="render a moving workpiece: one PCD + ground truth per frame",
                          description="Render a workpiece moving on the table, one frame_NNNNNN.pcd (+ .gt.json, "
                                      ".labels.png) per frame into DIR.")
    _common(seq, out_help="output folder (created if missing)")
    seq.add_argument("--frames", type=int, default=30, help="number of frames (default 30)")
    seq.add_argument("--fps", type=float, default=30.0, help="frame rate, Hz (default 30)")
    seq.add_argument("--speed", type=float, default=30.0, metavar="MM_S",
                     help="translation speed on the table, mm/s (default 30)")
    seq.add_argument("--angular-speed", type=float, default=2.0, metavar="DEG_S",
                     help="turning rate about the vertical, deg/s (default 2)")
    seq.add_argument("--direction", type=float, default=None, metavar="DEG",
                     help="direction of travel in the table plane, deg (default: from the seed)")
    seq.add_argument("--preview", action="store_true", help="also write frame_NNNNNN.preview.png per frame")
    seq.set_defaults(func=_sequence)

    scan = ssub.add_parser("scan", help="a robot-mounted sensor's sweep: views merged into one unorganized PCD",
                           description="Render VIEWS views of a sensor sweeping above the workpiece, each with its "
                                       "own noise, merged in the world frame (table top z = 0, z up, metres) and "
                                       "written unorganized (fields x y z label, VIEWPOINT 0 0 0 1 0 0 0), plus "
                                       "<stem>.gt.json in the same frame.")
    scan.add_argument("--family", required=True, help="workpiece family (see `weldseam sim list`)")
    scan.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    scan.add_argument("--out", required=True, help="output cloud, *.pcd")
    scan.add_argument("--views", type=int, default=5, help="viewpoints along the sweep, 1-64 (default 5)")
    scan.add_argument("--camera", default="kinect_v2", help="sensor model (default kinect_v2)")
    scan.add_argument("--noise", default=None, help="noise model (default: the camera's own)")
    scan.add_argument("--height", type=float, default=None, metavar="M",
                      help="sensor height above the workpiece centre, m (default: the camera's working distance "
                           "+-10%%)")
    scan.add_argument("--sweep", type=float, default=70.0, metavar="DEG",
                      help="full angle of the pass seen from the workpiece, deg (default 70)")
    scan.add_argument("--gap", type=float, default=None, metavar="M", help="gap between the halves, m")
    scan.add_argument("--clutter", type=int, default=None, metavar="N", help="clutter objects, 0-3")
    scan.add_argument("--voxel", type=float, default=None, metavar="M",
                      help="thin the merged cloud to one centroid per voxel of this size, m (default: no thinning)")
    scan.add_argument("--crop", type=float, default=None, metavar="M",
                      help="keep a box of this half-width around the workpiece, from 5 cm below the table top to "
                           "M above it, m (default: no cropping)")
    scan.add_argument("--base-tilt", type=float, default=0.0, metavar="DEG",
                      help="robot base tilted by this angle about its x axis: the table is not z = 0 (default 0)")
    scan.add_argument("--encoding", default="binary_compressed", choices=("ascii", "binary", "binary_compressed"),
                      help="PCD encoding (default binary_compressed)")
    scan.add_argument("--systematic", action="store_true", help="add the default systematic depth bias")
    scan.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    scan.set_defaults(func=_scan)

    lst = ssub.add_parser("list", help="list the workpiece families, cameras and noise models",
                          description="List the workpiece families, cameras and noise models.")
    lst.set_defaults(func=_list)
    sim.set_defaults(func=lambda args: (sim.print_help(), 0)[1] if args.sim_command is None else 2)


def _common(p: argparse.ArgumentParser, out_help: str = "output cloud, *.pcd") -> None:
    p.add_argument("--family", required=True, help="workpiece family (see `weldseam sim list`)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--out", required=True, help=out_help)
    p.add_argument("--camera", default="kinect_v2", help="camera model (default kinect_v2)")
    p.add_argument("--noise", default=None, help="noise model (default: the camera's own)")
    p.add_argument("--distance", type=float, default=None, metavar="M",
                   help="camera distance from the workpiece centre, m (default: from the seed)")
    p.add_argument("--elevation", type=float, default=None, metavar="DEG",
                   help="camera elevation above the table, deg (default: 30-70 from the seed)")
    p.add_argument("--azimuth", type=float, default=None, metavar="DEG", help="camera azimuth, deg")
    p.add_argument("--gap", type=float, default=None, metavar="M", help="gap between the halves, m")
    p.add_argument("--clutter", type=int, default=None, metavar="N", help="clutter objects, 0-3")
    p.add_argument("--systematic", action="store_true",
                   help="add the default systematic depth bias (range- and corner-dependent)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    p.add_argument("--profile", default="classic", metavar="NAME",
                   help="scene profile: classic (default) or wide (as wide as real cells: camera 0.6-1.2 m, "
                        "floor and walls in view, multipath and filtered stereo; see `weldseam sim list`)")


def _names(args) -> None:
    from weldseam.sim._cameras import camera
    from weldseam.sim._families import family
    from weldseam.sim._noise import noise_model

    from weldseam.sim._profiles import profile

    family(args.family)
    camera(args.camera)
    profile(args.profile)
    if args.noise is not None:
        noise_model(args.noise)


def _kw(args) -> dict:
    return dict(camera=args.camera, noise=args.noise, distance=args.distance, elevation_deg=args.elevation,
                azimuth_deg=args.azimuth, gap=args.gap, clutter=args.clutter, device=args.device,
                systematic=bool(args.systematic), profile=args.profile)


def _scene(args) -> int:
    from weldseam.errors import InputError

    _names(args)
    if not args.out.lower().endswith(".pcd"):
        raise InputError("the simulated cloud is written as PCD; name the output *.pcd", args.out)
    from weldseam.sim import render_scene, save_scene
    from weldseam.sim._preview import write_preview
    from weldseam.sim._truth import truth_paths

    t0 = time.perf_counter()
    scene = render_scene(args.family, seed=args.seed, **_kw(args))
    ms = (time.perf_counter() - t0) * 1000
    save_scene(scene, args.out)
    if args.preview:
        write_preview(scene, args.preview)
    gt, png = truth_paths(args.out)
    t = scene.truth
    visible = sum(int(s.visible.sum()) for s in t.seams)
    total = sum(len(s.visible) for s in t.seams)
    print(f"{args.out}: {t.family} seed {t.seed}, {t.camera}/{t.noise}, {scene.frame.n_valid} of "
          f"{scene.frame.n_points} points valid, joint {t.joint}, gap {t.gap_m * 1000:.1f} mm, "
          f"seam {visible}/{total} samples visible, pixel {t.pixel_footprint_m * 1000:.2f} mm, {ms:.0f} ms")
    print(f"ground truth: {gt}  labels: {png}" + (f"  preview: {args.preview}" if args.preview else ""))
    return 0


def _sequence(args) -> int:
    from weldseam.errors import InputError

    _names(args)
    if args.frames < 1:
        raise InputError(f"--frames {args.frames} must be at least 1")
    if args.fps <= 0:
        raise InputError(f"--fps {args.fps} must be positive")
    out = args.out
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError("output exists and is not a folder", out)
    os.makedirs(out, exist_ok=True)
    from weldseam.sim import render_sequence, save_scene
    from weldseam.sim._preview import write_preview

    tty = sys.stderr.isatty()
    t0 = time.perf_counter()
    frames = render_sequence(args.family, seed=args.seed, n_frames=args.frames, fps=args.fps,
                             speed_mm_s=args.speed, angular_speed_deg_s=args.angular_speed,
                             direction_deg=args.direction, **_kw(args))
    render_s: list[float] = []
    t_prev = time.perf_counter()
    for i, scene in enumerate(frames):
        render_s.append(time.perf_counter() - t_prev)
        path = os.path.join(out, f"frame_{i:06d}.pcd")
        save_scene(scene, path)
        if args.preview:
            write_preview(scene, os.path.join(out, f"frame_{i:06d}.preview.png"))
        if tty:
            sys.stderr.write(f"\rframe {i + 1}/{args.frames}")
            sys.stderr.flush()
        t_prev = time.perf_counter()
    if tty:
        sys.stderr.write("\n")
    total = time.perf_counter() - t0
    later = sorted(render_s[1:])
    per_frame = f", then {later[len(later) // 2] * 1000:.0f} ms/frame (median)" if later else ""
    print(f"{out}: {args.frames} frames of {args.family} seed {args.seed} at {args.fps:g} fps, "
          f"{args.speed:g} mm/s; first frame {render_s[0] * 1000:.0f} ms{per_frame}; total {total:.1f} s")
    return 0


def _scan(args) -> int:
    import numpy as np

    from weldseam.errors import InputError
    from weldseam.sim._cameras import camera
    from weldseam.sim._families import family
    from weldseam.sim._noise import noise_model

    family(args.family)
    camera(args.camera)
    if args.noise is not None:
        noise_model(args.noise)
    if not args.out.lower().endswith(".pcd"):
        raise InputError("the simulated scan is written as PCD; name the output *.pcd", args.out)
    if not (-60.0 <= args.base_tilt <= 60.0):
        raise InputError(f"--base-tilt {args.base_tilt} deg is outside -60-60 deg")
    from weldseam.sim._scan import render_scan, save_scan
    from weldseam.sim._truth import truth_paths

    a = np.deg2rad(args.base_tilt)
    base_to_world = np.eye(4)
    base_to_world[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    t0 = time.perf_counter()
    scan = render_scan(args.family, seed=args.seed, views=args.views, camera=args.camera, noise=args.noise,
                       height=args.height, sweep_deg=args.sweep, gap=args.gap, clutter=args.clutter,
                       voxel=args.voxel, crop=args.crop, device=args.device, systematic=bool(args.systematic),
                       base_to_world=base_to_world)
    ms = (time.perf_counter() - t0) * 1000
    save_scan(scan, args.out, encoding=args.encoding)
    t = scan.truth
    visible = sum(int(s.visible.sum()) for s in t.seams)
    total = sum(len(s.visible) for s in t.seams)
    gt, _ = truth_paths(args.out)
    print(f"{args.out}: {t.family} seed {t.seed}, {len(scan.views)} views of {t.camera}/{t.noise} at "
          f"{t.camera_pose['height_m']:.2f} m, {len(scan.points)} points, joint {t.joint}, gap "
          f"{t.gap_m * 1000:.1f} mm, seam {visible}/{total} samples visible, {ms:.0f} ms")
    print(f"ground truth: {gt}")
    return 0


def _list(args) -> int:
    from weldseam.sim import CAMERAS, FAMILIES, GROUPS
    from weldseam.sim._noise import NOISE_DESCRIPTIONS

    print("families:")
    for name, fam in FAMILIES.items():
        print(f"  {name:16s} [{fam.group}] {fam.description}")
    print("groups: " + "; ".join(f"{g} = {', '.join(names)}" for g, names in GROUPS.items()))
    print("cameras:")
    for name, cam in CAMERAS.items():
        print(f"  {name:16s} {cam.description} (noise {cam.noise}, distance {cam.distance_m:g} m)")
    print("noise models:")
    for name, text in NOISE_DESCRIPTIONS.items():
        print(f"  {name:16s} {text}")
    from weldseam.sim._profiles import PROFILES

    print("scene profiles:")
    for name, prof in PROFILES.items():
        print(f"  {name:16s} {prof.description}")
    return 0
