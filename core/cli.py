"""The ``weldseam`` command line: one entry point, one subcommand per job.

Each subsystem registers its own subcommands from a small ``cli`` module (the
commands that span several packages: from :mod:`weldseam.apps`) that imports
nothing heavy at import time (Warp, JAX and Zenoh load inside the
handlers), so ``weldseam --help`` stays instant.
"""

from __future__ import annotations

import importlib
from typing import Sequence

from weldseam import __version__
from weldseam.command import ArgumentParser, run_command

__all__ = ["ArgumentParser", "build_parser", "main"]  # ArgumentParser: its old address

# Modules that provide ``register(subparsers)``, in the order ``--help`` lists them.
COMMAND_MODULES = (
    "weldseam.apps.info",        # info
    "weldseam.sim.cli",          # sim
    "weldseam.seam.cli",         # extract, eval
    "weldseam.apps.bench",       # bench
    "weldseam.apps.run",         # run, router
    "weldseam.apps.track",       # track
    "weldseam.recording.cli",    # record, replay
    "weldseam.apps.calib",       # calib
    "weldseam.robot.cli",        # controller-sim
    "weldseam.nodes.cli",        # cameras
)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="weldseam",
        description="Find the weld seam in depth-camera point clouds and drive a robot along it.",
    )
    parser.add_argument("--version", action="version", version=f"weldseam {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # subsystem not installed in this build
        module.register(sub)
    return parser


#: options that name an output file, in every command that has them; they are checked before
#: the command does any work, so a bad output path never costs a run or leaves half the outputs
OUTPUT_OPTIONS = ("out", "json", "preview", "plot")
#: commands whose --out is a folder they create
FOLDER_OUTPUTS = {("sim", "sequence")}


def check_outputs(args) -> None:
    from weldseam.fileio import check_output_path

    command = (getattr(args, "command", None), getattr(args, "sim_command", None))
    for name in OUTPUT_OPTIONS:
        value = getattr(args, name, None)
        if not isinstance(value, str) or (name == "out" and command in FOLDER_OUTPUTS):
            continue
        check_output_path(value)


def check_params_file(args) -> None:
    """The seam pipeline's parameter file (extract, eval): read and range-checked before any work."""
    if getattr(args, "command", None) in ("extract", "eval") and isinstance(getattr(args, "params", None), str):
        from weldseam.param_ranges import load_checked_seam_params

        load_checked_seam_params(args.params)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2

    def handler() -> int | None:
        check_outputs(args)
        check_params_file(args)
        return args.func(args)

    return run_command(handler)
