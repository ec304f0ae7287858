"""``weldseam bench`` as an outside harness calls it (CONTRACTS.md section 2)."""

from __future__ import annotations

import json

from helpers import run_cli

FIELDS = {"stage", "cloud", "n_points", "device", "repeat", "ms_median", "ms_min", "ms_max", "out_size"}


def test_bench_on_a_kinect_cloud_writes_the_contract_json(tmp_path, kinect_clouds):
    out = tmp_path / "bench.json"
    cloud = str(kinect_clouds[0])
    r = run_cli("bench", "--cloud", cloud, "--stage", "voxel", "--stage", "normals", "--stage", "edges",
                "--repeat", "2", "--json", out)
    assert r.returncode == 0, r.stderr
    rows = json.loads(out.read_text())
    assert [row["stage"] for row in rows] == ["voxel", "normals", "edges"]
    for row in rows:
        assert FIELDS <= set(row)
        assert row["cloud"] == cloud and row["device"] == "cpu" and row["repeat"] == 2
        assert row["n_points"] == 640 * 480
        assert 0 < row["ms_min"] <= row["ms_median"] <= row["ms_max"]
        assert row["out_size"] > 0
    assert "voxel" in r.stdout and "median ms" in r.stdout
    assert "bench: voxel on" in r.stderr  # progress per stage


def test_bench_skips_organized_stages_on_unorganized_clouds(tmp_path):
    import numpy as np

    from weldseam.cloud import Frame, write_cloud

    path = tmp_path / "flat.ply"
    pts = (np.random.default_rng(0).random((5000, 3)) * 0.05).astype(np.float32)
    write_cloud(path, Frame(points=pts))
    out = tmp_path / "b.json"
    r = run_cli("bench", "--cloud", path, "--stage", "normals", "--stage", "cluster", "--repeat", "1",
                "--json", out)
    assert r.returncode == 0, r.stderr
    rows = json.loads(out.read_text())
    assert [row["stage"] for row in rows] == ["cluster"]
    assert "normals" in r.stdout and "skipped" in r.stdout
    assert rows[0]["n_points"] < 5000  # the voxelized cloud


def test_bench_bad_file_is_one_error_line(tmp_path):
    bad = tmp_path / "bad.pcd"
    bad.write_text("VERSION 0.7\nFIELDS x y\nnonsense\n")
    r = run_cli("bench", "--cloud", bad, "--stage", "voxel")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("error:") and str(bad) in lines[-1]
    assert "Traceback" not in r.stderr


def test_bench_rejects_unknown_stage():
    r = run_cli("bench", "--stage", "teleport")
    assert r.returncode == 2 and r.stderr.startswith("error:")


def test_bench_extract_reports_the_frame_costs(tmp_path):
    scene = tmp_path / "scene.pcd"
    r = run_cli("sim", "scene", "--family", "paper_straight", "--seed", "3", "--out", scene)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "extract.json"
    r = run_cli("bench", "--cloud", scene, "--stage", "extract", "--repeat", "3", "--json", out)
    assert r.returncode == 0, r.stderr
    (row,) = json.loads(out.read_text())
    assert FIELDS | {"ms_p90", "stages_ms", "host_syncs", "allocations_after_warmup", "launches"} <= set(row)
    assert row["stage"] == "extract" and row["n_points"] == 512 * 424 and row["status"] == "ok"
    assert row["ms_min"] <= row["ms_median"] <= row["ms_p90"] <= row["ms_max"]
    # The stages the pipeline ran, each timed within the frame: no stage's median exceeds the frame's
    # (each frame's stage time is at most that frame's time, so every order statistic is too; the sum
    # of the stages' medians is not bounded so, and failed once under load).
    assert {"flying_pixels", "support_plane", "roi", "normals", "edges", "parts", "interface", "path"} <= set(
        row["stages_ms"])
    assert max(row["stages_ms"].values()) <= row["ms_median"]
    # Buffers are kept between frames: a warm frame allocates nothing on the device.
    assert row["allocations_after_warmup"] == 0
    assert row["launches"] > 10 and row["host_syncs"] > 0
    assert row["out_size"] > 0
