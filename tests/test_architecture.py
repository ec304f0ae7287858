"""The layers of docs/architecture.md hold: import-linter's contracts (pyproject.toml) are kept.

Each top-level folder is installed as a subpackage of ``weldseam`` (pyproject's
``package-dir``), so the source tree is not a package tree that grimp can walk: the
test lays the modules out as installed (``weldseam/``, ``weldseam/cloud/``, ...) in a
temporary folder and runs ``lint-imports`` on that copy with the repository's
configuration. A broken contract fails the suite with import-linter's own report,
which names the offending import chain.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _install_layout(dest: Path) -> Path:
    """Copy every package's modules to where an install puts them; return the path root."""
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    package_dir = config["tool"]["setuptools"]["package-dir"]
    for package in config["tool"]["setuptools"]["packages"]:
        source = REPO / package_dir[package]
        target = dest.joinpath(*package.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for module in source.glob("*.py"):
            shutil.copy2(module, target / module.name)
    return dest


def _lint(root: Path) -> subprocess.CompletedProcess:
    """lint-imports with the repository's contracts on the modules laid out under ``root``."""
    env = dict(os.environ, PYTHONPATH=str(root))
    lint = Path(sys.executable).with_name("lint-imports")
    assert lint.exists(), "import-linter is missing: pip install -e '.[test]'"
    return subprocess.run([str(lint), str(REPO / "pyproject.toml"), "--no-cache"], cwd=root, env=env,
                          capture_output=True, text=True, timeout=180)


def test_the_import_contracts_are_kept(tmp_path):
    done = _lint(_install_layout(tmp_path / "site"))
    report = done.stdout + done.stderr
    assert done.returncode == 0, report
    assert "0 broken" in report and "kept" in report, report


def test_an_upward_import_breaks_the_layers_contract(tmp_path):
    """The check can fail: the same contracts on a copy where the cloud I/O imports the recorder."""
    root = _install_layout(tmp_path / "site")
    with open(root / "weldseam" / "cloud" / "io.py", "a", encoding="utf-8") as f:
        f.write("\n\ndef _upward():\n    from weldseam.recording import reader  # noqa: F401\n")
    done = _lint(root)
    assert done.returncode != 0
    assert "weldseam.cloud.io -> weldseam.recording.reader" in done.stdout, done.stdout


def test_help_imports_nothing_heavy():
    """``weldseam --help`` builds every command's parser, which must stay instant: the
    command modules and the packages they live in load NumPy, Warp and Zenoh lazily."""
    probe = ("import sys\n"
             "from weldseam.cli import build_parser\n"
             "build_parser()\n"
             "print(' '.join(m for m in ('numpy', 'warp', 'zenoh', 'jax') if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "", f"weldseam --help imports {done.stdout.strip()}"
