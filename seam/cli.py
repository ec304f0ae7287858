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
    p.add_argument("--frame", type=int, default=0, metavar="N", help="Nth depth frame of a recording (default 0)")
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
    e.add_argument("--params", metavar="PARAMS.toml", help="override pipeline parameters")
    e.add_argument("--device", default="cpu")
    e.add_argument("--json", metavar="OUT.json", help="write the table as JSON")
    e.set_defaults(func=run_eval)


def run_extract(args: argparse.Namespace) -> int:
    from weldseam.cloud import read_cloud
    from weldseam.fileio import write_json_atomic
    from weldseam.seam import SeamExtractor, load_params

    params = load_params(args.params)
    if args.frame < 0:
        from weldseam.errors import UsageError

        raise UsageError("--frame must be >= 0")
    frame = read_cloud(args.cloud, frame=args.frame)
    extractor = SeamExtractor(params, device=args.device)
    if args.warmup:
        extractor(frame)
    result = extractor(frame)
    out = result.to_json()
    out["cloud"] = str(args.cloud)
    write_json_atomic(args.out, out)
    if args.preview:
        from weldseam.seam.preview import write_preview

        write_preview(args.preview, frame, result)
    msg = (f"{result.status}: {len(result.seam_points)} seam points, path {result.length_m * 1000:.0f} mm"
           if result.ok else f"{result.status}: {result.reason}")
    print(f"{msg} ({result.timings_ms.get('total', 0):.0f} ms) -> {args.out}")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from weldseam.errors import UsageError
    from weldseam.fileio import write_json_atomic
    from weldseam.seam import load_params
    from weldseam.seam.evaluate import evaluate, format_failures, format_table, stderr_progress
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
    params = load_params(args.params)
    kw = {"distance": args.distance} if args.distance else {}
    rows = evaluate(dict.fromkeys(names), args.count, args.seed, args.camera, args.noise, params=params,
                    device=args.device, progress=stderr_progress, **kw)
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K")
    print(format_table(rows))
    failed = format_failures(rows)
    if failed:
        print(failed)
    if args.json:
        write_json_atomic(args.json, {"camera": args.camera, "noise": args.noise, "count": args.count,
                                      "seed": args.seed, "families": rows})
    return 0
