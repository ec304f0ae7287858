"""``weldseam bench``: time the kernels (and the seam pipeline) on standard inputs.

``weldseam bench graph ...`` is the graph runtime's benchmark (weldseam.graph.bench), ``bench
safety`` the safety stack's (weldseam.graph.safety_bench); the ``extract`` stage is the seam
package's (weldseam.seam.bench), handed to the kernels' benchmark as one more stage.
"""

from __future__ import annotations

import argparse

# weldseam.kernels.bench.KERNEL_STAGES and "extract", spelt out so that --help imports neither
STAGES = ("voxel", "ransac_plane", "cluster", "normals", "edges", "centroid_shift", "extract")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench", help="time the kernels and the seam pipeline (or: bench graph)",
        description="Time each processing stage on the built-in synthetic scenes (512x424, 640x480 and "
                    "1280x800 organized; 1M and 4M points unorganized) or on the given clouds. "
                    "'weldseam bench graph' benchmarks the Zenoh graph instead.")
    p.add_argument("what", nargs="?", choices=["graph", "safety"],
                   help="'graph': the graph runtime's benchmark; 'safety': stop latency and the Modbus surface")
    p.add_argument("graph_args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    p.add_argument("--cloud", action="append", metavar="FILE", help="benchmark this cloud (repeatable)")
    p.add_argument("--stage", action="append", choices=STAGES, metavar="NAME",
                   help=f"only this stage (repeatable): {', '.join(STAGES)}")
    p.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    p.add_argument("--repeat", type=int, default=10, metavar="N", help="timed runs per stage after a warm-up (default 10)")
    p.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    p.set_defaults(func=run_bench)


def run_bench(args: argparse.Namespace) -> int:
    if args.what in ("graph", "safety"):
        if args.what == "graph":
            from weldseam.graph.bench import main as graph_main
        else:
            from weldseam.graph.safety_bench import main as graph_main

        argv = list(args.graph_args or [])
        if args.json and "--json" not in argv:
            argv += ["--json", args.json]
        return int(graph_main(argv) or 0)
    if args.graph_args:
        from weldseam.errors import UsageError

        raise UsageError(f"unexpected arguments: {' '.join(args.graph_args)}")
    from weldseam.kernels.bench import main
    from weldseam.seam.bench import extract_rows

    return main(args, {"extract": extract_rows})
