"""The simulated welding cell's frames: where the robot and the camera stand in the simulator's world.

The simulator's world (``weldseam.sim``): table top at z = 0, z up, the table
centred on the origin, the workpiece within 10 cm of the centre. The cell puts:

* the **robot base** on the table top, 0.45 m from the table centre along world -x,
  its axes parallel to the world's (robot x points at the table centre, z up), so
  the workpiece sits about 0.45 m in front of the arm, where a vertical torch is
  reachable (0.10-0.70 m, ``docs/robot.md``):
  ``p_robot = p_world + (0.45, 0, 0)``;
* the **camera** where the simulated calibration cell mounts it
  (``weldseam calib collect --sim``: :class:`weldseam.calib.SimCell` defaults),
  1.10 m above the table at robot (0.45, -0.30, 1.10) m, looking at robot
  (0.45, 0.05, 0.20) m: world (0, -0.30, 1.10) looking at (0, 0.05, 0.20).

So the true camera -> robot transform is ``world_to_robot_base() @ camera_to_world()``,
which is exactly the pose the bundled calibration (``graph/cells/sim_calibration.json``)
was collected with; ``tests/test_cell_frames.py`` checks both.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CAMERA_LOOK_AT_ROBOT", "CAMERA_POSITION_ROBOT", "ROBOT_BASE_IN_WORLD", "camera_to_robot",
           "camera_to_world", "robot_base_to_world", "world_to_robot_base"]

#: robot base origin in the world frame, m (axes parallel to the world's)
ROBOT_BASE_IN_WORLD = (-0.45, 0.0, 0.0)
#: the camera's position and aim point in the robot base frame, m (the calibration cell's mount)
CAMERA_POSITION_ROBOT = (0.45, -0.30, 1.10)
CAMERA_LOOK_AT_ROBOT = (0.45, 0.05, 0.20)


def robot_base_to_world() -> np.ndarray:
    """4 x 4: robot base coordinates -> world coordinates."""
    T = np.eye(4)
    T[:3, 3] = ROBOT_BASE_IN_WORLD
    return T


def world_to_robot_base() -> np.ndarray:
    """4 x 4: world coordinates -> robot base coordinates."""
    T = np.eye(4)
    T[:3, 3] = -np.asarray(ROBOT_BASE_IN_WORLD, dtype=np.float64)
    return T


def camera_to_robot() -> np.ndarray:
    """4 x 4: the camera's true pose in the robot base frame (OpenCV camera axes)."""
    from weldseam.sim import look_at

    return look_at(np.asarray(CAMERA_POSITION_ROBOT, dtype=np.float64),
                   np.asarray(CAMERA_LOOK_AT_ROBOT, dtype=np.float64))


def camera_to_world() -> np.ndarray:
    """4 x 4: the camera's pose in the simulator's world (what the sim camera node mounts)."""
    return robot_base_to_world() @ camera_to_robot()
