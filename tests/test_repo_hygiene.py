"""Repository-level checks: the import contracts and lint hold."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> str | None:
    """The console script installed beside this interpreter (a venv), else the one on PATH."""
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else shutil.which(name)


def test_import_contracts_hold() -> None:
    exe = _tool("lint-imports")
    if exe is None:
        pytest.fail("lint-imports (import-linter) is not installed: pip install -e '.[test]'")
    proc = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_grid_path_does_not_load_pybullet() -> None:
    code = (
        "import sys\n"
        "from chaoswarm.mission.scenario import load_scenario\n"
        "from chaoswarm.mission.loop import run_mission\n"
        "s = load_scenario('scenarios/paper.toml')\n"
        "s = s.replace(mission=s.mission.__class__(duration_s=2.0))\n"
        "run_mission(s)\n"
        "bad = [m for m in ('pybullet', 'sim3d', 'autopilot', 'control', 'filterpy', 'numba')"
        " if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr


def test_ruff_clean() -> None:
    exe = _tool("ruff")
    if exe is None:
        pytest.fail("ruff is not installed: pip install -e '.[test]'")
    proc = subprocess.run(
        [exe, "check", "."], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout[-3000:]
    fmt = subprocess.run(
        [exe, "format", "--check", "."], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert fmt.returncode == 0, "ruff format would change:\n" + fmt.stdout[-3000:]
