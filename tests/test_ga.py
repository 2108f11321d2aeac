"""The GA: eq. (5), bounds, monotone best-so-far, determinism, and the analytic optimum."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.app.cli import main
from chaoswarm.evaluation.executor import Execution
from chaoswarm.evaluation.ga import GaConfig, Gene, fitness, optimize_recipe
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _scen(tmp_path: Path) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(
        (ROOT / "scenarios" / "paper_fixed_obstacles.toml")
        .read_text()
        .replace("duration_s = 60.0", "duration_s = 3.0")
    )
    return p


def test_eq5_by_hand() -> None:
    g = (Gene(40.0, 10.0, 23.0, 3),)
    cfg = GaConfig(energy_penalty_per_wh=0.5)
    # Per drone: (100 − 40) + 0.01·1600 + 0.02·100 = 60 + 16 + 2 = 78; three drones 234; energy 0.5·12 = 6.
    assert fitness(g, np.array([4.0, 4.0, 4.0]), 0.3, cfg) == pytest.approx(240.0)
    assert fitness(
        g, np.zeros(3), 0.3, GaConfig(energy_penalty_per_wh=0.0, coverage_weight=1.0)
    ) == pytest.approx(234.0 - 30.0)


def test_ga_bounds_monotone_and_reproducible(tmp_path: Path) -> None:
    s = load_scenario(_scen(tmp_path))
    cfg = GaConfig(population=6, generations=5)
    a = optimize_recipe(s, cfg, store_dir=tmp_path / "a", execution=Execution(jobs=1))
    b = optimize_recipe(s, cfg, store_dir=tmp_path / "b", execution=Execution(jobs=1))
    assert a.to_json() == b.to_json()
    best = [h["best_so_far"] for h in a.history]
    assert all(x >= y for x, y in itertools.pairwise(best))
    for g in a.best:
        assert 30.0 <= g.scan_width_m <= 50.0 and 5.0 <= g.cruise_speed_mps <= 15.0
    # Resuming the same store re-evaluates nothing and gives the same answer.
    again = optimize_recipe(s, cfg, store_dir=tmp_path / "a", execution=Execution(jobs=1))
    assert again.to_json() == a.to_json()


def test_ga_moves_toward_the_analytic_optimum(tmp_path: Path) -> None:
    # Eq. (5) alone is minimal at w_s = 50 (top of range) and v = v_min: the GA should head there.
    s = load_scenario(_scen(tmp_path))
    r = optimize_recipe(
        s,
        GaConfig(population=10, generations=12),
        store_dir=tmp_path / "opt",
        execution=Execution(jobs=1),
    )
    g = r.best[0]
    assert g.scan_width_m > 44.0
    assert g.cruise_speed_mps < 9.0
    assert r.history[-1]["best_so_far"] < r.history[0]["best"]


def test_cli_optimize_recipe(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ga"
    rc = main(
        [
            "optimize-recipe",
            str(_scen(tmp_path)),
            "--population",
            "4",
            "--generations",
            "2",
            "--jobs",
            "1",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert rc == 0
    js = json.loads(capsys.readouterr().out)
    assert set(js) == {"best", "history"} and len(js["history"]) == 2
    toml = (out / "best_fleet.toml").read_text()
    assert "[[fleet]]" in toml and 'model = "matrice300"' in toml
    import tomllib

    assert tomllib.loads(toml)["fleet"][0]["count"] == 3
    assert (out / "fitness.png").exists()
