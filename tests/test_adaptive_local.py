"""Mode adaptive_local (issue #14 item 4): each drone adapts θ to the profile of its window."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from chaoswarm.algorithm.analyser import LocalAnalyser, TerritoryAnalyser
from chaoswarm.algorithm.controller import LocalAdaptiveController, make_controller
from chaoswarm.algorithm.engine import DroneParams
from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import BASELINE, Params
from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import make_planner, run_mission
from chaoswarm.mission.scenario import scenario_from_dict

# 600 m × 200 m. Left half: rooms separated by 10 m walls at x = 60, 130, 200 and 270 m,
# each wall with a 20 m neck at y ∈ [90, 110] (notches from the bottom and top edges).
# Right half (x > 280 m): open.
WALLS = (60.0, 130.0, 200.0, 270.0)


def _outer() -> list[list[float]]:
    bottom = [[0.0, 0.0]]
    for x in WALLS:
        bottom += [[x, 0.0], [x, 90.0], [x + 10, 90.0], [x + 10, 0.0]]
    top = []
    for x in reversed(WALLS):
        top += [[x + 10, 200.0], [x + 10, 110.0], [x, 110.0], [x, 200.0]]
    return [*bottom, [600.0, 0.0], [600.0, 200.0], *top, [0.0, 200.0]]


# Drones 0, 1 in the rooms, 2, 3 in the open half.
STARTS = np.array([[30.0, 100.0], [240.0, 100.0], [420.0, 100.0], [560.0, 100.0]])


def _scenario(**mission) -> object:
    return scenario_from_dict(
        {
            "name": "rooms_and_open",
            "territory": {"outer": _outer(), "cell_size_m": 10.0},
            "mission": {"duration_s": 20.0, "tick_s": 0.1, "start_m": [450.0, 100.0], **mission},
            "fleet": [
                {
                    "model": "matrice300",
                    "count": 4,
                    "cruise_speed_mps": 10.0,
                    "scan_width_m": 20.0,
                    "battery_wh": 593.0,
                }
            ],
        }
    )


def _setup(sc):
    return dataclasses.replace(prepare(sc, 0), start_pos_m=STARTS.copy())


@pytest.fixture(scope="module")
def local() -> LocalAnalyser:
    terr = Territory(_outer())
    grid = CoverageGrid(terr, 10.0, 4)
    return LocalAnalyser(TerritoryAnalyser(terr, grid), 200.0)


def test_window_lattice_and_static_layer_by_hand(local: LocalAnalyser) -> None:
    # Lattice spacing W/2 = 100 m from (0, 0): (30, 100) -> (0, 1), box [-100, 100] × [0, 200].
    assert local.window_index(STARTS).tolist() == [[0, 1], [2, 1], [4, 1], [6, 1]]
    # Ω ∩ box: room [0, 60] × [0, 200], the neck [60, 70] × [90, 110], room [70, 100] × [0, 200]:
    # |P| = 12000 + 200 + 6000 = 18200 m², |∂P| = 960 m (200 + 60 + 90 + 10 + 90 + 30 + 200
    # + 30 + 90 + 10 + 90 + 60), w̄ = 18.958 m. Erosion splits P when the 20 m neck closes,
    # r_crit = 10 m, so γ = 10 / (2 · 18.958) = 0.2637 < 0.5: Rule 3 fires.
    left = local.static_of((0, 1))
    assert left.gamma == pytest.approx(10.0 / (2 * 18200 / 960), rel=5e-3)
    # (420, 100) -> (4, 1): box [300, 500] × [0, 200], a 200 m square: γ = 1, κ = 0, δ = 1.
    right = local.static_of((4, 1))
    assert right.gamma == pytest.approx(1.0, abs=2e-3)
    assert right.kappa == pytest.approx(0.0, abs=1e-12) and right.delta == pytest.approx(1.0)
    # (560, 100) -> (6, 1): box [500, 700] clips to a 100 × 200 strip: γ = 1/2 + 100/400.
    assert local.static_of((6, 1)).gamma == pytest.approx(0.75, rel=5e-3)
    n = local.windows_computed
    local.static_of((0, 1))
    assert local.windows_computed == n  # cached by lattice index


def test_window_dynamic_layer_is_the_grid_restricted_to_the_window() -> None:
    terr = Territory(_outer())
    grid = CoverageGrid(terr, 10.0, 2)
    loc = LocalAnalyser(TerritoryAnalyser(terr, grid), 200.0)
    # Two drones on one spot: every footprint cell gets two scan events (one redundant).
    p = np.array([[450.0, 100.0], [450.0, 100.0]])
    grid.mark(p, np.array([20.0, 20.0]), np.array([True, True]))
    marked = int(np.count_nonzero(grid.visits))
    assert marked > 0
    d = loc.dynamic_of((4, 1))  # box [300, 500] × [0, 200] holds every marked cell
    assert d.phi == pytest.approx(marked / 400)  # 20 × 20 free cells in the window
    assert d.rho_r == pytest.approx(grid.rho_r)
    assert d.C_u == 1  # the rest of the window is one 8-connected unscanned cluster
    empty = loc.dynamic_of((0, 1))
    assert (empty.phi, empty.rho_r) == (0.0, 0.0)


def test_left_drones_fire_rule_3_and_right_drones_do_not(local: LocalAnalyser) -> None:
    ctl = make_controller(Mode.ADAPTIVE_LOCAL, n_drones=4)
    assert isinstance(ctl, LocalAdaptiveController)
    theta = ctl.update(0.0, local.profiles(STARTS))
    fired3 = sorted({f.drone for f in ctl.firings if f.rule == 3})
    assert fired3 == [0, 1]
    # Rule 3 lowers ξ and s_max: only the left drones move, by α · Δ from θ₀.
    assert theta.xi[0] == pytest.approx(BASELINE.xi + 0.35 * -0.25)
    assert theta.xi[2] == BASELINE.xi and theta.xi[3] == BASELINE.xi
    assert theta.s_max_cells[1] < BASELINE.s_max_cells == theta.s_max_cells[2]
    doc = json.loads(json.dumps(ctl.to_json()))
    assert {f["drone"] for f in doc["firings"] if f["rule"] == 3} == {0, 1}


def test_mission_records_per_drone_theta_and_firings() -> None:
    sc = _scenario()
    r = run_mission(sc, mode="adaptive_local", setup=_setup(sc))
    at0 = {e.drone for e in r.events if e.kind == "rule" and e.detail["rule"] == 3 and e.t_s == 0}
    assert at0 == {0, 1}
    assert all(e.drone is not None for e in r.events if e.kind == "rule")
    rows = r.theta_drones
    assert {row["drone"] for row in rows} == {0, 1, 2, 3}
    first = [row for row in rows if row["t_s"] == 5.0]
    assert len(first) == 4 and first[0]["xi"] < first[2]["xi"]
    assert r.to_json()["theta_drones"] == rows
    # The whole-map controller sees one γ for everyone: Rule 3 fires swarm-wide, no drone.
    g = run_mission(sc, mode="adaptive", setup=_setup(sc))
    assert {e.drone for e in g.events if e.kind == "rule" and e.detail["rule"] == 3} == {None}
    assert "theta_drones" not in g.to_json()


def test_same_seed_same_result() -> None:
    sc = _scenario()
    a = run_mission(sc, mode="adaptive_local", seed=3)
    b = run_mission(sc, mode="adaptive_local", seed=3)
    assert a.deterministic_json() == b.deterministic_json()


def test_engine_with_equal_per_drone_theta_matches_one_theta() -> None:
    # With four equal rows every mean is exact, so both paths must give the same bits.
    from chaoswarm.plants.grid import GridPlant

    sc = _scenario()
    setup = _setup(sc)
    theta = dataclasses.replace(BASELINE, n_d=13.0, b=2.5, psi_max_rad=math.radians(12.0))
    per = DroneParams.from_params([theta] * 4)
    out = []
    for th in (theta, per):
        plant = GridPlant.from_spec(setup.plant_spec())
        grid = CoverageGrid(setup.territory, 10.0, 4)
        eng = make_planner(Mode.FIXED, setup, grid, 0)
        obs = plant.observe()
        headings = []
        for _ in range(150):
            grid.mark(obs.pos_m, setup.fleet.scan_radius_m, obs.active)
            cmd = eng.step(obs, th, 0.1)
            headings.append(cmd.heading_rad.copy())
            obs = plant.step(cmd, 0.1)
        out.append(np.array(headings))
    assert np.array_equal(out[0], out[1])


def test_per_drone_turn_limit_and_candidate_count() -> None:
    from chaoswarm.plants.grid import GridPlant

    sc = _scenario()
    setup = _setup(sc)
    slow = dataclasses.replace(BASELINE, psi_max_rad=math.radians(5.0), n_d=5.0)
    fast = dataclasses.replace(BASELINE, psi_max_rad=math.radians(30.0), n_d=20.0)
    per = DroneParams.from_params([slow, fast, slow, fast])
    assert per.n_directions().tolist() == [5, 20, 5, 20]
    assert per.tau == BASELINE.tau and per.swarm().n_d == 12.5
    plant = GridPlant.from_spec(setup.plant_spec())
    grid = CoverageGrid(setup.territory, 10.0, 4)
    eng = make_planner(Mode.FIXED, setup, grid, 0)
    obs = plant.observe()
    prev = np.asarray(obs.heading_rad).copy()
    for _ in range(50):
        grid.mark(obs.pos_m, setup.fleet.scan_radius_m, obs.active)
        cmd = eng.step(obs, per, 0.1)
        turn = np.abs(np.angle(np.exp(1j * (cmd.heading_rad - prev))))
        assert np.all(turn <= per.psi_max_rad + 1e-12)
        prev = cmd.heading_rad.copy()
        obs = plant.step(cmd, 0.1)


def test_drone_params_checks_its_shape() -> None:
    with pytest.raises(ValueError):
        DroneParams(np.zeros((3, 9)))
    d = DroneParams.from_params([BASELINE, Params(b=3.0)])
    assert d.drone(1).b == 3.0 and d.values.flags.writeable is False


def test_local_window_is_a_scenario_key() -> None:
    assert _scenario().controller.local_window_m == 200.0
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(
            {
                "territory": {"outer": _outer()},
                "fleet": [{"model": "matrice300", "count": 1, "cruise_speed_mps": 10.0,
                           "scan_width_m": 20.0, "battery_wh": 500.0}],
                "controller": {"local_window_m": -1.0},
            }
        )  # fmt: skip
    assert err.value.key == "controller.local_window_m"


@pytest.mark.physics
def test_adaptive_local_flies_on_the_physics_plant() -> None:
    from pathlib import Path

    from chaoswarm.mission.scenario import load_scenario

    sc = load_scenario(
        Path(__file__).resolve().parents[1] / "scenarios" / "sitl_calm.toml",
        {"mission.duration_s": 6.0},
    )
    r = run_mission(sc, mode="adaptive_local", plant="physics")
    assert r.plant == "physics" and r.mode == "adaptive_local"
    assert 0.0 < r.coverage <= 1.0
    assert {row["drone"] for row in r.theta_drones} == set(range(sc.n_drones))
