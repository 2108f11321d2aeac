"""Closed-loop flights in real PyBullet: the autopilot on every airframe, against the linear model.

Flights are shared through module-scoped fixtures (one still-air flight per airframe,
one Matrice flight in a 10 m/s wind) to keep the file fast.

Tolerances (stated here and in docs/physics.md):

* hover: altitude RMS < 0.1 m over the 10 s hover phase;
* linear check (1 m altitude step, small velocity step, still air): rise time within
  10 % of the linear model, overshoot within 0.05 (absolute, fraction of the step);
* 10 m altitude step: final error < 0.1 m, overshoot < 5 %, and the rise time within
  25 % of the larger of the linear prediction and the climb-rate limit 0.8 · 10 m / 3 m/s
  (the climb limit makes the large step slower than the linear model);
* 10 m/s wind: the ground-velocity error at the end of the cruise step < 0.2 m/s.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.cascade import Cascade, CascadeCommand, CascadeConfig, EstimatedState
from chaoswarm.core.airframes import G_MPS2, available_airframes, load_airframe
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.rotor import level_trim
from sim3d.commands import airframe_command, flight_test_command
from sim3d.flight_test import FlightTestResult, designed_gains, flight_test, step_metrics
from sim3d.multirotor import MultirotorSwarm, OutReason
from sim3d.vehicle_adapter import vehicle_params
from sim3d.world import World

pytestmark = pytest.mark.physics

MODELS = available_airframes()


@pytest.fixture(scope="module")
def still() -> dict[str, FlightTestResult]:
    return {m: flight_test(m) for m in MODELS}


@pytest.fixture(scope="module")
def windy() -> FlightTestResult:
    return flight_test("matrice300", wind_mps=10.0, wind_from_deg=250.0)


# -- trim -------------------------------------------------------------------------------
@pytest.mark.parametrize("model", MODELS)
def test_autopilot_hover_rotor_speeds_give_thrust_equal_to_weight(model: str) -> None:
    af = load_airframe(model)
    vehicle = vehicle_params(af)
    cascade = Cascade.build(vehicle, designed_gains(model, 48))
    w_h = cascade.hover_rotor_speed_radps(1)
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 10.0]], initial_rotor_speed_radps=w_h)
        s.step(w_h)
        assert s.thrust_n[0] == pytest.approx(af.mass_kg * G_MPS2, rel=1e-9)
        assert np.abs(s.state().omega_body_radps).max() < 1e-9  # no net torque either


# -- flights ----------------------------------------------------------------------------
@pytest.mark.parametrize("model", MODELS)
def test_every_airframe_holds_hover_and_matches_the_power_model(
    still: dict[str, FlightTestResult], model: str
) -> None:
    r = still[model]
    assert not r.crashed and r.crash_reason is None
    assert r.hover_alt_rms_m is not None and r.hover_alt_rms_m < 0.1
    # Still-air hover draws exactly the model's k km ω_h³ / η (the drone is in trim).
    assert r.hover_power_w == pytest.approx(r.hover_power_model_w, rel=1e-3)


@pytest.mark.parametrize("model", MODELS)
def test_small_steps_agree_with_the_linear_prediction(
    still: dict[str, FlightTestResult], model: str
) -> None:
    for loop in ("altitude_step", "velocity_step"):
        flown = still[model].linear_check[loop]["flown"]
        pred = still[model].linear_check[loop]["predicted"]
        assert flown.rise_time_s == pytest.approx(pred.rise_time_s, rel=0.10), loop
        assert abs(flown.overshoot - pred.overshoot) < 0.05, loop


@pytest.mark.parametrize("model", MODELS)
def test_ten_metre_step_is_climb_limited_and_settles(
    still: dict[str, FlightTestResult], model: str
) -> None:
    r = still[model]
    step, pred = r.altitude_step, r.predicted["altitude_step"]
    assert step is not None and step.step == 10.0
    assert step.final_error < 0.1 and step.overshoot < 0.05
    assert step.settling_time_s is not None
    climb_limited = 0.8 * 10.0 / CascadeConfig().max_climb_mps  # 10 % -> 90 % at 3 m/s
    assert step.rise_time_s == pytest.approx(max(pred.rise_time_s, climb_limited), rel=0.25)
    assert step.rise_time_s >= 0.95 * pred.rise_time_s  # limits can only slow it down
    vel = r.velocity_step
    assert vel is not None and vel.final_error < 0.1 * vel.step
    assert vel.step == pytest.approx(0.48 * load_airframe(model).max_speed_mps)


def test_velocity_loop_converges_in_a_10_mps_wind(windy: FlightTestResult) -> None:
    r = windy
    assert not r.crashed
    assert r.hover_alt_rms_m < 0.1
    assert r.velocity_ground_speed_error_mps < 0.2
    assert r.wind_estimate_error_mps < 0.5
    # Holding station in a 10 m/s wind is flying at 10 m/s airspeed: translational lift
    # makes it cheaper than hover (the drag, balanced by tilting, costs less than the
    # induced power saved), and it costs what the level trim of the same laws says
    # (chaoswarm.core.rotor.level_trim; docs/physics.md).
    assert r.hover_power_w < r.hover_power_model_w
    trim_w = level_trim(load_airframe("matrice300"), 10.0).power_w
    assert r.hover_power_w == pytest.approx(trim_w, rel=0.02)


def test_design_margins_hold_for_every_airframe() -> None:
    for model in MODELS:
        out = airframe_command(model)
        for loop in ("attitude", "velocity"):
            m = out["margins"][loop]
            assert m["pm_deg"] >= 45.0, (model, loop)
            assert m["gm_db"] is None or m["gm_db"] >= 6.0, (model, loop)
        assert out["mass_kg"] == load_airframe(model).mass_kg
        assert 1.8 < out["thrust_to_weight"] < 2.6
        json.dumps(out, allow_nan=False)  # finite numbers or null only


def test_a_drone_flown_into_an_obstacle_crashes_and_the_other_flies_on() -> None:
    af = load_airframe("x500")
    vehicle = vehicle_params(af)
    cascade = Cascade.build(vehicle, designed_gains("x500", 48))
    obs = Obstacles(center_m=np.array([[12.0, 0.0]]), radius_m=np.array([2.0]))
    with World(obstacles=obs) as w:
        start = [[0.0, 0.0, 10.0], [0.0, 20.0, 10.0]]
        s = MultirotorSwarm(
            w,
            [af, af],
            start,
            initial_rotor_speed_radps=cascade.hover_rotor_speed_radps(2),
            aero_every=5,
        )
        pos, vel, _q, om = s.state()
        cs = cascade.initial_state(EstimatedState(pos, vel, s.rotation(), om))
        # Both fly east at 5 m/s at 10 m; only drone 0 has the cylinder in its way.
        cmd = CascadeCommand(np.zeros(2), np.array([5.0, 5.0]), np.array([10.0, 10.0]))
        rotor = cascade.hover_rotor_speed_radps(2)
        for k in range(6 * 240):
            if k % 5 == 0:
                pos, vel, _q, om = s.state()
                out, cs = cascade.step(
                    cs, EstimatedState(pos, vel, s.rotation(), om), cmd, None, 1 / 48
                )
                rotor = out.rotor_speed_radps
            s.step(rotor)
        assert s.alive.tolist() == [False, True]
        assert s.out_reason[0] is OutReason.OBSTACLE
        pos = s.state().pos_m
        assert pos[1, 0] > 20.0 and abs(pos[1, 2] - 10.0) < 0.5  # flew on past x = 12 m


# -- determinism and commands -------------------------------------------------------------
def test_same_seed_same_flight_and_the_seed_drives_the_gnss_noise() -> None:
    kw = {"wind_mps": 1.0, "gnss": "consumer", "duration_s": 3.0, "steps": False}
    a = flight_test("crazyflie", seed=3, **kw)
    b = flight_test("crazyflie", seed=3, **kw)
    c = flight_test("crazyflie", seed=4, **kw)
    assert a.altitude_step is None and a.hover_alt_rms_m is not None
    assert a.to_json() == b.to_json()
    assert a.trace.pos_m.tobytes() == b.trace.pos_m.tobytes()
    assert a.to_json() != c.to_json()


def test_flight_test_command_validates_and_writes_the_plot(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as e:
        flight_test_command("x500", wind_mps=-3)
    assert e.value.key == "--wind-mps" and e.value.value == -3
    assert "a number >= 0" in str(e.value)
    with pytest.raises(ScenarioError, match=r"fleet\.model"):
        flight_test_command("nope")
    with pytest.raises(ScenarioError, match="duration"):
        flight_test_command("x500", duration_s=math.nan)
    with pytest.raises(ScenarioError, match=r"fleet\.model"):
        airframe_command("nope")
    out = flight_test_command("crazyflie", wind_mps=2.0, duration_s=None, out_dir=tmp_path)
    png = tmp_path / "flight_test_crazyflie.png"
    assert out["outputs"] == [str(png)]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    keys = {"hover_alt_rms_m", "hover_power_w", "crashed", "altitude_step", "velocity_step"}
    assert keys <= set(out)
    assert set(out["altitude_step"]) >= {"overshoot", "rise_time_s", "settling_time_s"}
    json.dumps(out, allow_nan=False)


def test_step_metrics_on_a_first_order_response() -> None:
    t = np.linspace(0.0, 10.0, 10001)
    m = step_metrics(t, 2.0 * (1.0 - np.exp(-t / 0.5)), 2.0)
    assert m.rise_time_s == pytest.approx(0.5 * math.log(9.0), rel=1e-3)  # τ ln 9
    assert m.settling_time_s == pytest.approx(0.5 * math.log(50.0), rel=1e-3)  # τ ln 50
    assert m.overshoot == 0.0 and m.final_error < 1e-6
    over = step_metrics(t, 1.0 - np.exp(-t) * np.cos(3 * t), 1.0)  # under-damped
    assert over.overshoot > 0.1
    never = step_metrics(t, 0.05 * t / 10.0, 1.0)
    assert never.rise_time_s is None and never.settling_time_s is None
