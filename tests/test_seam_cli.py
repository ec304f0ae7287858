"""`weldseam extract` and `weldseam eval` as users call them (CONTRACTS.md section 1)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from weldseam.cli import main

from helpers import REPO, run_cli


@pytest.fixture(scope="module")
def scene_pcd(tmp_path_factory):
    from weldseam.sim import render_scene, save_scene

    out = tmp_path_factory.mktemp("scene") / "plates.pcd"
    save_scene(render_scene("plates_straight", seed=2), out)
    return out


def test_extract_writes_the_contract_json(scene_pcd, tmp_path, capsys):
    out = tmp_path / "result.json"
    assert main(["extract", str(scene_pcd), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["status"] == "ok"
    assert result["frame_id"] == "camera"
    assert len(result["seam_points"]) > 20 and len(result["path"]) > 50
    assert all(len(p) == 3 for p in result["path"])
    assert "total" in result["timings_ms"]
    assert "reason" not in result
    assert "ok:" in capsys.readouterr().out


def test_extract_reads_a_recording_frame(tmp_path):
    rec = REPO / "recordings" / "paper_straight.mcap"
    if not rec.exists():
        pytest.skip("no bundled recording")
    out = tmp_path / "r.json"
    assert main(["extract", str(rec), "--frame", "1", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["status"] in ("ok", "no_seam")
    assert main(["extract", str(rec), "--frame", "999", "--out", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()


def test_extract_on_a_real_kinect_cloud_is_no_seam_or_ok(kinect_clouds, tmp_path):
    out = tmp_path / "k.json"
    assert main(["extract", str(kinect_clouds[0]), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["status"] in ("ok", "no_seam")
    if result["status"] == "no_seam":
        assert result["reason"]


def test_bad_cloud_leaves_no_output_and_one_error_line(tmp_path):
    bad = tmp_path / "bad.pcd"
    bad.write_bytes(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 100\nHEIGHT 1\n"
                    b"POINTS 100\nDATA binary\n" + b"\0" * 50)
    out = tmp_path / "result.json"
    proc = run_cli("extract", bad, "--out", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "bad.pcd" in lines[0], proc.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_bad_parameters_are_refused_with_file_and_key(scene_pcd, tmp_path, capsys):
    params = tmp_path / "p.toml"
    params.write_text("[interface]\nmax_gapp = 0.02\n")
    assert main(["extract", str(scene_pcd), "--out", str(tmp_path / "o.json"), "--params", str(params)]) == 2
    err = capsys.readouterr().err
    assert "p.toml" in err and "interface.max_gapp" in err
    params.write_text("[interface]\nmax_gap = -1\n")
    assert main(["extract", str(scene_pcd), "--out", str(tmp_path / "o.json"), "--params", str(params)]) == 2
    params.write_text("[interface\n")
    assert main(["extract", str(scene_pcd), "--out", str(tmp_path / "o.json"), "--params", str(params)]) == 2
    assert not (tmp_path / "o.json").exists()


def test_parameters_change_the_result(scene_pcd, tmp_path):
    params = tmp_path / "p.toml"
    params.write_text("[interface]\nmin_seam_length = 1.0\n")     # no seam here is 1 m long
    out = tmp_path / "o.json"
    assert main(["extract", str(scene_pcd), "--out", str(out), "--params", str(params)]) == 0
    result = json.loads(out.read_text())
    assert result["status"] == "no_seam" and "1000 mm" in result["reason"]


def test_missing_output_folder_is_an_input_error(scene_pcd, tmp_path, capsys):
    assert main(["extract", str(scene_pcd), "--out", str(tmp_path / "nope" / "r.json")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_eval_prints_table_one_and_writes_json(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval", "--family", "plates_curved", "--count", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "plates_curved" in text and "prec" in text and "recall" in text
    data = json.loads(out.read_text())
    row = data["families"][0]
    for key in ("tp", "fp", "fn", "precision", "recall", "f1", "path_rms_mm", "path_max_mm", "coverage",
                "failures", "ms_per_frame", "confident_wrong", "failed_scenes"):
        assert key in row
    assert row["precision"] > 0.8 and row["recall"] > 0.8
    assert main(["eval", "--family", "no_such_family"]) == 2


def test_a_preview_that_fails_leaves_no_result_behind(scene_pcd, tmp_path, monkeypatch):
    import weldseam.seam.preview as preview
    from weldseam.errors import InputError

    def broken(path, frame, result):
        raise InputError("disk full", path)

    monkeypatch.setattr(preview, "write_preview", broken)
    out = tmp_path / "result.json"
    assert main(["extract", str(scene_pcd), "--out", str(out), "--preview", str(tmp_path / "p.png")]) == 2
    assert not out.exists()


def test_extract_with_a_preview_writes_both(scene_pcd, tmp_path):
    out, png = tmp_path / "result.json", tmp_path / "p.png"
    assert main(["extract", str(scene_pcd), "--out", str(out), "--preview", str(png)]) == 0
    assert json.loads(out.read_text())["status"] == "ok"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
