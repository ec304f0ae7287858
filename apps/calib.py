"""``weldseam calib collect | fit | eval``: camera -> robot calibration from the command line."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Callable


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calib", help="camera -> robot calibration (collect, fit, eval)",
                       description="Camera -> robot calibration: collect plate detections at robot poses, "
                                   "fit a model with Levenberg-Marquardt, score it on held-out poses.")
    calib = p.add_subparsers(dest="calib_command", metavar="STEP")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    c = calib.add_parser("collect", help="move the plate through the workspace and record (camera, robot) pairs",
                         description="Move the robot through poses covering the workspace at several heights "
                                     "and tilts, detect the hexagonal plate at each, write the pairs.")
    c.add_argument("--sim", action="store_true", help="simulated controller and camera (with ground truth)")
    c.add_argument("--controller", choices=["trio-modbus"], help="a real controller; you jog and confirm each pose")
    c.add_argument("--host", help="controller address (with --controller)")
    c.add_argument("--port", type=int, default=502, help="controller port (default 502)")
    c.add_argument("--camera-key", default="weldseam/default/camera/frame",
                   help="Zenoh key the cell's camera node publishes frames on (with --controller; "
                        "default weldseam/default/camera/frame)")
    c.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint of the cell, e.g. tcp/192.168.1.10:7447 (repeatable; with --controller)")
    c.add_argument("--n", type=_positive_int, default=50, help="pairs to collect (default 50)")
    c.add_argument("--seed", type=int, default=0, help="seed of the pose plan and the simulation (default 0)")
    c.add_argument("--frames-per-pose", type=_positive_int, default=1,
                   help="frames detected and averaged at each pose (default 1)")
    c.add_argument("--circumradius", type=float, default=0.06,
                   help="plate size, centre to corner, metres (default 0.06)")
    c.add_argument("--thickness", type=float, default=0.005,
                   help="plate thickness behind its face, metres (default 0.005)")
    c.add_argument("--out", required=True, help="dataset file to write (JSON)")
    c.set_defaults(func=run_collect)

    f = calib.add_parser("fit", help="fit a calibration model to a dataset",
                         description="Fit a camera -> robot model with Levenberg-Marquardt (optimistix) on a "
                                     "seeded training split; the test split is held out in the model file.")
    f.add_argument("data", help="dataset file from 'calib collect'")
    f.add_argument("--model", required=True, choices=["affine", "rigid", "mlp", "rigid+mlp"],
                   help="affine (the paper's linear network), rigid (similarity), mlp (the paper's "
                        "3-9-3 tanh network), rigid+mlp (similarity plus a regularised residual network)")
    f.add_argument("--out", required=True, help="model file to write (JSON)")
    f.add_argument("--seed", type=int, default=0, help="seed of the split and the initialisation (default 0)")
    f.add_argument("--train-fraction", type=float, default=0.65, help="training share (default 0.65)")
    f.add_argument("--val-fraction", type=float, default=0.15, help="validation share (default 0.15)")
    f.add_argument("--no-compare", action="store_true",
                   help="skip the first-order (nonlinear conjugate gradient) comparison fit")
    f.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    f.set_defaults(func=run_fit)

    e = calib.add_parser("eval", help="score a model on a dataset (its held-out split, or all of another)",
                         description="RMS, median and max error in mm: on the model's held-out test split "
                                     "when DATA is the data it was fit to, else on all of DATA.")
    e.add_argument("model", help="model file from 'calib fit'")
    e.add_argument("data", help="dataset file")
    e.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    e.set_defaults(func=run_eval)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


# --- collect ---------------------------------------------------------------------------------

def run_collect(args: argparse.Namespace) -> int:
    from weldseam.errors import UsageError

    if args.sim == bool(args.controller):
        raise UsageError("calib collect: give either --sim or --controller trio-modbus --host HOST")
    from weldseam.calib import HexagonTarget, SimCell, collect_sim, write_data

    target = HexagonTarget(args.circumradius, args.thickness)   # refuses absurd sizes
    if args.sim:
        cell = SimCell(seed=args.seed, target=target)
        data = collect_sim(args.n, args.seed, cell=cell, progress=stderr_progress(),
                           frames_per_pose=args.frames_per_pose)
    else:
        if not args.host:
            raise UsageError("calib collect: --controller trio-modbus needs --host HOST")
        from weldseam.calib import collect_jog
        from weldseam.robot import open_controller

        controller = open_controller(f"trio-modbus://{args.host}:{args.port}")
        frames = ZenohFrames(args.camera_key, tuple(args.connect))
        try:
            data = collect_jog(args.n, controller, frames.next_frame, target=target, seed=args.seed,
                               frames_per_pose=args.frames_per_pose)
        finally:
            frames.close()
    write_data(args.out, data)
    r = [q["range_m"] for q in data.quality]
    print(f"collected {len(data)} pairs ({len(data.rejected)} poses refused) -> {args.out}")
    print(f"  range {min(r):.2f}-{max(r):.2f} m, "
          f"tilt up to {max(q['tilt_deg'] for q in data.quality):.0f} deg, "
          f"inlier RMS {_median([q['inlier_rms_mm'] for q in data.quality]):.2f} mm (median)")
    reasons: dict[str, int] = {}
    for rej in data.rejected:
        key = str(rej.get("reason", "?")).split(" (")[0]
        reasons[key] = reasons.get(key, 0) + 1
    for reason, count in sorted(reasons.items(), key=lambda kv: -kv[1]):
        print(f"  refused {count:3d} x {reason}")
    return 0


def _median(values: list[float]) -> float:
    v = sorted(values)
    return v[len(v) // 2] if v else math.nan


# --- progress lines, and a real cell's camera for collect --controller (frames off the graph) --
# (the calibration package itself knows no graph: collect_jog takes any frame source)

def stderr_progress() -> Callable[[str], None] | None:
    """A progress printer when stderr is a terminal, else None."""
    if not sys.stderr.isatty():
        return None
    return lambda line: print(line, file=sys.stderr, flush=True)


class ZenohFrames:
    """The newest frame the camera node publishes on ``key`` (a ``weldseam/frame`` message).

    ``connect``: Zenoh endpoints of the cell (e.g. ``tcp/192.168.1.10:7447``);
    empty to find the graph's peers on this host.
    """

    def __init__(self, key: str, connect: tuple[str, ...] = ()):
        import threading

        from weldseam.graph import ZenohSettings, open_session

        self.key = key
        self._cond = threading.Condition()
        self._latest: tuple[int, bytes] | None = None
        self._count = 0
        self._session = open_session(ZenohSettings(mode="peer", connect=tuple(connect), shm=False))
        self._sub = self._session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        with self._cond:
            self._count += 1
            self._latest = (self._count, sample.payload.to_bytes())
            self._cond.notify_all()

    def next_frame(self, timeout: float = 5.0) -> Frame:
        """The first frame published after this call (so it shows the pose the robot is at now)."""
        import time

        from weldseam.errors import InputError
        from weldseam.graph.message import MessageError, decode, message_to_frame

        with self._cond:
            after = self._count
            deadline = time.monotonic() + timeout
            while self._count <= after:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise InputError(f"no camera frame on {self.key!r} for {timeout:g} s "
                                     "(is the camera node running? --camera-key, --connect)")
                self._cond.wait(left)
            _, payload = self._latest
        try:
            return message_to_frame(decode(payload, copy=True))
        except (MessageError, KeyError) as exc:
            raise InputError(f"{self.key}: not a depth frame ({exc})") from None

    def close(self) -> None:
        try:
            self._sub.undeclare()
        finally:
            self._session.close()


# --- fit -------------------------------------------------------------------------------------

def run_fit(args: argparse.Namespace) -> int:
    from weldseam.calib import FitOptions, calibrate, read_data
    from weldseam.fileio import write_json_atomic

    data = read_data(args.data)
    _persistent_jax_cache()
    options = FitOptions(seed=args.seed, train_fraction=args.train_fraction, val_fraction=args.val_fraction,
                         compare=not args.no_compare)
    from weldseam.errors import InputError

    try:
        model = calibrate(data, args.model, options)
    except InputError as exc:
        raise InputError(exc.message, args.data) from None
    model.save(args.out)
    split = model.meta["split"]
    print(f"{args.model} model fit on {len(split['train'])} poses (validation {len(split['val'])}, "
          f"held out {len(split['test'])}) -> {args.out}")
    rows = [_row("LevenbergMarquardt", model.meta["solver"], model.meta["heldout"])]
    if "comparison" in model.meta:
        rows.append(_row("NonlinearCG", model.meta["comparison"]["solver"], model.meta["comparison"]["heldout"]))
    print(_table(rows, truth=data.has_truth))
    if args.json:
        write_json_atomic(args.json, _figures(model, model.meta["heldout"], "test"))
    return 0


def _persistent_jax_cache() -> None:
    """Keep compiled solves on disk (``WELDSEAM_JAX_CACHE``, default ~/.cache/weldseam/jax).

    Compiling the LM solve is most of a fit's time on a CPU; the next fit of the
    same model kind on a dataset of the same size loads it instead. ``off`` disables it.
    """
    import os

    path = os.environ.get("WELDSEAM_JAX_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "weldseam", "jax")
    if path == "off":
        return
    import jax

    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return  # a read-only home: compile every time
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


# --- eval ------------------------------------------------------------------------------------

def run_eval(args: argparse.Namespace) -> int:
    from weldseam.calib import CalibrationModel, evaluate, load_model, params_from_json, read_data
    from weldseam.fileio import write_json_atomic

    model = load_model(args.model)
    data = read_data(args.data)
    result = evaluate(model, data)
    fig = result["figures"]
    where = "held-out test split" if result["split"] == "test" else "all samples (not the data it was fit to)"
    print(f"{model.kind} model {args.model} on {args.data}: {where}, {fig['n_test']} poses")
    rows = [_row("LevenbergMarquardt", model.meta.get("solver", {}), fig)]
    out = _figures(model, fig, result["split"])
    comp = model.meta.get("comparison")
    if comp:
        other = CalibrationModel(kind=model.kind, params=params_from_json(model.kind, comp["params"], model.hidden),
                                 norm=model.norm, hidden=model.hidden, meta=model.meta)
        cfig = evaluate(other, data)["figures"]
        rows.append(_row(comp["solver"].get("solver", "first-order"), comp["solver"], cfig))
        out["first_order"] = {"solver": comp["solver"], **{k: cfig[k] for k in ("rms_mm", "median_mm", "max_mm")},
                              **({"truth": cfig["truth"]} if "truth" in cfig else {})}
    print(_table(rows, truth=data.has_truth))
    if args.json:
        write_json_atomic(args.json, out)
    return 0


def _figures(model: Any, fig: dict[str, Any], split: str) -> dict[str, Any]:
    out = {"model": model.kind, "n_test": fig["n_test"], "rms_mm": fig["rms_mm"], "median_mm": fig["median_mm"],
           "max_mm": fig["max_mm"], "split": split, "rms_xyz_mm": fig.get("rms_xyz_mm"),
           "data_hash": model.meta.get("data", {}).get("hash"), "solver": model.meta.get("solver")}
    if "truth" in fig:
        out["truth"] = fig["truth"]
    return out


def _row(name: str, solver: dict[str, Any], fig: dict[str, Any]) -> list[str]:
    def mm(v: Any) -> str:
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"

    truth = fig.get("truth", {})
    return [name, mm(solver.get("train_rms_mm")), mm(solver.get("val_rms_mm")), mm(fig.get("rms_mm")),
            mm(fig.get("median_mm")), mm(fig.get("max_mm")), mm(truth.get("rms_mm")), mm(truth.get("max_mm")),
            f"{solver.get('stop', '-')}/{solver.get('result', '-')}", str(solver.get("steps", "-")),
            f"{solver.get('seconds', math.nan):.2f}"]


def _table(rows: list[list[str]], truth: bool) -> str:
    head = ["solver", "train rms", "val rms", "test rms", "median", "max", "truth rms", "truth max",
            "stop/result", "steps", "s"]
    if not truth:
        head, rows = head[:6] + head[8:], [r[:6] + r[8:] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(head, widths)))]
    for r in rows:
        lines.append("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))))
    lines.append("errors in mm" + ("; truth: against where the target really was" if truth else ""))
    return "\n".join(lines)

