"""What a cloud file holds, for ``weldseam info``."""

from __future__ import annotations

import os
from typing import Any

from weldseam.cloud.io import read_cloud


def describe_cloud(path: str | os.PathLike) -> dict[str, Any]:
    frame = read_cloud(path)
    info: dict[str, Any] = {
        "file": os.fspath(path),
        "format": frame.meta.get("format"),
        "encoding": frame.meta.get("encoding"),
        "points": frame.n_points,
        "organized": frame.organized,
        "width": frame.width,
        "height": frame.height,
        "valid_points": frame.n_valid,
        "fields": frame.meta.get("fields") or (["x", "y", "z"] + (["rgb"] if frame.colors is not None else [])),
        "color": frame.colors is not None,
    }
    b = frame.bounds()
    info["bounds_min"] = None if b is None else [round(float(v), 4) for v in b[0]]
    info["bounds_max"] = None if b is None else [round(float(v), 4) for v in b[1]]
    if "viewpoint" in frame.meta:
        info["viewpoint"] = [round(float(v), 6) for v in frame.meta["viewpoint"]]
    if frame.intrinsics is not None:
        info["intrinsics"] = {k: (round(v, 3) if isinstance(v, float) else v)
                              for k, v in frame.intrinsics.to_dict().items()}
    return info


def format_info(info: dict[str, Any]) -> str:
    lines = [f"{info['file']}"]
    layout = (f"organized {info['width']} x {info['height']}" if info["organized"] else "unorganized")
    lines.append(f"  format        {info['format']} ({info['encoding']})")
    lines.append(f"  points        {info['points']:,} ({layout})")
    pct = 100.0 * info["valid_points"] / max(1, info["points"])
    lines.append(f"  valid points  {info['valid_points']:,} ({pct:.1f} %)")
    lines.append(f"  fields        {' '.join(info['fields'])}")
    if info["bounds_min"] is not None:
        lo, hi = info["bounds_min"], info["bounds_max"]
        lines.append("  bounds (m)    " + "  ".join(f"{a} {l:+.3f}..{h:+.3f}" for a, l, h in zip("xyz", lo, hi)))
    if "viewpoint" in info:
        from weldseam.cloud.pcd import viewpoint_is_identity

        vp = info["viewpoint"]
        hint = ""
        if not info["organized"]:
            hint = (" (no sensor pose: extract views it over its support plane)" if viewpoint_is_identity(vp)
                    else " (the sensor's pose: extract views it from there)")
        lines.append(f"  viewpoint     {' '.join(f'{v:g}' for v in vp)}{hint}")
    if "intrinsics" in info:
        k = info["intrinsics"]
        lines.append(f"  intrinsics    fx {k['fx']} fy {k['fy']} cx {k['cx']} cy {k['cy']}"
                     + ("" if info["format"] in ("npz",) else " (estimated from the pixel grid)"))
    return "\n".join(lines)
