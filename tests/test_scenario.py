"""Scenario loading, overrides, random obstacle draws and start positions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from chaoswarm.algorithm.territory import Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for, trial_seed
from chaoswarm.mission.draw import draw_obstacles, prepare
from chaoswarm.mission.scenario import Mode, PlantKind, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


@pytest.mark.parametrize("path", sorted(SCEN.glob("*.toml")), ids=lambda p: p.stem)
def test_bundled_scenarios_load(path: Path) -> None:
    s = load_scenario(path)
    assert s.n_drones >= 1
    setup = prepare(s)
    assert setup.start_pos_m.shape == (s.n_drones, 2)
    assert setup.territory.free_xy(setup.start_pos_m[:, 0], setup.start_pos_m[:, 1]).all()


def test_paper_scenario_matches_the_paper() -> None:
    s = load_scenario(SCEN / "paper.toml")
    assert s.mission.duration_s == 60.0 and s.mission.n_ticks == 600
    assert s.n_drones == 3 and all(
        g.model == "matrice300" and g.battery_wh == 593.0 for g in s.fleet
    )
    from chaoswarm.algorithm.territory import CoverageGrid

    setup = prepare(s)
    g = CoverageGrid(setup.territory, s.territory.cell_size_m, 3)
    assert (g.nx, g.ny) == (53, 40)
    assert len(setup.territory.obstacles) == 3
    assert s.mission.mode is Mode.ADAPTIVE and s.mission.plant is PlantKind.GRID


def test_dotted_overrides_reach_the_scenario() -> None:
    s = load_scenario(
        SCEN / "paper.toml", {"link.latency_s": 0.3, "mission.duration_s": 5.0, "fleet.0.count": 5}
    )
    assert s.link.latency_s == 0.3 and s.mission.duration_s == 5.0 and s.n_drones == 5


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ({"link.latncy_s": 0.3}, "link.latncy_s"),
        ({"link.loss": 1.5}, "link.loss"),
        ({"fleet.7.count": 1}, "fleet.7.count"),
    ],
)
def test_bad_overrides_rejected(override: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(SCEN / "paper.toml", override)
    assert key in str(e.value)


def test_psi_max_degrees_at_boundary_radians_inside(tmp_path: Path) -> None:
    text = (SCEN / "paper.toml").read_text() + "\n[params]\npsi_max = 20.0\n"
    p = tmp_path / "s.toml"
    p.write_text(text)
    s = load_scenario(p)
    assert s.params.psi_max_rad == pytest.approx(math.radians(20.0))
    assert s.params.to_json()["psi_max"] == pytest.approx(20.0)


def test_fingerprint_is_content_based(tmp_path: Path) -> None:
    a = load_scenario(SCEN / "paper.toml")
    p = tmp_path / "copy.toml"
    p.write_text((SCEN / "paper.toml").read_text())
    assert load_scenario(p).fingerprint() == a.fingerprint()
    assert load_scenario(SCEN / "paper.toml", {"seed": 1}).fingerprint() != a.fingerprint()


def test_trial_seeds_distinct_and_stable() -> None:
    seeds = [trial_seed(0, i) for i in range(100)]
    assert len(set(seeds)) == 100
    assert trial_seed(0, 7) == trial_seed(0, 7)
    assert all(0 <= s < 2**63 for s in seeds)


def test_streams_are_independent() -> None:
    a = rng_for(3, Stream.WIND).random(5)
    b = rng_for(3, Stream.GNSS).random(5)
    assert not np.allclose(a, b)
    assert np.array_equal(a, rng_for(3, Stream.WIND).random(5))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_obstacles_valid(seed: int) -> None:
    s = load_scenario(SCEN / "paper.toml")
    spec = s.territory.random_obstacles
    t = Territory(s.territory.outer)
    ob = draw_obstacles(t, spec, rng_for(seed, Stream.OBSTACLES))
    assert len(ob) == spec.count
    density = ob.area_m2() / t.area_m2
    assert spec.density[0] - 1e-9 <= density <= spec.density[1] + 1e-9
    from shapely.geometry import Point

    for i, (c, r) in enumerate(zip(ob.center_m, ob.radius_m, strict=True)):
        assert t.polygon.contains(Point(c).buffer(r))
        for j in range(i):
            assert math.dist(c, ob.center_m[j]) >= r + ob.radius_m[j]


def test_same_seed_same_setup_and_trials_differ() -> None:
    s = load_scenario(SCEN / "paper.toml")
    a, b, c = prepare(s, 11), prepare(s, 11), prepare(s, 12)
    assert np.array_equal(a.territory.obstacles.center_m, b.territory.obstacles.center_m)
    assert np.array_equal(a.start_pos_m, b.start_pos_m)
    assert not np.array_equal(a.territory.obstacles.center_m, c.territory.obstacles.center_m)


def test_impossible_density_is_a_clear_error() -> None:
    s = load_scenario(SCEN / "paper.toml", {"territory.random_obstacles.density": [0.85, 0.89]})
    with pytest.raises(ScenarioError) as e:
        prepare(s)
    assert "random_obstacles.density" in str(e.value)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_launch_keeps_clearance_from_obstacles(seed: int) -> None:
    from chaoswarm.mission.draw import LAUNCH_CLEARANCE_M

    s = load_scenario(SCEN / "paper.toml")
    setup = prepare(s, seed)
    ob = setup.territory.obstacles
    for p in setup.start_pos_m:
        for c, r in zip(ob.center_m, ob.radius_m, strict=True):
            assert math.dist(p, c) >= r + LAUNCH_CLEARANCE_M - 1e-9


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
@example(seed=1644)  # a launch where a snapped slot used to land 0.66 m from an unsnapped one
def test_launch_slots_are_distinct(seed: int) -> None:
    s = load_scenario(SCEN / "dense_obstacles.toml")
    setup = prepare(s, seed)
    p = setup.start_pos_m
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    assert np.all(d[np.triu_indices(len(p), 1)] >= 5.0 - 1e-9)


# --- bounds and limits (issue #10) ---------------------------------------------------------


def test_tick_must_divide_the_duration() -> None:
    s = load_scenario(SCEN / "paper.toml", {"mission.tick_s": 0.05})  # 60 / 0.05 = 1200
    assert s.mission.n_ticks == 1200
    with pytest.raises(ScenarioError) as e:
        load_scenario(SCEN / "paper.toml", {"mission.tick_s": 0.7})  # 85.7 ticks: 60.2 s
    assert "mission.tick_s" in str(e.value) and "60.2 s" in str(e.value)


def test_physics_tick_checked_at_load_and_on_override() -> None:
    from chaoswarm.mission.scenario import check_plant

    grid = load_scenario(SCEN / "paper.toml", {"mission.tick_s": 0.001})  # fine on the grid
    with pytest.raises(ScenarioError) as e:
        check_plant(grid, PlantKind.PHYSICS)  # 0.24 physics steps of 1/240 s
    assert "mission.tick_s" in str(e.value) and "1/240 s" in str(e.value)
    with pytest.raises(ScenarioError):
        load_scenario(SCEN / "sitl_calm.toml", {"mission.tick_s": 0.001})
    # 1/48 s is 5 physics steps at 240 Hz; 2.875 s is 138 such ticks
    ok = load_scenario(
        SCEN / "sitl_calm.toml", {"mission.tick_s": 1 / 48, "mission.duration_s": 2.875}
    )
    check_plant(ok, PlantKind.PHYSICS)


def test_fault_ending_after_the_mission_is_said_once(caplog: pytest.LogCaptureFixture) -> None:
    over = {"mission.duration_s": 10.0}
    raw_fault = [{"kind": "link_blackout", "from_s": 5.0, "to_s": 20.0}]
    with caplog.at_level("WARNING"):
        s = load_scenario(SCEN / "paper.toml", {**over, "faults": raw_fault})
    assert len(s.faults) == 1
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "faults[0].to_s" in lines[0] and "\n" not in lines[0]


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ({"engine.lookahead_m": 1e308}, "engine.lookahead_m"),
        ({"engine.ray_samples_max": 2**63 - 1}, "engine.ray_samples_max"),
        ({"engine.w_head": 1e308}, "engine.w_head"),
        ({"mission.region_cells": 2**63 - 1}, "mission.region_cells"),
        ({"mission.start_spacing_m": 1e308}, "mission.start_spacing_m"),
        ({"mission.duration_s": 1e9}, "mission.duration_s"),
        ({"mission.tick_s": 1e-9}, "mission.tick_s"),
        ({"territory.cell_size_m": 1e-300}, "territory.cell_size_m"),
        ({"territory.random_obstacles.count": 2**63 - 1}, "territory.random_obstacles.count"),
        ({"wind.gust_amplitude_mps": 1e308}, "wind.gust_amplitude_mps"),
        ({"wind.shear_ref_height_m": 1e308}, "wind.shear_ref_height_m"),
        ({"physics.physics_hz": 2**63 - 1}, "physics.physics_hz"),
        ({"gnss.bias_tau_s": 1e308}, "gnss.bias_tau_s"),
        ({"controller.t_r_cap_s": 1e308}, "controller.t_r_cap_s"),
        ({"seed": 2**64}, "seed"),
        ({"params.b": 10**400}, "params.b"),
        ({"mission.duration_s": 10**400}, "mission.duration_s"),
    ],
)
def test_upper_bounds(override: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(SCEN / "paper.toml", override)
    assert f"{key} = " in str(e.value), str(e.value)


def test_nesting_is_refused_without_recursion() -> None:
    from chaoswarm.mission.scenario import scenario_from_dict

    deep: list = []
    node = deep
    for _ in range(100_000):  # far beyond the interpreter's recursion limit
        node.append([])
        node = node[0]
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict({"name": "t", "description": deep})
    assert "nesting" in str(e.value)


def test_limits_for_the_command_line() -> None:
    """The CLI bounds flight-test arguments with these (docs/reliability.md)."""
    from chaoswarm.core import limits

    assert limits.MAX_FLIGHT_TEST_S == 3600.0 and limits.MAX_WIND_MPS == 60.0
    limits.check_range("--duration-s", 10.0, 0.0, limits.MAX_FLIGHT_TEST_S, strict_lo=True)
    with pytest.raises(ScenarioError) as e:
        limits.check_range("--wind-mps", 1e308, 0.0, limits.MAX_WIND_MPS)
    assert str(e.value) == "--wind-mps = 1e+308: expected a number >= 0 and <= 60"


def test_gust_after_the_end_is_said_once(caplog: pytest.LogCaptureFixture) -> None:
    over = {"wind.model": "gust", "wind.gust_start_s": 100.0}
    with caplog.at_level("WARNING"):
        load_scenario(SCEN / "sitl_wind.toml", over)
    (rec,) = caplog.records
    assert "wind.gust_start_s = 100" in rec.getMessage()
    caplog.clear()
    with caplog.at_level("WARNING"):
        load_scenario(SCEN / "sitl_wind.toml", {"wind.model": "gust", "wind.gust_start_s": 5.0})
    assert not caplog.records


def test_impossible_clearance_names_the_clearance() -> None:
    s = load_scenario(SCEN / "paper.toml", {"territory.random_obstacles.clearance_m": 10_000.0})
    with pytest.raises(ScenarioError) as e:
        prepare(s)
    assert "territory.random_obstacles.clearance_m = 10000.0" in str(e.value)


def test_a_gust_without_a_mean_wind_is_refused_at_load() -> None:
    """The 1 − cos gust travels with the mean wind: at 0 m/s the PyBullet model had no front
    and failed at the plant's start, after a sweep had been launched."""
    with pytest.raises(ScenarioError, match=r"wind\.speed_mps") as e:
        load_scenario(SCEN / "sitl_wind.toml", {"wind.model": "gust", "wind.speed_mps": 0.0})
    assert "gust" in str(e.value)
    load_scenario(SCEN / "sitl_wind.toml", {"wind.model": "constant", "wind.speed_mps": 0.0})
