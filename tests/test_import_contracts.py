"""The import contracts of pyproject.toml hold, and they catch a deliberate violation."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _lint_imports(cwd: Path, *, pythonpath: Path | None = None) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).parent / "lint-imports"
    assert exe.exists(), f"lint-imports not installed beside {sys.executable} (pip install -e '.[dev]')"
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([str(exe), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


def test_contracts_hold_on_the_code():
    """`lint-imports` keeps every contract of pyproject.toml on the package as it is."""
    done = _lint_imports(ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


def test_a_deliberate_violation_breaks_the_contracts(tmp_path):
    """A copy of the package with bt -> drone, bt -> numpy and perception -> estimation imports fails."""
    shutil.copytree(ROOT / "labdrone", tmp_path / "labdrone",
                    ignore=shutil.ignore_patterns("__pycache__", "*.png", "*.dat", "*.wfm"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    xmldoc = tmp_path / "labdrone" / "bt" / "xmldoc.py"
    xmldoc.write_text(xmldoc.read_text() + "\nimport numpy\nfrom labdrone.drone.types import Command\n")
    camera = tmp_path / "labdrone" / "perception" / "camera.py"
    camera.write_text(camera.read_text() + "\nfrom labdrone.estimation.state import StateEstimate\n")
    done = _lint_imports(tmp_path, pythonpath=tmp_path)
    out = done.stdout + done.stderr
    assert done.returncode != 0, out
    assert "Contracts: 1 kept, 2 broken." in out, out  # bt (forbidden) and the layers; the py_trees one holds
    assert "labdrone.bt.xmldoc -> labdrone.drone.types" in out, out
    assert "labdrone.bt.xmldoc -> numpy" in out, out
    assert "labdrone.perception.camera -> labdrone.estimation.state" in out, out
