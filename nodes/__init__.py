"""weldseam.nodes: the graph's nodes, one module each.

``BUILTIN_NODES`` maps the name a graph file uses (``node = "relay"``) to the
node class as ``"module:Class"``; it is imported lazily, so listing a node here
costs nothing until a graph uses it. Add a node with a one-line entry.
"""

BUILTIN_NODES: dict[str, str] = {
    # generic utility nodes (graph runtime)
    "synthetic_source": "weldseam.nodes.synthetic:SyntheticSource",
    "sequence_source": "weldseam.nodes.synthetic:SequenceSource",
    "relay": "weldseam.nodes.relay:Relay",
    "sink": "weldseam.nodes.sink:Sink",
    "motion_gate": "weldseam.nodes.motion_gate:MotionGate",
    "seam": "weldseam.nodes.seam:SeamNode",                         # frames -> seam path (the pipeline)
    "calib_transform": "weldseam.nodes.transform:CalibTransform",   # camera -> robot_base (calibration)
    "robot": "weldseam.nodes.robot:RobotNode",                      # seam in robot frame -> controller moves
    "replay": "weldseam.nodes.replay:Replay",                       # a camera that plays an MCAP recording
    "oak_camera": "weldseam.nodes.oak:OakCamera",                   # Luxonis OAK stereo camera (depthai 3)
    "sim_camera": "weldseam.nodes.sim_camera:SimCamera",            # the simulator as a camera (+ ground truth)
    "track_score": "weldseam.nodes.track_score:TrackScore",         # torch tip vs the true seam (simulation)
    "recorder": "weldseam.nodes.recorder:Recorder",                 # inputs -> MCAP (as weldseam record)
    "foxglove_bridge": "weldseam.nodes.foxglove_bridge:FoxgloveBridge",  # inputs -> Foxglove WebSocket
    "ros2_topics": "weldseam.nodes.ros2_topics:Ros2Topics",         # inputs -> ROS 2 topics (rmw_zenoh), ROS commands in
}
