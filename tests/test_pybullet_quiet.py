"""Importing the physics stack prints nothing: pybullet's build-time banner is suppressed."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.physics


@pytest.mark.parametrize("module", ["sim3d.world", "sim3d.multirotor", "sim3d.plant"])
def test_importing_the_physics_stack_leaves_stderr_empty(module: str) -> None:
    run = subprocess.run(
        [sys.executable, "-c", f"import {module}"], capture_output=True, text=True, check=True
    )
    assert run.stderr == ""
    assert "pybullet build time" not in run.stdout


def test_stderr_still_works_after_the_import() -> None:
    code = "import sys, sim3d.world; print('after', file=sys.stderr)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stderr == "after\n"
