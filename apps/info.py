"""``weldseam info FILE``."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="what a cloud (PCD, PLY, NPZ), recording (MCAP) or ROS 2 bag holds",
                       description="Print what a cloud (PCD, PLY, NPZ), recording (MCAP) or rosbag2 bag "
                                   "(MCAP file or bag folder) holds.")
    p.add_argument("file", help="cloud or recording")
    p.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    p.set_defaults(func=run_info)


def run_info(args: argparse.Namespace) -> int:
    from weldseam.cloud.io import sniff

    kind = sniff(args.file)
    if kind == "rosbag2" or (kind == "mcap" and _is_ros2_bag(args.file)):
        from weldseam.recording.ros2_info import describe_bag, format_bag

        info = describe_bag(args.file)
        text = format_bag(info)
    elif kind == "mcap":
        from weldseam.recording.info import describe_recording, format_recording

        info = describe_recording(args.file)
        text = format_recording(info)
    else:
        from weldseam.cloud.info import describe_cloud, format_info

        info = describe_cloud(args.file)
        text = format_info(info)
    print(text)
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, info)
    return 0


def _is_ros2_bag(path: str) -> bool:
    from weldseam.recording.ros2_bag import is_ros2_bag

    return is_ros2_bag(path)
