"""``weldseam extract`` and ``weldseam eval``."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("extract", help="find the weld seam in one cloud (PCD, PLY, NPZ or MCAP frame)",
                       description="Find the weld seam in one cloud and write RESULT.json "
                                   "(CONTRACTS.md section 1).")
    p.add_argument("cloud", help="PCD, PLY, NPZ or MCAP file")
    p.add_argument("--out", required=True, metavar="RESULT.json", help="result file (written atomically)")
    p.add_argument("--params", metavar="PARAMS.toml", help="override pipeline parameters")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda or cuda:N")
    p.add_argument("--topic", metavar="TOPIC", help="topic of a recording or ROS 2 bag that holds the frames")
    p.add_argument("--frame", default="0", metavar="N|world|camera",
                   help="a number: the Nth depth frame of a recording (default 0); world or camera: the frame of "
                        "the result of an unorganized cloud (as --output-frame)")
    p.add_argument("--output-frame", choices=("world", "camera"), default=None,
                   help="unorganized clouds: results in the input's own frame (world, default) or the virtual "
                        "camera's (camera)")
    p.add_argument("--view", choices=("auto", "support_plane", "sensor", "origin"), default="auto",
                   help="unorganized clouds: virtual camera over the support plane, at the PCD VIEWPOINT (sensor) "
                        "or at the origin; auto (default): sensor when the file has a VIEWPOINT other than "
                        "identity, else support_plane")
    p.add_argument("--up", metavar="X,Y,Z", default=None,
                   help="unorganized clouds: the up direction in the input frame; overrides the support plane's "
                        "normal (a part held in a fixture with no table in view)")
    p.add_argument("--no-side-views", action="store_true",
                   help="support_plane view: look only from above (faster; loop seams lose their flanks)")
    p.add_argument("--warmup", action="store_true", help="run once before timing (timings exclude compilation)")
    p.add_argument("--preview", metavar="PNG", help="also draw the cloud with the seam points and path")
    p.set_defaults(func=run_extract)

    e = sub.add_parser("eval", help="score the pipeline on simulated scenes (the paper's Table I)",
                       description="Render scenes with the simulator, run the pipeline and print the "
                                   "paper's Table I per family, plus F1, path error and timing.")
    e.add_argument("--family", action="append", metavar="NAME",
                   help="family or group (paper, shapes, tight, touching, all); repeatable; default paper")
    e.add_argument("--count", type=int, default=5, help="scenes per family (default 5)")
    e.add_argument("--seed", type=int, default=0, help="seed of the first scene (default 0)")
    e.add_argument("--camera", default="kinect_v2", help="simulated camera (default kinect_v2)")
    e.add_argument("--noise", default=None, help="noise model (default: the camera's)")
    e.add_argument("--distance", type=float, default=None, help="camera distance in m (default: random)")
    e.add_argument("--profile", default="wide", metavar="NAME",
                   help="scene profile of the frames: wide (default; as wide as real cells, docs/sim.md) or "
                        "classic (the distribution the pipeline was developed on)")
    e.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="worker processes sharing the scenes (default 1; the figures do not depend on it)")
    e.add_argument("--params", metavar="PARAMS.toml", help="override pipeline parameters")
    e.add_argument("--input", choices=("frame", "scan"), default="frame",
                   help="frame: one organized camera frame per scene (default); scan: a merged unorganized "
                        "world-frame scan per scene (weldseam sim scan)")
    e.add_argument("--views", type=int, default=5, help="scan: viewpoints per scan (default 5)")
    e.add_argument("--voxel", type=float, default=0.002, metavar="M",
                   help="scan: voxel thinning of the merged cloud, m (default 0.002; 0 = none)")
    e.add_argument("--crop", type=float, default=0.4, metavar="M",
                   help="scan: crop half-width around the workpiece, m (default 0.4; 0 = none)")
    e.add_argument("--device", default="cpu")
    e.add_argument("--json", metavar="OUT.json", help="write the table as JSON")
    e.set_defaults(func=run_eval)


def run_extract(args: argparse.Namespace) -> int:
    from weldseam.cloud import read_cloud
    from weldseam.fileio import write_json_atomic
    from weldseam.seam import SeamExtractor, load_params

    from weldseam.errors import UsageError

    params = load_params(args.params)
    output_frame = args.output_frame
    if args.frame in ("world", "camera"):
        if output_frame not in (None, args.frame):
            raise UsageError(f"--frame {args.frame} contradicts --output-frame {output_frame}")
        output_frame, index = args.frame, 0
    else:
        try:
            index = int(args.frame)
        except ValueError:
            raise UsageError(f"--frame {args.frame!r} is neither a frame number nor world or camera") from None
        if index < 0:
            raise UsageError("--frame must be >= 0")
    up = None
    if args.up is not None:
        try:
            up = tuple(float(v) for v in args.up.split(","))
        except ValueError:
            up = ()
        if len(up) != 3 or not all(abs(v) < 1e9 for v in up) or sum(v * v for v in up) < 1e-18:
            raise UsageError(f"--up {args.up!r} must be three numbers X,Y,Z, not all zero")
    frame = read_cloud(args.cloud, frame=index, topic=args.topic)
    if not frame.organized:
        from weldseam.seam._scan_view import ScanOptions

        frame.meta["scan"] = ScanOptions(view=args.view, up=up, output_frame=output_frame or "world",
                                         side_views=not args.no_side_views)
    elif up is not None or args.view != "auto" or output_frame == "camera":
        raise UsageError("--up, --view and --frame world|camera apply to unorganized clouds; "
                         f"{args.cloud} is organized (its own camera frame)")
    extractor = SeamExtractor(params, device=args.device)
    if args.warmup:
        extractor(frame)
    result = extractor(frame)
    out = result.to_json()
    out["cloud"] = str(args.cloud)
    # The result is written last: a preview that cannot be written leaves no result behind.
    if args.preview:
        from weldseam.seam.preview import write_preview

        write_preview(args.preview, frame, result)
    write_json_atomic(args.out, out)
    msg = (f"{result.status}: {len(result.seam_points)} seam points, path {result.length_m * 1000:.0f} mm"
           if result.ok else f"{result.status}: {result.reason}")
    print(f"{msg} ({result.timings_ms.get('total', 0):.0f} ms) -> {args.out}")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from weldseam.errors import UsageError
    from weldseam.fileio import write_json_atomic
    from weldseam.seam import load_params
    from weldseam.seam.evaluate import evaluate, format_failures, format_table, stderr_progress, totals
    from weldseam.sim import FAMILIES, GROUPS

    names: list[str] = []
    for item in args.family or ["paper"]:
        if item == "all":
            names += list(FAMILIES)
        elif item in GROUPS:
            names += list(GROUPS[item])
        elif item in FAMILIES:
            names.append(item)
        else:
            raise UsageError(f"unknown family or group {item!r} (groups: {', '.join(GROUPS)}, all; "
                             f"families: {', '.join(FAMILIES)})")
    if args.count < 1:
        raise UsageError("--count must be >= 1")
    if args.jobs < 1:
        raise UsageError("--jobs must be >= 1")
    from weldseam.sim import camera, profile

    camera(args.camera)
    profile(args.profile)
    params = load_params(args.params)
    kw = {"distance": args.distance} if args.distance else {}
    kw["profile"] = args.profile
    scan = None
    if args.input == "scan":
        if args.views < 1:
            raise UsageError("--views must be >= 1")
        if args.voxel < 0 or args.crop < 0:
            raise UsageError("--voxel and --crop must be >= 0 (0 = none)")
        scan = {"views": args.views, "voxel": args.voxel or None, "crop": args.crop or None}
        if args.distance:
            scan["height"] = args.distance
        kw = {}
    import time

    t0 = time.perf_counter()
    rows = evaluate(dict.fromkeys(names), args.count, args.seed, args.camera, args.noise, params=params,
                    device=args.device, progress=stderr_progress, input=args.input, scan=scan, jobs=args.jobs,
                    **kw)
    wall_s = time.perf_counter() - t0
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K")
    print(format_table(rows))
    t = totals(rows)
    print(f"{t['scenes']} scenes: {t['ok']} ok, {t['failures']} without a seam, {t['confident_wrong']} confident "
          f"wrong (ok with path RMS > {t['wrong_path_rms_mm']:g} mm); {wall_s:.0f} s wall with --jobs {args.jobs}")
    failed = format_failures(rows)
    if failed:
        print(failed)
    if args.json:
        write_json_atomic(args.json, {"camera": args.camera, "noise": args.noise, "count": args.count,
                                      "seed": args.seed, "input": args.input, "scan": scan,
                                      "profile": args.profile if args.input == "frame" else None,
                                      "jobs": args.jobs, "wall_s": round(wall_s, 1), "families": rows,
                                      "totals": totals(rows)})
    return 0
