"""The URDF models are found from an installed wheel, not only from a checkout.

The wheel goes into a fresh venv of its own. Its dependencies come from the environment
running the tests, whatever that is (a venv, a conda env, the system Python): the inner
venv reads the outer site-packages through a ``.pth`` file, after its own, so nothing is
downloaded and nothing is assumed about the base interpreter.
"""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _outer_site_dirs() -> list[str]:
    """The site-packages directories of the interpreter running the tests."""
    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE and os.path.isdir(site.getusersitepackages()):
        dirs.append(site.getusersitepackages())
    return [d for d in dirs if os.path.isdir(d)]


def _inner_site_dir(py: Path) -> Path:
    out = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    return Path(out.stdout.strip())


@pytest.mark.slow
def test_wheel_install_finds_models_and_flies(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    # Plain path lines: the outer directories are appended after the venv's own
    # site-packages, and their .pth files (an editable chaoswarm) are not run.
    (_inner_site_dir(py) / "outer-env.pth").write_text("\n".join(_outer_site_dirs()) + "\n")
    build = tmp_path / "src"
    subprocess.run(
        ["git", "clone", "-q", "--no-hardlinks", str(ROOT), str(build)], check=False, timeout=120
    )
    src = build if (build / "pyproject.toml").exists() else ROOT
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(src)],
        check=True,
        timeout=300,
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("chaoswarm-*.whl")
    subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--no-deps", str(wheel)],
        check=True,
        timeout=300,
        cwd=tmp_path,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = subprocess.run(
        [
            str(py),
            "-c",
            "import chaoswarm_models, chaoswarm; print(chaoswarm_models.__file__); print(chaoswarm.__file__)",
        ],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        check=True,
        env=env,
    ).stdout.split()
    assert all(str(venv) in p for p in where), where
    exe = venv / "bin" / "chaoswarm"
    out = subprocess.run(
        [str(exe), "airframe", "x500", "--json"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["mass_kg"] > 1.0
    ft = subprocess.run(
        [str(exe), "flight-test", "x500", "--duration-s", "4", "--json"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert ft.returncode == 0, ft.stderr
    assert json.loads(ft.stdout)["crashed"] is False
