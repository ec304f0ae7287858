"""The bad inputs a hostile but fair user tried: each exits 2 with one line naming the file, no output left.

(Issue 15's list: one-point PCD, NPZ with wrong-typed metadata, binary and absurd parameter
files, output paths that are folders, devices or pipes, graphs with cycles, self-loops,
unbounded rates or port-less endpoints, node parameters wrong at load time, calibration
data in mm or with NaN, a replay that can publish nothing.)
"""

from __future__ import annotations

import json
import os
import stat

import numpy as np
import pytest

from weldseam.cli import main

ONE_POINT = ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
             "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n0.1 0.2 0.9\n")


def _one_error_line(capsys, *names: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert "internal error" not in err[0] and "Traceback" not in err[0]
    for name in names:
        assert name in err[0], (name, err[0])
    return err[0]


@pytest.fixture
def cloud(tmp_path):
    path = tmp_path / "one.pcd"
    path.write_text(ONE_POINT)
    return path


def test_a_one_point_ascii_pcd_is_read(cloud, capsys):
    assert main(["info", str(cloud)]) == 0
    assert "1" in capsys.readouterr().out


@pytest.mark.parametrize("extra", [
    {"stamp": np.array("yesterday")},
    {"frame_id": np.array([1.0, 2.0])},
    {"intrinsics": np.array(["fx", "fy", "cx", "cy"])},
    {"colors": np.array(["red"] * 10)},
])
def test_npz_with_wrong_typed_metadata_is_named(tmp_path, capsys, extra):
    path = tmp_path / "meta.npz"
    np.savez(path, points=np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32), **extra)
    assert main(["info", str(path)]) == 2
    _one_error_line(capsys, str(path), next(iter(extra)))


@pytest.mark.parametrize("text, key", [
    (None, "UTF-8"),
    ("[path]\nspacing = 0\n", "path.spacing"),
    ("[path]\nspacing = 1e-9\n", "path.spacing"),
    ("[interface]\nmax_normal_angle = 720\n", "interface.max_normal_angle"),
    ("[cluster]\nmin_part_fraction = 7\n", "cluster.min_part_fraction"),
    ("[interface]\nband = 10\n", "interface.band"),
    ("[path]\nsmoothing = 0\n", "path.smoothing"),
    ("[table]\nmax_iterations = 0\n", "table.max_iterations"),
])
def test_bad_parameter_files_fail_before_any_work(tmp_path, cloud, capsys, text, key):
    params = tmp_path / "p.toml"
    if text is None:
        params.write_bytes(bytes(range(256)))
    else:
        params.write_text(text)
    out = tmp_path / "r.json"
    assert main(["extract", str(cloud), "--out", str(out), "--params", str(params)]) == 2
    _one_error_line(capsys, str(params), key)
    assert not out.exists()


def test_output_paths_are_checked_before_the_work_and_nothing_is_left(tmp_path, cloud, capsys):
    out = tmp_path / "r.json"
    assert main(["extract", str(cloud), "--out", str(out), "--preview", str(tmp_path / "nowhere" / "p.png")]) == 2
    _one_error_line(capsys, "nowhere")
    assert not out.exists()                                  # the result is not written before the preview fails
    assert main(["extract", str(cloud), "--out", str(tmp_path)]) == 2
    _one_error_line(capsys, str(tmp_path), "folder")
    assert os.listdir(tmp_path) == ["one.pcd"]


