"""Baseline planners fly through the same plant and metrics, and behave like their definitions."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.algorithm.baselines import LevyWalk
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import Mode, load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fixed_map():
    s = load_scenario(ROOT / "scenarios" / "paper_fixed_obstacles.toml")
    return s.replace(mission=replace(s.mission, duration_s=30.0))


@pytest.mark.parametrize("mode", [Mode.LAWNMOWER, Mode.RANDOM, Mode.LEVY, Mode.FRONTIER])
def test_baseline_flies_inside_free_space(fixed_map, mode: Mode) -> None:
    r = run_mission(fixed_map, mode=mode, seed=1)
    assert 0 < r.coverage <= 1
    setup = prepare(fixed_map, 1)
    xy = r.arrays.trajectory_m[:, :, :2].reshape(-1, 2)
    assert setup.territory.free_xy(xy[:, 0], xy[:, 1]).all()
    again = run_mission(fixed_map, mode=mode, seed=1)
    assert again.coverage == r.coverage and again.distance_m == r.distance_m


def test_lawnmower_beats_random_on_open_field(fixed_map) -> None:
    # A systematic sweep re-scans less than a random walk; on 30 s this shows in redundancy.
    lm = run_mission(fixed_map, mode=Mode.LAWNMOWER, seed=2)
    rw = run_mission(fixed_map, mode=Mode.RANDOM, seed=2)
    assert lm.redundancy < rw.redundancy


def test_frontier_heads_for_unscanned_space(fixed_map) -> None:
    r = run_mission(fixed_map, mode=Mode.FRONTIER, seed=3)
    assert r.redundancy < 0.5


def test_levy_leg_lengths_follow_power_law(fixed_map) -> None:
    setup = prepare(fixed_map, 0)
    grid = CoverageGrid(setup.territory, 10.0, setup.fleet.n)
    walk = LevyWalk(setup.plant_spec(), grid, rng_for(0, Stream.BASELINE))
    legs = walk._draw_lengths(200_000)
    assert legs.min() >= walk.l_min - 1e-9 and legs.max() <= walk.l_max + 1e-9
    # For μ = 2 truncated to [a, b]: P(L > x) = (1/x − 1/b) / (1/a − 1/b).
    a, b, x = walk.l_min, walk.l_max, 4 * walk.l_min
    expected = (1 / x - 1 / b) / (1 / a - 1 / b)
    assert np.mean(legs > x) == pytest.approx(expected, abs=0.005)
