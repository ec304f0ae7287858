"""Fuzzing the readers and parsers with hypothesis: no input takes them outside the contract.

The contract (README, CONTRACTS.md section 1): a file a user can give either reads, or
fails with exit 2 and one ``error:`` line that names it, never a traceback or an
"internal error", and leaves no file behind. The decoder of graph messages raises only
its ``MessageError`` (the runtime counts it as malformed and carries on).

Time-bounded for CI: a few hundred examples per target, no per-example deadline,
derandomized so a run is repeatable; the whole module takes well under 30 s on 2
cores. ``WELDSEAM_FUZZ_SCALE=50`` (and a random seed: ``--hypothesis-seed=N``, with
``WELDSEAM_FUZZ_RANDOM=1``) runs a longer campaign locally.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from weldseam.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCALE = float(os.environ.get("WELDSEAM_FUZZ_SCALE", "1"))
# no shrinking: a failure is reported as found, so even a failing run stays within its time
FUZZ = settings(max_examples=int(120 * SCALE), deadline=None, database=None,
                phases=[Phase.explicit, Phase.generate],
                derandomize=not os.environ.get("WELDSEAM_FUZZ_RANDOM"),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _examples(n: int) -> int:
    return int(n * SCALE)


def _info_keeps_the_contract(name: str, data: bytes, capsys) -> None:
    """``weldseam info`` on these bytes: 0, or 2 with one error line naming the file; no file left."""
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, name)
        with open(path, "wb") as f:
            f.write(data)
        capsys.readouterr()
        rc = main(["info", path])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc in (0, 2), (rc, err)
        if rc == 2:
            assert len(err) == 1 and err[0].startswith(f"error: {path}"), err
        assert "internal error" not in "\n".join(err)
        assert os.listdir(d) == [name]


def _mutated(base: bytes):
    """Byte-level damage to a valid file: cut, flip, splice, repeat."""
    n = len(base)
    return st.one_of(
        st.integers(0, n).map(lambda k: base[:k]),
        st.lists(st.tuples(st.integers(0, max(0, n - 1)), st.integers(1, 255)), min_size=1, max_size=8).map(
            lambda flips: bytes(b ^ dict(flips).get(i, 0) for i, b in enumerate(base))),
        st.tuples(st.integers(0, n), st.binary(max_size=64)).map(lambda t: base[:t[0]] + t[1] + base[t[0]:]),
        st.tuples(st.integers(0, n), st.integers(0, n)).map(lambda t: base[:t[0]] + base[t[1]:]),
    )


# -- PCD ------------------------------------------------------------------------------------

def _pcd_bytes(encoding: str) -> bytes:
    from weldseam.cloud import Frame
    from weldseam.cloud.pcd import write_pcd

    pts = np.random.default_rng(0).normal(size=(24, 3)).astype(np.float32)
    with tempfile.TemporaryDirectory() as d:
        write_pcd(os.path.join(d, "c.pcd"), Frame(points=pts), encoding=encoding)
        return Path(d, "c.pcd").read_bytes()


_PCD_FIELD = st.sampled_from(["x", "y", "z", "rgb", "rgba", "intensity", "a", ""])
_pcd_header = st.builds(
    lambda fields, size, typ, count, w, h, pts, data: (
        "VERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {}\nHEIGHT {}\nVIEWPOINT 0 0 0 1 0 0 0\n"
        "POINTS {}\nDATA {}\n").format(" ".join(fields), " ".join(map(str, size)), " ".join(typ),
                                       " ".join(map(str, count)), w, h, pts, data).encode(),
    st.lists(_PCD_FIELD, min_size=0, max_size=5), st.lists(st.sampled_from([0, 1, 2, 4, 8, 3]), max_size=5),
    st.lists(st.sampled_from(["F", "U", "I", "X"]), max_size=5), st.lists(st.integers(-1, 3), max_size=5),
    st.integers(-2, 10**7), st.integers(-2, 4), st.integers(-2, 10**7),
    st.sampled_from(["ascii", "binary", "binary_compressed", "bogus"]))


@FUZZ
@given(data=st.one_of(_mutated(_pcd_bytes("ascii")), _mutated(_pcd_bytes("binary")),
                      _mutated(_pcd_bytes("binary_compressed")),
                      st.tuples(_pcd_header, st.binary(max_size=200)).map(lambda t: t[0] + t[1]),
                      st.binary(max_size=300)))
def test_pcd_reader(data, capsys):
    _info_keeps_the_contract("fuzz.pcd", data, capsys)


# -- PLY ------------------------------------------------------------------------------------

def _ply_bytes() -> bytes:
    from weldseam.cloud import Frame
    from weldseam.cloud.io import write_cloud

    pts = np.random.default_rng(1).normal(size=(16, 3)).astype(np.float32)
    with tempfile.TemporaryDirectory() as d:
        write_cloud(os.path.join(d, "c.ply"), Frame(points=pts))
        return Path(d, "c.ply").read_bytes()


_ply_header = st.builds(
    lambda fmt, n, props, extra: ("ply\nformat {} 1.0\nelement vertex {}\n{}{}end_header\n".format(
        fmt, n, "".join(f"property {t} {p}\n" for t, p in props), extra)).encode(),
    st.sampled_from(["ascii", "binary_little_endian", "binary_big_endian", "weird"]),
    st.integers(-1, 10**8),
    st.lists(st.tuples(st.sampled_from(["float", "double", "uchar", "int", "list uchar int", "bogus"]),
                       st.sampled_from(["x", "y", "z", "red", "nx", "vertex_indices"])), max_size=6),
    st.sampled_from(["", "element face 3\nproperty list uchar int vertex_indices\n", "comment hi\n"]))


@FUZZ
@given(data=st.one_of(_mutated(_ply_bytes()), st.tuples(_ply_header, st.binary(max_size=200)).map(lambda t: t[0] + t[1]),
                      st.binary(max_size=300)))
def test_ply_reader(data, capsys):
    _info_keeps_the_contract("fuzz.ply", data, capsys)


# -- NPZ ------------------------------------------------------------------------------------

_dtype = st.sampled_from(["f4", "f8", "i4", "u1", "b1", "U3", "c8"])
_shape = st.lists(st.integers(0, 5), min_size=0, max_size=3).map(tuple)
def _filled(dt: str, shape: tuple, fill: float) -> np.ndarray:
    if dt[0] == "U":
        return np.full(shape, "ab", dtype=dt)
    with np.errstate(invalid="ignore"):          # NaN into an integer array: whatever it becomes
        return np.full(shape, fill, dtype=np.float64).astype(dt)


_array = st.builds(_filled,
                   _dtype, _shape, st.floats(allow_nan=True, allow_infinity=True, width=32))
_npz_arrays = st.dictionaries(st.sampled_from(["points", "depth", "intrinsics", "colors", "stamp", "seq",
                                               "frame_id", "other"]), _array, max_size=5)


def _npz(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@FUZZ
@given(data=st.one_of(_npz_arrays.map(_npz), _mutated(_npz({"points": np.zeros((8, 3), np.float32)})),
                      st.binary(max_size=300)))
def test_npz_reader(data, capsys):
    _info_keeps_the_contract("fuzz.npz", data, capsys)


# -- MCAP -----------------------------------------------------------------------------------

_MCAP = (ROOT / "recordings" / "paper_straight.mcap").read_bytes()


@settings(FUZZ, max_examples=_examples(60))
@given(data=st.one_of(_mutated(_MCAP[:4096]), _mutated(_MCAP), st.binary(max_size=300).map(lambda b: _MCAP[:8] + b)))
def test_mcap_reader(data, capsys):
    _info_keeps_the_contract("fuzz.mcap", data, capsys)


# -- graph messages -------------------------------------------------------------------------

def _message_bytes() -> bytes:
    from weldseam.graph import Message
    from weldseam.graph.message import encode

    return encode(Message("weldseam/seam", stamp=5, frame_id="robot_base",
                          arrays={"path": np.zeros((4, 3)), "ok": np.ones(3, bool)}, meta={"status": "ok"}))


_header_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                            lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=6), kids,
                                                                                      max_size=4), max_leaves=12)


def _with_header(header) -> bytes:
    import json
    import struct

    from weldseam.graph.message import MAGIC

    h = json.dumps(header).encode()
    return MAGIC + struct.pack("<I", len(h)) + h + b"\0" * 64


@settings(FUZZ, max_examples=_examples(600))
@given(data=st.one_of(_mutated(_message_bytes()), st.binary(max_size=200),
                      st.fixed_dictionaries({"encoding": st.text(max_size=3), "stamp": st.integers(), "seq": st.integers(),
                                             "frame_id": st.text(max_size=3)},
                                            optional={"arrays": _header_json}).map(_with_header),
                      _header_json.map(_with_header)))
def test_message_decoder_raises_only_message_error(data):
    from weldseam.graph.message import MessageError, decode

    try:
        decode(data)
    except MessageError:
        pass


# -- graph files ----------------------------------------------------------------------------

_DEFAULT_CELL = (ROOT / "graph" / "cells" / "default.toml").read_text()
_toml_value = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True), st.booleans(),
                        st.text(alphabet="abc/_-*$#?:. ", max_size=12).map(lambda s: '"' + s + '"'),
                        st.just("[]"), st.just("{}"), st.just('["tcp/1.2.3.4"]'), st.just('{ key = "x" }'))


def _edit_lines(text: str):
    lines = text.splitlines()
    n = len(lines)

    def apply(edits):
        out = list(lines)
        for kind, i, value in edits:
            i %= max(1, len(out))
            if kind == "drop" and out:
                out.pop(i)
            elif kind == "dup" and out:
                out.insert(i, out[i])
            elif kind == "value" and out and "=" in out[i]:
                out[i] = out[i].split("=", 1)[0] + "= " + str(value)
        return "\n".join(out) + "\n"

    return st.lists(st.tuples(st.sampled_from(["drop", "dup", "value"]), st.integers(0, n), _toml_value),
                    min_size=1, max_size=4).map(apply)


@settings(FUZZ, max_examples=_examples(150))
@given(text=st.one_of(_edit_lines(_DEFAULT_CELL), st.text(max_size=200),
                      st.binary(max_size=100).map(lambda b: b.decode("latin-1"))))
def test_graph_file_loader_raises_only_input_errors(text):
    from weldseam.errors import InputError
    from weldseam.graph._graphfile import load_graph

    with tempfile.TemporaryDirectory() as d:
        path = Path(d, "g.toml")
        path.write_text(text, encoding="utf-8", errors="surrogateescape")
        # the bundled cell names its calibration model beside itself
        (Path(d) / "sim_calibration.json").write_bytes((ROOT / "graph" / "cells" / "sim_calibration.json").read_bytes())
        try:
            load_graph(path)
        except InputError as exc:
            assert str(exc).startswith(str(path)), str(exc)


@pytest.mark.parametrize("target", ["pcd", "ply", "npz"])
def test_the_fuzzers_reach_valid_files_too(target, capsys):
    """A fuzzer that only ever produced rubbish would prove little: the unmutated seeds read."""
    data = {"pcd": _pcd_bytes("binary"), "ply": _ply_bytes(), "npz": _npz({"points": np.ones((8, 3), np.float32)})}
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, f"ok.{target}")
        Path(path).write_bytes(data[target])
        assert main(["info", path]) == 0


# -- seam parameter files -------------------------------------------------------------------

_sections = {"table": ["distance_threshold", "max_iterations", "seed_sigma", "grow_sigma", "min_height"],
             "cluster": ["min_cluster_size", "min_part_fraction"], "normals": ["method", "smoothing_size"],
             "edges": ["hc_canny_low", "hc_canny_high"],
             "interface": ["max_gap", "band", "max_normal_angle"], "path": ["spacing", "smoothing", "max_bridge"],
             "bogus": ["x"]}
_param_line = st.sampled_from(sorted(_sections)).flatmap(
    lambda sec: st.tuples(st.just(sec), st.sampled_from(_sections[sec] + ["typo"]), _toml_value))


@settings(FUZZ, max_examples=_examples(150))
@given(doc=st.one_of(st.lists(_param_line, max_size=6).map(
    lambda items: "".join(f"[{sec}]\n{key} = {value}\n" for sec, key, value in items)),
    st.binary(max_size=120).map(lambda b: b.decode("latin-1"))))
def test_seam_parameter_files_raise_only_input_errors(doc):
    from weldseam.errors import InputError
    from weldseam.param_ranges import load_checked_seam_params

    with tempfile.TemporaryDirectory() as d:
        path = Path(d, "p.toml")
        path.write_bytes(doc.encode("utf-8", "surrogateescape"))
        try:
            load_checked_seam_params(path)
        except InputError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc).strip(), str(exc)
