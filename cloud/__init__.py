"""Frames, camera intrinsics and cloud files (PCD, PLY, NPZ)."""

from weldseam.cloud.frame import CameraIntrinsics, Frame, depth_to_points, points_to_depth
from weldseam.cloud.io import read_cloud, register_reader, sniff, write_cloud

__all__ = ["CameraIntrinsics", "Frame", "depth_to_points", "points_to_depth", "read_cloud", "register_reader", "sniff",
           "write_cloud"]
