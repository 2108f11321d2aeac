"""Return to launch (issue #13, item 1): the energy-home prediction, the flight home, the
landing on both plants, and how a mission ends."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.app.cli import main
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.fleet import Fleet, FleetGroup
from chaoswarm.core.plant import DESCENT, Commands
from chaoswarm.mission.homing import (
    APPROACH_DECEL_MPS2,
    APPROACH_TAU_S,
    LAND_RADIUS_M,
    HomeEnergy,
    HomePaths,
    ground_speed_mps,
)
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario
from chaoswarm.plants.energy import PowerModel

SCENARIO = """
name = "homing"
seed = 4
[territory]
outer = [[0.0, 0.0], [240.0, 0.0], [240.0, 160.0], [0.0, 160.0]]
cell_size_m = 10.0
obstacles = [ {{ center_m = [120.0, 80.0], radius_m = 25.0 }} ]
[mission]
duration_s = {duration}
mode = "{mode}"
start_m = [20.0, 20.0]
{extra}
[[fleet]]
model = "matrice300"
count = 3
cruise_speed_mps = 12.0
scan_width_m = 20.0
battery_wh = {battery}
"""


def _scenario(tmp_path: Path, *, duration=300.0, mode="adaptive", battery=16.0, extra=""):
    p = tmp_path / "s.toml"
    p.write_text(SCENARIO.format(duration=duration, mode=mode, battery=battery, extra=extra))
    return load_scenario(p)


def _flat_model(power_w: float) -> PowerModel:
    """A power model that draws ``power_w`` at every speed (tip speed → ∞, no induced part)."""
    return PowerModel("flat", power_w, 0.0, 1e12, 1.0, 0.0, 1.0)


# -- the prediction --------------------------------------------------------------------
def test_wind_triangle_ground_speeds() -> None:
    v_a = np.full(4, 10.0)
    track = np.zeros(4)
    wind = np.array([[-4.0, 0.0], [0.0, 6.0], [-3.0, 4.0], [0.0, 11.0]])
    g = ground_speed_mps(v_a, track, wind)
    # head wind subtracts; crosswind: sqrt(V² − c²); both; a crosswind above V_a: no way home
    np.testing.assert_allclose(g, [6.0, 8.0, math.sqrt(100.0 - 16.0) - 3.0, 0.0], rtol=1e-12)


def test_energy_home_at_constant_power_is_hand_derived() -> None:
    p_w, v, omega, d, h = 400.0, 10.0, math.pi / 2, 500.0, 30.0
    he = HomeEnergy([_flat_model(p_w)], np.array([v]), np.array([omega]), margin=0.0)
    assert he.airspeed_mps[0] == v  # P/V falls with V: the max-range speed is the cap
    leg = he.leg(np.array([d]), np.zeros(1), np.zeros((1, 2)), h)
    t_descent = (h - 3.0) / 1.5 + 3.0 / 0.5  # DESCENT: 1.5 m/s, 0.5 m/s below 3 m: 24 s
    tau, a = APPROACH_TAU_S, APPROACH_DECEL_MPS2  # brake at a, then v = d / τ below 2aτ = 6 m/s
    t_approach = v / (2 * a) + tau * math.log(2 * a * tau * tau / LAND_RADIUS_M)
    expect = p_w * (d / v + math.pi / omega + t_approach + t_descent) / 3600.0
    assert leg.energy_wh[0] == pytest.approx(expect, rel=1e-12)
    assert t_descent == pytest.approx(float(DESCENT.time_to_ground_s(h)))


def test_head_wind_costs_the_wind_triangle_and_the_margin_scales() -> None:
    p_w, v, d = 400.0, 10.0, 600.0
    he = HomeEnergy([_flat_model(p_w)] * 2, np.full(2, v), np.full(2, math.pi), margin=0.1)
    wind = np.array([[-4.0, 0.0], [0.0, 0.0]])  # drone 0 flies east into a 4 m/s head wind
    leg = he.leg(np.full(2, d), np.zeros(2), wind, 10.0)
    assert leg.ground_speed_mps[0] == pytest.approx(6.0)
    np.testing.assert_allclose(leg.airspeed_mps, [v, v])
    # the cruise term d / g and the braking g / 2a differ (both still reach 2aτ = 6 m/s)
    cruise = 1.1 * p_w * d * (1 / 6.0 - 1 / 10.0) / 3600.0
    approach = 1.1 * p_w * (6.0 - 10.0) / (2 * APPROACH_DECEL_MPS2) / 3600.0
    assert leg.energy_wh[0] - leg.energy_wh[1] == pytest.approx(cruise + approach, rel=1e-12)
    # a wind the drone cannot beat: it never gets home
    hopeless = he.leg(np.full(2, d), np.zeros(2), np.full((2, 2), [-12.0, 0.0]), 10.0)
    assert np.all(np.isinf(hopeless.energy_wh))


def test_real_airframe_returns_at_its_max_range_speed() -> None:
    pm = PowerModel.from_airframe(load_airframe("matrice300"))
    he = HomeEnergy([pm], np.array([23.0]), np.array([math.pi / 2]))
    assert he.airspeed_mps[0] == pytest.approx(pm.max_range_speed_mps())
    assert he.hover_w[0] == pytest.approx(pm.hover_power_w)


def test_path_home_goes_round_a_wall() -> None:
    free = np.ones((10, 10), dtype=bool)
    free[0:8, 5] = False  # a wall at x ∈ [50, 60) m from y = 0 to 80 m
    paths = HomePaths(free, np.zeros(2), 10.0, np.array([[15.0, 15.0]]))
    dist, track = paths.route(np.array([[85.0, 15.0]]))
    # the shortest way over the wall's top corners (60, 80), (50, 80); the cell path is longer
    around = math.hypot(25.0, 65.0) + 10.0 + math.hypot(35.0, 65.0)
    assert around < dist[0] < 1.25 * around
    assert 0.0 < track[0] < math.pi  # heads north first (up to the gap), not west into it
    d_near, _ = paths.route(np.array([[25.0, 15.0]]))
    assert d_near[0] == pytest.approx(10.0)  # in sight: the straight line


# -- the grid plant's landing ----------------------------------------------------------
def test_grid_landing_descends_by_the_profile_at_hover_power() -> None:
    from chaoswarm.algorithm.territory import Territory
    from chaoswarm.plants.grid import GridPlant

    fleet = Fleet.from_groups([FleetGroup("matrice300", 1, 12.0, 20.0, 100.0)], {"matrice300": 23})
    terr = Territory([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])
    plant = GridPlant(terr, fleet, np.array([[20.0, 20.0]]), np.zeros(1), 30.0)
    cmd = Commands(np.zeros(1), np.array([12.0]), np.full(1, 30.0), land=np.ones(1, bool))
    hold = Commands(np.zeros(1), np.array([12.0]), np.full(1, 30.0))  # the latch holds
    obs = plant.step(cmd, 0.1)
    while obs.active[0]:
        obs = plant.step(hold, 0.1)
    (ev,) = plant.drain_events()
    assert ev.kind == "landed" and ev.t_s == pytest.approx(24.0)  # 27/1.5 + 3/0.5
    assert ev.detail["touchdown_mps"] == DESCENT.slow_mps
    assert ev.detail["distance_from_launch_m"] == 0.0  # it stopped where it was told
    hover_wh = PowerModel.from_airframe(load_airframe("matrice300")).hover_power_w * 24.0 / 3600
    assert obs.energy_wh[0] == pytest.approx(hover_wh, rel=1e-9)
    assert plant.truth().pos_m[0, 2] == 0.0


# -- grid missions ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def returned(tmp_path_factory: pytest.TempPathFactory):
    sc = _scenario(tmp_path_factory.mktemp("rtl"))
    return sc, run_mission(sc)


def test_every_drone_returns_and_lands_with_its_reserve(returned) -> None:
    sc, res = returned
    fleet_wh = sc.fleet[0].battery_wh
    s = res.summary()
    assert s["mission_end"] == "battery"
    assert s["drones_returned"] == 3 and s["depleted_in_air"] == 0
    for d in res.drones:
        assert fleet_wh - d.energy_wh >= 0.2 * fleet_wh  # landed with at least the reserve
        assert not d.active_at_end
    assert s["energy_left_wh"] == pytest.approx(sum(fleet_wh - d.energy_wh for d in res.drones))
    kinds = [(e.kind, e.drone) for e in res.events if e.kind in ("return", "landed")]
    for i in range(3):  # each drone: one return, then one landing near its launch point
        assert kinds.count(("return", i)) == 1 and kinds.count(("landed", i)) == 1
        assert kinds.index(("return", i)) < kinds.index(("landed", i))
    for e in res.events:
        if e.kind == "landed":
            assert e.detail["distance_from_launch_m"] < LAND_RADIUS_M
        if e.kind == "return":  # the trigger: left − predicted reached the reserve
            left, pred = e.detail["energy_left_wh"], e.detail["predicted_home_wh"]
            assert left - pred <= 0.2 * fleet_wh < left - pred + 0.2  # within one tick's use
    # the mission ended when the last drone touched down, and every series ends there
    assert res.duration_s < sc.mission.duration_s
    n = round(res.duration_s / sc.mission.tick_s) + 1
    assert len(res.time_s) == len(res.coverage_series) == n
    assert res.arrays.trajectory_t_s[-1] == pytest.approx(res.duration_s)


def test_same_seed_same_mission(returned) -> None:
    sc, res = returned
    again = run_mission(sc)
    assert again.deterministic_json() == res.deterministic_json()


def test_the_check_screen_skips_no_return(returned, monkeypatch) -> None:
    import chaoswarm.mission.homing as homing

    sc, res = returned
    monkeypatch.setattr(homing, "CHECK_MAX_GAP_S", 0.0)  # check every tick
    every_tick = run_mission(sc)
    assert every_tick.deterministic_json() == res.deterministic_json()


def test_the_path_free_bound_sends_home_on_the_same_tick(tmp_path: Path, monkeypatch) -> None:
    """The calm-air bound (the longest way home there is: ~5 km here, ~75 Wh) answers the
    early checks of a 120 Wh mission without a path; with it off and the exact check run
    every tick, the mission is the same."""
    import chaoswarm.mission.homing as homing

    sc = _scenario(tmp_path, duration=900.0, battery=120.0, extra="tick_s = 0.5")
    res = run_mission(sc)
    assert res.summary()["drones_returned"] == 3
    answered = []
    bound = homing.Homing._clear_by_bound

    def spy(self, obs):
        answered.append(bound(self, obs))
        return answered[-1]

    monkeypatch.setattr(homing.Homing, "_clear_by_bound", spy)
    assert run_mission(sc).deterministic_json() == res.deterministic_json()
    assert any(answered) and not all(answered)  # early checks by the bound, late ones exact
    monkeypatch.setattr(homing.Homing, "_clear_by_bound", lambda self, obs: False)
    monkeypatch.setattr(homing, "CHECK_MAX_GAP_S", 0.0)
    assert run_mission(sc).deterministic_json() == res.deterministic_json()


def test_paths_home_are_built_only_when_a_check_needs_them(tmp_path: Path, monkeypatch) -> None:
    import chaoswarm.mission.homing as homing

    built = []
    init = homing.HomePaths.__init__

    def spy(self, *a, **k):
        built.append(1)
        init(self, *a, **k)

    monkeypatch.setattr(homing.HomePaths, "__init__", spy)
    run_mission(_scenario(tmp_path, duration=60.0, battery=593.0))  # far from the reserve
    assert built == []
    run_mission(_scenario(tmp_path, battery=16.0))  # goes home: one field, built once
    assert built == [1]


def test_without_return_drones_run_empty(tmp_path: Path) -> None:
    res = run_mission(_scenario(tmp_path, extra="return_to_launch = false"))
    s = res.summary()
    assert s["depleted_in_air"] == 3 and s["drones_returned"] == 0
    assert s["mission_end"] == "battery" and s["energy_left_wh"] == 0.0
    assert not any(e.kind == "return" for e in res.events)


def test_stop_at_coverage_ends_at_the_first_tick_past_it(tmp_path: Path) -> None:
    res = run_mission(_scenario(tmp_path, battery=500.0, extra="stop_at_coverage = 0.3"))
    assert res.summary()["mission_end"] == "coverage"
    assert res.coverage_series[-1] >= 0.3 > res.coverage_series[-2]  # grid: claimed = true
    assert res.duration_s < 300.0


def test_an_early_end_cuts_every_series_at_the_real_end(tmp_path: Path) -> None:
    extra = "stop_at_coverage = 0.3\n\n[targets]\ncount = 50"
    res = run_mission(_scenario(tmp_path, battery=500.0, extra=extra))
    n = len(res.time_s)
    assert res.summary()["mission_end"] == "coverage" and n < 3001
    assert len(res.series["pod"]) == len(res.series["coverage_factor"]) == n
    assert res.series["pod"][-1] == res.summary()["targets_found"] / 50


def test_duration_end_with_a_big_battery(tmp_path: Path) -> None:
    res = run_mission(_scenario(tmp_path, duration=20.0, battery=500.0))
    s = res.summary()
    assert s["mission_end"] == "duration" and s["drones_returned"] == 0
    assert res.duration_s == 20.0 and len(res.time_s) == 201


@pytest.mark.parametrize("mode", ["lawnmower", "frontier", "random", "random_search", "fixed"])
def test_baselines_and_fixed_re_spread_and_bring_everyone_home(tmp_path: Path, mode) -> None:
    res = run_mission(_scenario(tmp_path, mode=mode, battery=12.0))
    s = res.summary()
    assert s["mission_end"] == "battery" and s["drones_returned"] == 3
    assert s["depleted_in_air"] == 0


# -- bad input -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("line", "key"),
    [
        ("battery_reserve = 1.0", "mission.battery_reserve"),
        ("battery_reserve = -0.1", "mission.battery_reserve"),
        ("stop_at_coverage = 0.0", "mission.stop_at_coverage"),
        ("stop_at_coverage = 1.5", "mission.stop_at_coverage"),
        ('return_to_launch = "yes"', "mission.return_to_launch"),
        ("retrun_to_launch = true", "mission.retrun_to_launch"),
    ],
)
def test_bad_keys_exit_2_with_one_line(
    line: str, key: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(SCENARIO.format(duration=10.0, mode="adaptive", battery=16.0, extra=line))
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--json"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and key in lines[0] and str(p) in lines[0], lines
    assert not out.exists()


# -- the physics plant -----------------------------------------------------------------
PHYSICS = """
name = "homing_physics"
seed = 3
[territory]
outer = [[0.0, 0.0], [120.0, 0.0], [120.0, 100.0], [0.0, 100.0]]
cell_size_m = 10.0
[mission]
duration_s = 60.0
mode = "adaptive"
plant = "physics"
start_m = [20.0, 20.0]
[[fleet]]
model = "matrice300"
count = 1
cruise_speed_mps = 8.0
scan_width_m = 20.0
battery_wh = 5.0
[physics]
altitude_m = 6.0
[wind]
model = "none"
[gnss]
preset = "perfect"
[link]
latency_s = 0.0
jitter_s = 0.0
loss = 0.0
"""


@pytest.mark.physics
def test_physics_drone_flies_home_and_lands_softly(tmp_path: Path) -> None:
    from sim3d.landing import HARD_LANDING_MPS

    p = tmp_path / "p.toml"
    p.write_text(PHYSICS)
    res = run_mission(load_scenario(p))
    s = res.summary()
    assert s["mission_end"] == "battery" and s["drones_returned"] == 1
    assert s["crashes"] == 0 and s["depleted_in_air"] == 0
    (ret,) = [e for e in res.events if e.kind == "return"]
    (land,) = [e for e in res.events if e.kind == "landed"]
    assert ret.detail["distance_home_m"] > 20.0  # it really had to fly home
    assert land.detail["distance_from_launch_m"] < 2.0
    assert 0.2 < land.detail["touchdown_mps"] < HARD_LANDING_MPS
    assert land.detail["hard_landing"] is False
    assert 5.0 - res.drones[0].energy_wh >= 0.2 * 5.0  # home with the reserve
    assert res.arrays.trajectory_m[-1, 0, 2] < 0.5  # on the ground
    assert len(res.time_s) == len(res.series["true_coverage"]) == len(res.series["wind_est_e"])
