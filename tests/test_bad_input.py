"""Every kind of bad cloud gives one ``error:`` line naming the file, exit 2, no traceback."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.cli import main
from weldseam.cloud import Frame
from weldseam.cloud.pcd import write_pcd

from helpers import run_cli

HEADER = ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\nHEIGHT 1\n"
          "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n")


def _good_binary(tmp_path, name="good.pcd", encoding="binary"):
    path = tmp_path / name
    pts = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32)
    write_pcd(path, Frame(points=pts), encoding=encoding)
    return path


def make_cases(tmp_path):
    cases = {}
    cases["missing"] = tmp_path / "does_not_exist.pcd"
    (tmp_path / "empty.pcd").write_bytes(b"")
    cases["empty file"] = tmp_path / "empty.pcd"
    good = _good_binary(tmp_path).read_bytes()
    (tmp_path / "trunc.pcd").write_bytes(good[: len(good) // 2])
    cases["truncated binary"] = tmp_path / "trunc.pcd"
    rng = np.random.default_rng(0)
    smooth = np.repeat(rng.normal(size=(100, 3)).astype(np.float32), 10, axis=0)
    write_pcd(tmp_path / "comp.pcd", Frame(points=smooth), encoding="binary_compressed")
    comp = (tmp_path / "comp.pcd").read_bytes()
    assert b"binary_compressed" in comp
    (tmp_path / "trunc_c.pcd").write_bytes(comp[: len(comp) - 40])
    cases["truncated compressed"] = tmp_path / "trunc_c.pcd"
    (tmp_path / "hdr.pcd").write_bytes(b"VERSION 0.7\nFIELDS x y z\nBOGUS 1\nDATA ascii\n1 2 3\n")
    cases["wrong header"] = tmp_path / "hdr.pcd"
    (tmp_path / "zero.pcd").write_text(HEADER.format(w=0, n=0, data="ascii"))
    cases["zero points"] = tmp_path / "zero.pcd"
    (tmp_path / "nan.pcd").write_text(HEADER.format(w=2, n=2, data="ascii") + "nan nan nan\nnan nan nan\n")
    cases["all NaN"] = tmp_path / "nan.pcd"
    (tmp_path / "types.pcd").write_text(HEADER.replace("TYPE F F F", "TYPE U U U").replace("SIZE 4 4 4", "SIZE 1 1 1")
                                         .format(w=1, n=1, data="ascii") + "1 2 3\n")
    cases["wrong field types"] = tmp_path / "types.pcd"
    (tmp_path / "absurd.pcd").write_bytes(HEADER.format(w=10**12, n=10**12, data="binary").encode() + b"\0" * 12)
    cases["absurd size"] = tmp_path / "absurd.pcd"
    (tmp_path / "mismatch.pcd").write_text(HEADER.format(w=5, n=3, data="ascii") + "1 2 3\n" * 3)
    cases["points != width x height"] = tmp_path / "mismatch.pcd"
    (tmp_path / "noxyz.pcd").write_text(HEADER.replace("FIELDS x y z", "FIELDS a b c").format(w=1, n=1, data="ascii") + "1 2 3\n")
    cases["no xyz"] = tmp_path / "noxyz.pcd"
    (tmp_path / "junk.pcd").write_bytes(np.random.default_rng(1).bytes(4096))
    cases["random bytes"] = tmp_path / "junk.pcd"
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nend_header\n1\n")
    cases["ply without y z"] = tmp_path / "bad.ply"
    (tmp_path / "t.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\n"
                                     b"property float y\nproperty float z\nend_header\n" + b"\0" * 100)
    cases["ply truncated"] = tmp_path / "t.ply"
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04garbage")
    cases["npz garbage"] = tmp_path / "bad.npz"
    cases["folder"] = tmp_path
    return cases


def test_every_bad_cloud_exits_2_with_one_line(tmp_path, capsys):
    for what, path in make_cases(tmp_path).items():
        code = main(["info", str(path)])
        err = capsys.readouterr().err
        assert code == 2, what
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), (what, err)
        assert str(path) in lines[0], (what, err)
        assert "Traceback" not in err


def test_bad_input_from_a_real_process_has_no_traceback(tmp_path):
    cases = make_cases(tmp_path)
    proc = run_cli("info", cases["truncated compressed"])
    assert proc.returncode == 2
    assert proc.stderr.startswith("error:") and "Traceback" not in proc.stderr
    assert "trunc_c.pcd" in proc.stderr


def test_bad_arguments_exit_2_with_error_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["info"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1


def test_info_prints_the_layout(kinect_clouds, capsys):
    assert main(["info", str(kinect_clouds[0])]) == 0
    out = capsys.readouterr().out
    assert "organized 640 x 480" in out and "valid points" in out and "bounds" in out


def test_every_numeric_seam_parameter_has_a_checked_range():
    from weldseam.param_ranges import SEAM_RANGES
    from weldseam.seam import SeamParams

    numeric = {f"{section}.{key}" for section, values in SeamParams().to_dict().items()
               for key, value in values.items() if isinstance(value, (int, float)) and not isinstance(value, bool)}
    assert numeric == set(SEAM_RANGES)
