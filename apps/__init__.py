"""weldseam.apps: the commands that span several packages (the application layer).

Each module registers ``weldseam`` subcommands and wires the packages below it
together: ``info`` (clouds and recordings), ``bench`` (kernels, the seam
pipeline, the graph), ``run``/``router`` (a cell and its live view), ``track``
(the whole simulated cell), ``calib`` (collection on a real or simulated cell).
Nothing below imports them (docs/architecture.md); like every command module they
import nothing heavy at import time, so ``weldseam --help`` stays instant.
"""
