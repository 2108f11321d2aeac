"""Software in the loop: the paper's engine, analyser and controller flying PyBullet multirotors.

Real PyBullet throughout (no mocks). Missions are 10-15 s on the paper's map with 2-3
Matrice-class drones, so the whole file stays well under a minute and a half.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.plant import Commands, Plant
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.result import MissionResult
from chaoswarm.mission.scenario import (
    GnssConfig,
    GnssPreset,
    Scenario,
    load_scenario,
    scenario_from_dict,
)

pytestmark = pytest.mark.physics

sim3d_plant = pytest.importorskip("sim3d.plant")
sim3d_replay = pytest.importorskip("chaoswarm.mission.replay")
record_mission, replay = sim3d_replay.record_mission, sim3d_replay.replay
PhysicsPlant = sim3d_plant.PhysicsPlant
BoundarySegments = sim3d_plant.BoundarySegments
geofence_velocity = sim3d_plant.geofence_velocity
braking_speed_mps = sim3d_plant.braking_speed_mps
cap_approach = sim3d_plant.cap_approach

SQUARE = [[0.0, 0.0], [530.0, 0.0], [530.0, 400.0], [0.0, 400.0]]


def _scenario(
    *,
    seed: int = 11,
    duration_s: float = 15.0,
    count: int = 3,
    wind: float = 0.0,
    gnss: str = "perfect",
    latency_s: float = 0.0,
    jitter_s: float = 0.0,
    loss: float = 0.0,
    crab: bool = True,
    faults: list[dict[str, Any]] | None = None,
    obstacles: bool = True,
    start_m: list[float] | None = None,
) -> Scenario:
    raw: dict[str, Any] = {
        "name": "sitl_test",
        "seed": seed,
        "territory": {"outer": SQUARE, "cell_size_m": 10.0},
        "mission": {"duration_s": duration_s, "plant": "physics", "mode": "adaptive"},
        "fleet": [
            {
                "model": "matrice300",
                "count": count,
                "cruise_speed_mps": 12.0,
                "scan_width_m": 40.0,
                "battery_wh": 593.0,
            }
        ],
        "physics": {"physics_hz": 240, "autopilot_hz": 48, "altitude_m": 30.0},
        "wind": {"model": "constant" if wind > 0 else "none", "speed_mps": wind, "from_deg": 90.0},
        "gnss": {"preset": gnss},
        "link": {"latency_s": latency_s, "jitter_s": jitter_s, "loss": loss},
        "autopilot": {"crab_compensation": crab},
        "faults": faults or [],
    }
    if obstacles:
        raw["territory"]["random_obstacles"] = {"count": 3, "density": [0.032, 0.299]}
    if start_m is not None:
        raw["mission"]["start_m"] = start_m
    return scenario_from_dict(raw)


@pytest.fixture(scope="module")
def calm() -> MissionResult:
    """Still air, perfect GNSS, ideal link."""
    return run_mission(_scenario())


@pytest.fixture(scope="module")
def consumer() -> MissionResult:
    """Still air, consumer GNSS (2.5 m CEP, 5 Hz, 0.15 s lag), ideal link."""
    return run_mission(_scenario(gnss="consumer"))


def test_plant_satisfies_the_protocol() -> None:
    plant = PhysicsPlant.from_spec(prepare(_scenario(duration_s=1.0)).plant_spec())
    try:
        assert isinstance(plant, Plant)
        assert plant.name == "physics" and plant.n_drones == 3
        obs = plant.observe()
        assert obs.pos_m.shape == (3, 2) and obs.reporting.all() and obs.active.all()
        assert plant.nav_sigma_m == 0.0
    finally:
        plant.close()


def test_perfect_gnss_claimed_equals_true(calm: MissionResult) -> None:
    assert calm.arrays.true_visits is not None
    np.testing.assert_array_equal(calm.arrays.visits, calm.arrays.true_visits)
    assert calm.extra["false_claimed"] == 0.0
    assert calm.extra["claimed_coverage"] == calm.extra["true_coverage"] > 0.0


def test_no_crash_in_calm_air(calm: MissionResult) -> None:
    assert calm.extra["crashes"] == 0
    assert all(d.active_at_end for d in calm.drones)
    assert not [e for e in calm.events if e.kind == "crash"]
    alt = calm.series["altitude_m_mean"]
    assert np.all(np.abs(alt - 30.0) < 1.0)  # the altitude loop holds the survey height


def test_energy_is_within_the_airframes_physical_band(calm: MissionResult) -> None:
    af = load_airframe("matrice300")
    hover_w = af.hover_shaft_power_w / af.powertrain_efficiency
    hover_wh = hover_w * calm.duration_s / 3600.0
    for d in calm.drones:
        assert 0.7 * hover_wh <= d.energy_wh <= 2.0 * hover_wh, (d.energy_wh, hover_wh)
    assert calm.extra["energy_wh"] == pytest.approx(calm.energy_wh)


def test_consumer_gnss_claims_cells_it_never_saw(consumer: MissionResult) -> None:
    assert consumer.arrays.true_visits is not None
    assert not np.array_equal(consumer.arrays.visits > 0, consumer.arrays.true_visits > 0)
    assert consumer.extra["false_claimed"] > 0.0
    assert consumer.extra["claimed_coverage"] != consumer.extra["true_coverage"]
    # The 3σ inflation needs the receiver's total per-axis σ: 2.5 m CEP / 1.1774.
    assert consumer.extra["nav_sigma_m"] == pytest.approx(2.5 / math.sqrt(2 * math.log(2)))


def test_gnss_sigma_override_is_the_total_sigma() -> None:
    gnss_params = sim3d_plant.gnss_params_from_config
    p = gnss_params(GnssConfig(preset=GnssPreset.CONSUMER, sigma_m=3.0, rate_hz=10.0))
    assert p.total_sigma_m == pytest.approx(3.0) and p.rate_hz == 10.0
    assert p.sigma_m / p.bias_sigma_m == pytest.approx(0.5 / math.sqrt(0.75))  # preset's split
    assert gnss_params(GnssConfig(preset=GnssPreset.PERFECT, sigma_m=2.0)).total_sigma_m == (
        pytest.approx(2.0)
    )
    assert gnss_params(GnssConfig(preset=GnssPreset.CONSUMER, sigma_m=0.0)).total_sigma_m == 0.0


def _fly_legs(crab: bool) -> dict[str, float]:
    """Scripted crosswind legs (north, then 45° east of north, 5 s each) in 8 m/s from the east."""
    s = _scenario(
        count=2, wind=8.0, gnss="consumer", crab=crab, obstacles=False, start_m=[265.0, 120.0]
    )
    plant = PhysicsPlant.from_spec(prepare(s).plant_spec())
    try:
        for k in range(200):  # 20 s
            track = math.pi / 2 - (math.pi / 4 if (k // 50) % 2 else 0.0)
            plant.step(Commands(np.full(2, track), np.full(2, 12.0), np.full(2, 30.0)), 0.1)
        out = plant.extra_metrics()
        out["final_wind_error_mps"] = float(
            np.max(np.linalg.norm(plant.wind_estimate_mps - np.array([-8.0, 0.0]), axis=1))
        )
        return out
    finally:
        plant.close()


def test_crosswind_estimate_converges_and_crab_compensation_pays() -> None:
    on, off = _fly_legs(True), _fly_legs(False)
    for m in (on, off):
        assert m["wind_estimate_error_mps"] < 1.0
        assert m["final_wind_error_mps"] < 1.0
        assert m["crashes"] == 0
    # Steady flight (turns excluded): the wind's bias between command and ground track.
    assert on["track_error_samples"] > 100 and off["track_error_samples"] > 100
    assert on["track_error_deg"] < 0.5 * off["track_error_deg"], (on, off)


def _replayed_track_errors(seed: int) -> tuple[float, float, int]:
    """Steady track error (deg) of one 60-s sitl_wind mission, crab on and off.

    Paired as bench/crab_replay.py pairs them: the mission flies closed loop with
    compensation on, its commands are recorded, and the same commands are flown again
    with compensation off (same seed: the same wind, GNSS and link draws).
    """
    path = Path(__file__).resolve().parents[1] / "scenarios" / "sitl_wind.toml"
    over = {"seed": seed, "mission.duration_s": 60.0}
    on = load_scenario(path, {**over, "autopilot.crab_compensation": True})
    off = load_scenario(path, {**over, "autopilot.crab_compensation": False})
    r_on, log = record_mission(on)
    m_off = replay(off, log)
    samples = min(r_on.extra["track_error_samples"], m_off["track_error_samples"])
    return r_on.extra["track_error_deg"], m_off["track_error_deg"], int(samples)


def test_recording_a_grid_mission_is_a_clear_error() -> None:
    path = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
    grid = load_scenario(path, {"mission.duration_s": 1.0})
    with pytest.raises(ValueError, match="does not fly the physics plant"):
        record_mission(grid)
    assert PhysicsPlant.step is sim3d_plant.PhysicsPlant.step  # the wrapper is gone again
    assert PhysicsPlant.step.__name__ == "step"


def test_crab_compensation_pays_under_the_engines_own_commands() -> None:
    """With the trimming integrator (vel_xy_wind_ff) compensation lowers the steady track
    error under the chaotic engine too, not only on held legs (docs/sitl.md: 10 of 10
    seeds); here seeds 0-4, every one with a steady figure. The engine and the guards
    rarely hold a command for long, so a mission may have only a handful of steady
    samples (seed 4: 3-7 of ~1800 ticks); an RMS of fewer than 10 is no figure, and such a
    seed is left out (at least three must remain)."""
    runs = [_replayed_track_errors(seed) for seed in range(5)]
    pairs = [(on, off) for on, off, samples in runs if samples >= 10]
    assert len(pairs) >= 3, runs
    for on, off in pairs:
        assert on < off, runs
    assert np.mean([off - on for on, off in pairs]) > 0.2, runs


def test_drone_loss_stops_that_drone_and_the_others_fly_on() -> None:
    s = _scenario(faults=[{"kind": "drone_loss", "drone": 1, "at_s": 5.0}])
    r = run_mission(s)
    losses = [e for e in r.events if e.kind == "drone_loss"]
    assert [(e.drone, e.t_s) for e in losses] == [(1, pytest.approx(5.0))]
    assert not r.drones[1].active_at_end and r.drones[0].active_at_end and r.drones[2].active_at_end
    after = r.arrays.trajectory_t_s >= 5.0 + 0.1
    lost = r.arrays.trajectory_m[after, 1]
    np.testing.assert_array_equal(lost, np.broadcast_to(lost[0], lost.shape))  # it stopped
    for i in (0, 2):  # the others keep flying
        moved = np.linalg.norm(
            r.arrays.trajectory_m[after][-1, i, :2] - r.arrays.trajectory_m[after][0, i, :2]
        )
        assert moved > 50.0
    assert r.extra["crashes"] == 0


def test_lost_drone_adds_no_true_cells() -> None:
    s = _scenario(duration_s=10.0, faults=[{"kind": "drone_loss", "drone": 0, "at_s": 2.0}])
    plant = PhysicsPlant.from_spec(prepare(s).plant_spec())
    try:
        cmds = Commands(np.zeros(3), np.full(3, 12.0), np.full(3, 30.0))
        for _ in range(21):
            plant.step(cmds, 0.1)
        frozen = plant.truth()
        assert not frozen.active[0] and frozen.active[1:].all()
        assert not plant.observe().active[0]
        for _ in range(20):
            plant.step(cmds, 0.1)
        later = plant.truth()
        np.testing.assert_array_equal(later.pos_m[0], frozen.pos_m[0])
        assert not later.active[0]
    finally:
        plant.close()


def test_link_blackout_does_not_crash_the_run_and_is_measured() -> None:
    s = _scenario(
        gnss="consumer",
        latency_s=0.1,
        jitter_s=0.02,
        loss=0.05,
        faults=[{"kind": "link_blackout", "from_s": 3.0, "to_s": 9.5}],
    )
    r = run_mission(s)
    assert [e.kind for e in r.events if e.kind == "link_blackout"] == ["link_blackout"]
    x = r.extra
    assert x["crashes"] == 0 and all(d.active_at_end for d in r.drones)
    # 65 ticks x 3 drones of commands pushed in the blackout are all lost, plus ~5 % random.
    assert x["uplink_lost"] >= 3 * 65
    in_flight = x["uplink_sent"] - x["uplink_delivered"] - x["uplink_lost"]
    assert 0 <= in_flight <= 3 * 2  # the last tick's commands are still in the air
    # A blackout longer than the redirect cooldown t_r = 5 s empties some t_r windows.
    assert x["uplink_max_gap_s"] > 6.0
    assert 0.0 < x["redirect_window_miss_rate"] < 1.0
    # The claimed coverage froze during the blackout (no telemetry came down).
    t = r.time_s
    during = (t > 3.5) & (t < 9.5)
    assert np.ptp(r.coverage_series[during]) == 0.0


def test_random_loss_only_costs_nothing_inside_the_redirect_window() -> None:
    r = run_mission(_scenario(duration_s=10.0, gnss="consumer", latency_s=0.1, loss=0.05))
    x = r.extra
    assert 0.01 < x["uplink_loss_measured"] < 0.12 and 0.0 < x["downlink_loss_measured"] < 0.15
    # 5 % loss, a command every 0.1 s: losing all 50 of a 5 s window has probability 1e-65.
    assert x["redirect_windows"] > 0 and x["redirect_window_miss_rate"] == 0.0


def test_gnss_dropout_reports_dead_reckoning_then_no_fix() -> None:
    """Dropout [2, 4) s of a 5 Hz receiver: the last fix is from t = 1.8 s.

    The drone reports its dead-reckoned solution while that fix is younger than the
    0.5 s timeout (up to t = 2.3 s), then 'no fix' (reporting False, position frozen at
    the ground station) until the fix at t = 4.0 s; the other drones report every tick.
    """
    s = _scenario(
        duration_s=6.0,
        gnss="consumer",
        faults=[{"kind": "gnss_dropout", "drone": 2, "from_s": 2.0, "to_s": 4.0}],
    )
    plant = PhysicsPlant.from_spec(prepare(s).plant_spec())
    try:
        assert plant.nav_timeout_s == pytest.approx(0.5)
        cmds = Commands(np.zeros(3), np.full(3, 8.0), np.full(3, 30.0))
        rep = {}
        for k in range(60):
            obs = plant.step(cmds, 0.1)
            rep[k + 1] = (obs.reporting.copy(), obs.pos_m[2].copy())
        assert all(rep[k][0][:2].all() for k in rep)  # the others: every tick
        assert all(rep[k][0][2] for k in range(1, 24))  # fixes, then dead reckoning to 2.3 s
        silent = range(24, 40)  # 2.4 ... 3.9 s: 'no fix'
        assert not any(rep[k][0][2] for k in silent)
        frozen = np.array([rep[k][1] for k in silent])
        np.testing.assert_array_equal(frozen, np.broadcast_to(frozen[0], frozen.shape))
        assert all(rep[k][0][2] for k in range(40, 61))  # the fix at 4.0 s is back
        x = plant.extra_metrics()
        assert x["downlink_no_fix"] == len(silent)
        assert [e.kind for e in plant.drain_events()] == ["gnss_dropout"]
        assert plant.truth().active.all()  # it kept flying its last command
    finally:
        plant.close()


def test_telemetry_carries_the_lag_free_nav_solution_every_tick() -> None:
    """A 5 Hz receiver with a 0.15 s lag but no position error, ideal link, 12 m/s east.

    One packet per drone per tick, every tick reporting. The reported position is the
    fix propagated to now: the receiver's lag (1.8 m at 12 m/s) and the 0.1-0.2 s hold
    between fixes are gone; what is left is the 0.1 m/s velocity noise integrated over
    at most 0.35 s (a few cm).
    """
    raw = _scenario(duration_s=4.0, gnss="consumer", obstacles=False).to_json()
    raw.pop("engine")
    raw["gnss"] = {"preset": "consumer", "sigma_m": 0.0}
    plant = PhysicsPlant.from_spec(prepare(scenario_from_dict(raw)).plant_spec())
    try:
        cmds = Commands(np.zeros(3), np.full(3, 12.0), np.full(3, 30.0))
        worst = 0.0
        for _ in range(40):
            obs = plant.step(cmds, 0.1)
            assert obs.reporting.all()
            err = np.linalg.norm(obs.pos_m - plant.truth().pos_m[:, :2], axis=1)
            worst = max(worst, float(err.max()))
        assert plant.truth().vel_mps[:, 0].min() > 10.0  # at speed: a lag would show
        assert worst < 0.3, worst
        x = plant.extra_metrics()
        assert x["downlink_sent"] == 3 * 40 and x["reporting_fraction"] == 1.0
    finally:
        plant.close()


def test_same_seed_same_result() -> None:
    s = _scenario(
        duration_s=10.0, wind=8.0, gnss="consumer", latency_s=0.1, jitter_s=0.02, loss=0.05
    )
    a, b = run_mission(s), run_mission(s)
    assert a.deterministic_json() == b.deterministic_json()


def test_heterogeneous_fleet_flies_one_cascade_per_model() -> None:
    raw = _scenario(duration_s=3.0).to_json()
    raw.pop("engine")
    raw["fleet"] = [
        {
            "model": "matrice300",
            "count": 1,
            "cruise_speed_mps": 12.0,
            "scan_width_m": 40.0,
            "battery_wh": 593.0,
        },
        {
            "model": "x500",
            "count": 2,
            "cruise_speed_mps": 8.0,
            "scan_width_m": 30.0,
            "battery_wh": 80.0,
        },
    ]
    plant = PhysicsPlant.from_spec(prepare(scenario_from_dict(raw)).plant_spec())
    try:
        assert [g.model for g in plant._ap.groups] == ["matrice300", "x500"]
        cmds = Commands(np.zeros(3), np.array([12.0, 8.0, 8.0]), np.full(3, 30.0))
        for _ in range(30):
            plant.step(cmds, 0.1)
        tr = plant.truth()
        assert tr.active.all() and np.all(np.abs(tr.pos_m[:, 2] - 30.0) < 1.0)
        assert np.all(tr.vel_mps[:, 0] > 4.0)  # all flying east
    finally:
        plant.close()


def test_bad_tick_is_a_clear_error() -> None:
    plant = PhysicsPlant.from_spec(prepare(_scenario(duration_s=1.0)).plant_spec())
    try:
        with pytest.raises(ScenarioError, match=r"mission\.tick_s"):
            plant.step(Commands(np.zeros(3), np.zeros(3), np.full(3, 30.0)), 0.1001)
    finally:
        plant.close()


def test_non_finite_state_is_a_failure_with_its_reason() -> None:
    plant = PhysicsPlant.from_spec(prepare(_scenario(duration_s=1.0)).plant_spec())
    try:
        plant._wind_now = np.full((3, 3), np.nan)  # a wind model gone bad
        plant._wind_steady = True
        with pytest.raises(SimulationFailure, match="non_finite"):
            for _ in range(3):
                plant.step(Commands(np.zeros(3), np.full(3, 5.0), np.full(3, 30.0)), 0.1)
    finally:
        plant.close()


# --- geofence ------------------------------------------------------------------------------
BRAKE = np.array([3.0])  # m/s² (one drone)


def _square_with_hole() -> BoundarySegments:
    return BoundarySegments.from_polygon(
        Polygon(SQUARE, [[[200.0, 150.0], [300.0, 150.0], [300.0, 250.0], [200.0, 250.0]]])
    )


def test_boundary_segments_inside_and_distance_outside() -> None:
    segs = _square_with_hole()
    assert segs.start_m.shape == (8, 2)  # 4 outer + 4 hole
    xy = np.array([[10.0, 10.0], [250.0, 200.0], [540.0, 200.0], [-3.0, -4.0], [195.0, 200.0]])
    np.testing.assert_array_equal(segs.contains(xy), [True, False, False, False, True])
    # in the hole: 50 m to its nearest side; east of Ω: 10 m; beyond the SW corner: 5 m.
    np.testing.assert_allclose(segs.outside_m(xy), [0.0, 50.0, 10.0, 5.0, 0.0])


def test_geofence_caps_the_approach_to_the_braking_speed() -> None:
    segs = _square_with_hole()
    margin, t_r = 2.0, 0.6
    # 20 m from the east wall, flying east at 12 m/s: the east component is capped to the
    # speed that stops 2 m inside, v = a (sqrt(t_r^2 + 2 d / a) - t_r), d = 18 m.
    v_allow = 3.0 * (math.sqrt(t_r**2 + 2 * 18.0 / 3.0) - t_r)
    assert float(braking_speed_mps(np.array(18.0), 3.0, t_r)) == pytest.approx(v_allow)
    out, hit = geofence_velocity(
        np.array([[510.0, 200.0]]), np.array([[12.0, 5.0]]), segs, margin, BRAKE
    )
    assert hit.all()
    np.testing.assert_allclose(out, [[v_allow, 5.0]])  # the slide along the wall is kept
    # Parallel to the wall, or far from every wall: untouched.
    for p, v in (([510.0, 200.0], [0.0, 12.0]), ([100.0, 100.0], [12.0, 0.0])):
        out, hit = geofence_velocity(np.array([p]), np.array([v]), segs, margin, BRAKE)
        assert not hit.any() and np.array_equal(out, [v])
    # Toward the hole's west side (10 m away): capped like a wall.
    v_hole = 3.0 * (math.sqrt(t_r**2 + 2 * 8.0 / 3.0) - t_r)
    out, _ = geofence_velocity(
        np.array([[190.0, 200.0]]), np.array([[12.0, 0.0]]), segs, margin, BRAKE
    )
    np.testing.assert_allclose(out, [[v_hole, 0.0]])
    # Into the NE corner: both walls cap their own component.
    d = 530.0 - 515.0 - margin
    v_c = 3.0 * (math.sqrt(t_r**2 + 2 * d / 3.0) - t_r)
    out, _ = geofence_velocity(
        np.array([[515.0, 385.0]]), np.array([[9.0, 9.0]]), segs, margin, BRAKE
    )
    np.testing.assert_allclose(out, [[v_c, v_c]])
    # 3 m outside the east wall, still flying east: pulled back at (3 + 2) / 2 s, capped at 2 m/s.
    out, _ = geofence_velocity(
        np.array([[533.0, 200.0]]), np.array([[12.0, 4.0]]), segs, margin, BRAKE
    )
    np.testing.assert_allclose(out, [[-2.0, 4.0]])


def test_geofence_counts_a_reflex_vertex_once() -> None:
    """L-shape: from (140, 140) the nearest point of both walls at the inner corner is the
    vertex (150, 150); its constraint must be applied once, not twice."""
    segs = BoundarySegments.from_polygon(
        Polygon([[0, 0], [400, 0], [400, 150], [150, 150], [150, 400], [0, 400]])
    )
    d = math.hypot(10.0, 10.0) - 2.0
    v_allow = 3.0 * (math.sqrt(0.36 + 2 * d / 3.0) - 0.6)
    v = np.array([[12.0, 12.0]]) / math.sqrt(2.0)
    out, hit = geofence_velocity(np.array([[140.0, 140.0]]), v, segs, 2.0, BRAKE)
    assert hit.all()
    np.testing.assert_allclose(out, v / 12.0 * v_allow)


def test_brake_first_lowers_the_cap_when_already_too_fast() -> None:
    toward = np.array([[[1.0, 0.0]]])
    cmd = np.array([[6.0, 3.0]])
    out, hit = cap_approach(cmd, toward, np.array([[5.0]]))
    assert hit.all() and np.allclose(out, [[5.0, 3.0]])
    # closing at 8 m/s with 5 allowed: the cap becomes 2 * 5 - 8 = 2 m/s
    out, _ = cap_approach(cmd, toward, np.array([[5.0]]), np.array([[8.0, 0.0]]))
    assert np.allclose(out, [[2.0, 3.0]])


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(1.0, 529.0),
    y=st.floats(1.0, 399.0),
    speed=st.floats(0.0, 15.0),
    hdg=st.floats(-math.pi, math.pi),
)
def test_geofence_never_lets_the_approach_exceed_the_braking_speed(
    x: float, y: float, speed: float, hdg: float
) -> None:
    segs = BoundarySegments.from_polygon(Polygon(SQUARE))  # walls orthogonal: exact caps
    p = np.array([[x, y]])
    v = speed * np.array([[math.cos(hdg), math.sin(hdg)]])
    out, hit = geofence_velocity(p, v, segs, 2.0, BRAKE)
    to_wall, _, dist = segs.nearest(p)
    gap = dist[0] - 2.0
    allow = braking_speed_mps(gap, 3.0, 0.6) + np.maximum(np.minimum(gap, 0.0) / 2.0, -2.0)
    approach = (to_wall[0] / dist[0][:, None]) @ out[0]
    assert np.all(approach <= allow + 1e-9)
    if not hit.any():
        assert np.array_equal(out, v)


def test_geofence_stops_a_drone_flown_at_the_wall() -> None:
    """Commanded east at 12 m/s from 90 m off the east wall for 12 s: without the fence it
    leaves Ω by more than 10 m (14 m measured, 19 m before the inflow thrust slowed the
    upwind leg by 0.3 m/s); with it, it stops inside (tolerance 1 m) and slides."""
    for gnss in ("perfect", "consumer"):
        s = _scenario(count=2, obstacles=False, gnss=gnss, wind=8.0, start_m=[440.0, 200.0])
        out = {}
        for fence in (False, True):
            plant = PhysicsPlant(prepare(s).plant_spec(), geofence=fence)
            try:
                hdg = np.full(2, math.radians(30.0))  # into the wall at 60°
                for _ in range(120):
                    plant.step(Commands(hdg, np.full(2, 12.0), np.full(2, 30.0)), 0.1)
                out[fence] = (plant.extra_metrics(), plant.truth().pos_m)
            finally:
                plant.close()
        (off, _), (on, pos) = out[False], out[True]
        assert off["max_outside_m"] > 10.0 and off["geofence_steps"] == 0
        assert on["max_outside_m"] <= 1.0 and on["geofence_steps"] > 0 and on["crashes"] == 0
        margin = 2.0 + (3.0 * 2.5 / math.sqrt(2 * math.log(2)) if gnss == "consumer" else 0.0)
        assert on["geofence_margin_m"] == pytest.approx(margin)
        assert np.all(pos[:, 0] < 530.0) and np.all(pos[:, 0] > 530.0 - margin - 5.0)
        assert np.all(pos[:, 1] > 250.0)  # the northward part of the command was kept


@pytest.mark.parametrize("kind", ["calm", "wind"])
def test_engine_missions_stay_inside_the_territory(kind: str) -> None:
    """20 s engine missions launched near the outline, three seeds each: no drone's true
    position leaves Ω by more than 1 m (the tolerance), and the fence did act."""
    kw: dict[str, Any] = (
        {"gnss": "consumer", "wind": 8.0, "latency_s": 0.1, "jitter_s": 0.02, "loss": 0.05}
        if kind == "wind"
        else {}
    )
    start = [20.0, 200.0] if kind == "calm" else [510.0, 40.0]
    steps = 0
    for seed in range(3):
        x = run_mission(_scenario(seed=seed, duration_s=20.0, start_m=start, **kw)).extra
        assert x["max_outside_m"] <= 1.0, (seed, x["max_outside_m"])
        assert x["crashes"] == 0
        steps += x["geofence_steps"]
    assert steps > 0


def test_min_pair_distance_of_a_hand_placed_pair() -> None:
    """(0, 0, 30) and (3, 4, 30): 5 m; a closer third drone that is not flying is ignored,
    and the 3-D distance counts the height (1 m apart straight above: 1 m)."""
    from sim3d.metrics import min_pair_distance

    pos = np.array([[0.0, 0.0, 30.0], [3.0, 4.0, 30.0], [0.5, 0.0, 30.0]])
    assert min_pair_distance(pos, np.array([True, True, False])) == pytest.approx(5.0)
    assert min_pair_distance(pos, np.array([True, True, True])) == pytest.approx(0.5)
    assert min_pair_distance(pos, np.array([True, False, False])) == math.inf
    stacked = np.array([[10.0, 10.0, 30.0], [10.0, 10.0, 31.0]])
    assert min_pair_distance(stacked, np.ones(2, dtype=bool)) == pytest.approx(1.0)
    # the k-d tree path (> 64 drones) agrees with all pairs
    rng = np.random.default_rng(0)
    many = rng.uniform(0.0, 500.0, (200, 3))
    d = np.linalg.norm(many[:, None] - many[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert min_pair_distance(many, np.ones(200, dtype=bool)) == pytest.approx(d.min())


def test_min_separation_is_the_closest_true_approach() -> None:
    """Two hovering drones (speed 0): the closest approach is their distance at spawn."""
    s = _scenario(count=2, obstacles=False, duration_s=2.0, start_m=[265.0, 200.0])
    plant = PhysicsPlant.from_spec(prepare(s).plant_spec())
    try:
        d0 = float(np.linalg.norm(np.diff(plant.truth().pos_m, axis=0)))
        for _ in range(10):
            plant.step(Commands(np.zeros(2), np.zeros(2), np.full(2, 30.0)), 0.1)
        m = plant.extra_metrics()
        assert m["min_separation_samples"] == 11
        assert m["min_separation_m"] == pytest.approx(d0, abs=0.3)
        assert 0 < m["min_separation_m"] < 30.0
    finally:
        plant.close()
