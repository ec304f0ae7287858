"""Tabulates docs/bench/pcl/run.sh's rounds: per (stage, cloud) the lowest of the rounds' medians."""

import glob
import json
import os
import sys


def rows(path: str) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()] if path.endswith(".jsonl") else json.load(f)


def best(pattern: str) -> dict[tuple[str, str], dict]:
    out: dict[tuple[str, str], dict] = {}
    for path in sorted(glob.glob(pattern)):
        for r in rows(path):
            key = (r["stage"], os.path.basename(r["cloud"]).removesuffix(".pcd"))
            if key not in out or r["ms_median"] < out[key]["ms_median"]:
                out[key] = r
    return out


def main(out: str) -> None:
    pcl, ws = best(f"{out}/pcl_stages_*.jsonl"), best(f"{out}/weldseam_stages_*.json")
    print("| stage | cloud | points | PCL 1.13 ms | weldseam ms | weldseam / PCL speed |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for (stage, cloud), p in pcl.items():
        w = ws.get((stage, cloud))
        if w:
            print(f"| {stage} | {cloud} | {p['n_points']} | {p['ms_median']:.1f} | {w['ms_median']:.1f} | "
                  f"{p['ms_median'] / w['ms_median']:.1f}x |")
    pcl, ws = best(f"{out}/pcl_paper_*.jsonl"), best(f"{out}/weldseam_extract_*.json")
    print()
    print("| frame | paper's pipeline on PCL ms | of which normals + edges | weldseam extract ms | speed-up |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for (_, cloud), p in pcl.items():
        w = ws.get(("extract", cloud))
        if w:
            branch2 = p["stages_ms"].get("normals", 0) + p["stages_ms"].get("edges", 0)
            print(f"| {cloud} | {p['ms_median']:.0f} | {branch2:.0f} | {w['ms_median']:.1f} | "
                  f"{p['ms_median'] / w['ms_median']:.1f}x |")


if __name__ == "__main__":
    main(sys.argv[1])
