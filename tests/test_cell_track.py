"""`weldseam track --sim`: the contract JSON from a short run of the whole cell."""

from __future__ import annotations

import json
import math

from helpers import run_cli
from weldseam.apps.track import CONTRACT_KEYS


def test_track_sim_writes_the_contract_figures_and_a_plot(tmp_path):
    out, png = tmp_path / "track.json", tmp_path / "track.png"
    # a small cylinder (85 mm of seam in view): the run ends when the trace is done (--duration: a bound)
    r = run_cli("track", "--sim", "--inproc", "--family", "paper_straight", "--seed", "0", "--fps", "5",
                "--duration", "120", "--json", out, "--plot", png, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    f = json.loads(out.read_text())
    assert set(CONTRACT_KEYS) <= set(f)
    assert f["speed_mm_s"] == 0.0
    assert f["frames"] > 0 and 0 <= f["dropped"] < f["frames"]
    assert f["seams"] >= 3 and f["commands"] >= 1
    assert f["samples"] > 0
    assert math.isfinite(f["rms_mm"]) and 0 < f["rms_mm"] <= f["max_mm"] < 100
    assert math.isfinite(f["seam_rms_mm"]) and 0 < f["seam_rms_mm"] < 100     # the perception's share
    assert 0 <= f["coverage"] <= 1
    assert 0 < f["latency_ms_p50"] <= f["latency_ms_p99"]
    assert f["traces_done"] == 1 and f["robot_fault"] is None
    assert "torch vs true seam: rms" in r.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
