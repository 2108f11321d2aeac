"""CI smoke scenarios (scenarios/ci/) through the real CLI: exit 0, the JSON keys and physical ranges."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.core.airframes import load_airframe
from chaoswarm.mission.result import SUMMARY_KEYS
from chaoswarm.mission.scenario import load_scenario
from chaoswarm.plants.energy import PowerModel

ROOT = Path(__file__).resolve().parents[1]
CI = ROOT / "scenarios" / "ci"
SCENARIOS = sorted(p for p in CI.glob("*.toml") if "base" not in tomllib.loads(p.read_text()))
SWEEPS = sorted(p for p in CI.glob("*.toml") if "base" in tomllib.loads(p.read_text()))


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "chaoswarm", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_smoke_set_is_complete() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {"ci_grid_adaptive", "ci_grid_fixed"} <= names
    assert SWEEPS, "a 2-point CI sweep"


def _energy_band_wh(path: Path) -> tuple[float, float]:
    """Physical band: every drone between its minimum-power draw and 1.5x its top-speed draw."""
    s = load_scenario(path)
    lo = hi = 0.0
    for g in s.fleet:
        pm = PowerModel.from_airframe(load_airframe(g.model))
        v = np.linspace(0.0, g.max_speed_mps or load_airframe(g.model).max_speed_mps, 200)
        p = pm.power_w(v)
        lo += g.count * float(p.min())
        hi += g.count * 1.5 * float(p.max())
    t_h = s.mission.duration_s / 3600.0
    return lo * t_h, hi * t_h


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_smoke_scenario(path: Path, tmp_path: Path) -> None:
    s = load_scenario(path)
    assert 10.0 <= s.mission.duration_s <= 20.0, "smoke scenarios fly 10-20 s"
    proc = _cli("run", str(path), "--out", str(tmp_path / "out"), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    for k in SUMMARY_KEYS:
        assert k in out
    assert 0.0 < out["coverage"] <= 1.0
    assert 0.0 <= out["region_coverage"] <= 1.0 and 0.0 <= out["redundancy"] < 1.0
    assert out["plant"] == s.mission.plant.value and out["mode"] == s.mission.mode.value
    lo, hi = _energy_band_wh(path)
    n_lost = sum(1 for f in s.faults if f.kind.value == "drone_loss")
    assert lo * (1 - n_lost / s.n_drones) * 0.9 <= out["energy_wh"] <= hi, (
        lo,
        out["energy_wh"],
        hi,
    )
    if s.mission.plant.value == "physics":
        for k in ("true_coverage", "claimed_coverage", "false_claimed", "crashes", "rtf"):
            assert k in out
        calm = s.wind.model.value == "none" and not s.faults
        if calm:
            assert out["crashes"] == 0


@pytest.mark.parametrize("path", SWEEPS, ids=lambda p: p.stem)
def test_smoke_sweep(path: Path, tmp_path: Path) -> None:
    proc = _cli(
        "sweep", str(path), "--out", str(tmp_path / "sw"), "--jobs", "1", "--json", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    assert out["points"] == 2 and out["failed"] == 0
    assert out["runs"] == 2 * 2 * tomllib.loads(path.read_text())["trials"]
    assert (tmp_path / "sw" / "runs.csv").exists() and (tmp_path / "sw" / "report.md").exists()
