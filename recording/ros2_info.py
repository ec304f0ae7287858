"""What a rosbag2 bag holds, for ``weldseam info BAG`` (an MCAP file or a bag folder)."""

from __future__ import annotations

import os
from typing import Any

from weldseam.errors import InputError
from weldseam.recording.info import describe_recording
from weldseam.recording.ros2_bag import Ros2Bag
from weldseam.recording.ros2_frames import frame_topics, iter_bag_frames


def describe_bag(path: str | os.PathLike) -> dict[str, Any]:
    """Topics (ROS type, count, rate), duration, completeness, and for each frame topic
    the size of its first frame. JSON keys follow ``describe_recording``'s."""
    path = os.fspath(path)
    bag = Ros2Bag(path)
    files = []
    channels: dict[str, dict[str, Any]] = {}
    if bag.storage == "mcap":
        for f in bag.files:
            d = describe_recording(f)
            files.append({k: d.get(k) for k in ("file", "size_bytes", "profile", "library", "complete", "messages",
                                                "start_ns", "end_ns", "stopped_at") if k in d})
            for ch in d["channels"]:
                e = channels.setdefault(ch["topic"], {"topic": ch["topic"], "type": ch["schema"],
                                                      "message_encoding": ch["message_encoding"], "messages": 0,
                                                      "rate_hz": ch["rate_hz"]})
                e["messages"] += ch["messages"]
    else:
        counts = {t["name"]: t for t in _sqlite_topics(bag)}
        for topic, msgtype in bag.topics().items():
            channels[topic] = {"topic": topic, "type": msgtype, "message_encoding": "cdr",
                               "messages": int(counts.get(topic, {}).get("count", 0)), "rate_hz": None}
        files = [{"file": f, "size_bytes": os.path.getsize(f), "complete": True} for f in bag.files]
    starts = [f["start_ns"] for f in files if f.get("start_ns") is not None]
    ends = [f["end_ns"] for f in files if f.get("end_ns") is not None]
    frames = {}
    for topic in frame_topics(bag):
        try:
            first = next(iter_bag_frames(bag, topic), None)
        except InputError as exc:  # info reports a frame it cannot read rather than failing
            frames[topic] = {"error": exc.message}
            continue
        if first is not None:
            frames[topic] = _frame_summary(first[2])
    info: dict[str, Any] = {
        "file": path,
        "format": "rosbag2",
        "storage": bag.storage,
        "folder": os.path.isdir(path),
        "ros_distro": (bag.metadata or {}).get("ros_distro"),
        "complete": all(f.get("complete") for f in files),
        "messages": sum(e["messages"] for e in channels.values()),
        "start_ns": min(starts) if starts else None,
        "end_ns": max(ends) if ends else None,
        "duration_s": round((max(ends) - min(starts)) / 1e9, 6) if starts and ends else 0.0,
        "files": files,
        "topics": sorted(channels.values(), key=lambda e: e["topic"]),
        "frame_topics": frames,
    }
    return info


def _sqlite_topics(bag: Ros2Bag) -> list[dict[str, Any]]:
    return [{"name": t["topic_metadata"]["name"], "count": t.get("message_count", 0)}
            for t in (bag.metadata or {}).get("topics_with_message_count") or []]


def _frame_summary(frame) -> dict[str, Any]:
    return {"encoding": frame.meta.get("encoding"), "organized": frame.organized, "width": frame.width,
            "height": frame.height, "points": frame.n_points, "valid_points": frame.n_valid,
            "fields": frame.meta.get("fields"), "camera_info_topic": frame.meta.get("camera_info_topic"),
            "frame_id": frame.frame_id}


def format_bag(info: dict[str, Any]) -> str:
    kind = f"rosbag2 {'folder' if info['folder'] else 'MCAP file'} ({info['storage']})"
    lines = [info["file"], f"  format        {kind}" + (f", {info['ros_distro']}" if info.get("ros_distro") else "")]
    state = "complete" if info["complete"] else "readable only in part"
    lines.append(f"  state         {state}")
    for f in info["files"]:
        if f.get("stopped_at"):
            s = f["stopped_at"]
            where = f"at byte {s['offset']:,}" if s.get("offset") is not None else "early"
            lines.append(f"  stopped       {os.path.basename(f['file'])} {where} ({s['reason']})")
    lines.append(f"  messages      {info['messages']:,} in {info['duration_s']:.1f} s")
    rows = [(t["topic"], t["type"], f"{t['messages']:,}",
             "" if t["rate_hz"] is None else f"{t['rate_hz']:g} Hz") for t in info["topics"]]
    if rows:
        widths = [max(len(r[i]) for r in rows) for i in range(4)]
        lines.append("  topics (* = frames weldseam reads)")
        for r in rows:
            mark = "*" if r[0] in info["frame_topics"] else " "
            lines.append(f"   {mark} " + "  ".join(c.rjust(w) if i == 2 else c.ljust(w)
                                             for i, (c, w) in enumerate(zip(r, widths))).rstrip())
    for topic, fr in info["frame_topics"].items():
        if "error" in fr:
            lines.append(f"  frames        {topic}: unreadable ({fr['error']})")
            continue
        layout = f"organized {fr['width']} x {fr['height']}" if fr["organized"] else f"{fr['points']:,} points"
        extra = f", intrinsics from {fr['camera_info_topic']}" if fr.get("camera_info_topic") else ""
        lines.append(f"  frames        {topic}: {fr['encoding']}, {layout}, {fr['valid_points']:,} valid{extra}")
    if not info["frame_topics"]:
        lines.append("  frames        none (no PointCloud2 or depth Image topic)")
    return "\n".join(lines)