def test_an_output_that_is_a_pipe_is_not_replaced(tmp_path, cloud, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert main(["extract", str(cloud), "--out", str(fifo)]) == 2
    _one_error_line(capsys, str(fifo), "not a regular file")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(os.listdir(tmp_path)) == ["one.pcd", "pipe"]     # no temporary file left


def test_atomic_writes_refuse_to_replace_a_special_file(tmp_path):
    from weldseam.errors import InputError
    from weldseam.fileio import write_json_atomic

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        write_json_atomic(fifo, {"a": 1})
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and os.listdir(tmp_path) == ["pipe"]


GRAPH_HEAD = '[graph]\nname = "g"\nprefix = "wstest/badgraph"\n\n'


@pytest.mark.parametrize("body, line, what", [
    ('[[nodes]]\nname = "a"\nnode = "relay"\ninputs.in = "b/out"\n\n'
     '[[nodes]]\nname = "b"\nnode = "relay"\ninputs.in = "a/out"\n', None, "cycle"),
    ('[[nodes]]\nname = "a"\nnode = "relay"\ninputs.in = "a/out"\n', 8, "self-loop"),
    ('[[nodes]]\nname = "cam"\nnode = "synthetic_source"\nparams = { rate_hz = 1e9 }\n'
     '[[nodes]]\nname = "sink"\nnode = "sink"\ninputs.in = "cam/frame"\n', 8, "rate_hz"),
    ('[zenoh]\nconnect = ["tcp/10.0.0.1"]\n[[nodes]]\nname = "cam"\nnode = "synthetic_source"\n', 6, "port"),
    ('[[nodes]]\nname = "robot"\nnode = "robot"\nparams = { speed = -0.01 }\n'
     'inputs.seam_robot = { key = "x/y/z", external = true }\ninputs.command = { key = "x/y/c", external = true }\n',
     8, "speed"),
    ('[[nodes]]\nname = "robot"\nnode = "robot"\nparams = { tick_hz = -5 }\n'
     'inputs.seam_robot = { key = "x/y/z", external = true }\ninputs.command = { key = "x/y/c", external = true }\n',
     8, "tick_hz"),
    ('[[nodes]]\nname = "cam"\nnode = "sim_camera"\nparams = { family = "teapot" }\n', 8, "teapot"),
    ('[[nodes]]\nname = "calib"\nnode = "calib_transform"\nparams = { model = "missing.json" }\n'
     'inputs.seam = { key = "x/y/z", external = true }\n', 8, "missing.json"),
])
def test_bad_graphs_fail_at_load_with_file_and_line(tmp_path, capsys, body, line, what):
    g = tmp_path / "g.toml"
    g.write_text(GRAPH_HEAD + body)
    assert main(["run", str(g), "--duration", "1"]) == 2
    text = _one_error_line(capsys, what)
    assert text.startswith(f"error: {g}:")
    if line is not None:
        assert text.startswith(f"error: {g}:{line}:"), text


def test_calibration_data_in_mm_or_with_nan_is_refused(tmp_path, capsys):
    rng = np.random.default_rng(0)
    samples = [{"camera_xyz": list(rng.normal(size=3)), "robot_xyz": list(rng.normal(size=3))} for _ in range(10)]
    mm = tmp_path / "mm.json"
    mm.write_text(json.dumps({"units": "mm", "samples": samples}))
    assert main(["calib", "fit", str(mm), "--model", "affine", "--out", str(tmp_path / "m.json")]) == 2
    _one_error_line(capsys, str(mm), "units")
    samples[3]["camera_xyz"][1] = None            # JSON has no NaN: a null is what a NaN becomes
    nan = tmp_path / "nan.json"
    nan.write_text(json.dumps({"units": "m", "samples": samples}))
    assert main(["calib", "fit", str(nan), "--model", "affine", "--out", str(tmp_path / "m.json")]) == 2
    _one_error_line(capsys, str(nan), "sample 3")
    assert not (tmp_path / "m.json").exists()


def test_replay_of_a_corrupt_recording_publishes_nothing_and_exits_2(tmp_path, capsys):
    from pathlib import Path

    from graph_support import free_port

    data = bytearray((Path(__file__).resolve().parents[1] / "recordings" / "paper_straight.mcap").read_bytes())
    for i in range(len(data) // 4, 3 * len(data) // 4, 97):
        data[i] ^= 0x5A                                   # the compressed chunks no longer decompress
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    out = tmp_path / "replay.json"
    assert main(["replay", str(bad), "--listen", f"tcp/127.0.0.1:{free_port()}", "--wait", "0",
                 "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"error: {bad}: nothing to replay") and "Traceback" not in "\n".join(err)
    assert not out.exists()
