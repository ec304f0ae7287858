"""``weldseam eval``: render scenes with the simulator, run the pipeline, score it.

Scores are summed over the scenes of a family (micro-averages): precision =
sum TP / sum predicted points, recall = sum found / sum visible samples; path
RMS pools every path sample of every scene; max is the worst sample.

A scene *fails* when the pipeline gives no seam (``failures`` counts these) or
gives a *confident wrong* seam: status ``ok`` with a path RMS above
``WRONG_PATH_RMS_MM`` (a robot would weld the wrong place; ``confident_wrong``).
Every failed scene is listed in the row's ``failed_scenes`` (family, seed,
status, reason, path RMS, coverage, confidence), so a bad figure can be traced to
the scene that caused it and re-run with ``weldseam sim scene``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np

from weldseam.seam.metrics import score_seam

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
    reasons: list[str] = field(default_factory=list)
    confident_wrong: int = 0
    failed_scenes: list[dict[str, Any]] = field(default_factory=list)

    def add(self, result, truth, focal: float, footprint: float | None = None, seed: int | None = None) -> None:
        self.scenes += 1
        self.ms.append(result.timings_ms.get("total", float("nan")))
        if not result.ok:
            self.failures += 1
            self.reasons.append(result.reason)
        s = score_seam(result.seam_points, result.path, truth, focal, footprint)
        self.tp += s.tp
        self.fp += s.fp
        self.fn += s.fn
        self.visible += s.n_visible
        self.found += s.n_visible - s.fn
        self.coverage.append(s.coverage)
        if result.ok and len(result.path) and np.isfinite(s.path_rms_mm):
            n = len(result.path)
            self.path_sq += (s.path_rms_mm ** 2) * n
            self.path_n += n
            self.path_max_mm = max(self.path_max_mm, s.path_max_mm)
        wrong = result.ok and not (s.path_rms_mm <= WRONG_PATH_RMS_MM)
        self.confident_wrong += int(wrong)
        if wrong or not result.ok:
            rms = s.path_rms_mm if result.ok and np.isfinite(s.path_rms_mm) else None
            self.failed_scenes.append({
                "family": self.family, "seed": seed, "status": result.status,
                "reason": result.reason if not result.ok else f"path RMS above {WRONG_PATH_RMS_MM:g} mm",
                "path_rms_mm": None if rms is None else round(rms, 2), "coverage": round(s.coverage, 3),
                "confidence": round(float(getattr(result, "confidence", 0.0)), 3)})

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
            "reasons": sorted(set(r for r in self.reasons if r)),
            "confident_wrong": self.confident_wrong,
            "failed_scenes": list(self.failed_scenes),
        }


def evaluate(families: Iterable[str], count: int, seed: int, camera: str, noise: str | None,
             params=None, device: str = "cpu", progress: Callable[[str], None] | None = None,
             input: str = "frame", scan: dict[str, Any] | None = None, **scene_kw: Any) -> list[dict[str, Any]]:
    """Score the pipeline per family. ``input``: ``frame`` (one organized camera frame per scene, as
    :func:`weldseam.sim.render_scene` gives) or ``scan`` (a merged, unorganized world-frame scan per
    scene, :func:`weldseam.sim.render_scan` with the ``scan`` keywords: views, voxel, crop, ...)."""
    from weldseam.cloud import Frame
    from weldseam.seam.pipeline import SeamExtractor
    from weldseam.sim import render_scan, render_scene

    extractor = SeamExtractor(params, device=device)
    rows = []
    for family in families:
        fs = FamilyScore(family)
        for k in range(count):
            if input == "scan":
                sc = render_scan(family, seed=seed + k, camera=camera, noise=noise, **(scan or {}))
                result = extractor(Frame(points=sc.points, frame_id="world"))
                # Scored as a frame is: the tolerance grows with the sensor's pixel at its working height.
                fs.add(result, sc.truth, 1.0, footprint=sc.truth.pixel_footprint_m, seed=seed + k)
            else:
                scene = render_scene(family, seed=seed + k, camera=camera, noise=noise, **scene_kw)
                frame = scene.frame
                focal = 0.5 * (frame.intrinsics.fx + frame.intrinsics.fy)
                result = extractor(frame)
                fs.add(result, scene.truth, focal, seed=seed + k)
            if progress:
                progress(f"{family} {k + 1}/{count}: {result.status} {result.reason}".rstrip())
        rows.append(fs.row())
    return rows


PAPER_TABLE = {
    "paper_straight": (0.973, 0.907),
    "paper_inclined": (0.810, 0.895),
    "paper_curved": (0.770, 0.770),
}


def format_table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'family':<16} {'n':>3} {'TP':>6} {'FP':>5} {'FN':>5} {'prec':>6} {'recall':>6} {'F1':>6} "
            f"{'rms mm':>7} {'max mm':>7} {'cover':>6} {'fail':>4} {'wrong':>5} {'ms':>7}  paper P/R")
    lines = [head, "-" * len(head)]
    for r in rows:
        paper = PAPER_TABLE.get(r["family"])
        lines.append(
            f"{r['family']:<16} {r['scenes']:>3} {r['tp']:>6} {r['fp']:>5} {r['fn']:>5} {r['precision']:>6.3f} "
            f"{r['recall']:>6.3f} {r['f1']:>6.3f} {_f(r['path_rms_mm']):>7} {_f(r['path_max_mm']):>7} "
            f"{r['coverage']:>6.3f} {r['failures']:>4} {r.get('confident_wrong', 0):>5} {_f(r['ms_per_frame'], 1):>7}  "
            + (f"{paper[0]:.3f}/{paper[1]:.3f}" if paper else "-"))
    return "\n".join(lines)


def format_failures(rows: list[dict[str, Any]]) -> str:
    """One line per failed scene (no seam, or a confident wrong one); empty when none failed."""
    lines = []
    for r in rows:
        for f in r.get("failed_scenes", []):
            rms = "-" if f["path_rms_mm"] is None else f"{f['path_rms_mm']:.1f} mm"
            lines.append(f"  {f['family']:<16} seed {f['seed']!s:>5}  {f['status']:<8} rms {rms:>9}  "
                         f"cover {f['coverage']:.2f}  conf {f['confidence']:.2f}  {f['reason']}")
    return ("failed scenes (no seam, or ok with path RMS > "
            f"{WRONG_PATH_RMS_MM:g} mm):\n" + "\n".join(lines)) if lines else ""


def _f(v, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def stderr_progress(text: str) -> None:
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K" + text)
        sys.stderr.flush()
