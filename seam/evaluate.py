"""``weldseam eval``: render scenes with the simulator, run the pipeline, score it.

Scores are summed over the scenes of a family (micro-averages): precision =
sum TP / sum predicted points, recall = sum found / sum visible samples; path
RMS pools every path sample of every scene; max is the worst sample.

A scene *fails* when the pipeline gives no seam (``failures`` counts these) or
gives a *confident wrong* seam: status ``ok`` with a path RMS above
``WRONG_PATH_RMS_MM`` (a robot would weld the wrong place; ``confident_wrong``).
Every failed scene is listed in the row's ``failed_scenes`` (id, family, seed,
camera, profile, status, reason, path RMS, coverage, confidence), so a bad figure
can be traced to the scene that caused it and re-run with ``weldseam sim scene``
(the id is ``family/camera/profile/seed``).

Scenes are independent: ``jobs`` > 1 spreads them over that many worker
processes (each with its own extractor); the figures do not depend on it.
"""

from __future__ import annotations

import math
import sys
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np

from weldseam.seam.metrics import score_seam, torch_error_deg

WRONG_PATH_RMS_MM = 5.0  # a path this far from the joint misses it with any torch (issue 13)


@dataclass
class FamilyScore:
    family: str
    scenes: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    found: int = 0
    visible: int = 0
    failures: int = 0
    path_sq: float = 0.0
    path_n: int = 0
    path_max_mm: float = 0.0
    coverage: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    torch_deg: list[float] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    confident_wrong: int = 0
    failed_scenes: list[dict[str, Any]] = field(default_factory=list)

    def add(self, result, truth, focal: float, footprint: float | None = None, seed: int | None = None,
            camera: str | None = None, profile: str | None = None) -> None:
        self.add_record(scene_record(result, truth, focal, footprint, seed, camera, profile))

    def add_record(self, rec: dict[str, Any]) -> None:
        """Fold in one scene's :func:`scene_record`."""
        self.scenes += 1
        self.ms.append(rec["ms"])
        ok = rec["ok"]
        if not ok:
            self.failures += 1
            self.reasons.append(rec["reason"])
        self.tp += rec["tp"]
        self.fp += rec["fp"]
        self.fn += rec["fn"]
        self.visible += rec["n_visible"]
        self.found += rec["n_visible"] - rec["fn"]
        self.coverage.append(rec["coverage"])
        rms = rec["path_rms_mm"]
        if ok and rec["path_n"] and np.isfinite(rms):
            self.path_sq += (rms ** 2) * rec["path_n"]
            self.path_n += rec["path_n"]
            self.path_max_mm = max(self.path_max_mm, rec["path_max_mm"])
        if ok and rec.get("torch_deg") is not None:
            self.torch_deg.append(rec["torch_deg"])
        wrong = ok and not (rms <= WRONG_PATH_RMS_MM)
        self.confident_wrong += int(wrong)
        if wrong or not ok:
            seed, camera, profile = rec.get("seed"), rec.get("camera"), rec.get("profile")
            self.failed_scenes.append({
                "id": "/".join(str(x) for x in (self.family, camera, profile, seed) if x is not None), "family": self.family, "seed": seed,
                "camera": camera, "profile": profile, "status": rec["status"],
                "reason": rec["reason"] if not ok else f"path RMS above {WRONG_PATH_RMS_MM:g} mm",
                "path_rms_mm": round(rms, 2) if ok and np.isfinite(rms) else None,
                "coverage": round(rec["coverage"], 3), "confidence": round(rec["confidence"], 3)})

    def row(self) -> dict[str, Any]:
        pred = self.tp + self.fp
        precision = self.tp / pred if pred else 0.0
        recall = self.found / self.visible if self.visible else 0.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
        return {
            "family": self.family, "scenes": self.scenes, "tp": self.tp, "fp": self.fp, "fn": self.fn,
            "precision": round(precision, 4), "recall": round(recall, 4), "f1": round(f1, 4),
            "path_rms_mm": round(math.sqrt(self.path_sq / self.path_n), 3) if self.path_n else None,
            "path_max_mm": round(self.path_max_mm, 3) if self.path_n else None,
            "coverage": round(float(np.mean(self.coverage)), 4) if self.coverage else 0.0,
            "failures": self.failures,
            "ms_per_frame": round(float(np.median(self.ms)), 1) if self.ms else None,
            "torch_deg": round(float(np.median(self.torch_deg)), 2) if self.torch_deg else None,
            "reasons": sorted(set(r for r in self.reasons if r)),
            "confident_wrong": self.confident_wrong,
            "failed_scenes": list(self.failed_scenes),
        }


def scene_record(result, truth, focal: float, footprint: float | None = None, seed: int | None = None,
                 camera: str | None = None, profile: str | None = None) -> dict[str, Any]:
    """One scene's figures (plain numbers: they cross process boundaries)."""
    s = score_seam(result.seam_points, result.path, truth, focal, footprint)
    torch = torch_error_deg(result.path, getattr(result, "torch_dir", None), truth) if result.ok else None
    return {"seed": seed, "camera": camera, "profile": profile, "ok": bool(result.ok), "status": result.status,
            "reason": result.reason, "confidence": float(getattr(result, "confidence", 0.0)),
            "ms": float(result.timings_ms.get("total", float("nan"))), "tp": int(s.tp), "fp": int(s.fp),
            "fn": int(s.fn), "n_visible": int(s.n_visible), "coverage": float(s.coverage),
            "path_rms_mm": float(s.path_rms_mm), "path_max_mm": float(s.path_max_mm),
            "path_n": int(len(result.path)) if result.ok else 0, "torch_deg": torch}


_WORKER: dict[str, Any] = {}


