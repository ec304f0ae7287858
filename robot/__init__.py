"""weldseam.robot: controller drivers and the simulated 5-DOF arm.

Every driver implements :class:`Controller` (Cartesian targets in, IK inside the
controller). ``open_controller(spec)`` builds one from a short spec string:

=========================== =================================================
``sim``                     simulated arm in this process, real-time clock
``sim:virtual``             simulated arm on a virtual clock (tests, batch runs)
``trio-modbus://HOST:PORT`` Trio Motion Coordinator over Modbus TCP (port 502)
=========================== =================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from weldseam.lazy import lazy_exports

# The names load on first use (PEP 562): ``weldseam --help`` imports ``weldseam.robot.cli``
# and with it this package, and must not pay for NumPy.
_EXPORTS = {
    "weldseam.robot.controller": ("Controller", "ControllerDisconnected", "ControllerError", "ControllerFault",
                                  "ControllerState", "ReachabilityError", "Target", "TargetStream", "as_target"),
    "weldseam.robot.kinematics": ("BRABO_LIKE", "Arm", "ArmGeometry", "IKFailure"),
    "weldseam.robot.motion": ("CartesianPlanner", "PlannerLimits"),
    "weldseam.robot.sim": ("SimArm", "SimController"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [*sorted(_WHERE), "open_controller"]

__getattr__, __dir__ = lazy_exports(__name__, _WHERE)

if TYPE_CHECKING:  # for type checkers and IDEs
    from weldseam.robot.controller import (  # noqa: F401
        Controller,
        ControllerDisconnected,
        ControllerError,
        ControllerFault,
        ControllerState,
        ReachabilityError,
        Target,
        TargetStream,
        as_target,
    )
    from weldseam.robot.kinematics import BRABO_LIKE, Arm, ArmGeometry, IKFailure  # noqa: F401
    from weldseam.robot.motion import CartesianPlanner, PlannerLimits  # noqa: F401
    from weldseam.robot.sim import SimArm, SimController  # noqa: F401


def open_controller(spec: str = "sim", **options) -> Controller:
    """Build (not yet connect) the controller named by ``spec`` (see module docstring).

    ``options`` go to the driver's constructor (e.g. ``seed``, ``repeatability_m``
    for the simulation, ``timeout`` for Modbus).
    """
    from weldseam.robot._factory import open_controller as _open

    return _open(spec, **options)
