"""`weldseam run` with no graph: the bundled cell (sim camera -> seam -> calibration -> robot), stopped by Ctrl-C."""

from __future__ import annotations

import json
import signal
import sys

from graph_support import Proc

NODE_KEYS = {"rate_hz", "latency_ms_p50", "latency_ms_p99", "drops", "restarts"}


def test_default_cell_traces_the_seam_and_ctrl_c_prints_the_summary(tmp_path):
    out = tmp_path / "summary.json"
    run = Proc([sys.executable, "-m", "weldseam", "run", "--json", str(out)])
    try:
        # the robot reaches the seam only after frames went through seam pipeline and calibration
        run.wait_line(r"\[score\] trace started", timeout=180)
        run.proc.send_signal(signal.SIGINT)
        rc = run.wait(60)
    finally:
        run.kill()
    assert rc == 0, "\n".join(run.err[-30:])
    assert any(line.startswith("summary after") for line in run.out)
    assert any("rate Hz" in line for line in run.out)
    assert not any("Traceback" in line for line in run.err)
    s = json.loads(out.read_text())
    assert set(s["nodes"]) == {"camera", "seam", "calib", "robot", "score"}
    for name, node in s["nodes"].items():
        assert NODE_KEYS <= set(node), name
        assert node["restarts"] == 0, name
    assert s["seams"] >= 3 and s["commands"] >= 1            # track mode starts after three seams
    assert s["nodes"]["camera"]["sent"]["frame"] >= s["seams"]
    # frame capture -> robot command: at least the seam pipeline's time, which is not zero
    assert 0 < s["end_to_end_ms_p50"] <= s["end_to_end_ms_p99"]
    tracking = s["tracking"]
    assert {"rms_mm", "max_mm", "speed_mm_s"} <= set(tracking)
    assert tracking["speed_mm_s"] == 0.0                      # the default workpiece lies still
    # a hold (a seam late on this loaded host, 0.3 s) pauses the trace; it is no fault
    assert tracking["phase"] in ("trace", "retreat", "idle", "held")
    robot = s["nodes"]["robot"]["extra"]["robot"]
    if robot["phase"] == "held":
        assert "no fresh seam" in robot["fault"] or "reported down" in robot["fault"], robot
    else:
        assert robot["fault"] is None, robot