def _score_scene(task: tuple) -> tuple[str, int, dict[str, Any]]:
    """Render and score one scene (in this process or a worker's); the extractor is kept per process."""
    from weldseam.cloud import Frame
    from weldseam.sim import render_scan, render_scene

    family, seed, camera, noise, params, device, input, scan, scene_kw = task
    key = (repr(params), device)
    if _WORKER.get("key") != key:
        from weldseam.seam.pipeline import SeamExtractor

        _WORKER.update(key=key, extractor=SeamExtractor(params, device=device))
    extractor = _WORKER["extractor"]
    profile = scene_kw.get("profile") or "classic"
    if input == "scan":
        sc = render_scan(family, seed=seed, camera=camera, noise=noise, **(scan or {}))
        result = extractor(Frame(points=sc.points, frame_id="world"))
        # Scored as a frame is: the tolerance grows with the sensor's pixel at its working height.
        rec = scene_record(result, sc.truth, 1.0, sc.truth.pixel_footprint_m, seed, camera, "classic")
    else:
        scene = render_scene(family, seed=seed, camera=camera, noise=noise, **scene_kw)
        frame = scene.frame
        result = extractor(frame)
        rec = scene_record(result, scene.truth, 0.5 * (frame.intrinsics.fx + frame.intrinsics.fy), None, seed,
                           camera, profile)
    return family, seed, rec


def evaluate(families: Iterable[str], count: int, seed: int, camera: str, noise: str | None,
             params=None, device: str = "cpu", progress: Callable[[str], None] | None = None,
             input: str = "frame", scan: dict[str, Any] | None = None, jobs: int = 1,
             **scene_kw: Any) -> list[dict[str, Any]]:
    """Score the pipeline per family. ``input``: ``frame`` (one organized camera frame per scene, as
    :func:`weldseam.sim.render_scene` gives, with ``scene_kw`` such as ``profile="wide"``) or ``scan``
    (a merged, unorganized world-frame scan per scene, :func:`weldseam.sim.render_scan` with the
    ``scan`` keywords: views, voxel, crop, ...). ``jobs`` worker processes share the scenes."""
    families = list(families)
    tasks = [(family, seed + k, camera, noise, params, device, input, scan, scene_kw)
             for family in families for k in range(count)]
    records: dict[str, dict[int, dict]] = {f: {} for f in families}

    def done(family: str, s: int, rec: dict) -> None:
        records[family][s] = rec
        if progress:
            n = sum(len(r) for r in records.values())
            progress(f"{n}/{len(tasks)} {family} seed {s}: {rec['status']} {rec['reason'] or ''}".rstrip())

    if jobs <= 1 or device != "cpu":
        for task in tasks:
            done(*_score_scene(task))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(jobs, len(tasks))) as pool:
            for out in pool.imap_unordered(_score_scene, tasks):
                done(*out)
    rows = []
    for family in families:  # in seed order, whatever order the workers finished in
        fs = FamilyScore(family)
        for s in sorted(records[family]):
            fs.add_record(records[family][s])
        rows.append(fs.row())
    return rows


PAPER_TABLE = {
    "paper_straight": (0.973, 0.907),
    "paper_inclined": (0.810, 0.895),
    "paper_curved": (0.770, 0.770),
}


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'family':<16} {'n':>3} {'TP':>6} {'FP':>5} {'FN':>5} {'prec':>6} {'recall':>6} {'F1':>6} "
            f"{'rms mm':>7} {'max mm':>7} {'cover':>6} {'fail':>4} {'wrong':>5} {'torch':>5} {'ms':>7}  paper P/R")
    lines = [head, "-" * len(head)]
    for r in rows:
        paper = PAPER_TABLE.get(r["family"])
        lines.append(
            f"{r['family']:<16} {r['scenes']:>3} {r['tp']:>6} {r['fp']:>5} {r['fn']:>5} {r['precision']:>6.3f} "
            f"{r['recall']:>6.3f} {r['f1']:>6.3f} {_f(r['path_rms_mm']):>7} {_f(r['path_max_mm']):>7} "
            f"{r['coverage']:>6.3f} {r['failures']:>4} {r.get('confident_wrong', 0):>5} {_f(r.get('torch_deg'), 1):>5} "
            f"{_f(r['ms_per_frame'], 1):>7}  "
            + (f"{paper[0]:.3f}/{paper[1]:.3f}" if paper else "-"))
    return "\n".join(lines)


def format_failures(rows: list[dict[str, Any]]) -> str:
    """One line per failed scene (no seam, or a confident wrong one); empty when none failed."""
    lines = []
    for r in rows:
        for f in r.get("failed_scenes", []):
            rms = "-" if f["path_rms_mm"] is None else f"{f['path_rms_mm']:.1f} mm"
            where = "/".join(str(f[k]) for k in ("camera", "profile") if f.get(k) is not None)
            lines.append(f"  {f['family']:<16} seed {f['seed']!s:>5}  {where:<15} {f['status']:<8} rms {rms:>9}  "
                         f"cover {f['coverage']:.2f}  conf {f['confidence']:.2f}  {f['reason']}")
    return ("failed scenes (no seam, or ok with path RMS > "
            f"{WRONG_PATH_RMS_MM:g} mm):\n" + "\n".join(lines)) if lines else ""


def totals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Scene counts over all rows: scenes, ok, without a seam, confident wrong."""
    scenes = sum(r["scenes"] for r in rows)
    failures = sum(r["failures"] for r in rows)
    return {"scenes": scenes, "ok": scenes - failures, "failures": failures,
            "confident_wrong": sum(r.get("confident_wrong", 0) for r in rows),
            "wrong_path_rms_mm": WRONG_PATH_RMS_MM}


def _f(v, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def stderr_progress(text: str) -> None:
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K" + text)
        sys.stderr.flush()
