"""End-to-end grid missions: reproducibility, result contents, CLI outputs."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.app.cli import main
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.result import SUMMARY_KEYS
from chaoswarm.mission.scenario import Mode, load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper():
    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    return s.replace(mission=replace(s.mission, duration_s=20.0))


def test_same_seed_same_mission(paper) -> None:
    a = run_mission(paper, seed=7).deterministic_json()
    b = run_mission(paper, seed=7).deterministic_json()
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_different_seed_differs(paper) -> None:
    a = run_mission(paper, seed=1)
    b = run_mission(paper, seed=2)
    assert a.coverage != b.coverage or a.distance_m != b.distance_m


def test_result_is_physically_consistent(paper) -> None:
    r = run_mission(paper, seed=3)
    n_ticks = paper.mission.n_ticks
    assert r.time_s.shape == (n_ticks + 1,) and r.coverage_series.shape == (n_ticks + 1,)
    assert np.all(np.diff(r.coverage_series) >= 0), "coverage never decreases"
    assert r.coverage == pytest.approx(r.coverage_series[-1])
    assert 0 < r.coverage <= 1 and 0 <= r.region_coverage <= 1 and 0 <= r.redundancy < 1
    # 3 drones at 12 m/s for 20 s fly at most 720 m (less if they meet a wall).
    assert 0.8 * 720 <= r.distance_m <= 720 + 1e-6
    # Energy: hover-ish power of a Matrice is ~500-600 W: 3 drones x 20 s ≈ 8-10 Wh.
    assert 5.0 < r.energy_wh < 15.0
    assert set(SUMMARY_KEYS) <= set(r.summary())
    # θ(t) recorded at every T_adapt in adaptive mode, with ψ_max in degrees within Table 2.
    assert len(r.theta_series) >= int(paper.mission.duration_s / paper.mission.adapt_period_s)
    assert all(5.0 <= row["psi_max"] <= 30.0 for row in r.theta_series)


def test_fixed_mode_keeps_baseline(paper) -> None:
    r = run_mission(paper, mode=Mode.FIXED, seed=3)
    assert all(row == {**r.theta_series[0], "t_s": row["t_s"]} for row in r.theta_series)
    assert not [e for e in r.events if e.kind == "rule"]


def test_cli_run_writes_result_and_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text(
        (ROOT / "scenarios" / "paper.toml")
        .read_text()
        .replace("duration_s = 60.0", "duration_s = 5.0")
    )
    out = tmp_path / "out"
    assert main(["run", str(scen), "--out", str(out), "--json", "--seed", "4"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for k in SUMMARY_KEYS:
        assert k in summary
    assert summary["seed"] == 4 and summary["plant"] == "grid" and summary["duration_s"] == 5.0
    full = json.loads((out / "result.json").read_text())
    assert full["coverage"] == summary["coverage"]
    for png in ("coverage_map.png", "coverage_vs_time.png", "theta.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_analyze_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["analyze", str(ROOT / "scenarios" / "ushape.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["static"]) == {"kappa", "rho_o", "gamma", "delta", "Q"}
    assert set(out["target_params"]) == {
        "b",
        "xi",
        "tau",
        "z",
        "dt_c",
        "n_d",
        "s_max",
        "t_r",
        "T_v",
        "psi_max",
    }
    # The deep U: κ = 1 − 130000/250000 = 0.48 > 0.3, so Rule 1 raises b and ξ above the baseline.
    assert out["static"]["kappa"] == pytest.approx(0.48, abs=1e-9)
    assert 1 in out["fired_rules"]
    assert out["target_params"]["b"] > 2.0 and out["target_params"]["xi"] > 0.9
    assert out["target_params"]["psi_max"] >= 5.0  # degrees at the boundary


@pytest.mark.parametrize("name", ["lshape", "corridor", "dense_obstacles", "mixed_fleet"])
def test_bundled_scenarios_fly(name: str) -> None:
    s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    s = s.replace(mission=replace(s.mission, duration_s=10.0))
    r = run_mission(s)
    assert 0 < r.coverage <= 1
    assert r.arrays.trajectory_m.shape[1] == s.n_drones
