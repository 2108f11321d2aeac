"""Mixer and cascade: allocation by hand, hover, limits, anti-windup, crab geometry, and a
small numpy closed loop (no PyBullet) that catches sign errors before sim3d flies it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.cascade import (
    Cascade,
    CascadeCommand,
    CascadeConfig,
    CascadeRunner,
    CascadeState,
    EstimatedState,
    YawMode,
    crab_compensate,
    quat_xyzw_to_rotmat,
    world_to_body,
)
from autopilot.design import GainSet, design_gains, predicted_altitude_step
from autopilot.mixer import Mixer
from autopilot.vehicle import VehicleParams, VehicleParamsError
from autopilot.wind_estimator import WindEstimator, WindNoise, air_velocity_from_thrust
from chaoswarm.core.angles import wrap_angle

G = 9.80665
AUTOPILOT_HZ = 48.0
PHYSICS_HZ = 240.0


def ring(k: int, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    ang = math.pi / k + 2 * np.pi * np.arange(k) / k
    pos = np.column_stack([radius_m * np.cos(ang), radius_m * np.sin(ang), np.zeros(k)])
    return pos, np.where(np.arange(k) % 2 == 0, 1.0, -1.0)


def vehicle(name: str) -> VehicleParams:
    """The real airframes when chaoswarm ships them; plausible hand numbers otherwise."""
    try:
        from chaoswarm.core.airframes import load_airframe

        return VehicleParams.from_airframe(load_airframe(name))
    except ImportError:  # pragma: no cover - the airframe module is part of the repo
        pass
    mass, diag, inertia, hover, tau = {
        "matrice300": (6.3, 0.895, (0.22, 0.24, 0.43), 250.0, 0.08),
        "x500": (2.0, 0.5, (0.019, 0.021, 0.038), 590.0, 0.04),
        "crazyflie": (0.027, 0.092, (1.45e-5, 1.45e-5, 2.85e-5), 1516.0, 0.03),
    }[name]
    pos, spin = ring(4, diag / 2)
    kf = mass * G / (4 * hover**2)
    return VehicleParams(
        mass_kg=mass, inertia_kgm2=np.diag(inertia), rotor_pos_m=pos, rotor_spin=spin,
        kf_n_per_radps2=kf, km_nm_per_radps2=0.016 * kf, motor_tau_s=tau,
        max_rotor_speed_radps=1.5 * hover, min_rotor_speed_radps=0.3 * hover,
        max_tilt_rad=math.radians(35), max_speed_mps=12.0, drag_coeff_xy_n_per_mps2=0.05 * mass,
    )  # fmt: skip


def hexa() -> VehicleParams:
    pos, spin = ring(6, 0.4)
    return VehicleParams(
        mass_kg=4.0, inertia_kgm2=np.diag([0.1, 0.1, 0.18]), rotor_pos_m=pos, rotor_spin=spin,
        kf_n_per_radps2=4e-5, km_nm_per_radps2=6e-7, motor_tau_s=0.05,
        max_rotor_speed_radps=600.0, min_rotor_speed_radps=80.0,
        max_tilt_rad=math.radians(30), max_speed_mps=15.0,
    )  # fmt: skip


NAMES = ("matrice300", "x500", "crazyflie")
_GAINS: dict[str, GainSet] = {}


def cascade(name: str, config: CascadeConfig | None = None) -> Cascade:
    if name not in _GAINS:
        _GAINS[name] = design_gains(vehicle(name), AUTOPILOT_HZ)
    return Cascade.build(vehicle(name), _GAINS[name], config)


def level_state(n: int, z_m: float = 10.0, yaw_rad: float = 0.0) -> EstimatedState:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.tile(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), (n, 1, 1))
    pos = np.zeros((n, 3))
    pos[:, 2] = z_m
    return EstimatedState(pos, np.zeros((n, 3)), rot, np.zeros((n, 3)))


def hold(n: int, z_m: float = 10.0) -> CascadeCommand:
    return CascadeCommand(np.zeros(n), np.zeros(n), np.full(n, z_m))


# ================================================================== mixer
def test_allocation_matrix_by_hand_for_a_quad_x() -> None:
    """Rotor at (+a, -a) (front right) spinning CCW: T = kf, τx = -a kf, τy = -a kf, τz = -km."""
    a, kf, km = 0.2, 2e-5, 3e-7
    pos = np.array([[a, -a, 0], [-a, -a, 0], [-a, a, 0], [a, a, 0]], dtype=float)
    v = replace(vehicle("x500"), rotor_pos_m=pos, rotor_spin=np.array([1.0, -1.0, 1.0, -1.0]),
                kf_n_per_radps2=kf, km_nm_per_radps2=km)  # fmt: skip
    m = Mixer.from_vehicle(v)
    np.testing.assert_allclose(m.allocation[:, 0], [kf, -a * kf, -a * kf, -km])
    np.testing.assert_allclose(m.allocation[:, 2], [kf, a * kf, a * kf, -km])  # back left, CCW
    # positive roll torque: the left rotors (y > 0) speed up
    u = m.rotor_speed_sq(np.array([[v.weight_n, 0.01, 0.0, 0.0]]))[0]
    assert u[2] > u[1] and u[3] > u[0]
    # positive yaw torque: the CW rotors (spin -1) speed up, their reaction turns the body CCW
    u = m.rotor_speed_sq(np.array([[v.weight_n, 0.0, 0.0, 0.001]]))[0]
    assert u[1] > u[0] and u[3] > u[2]


@pytest.mark.parametrize(
    "v", [vehicle("x500"), vehicle("crazyflie"), hexa()], ids=["x500", "cf", "hexa"]
)
def test_mixer_round_trip(v: VehicleParams) -> None:
    m = Mixer.from_vehicle(v)
    rng = np.random.default_rng(3)
    n = 50
    tau_max = m.max_torque_at_hover_nm(v.weight_n)
    w = np.column_stack(
        [v.weight_n * rng.uniform(0.9, 1.1, n), (rng.uniform(-0.2, 0.2, (n, 3)) * tau_max)]
    )
    out = m.mix(w)
    assert not out.saturated.any()
    np.testing.assert_allclose(out.wrench_achieved, w, rtol=1e-9, atol=1e-12 * v.weight_n)
    np.testing.assert_allclose(
        m.wrench(out.rotor_speed_radps), w, rtol=1e-9, atol=1e-12 * v.weight_n
    )
    # and the other way: rotor speeds -> wrench -> the same rotor speeds
    omega = rng.uniform(v.min_rotor_speed_radps, v.max_rotor_speed_radps, (n, v.n_rotors))
    if v.n_rotors == 4:  # unique only for a quad (a hexa has a null space)
        np.testing.assert_allclose(m.mix(m.wrench(omega)).rotor_speed_radps, omega, rtol=1e-9)


def test_mixer_priorities_yaw_gives_way_first() -> None:
    v = vehicle("x500")
    m = Mixer.from_vehicle(v)
    tau_max = m.max_torque_at_hover_nm(v.weight_n)
    w = np.array([[v.weight_n, 0.5 * tau_max[0], 0.0, 10 * tau_max[2]]])
    out = m.mix(w)
    assert out.saturated[0] and out.rp_scale[0] == 1.0 and 0.0 <= out.yaw_scale[0] < 1.0
    np.testing.assert_allclose(
        out.wrench_achieved[0, :3], w[0, :3], rtol=1e-9, atol=1e-12
    )  # thrust + roll kept
    assert out.wrench_achieved[0, 3] > 0  # yaw reduced, same sign
    # roll/pitch beyond authority: scaled with the direction kept, using the WHOLE speed
    # range (one rotor at ω_max, one at ω_min); the thrust moves to where that fits
    # (roll/pitch before thrust: the attitude keeps the thrust vector under control)
    w = np.array([[v.weight_n, 3 * tau_max[0], 3 * tau_max[0], 0.0]])
    out = m.mix(w)
    ach = out.wrench_achieved[0]
    assert 0 < out.rp_scale[0] < 1 and ach[1] == pytest.approx(ach[2], rel=1e-9)
    assert out.rotor_speed_radps.max() == pytest.approx(v.max_rotor_speed_radps, rel=1e-9)
    assert out.rotor_speed_radps.min() == pytest.approx(v.min_rotor_speed_radps, rel=1e-9)
    # roll within authority but thrust near the top: thrust gives way, roll is kept
    w = np.array([[0.98 * v.max_thrust_n, 0.5 * tau_max[0], 0.0, 0.0]])
    out = m.mix(w)
    assert out.rp_scale[0] == 1.0 and out.wrench_achieved[0, 1] == pytest.approx(w[0, 1], rel=1e-9)
    assert out.wrench_achieved[0, 0] < w[0, 0]
    # thrust beyond the maximum: clipped, torques kept
    out = m.mix(np.array([[3 * v.max_thrust_n, 0.1 * tau_max[0], 0.0, 0.0]]))
    assert out.wrench_achieved[0, 1] == pytest.approx(0.1 * tau_max[0], rel=1e-9)
    assert out.rotor_speed_radps.max() <= v.max_rotor_speed_radps * (1 + 1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4),
    st.sampled_from(["x500", "crazyflie", "hexa"]),
)
def test_mixer_limits_hold_for_any_wrench(raw: list[float], name: str) -> None:
    v = hexa() if name == "hexa" else vehicle(name)
    m = Mixer.from_vehicle(v)
    tau_max = m.max_torque_at_hover_nm(v.weight_n)
    w = np.array([[raw[0] * v.weight_n / 100, *(np.array(raw[1:]) * tau_max / 10)]])
    out = m.mix(w)
    assert np.all(out.rotor_speed_radps >= v.min_rotor_speed_radps * (1 - 1e-9))
    assert np.all(out.rotor_speed_radps <= v.max_rotor_speed_radps * (1 + 1e-9))
    ach = out.wrench_achieved[0]
    if np.linalg.norm(w[0, 1:3]) > 1e-3 * tau_max[0] and out.rp_scale[0] > 1e-6:  # direction kept
        assert np.dot(ach[1:3], w[0, 1:3]) >= 0.999999 * np.linalg.norm(ach[1:3]) * np.linalg.norm(
            w[0, 1:3]
        )


def test_mixer_rejects_a_degenerate_layout() -> None:
    v = vehicle("x500")
    line = np.array([[0.0, y, 0.0] for y in (-0.3, -0.1, 0.1, 0.3)])
    with pytest.raises(VehicleParamsError, match="rotor_pos_m"):
        Mixer.from_vehicle(replace(v, rotor_pos_m=line))


# ================================================================== rotations
def test_quaternion_to_rotation() -> None:
    s = math.sin(math.pi / 4)
    r = quat_xyzw_to_rotmat(np.array([[0.0, 0.0, s, s], [0.0, 0.0, 0.0, 2.0]]))  # yaw 90°, identity
    np.testing.assert_allclose(r[0] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(r[1], np.eye(3), atol=1e-12)  # normalised first
    q = np.random.default_rng(0).normal(size=(20, 4))
    r = quat_xyzw_to_rotmat(q)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.tile(np.eye(3), (20, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)
    w = np.random.default_rng(1).normal(size=(20, 3))
    np.testing.assert_allclose(world_to_body(r, np.einsum("nij,nj->ni", r, w)), w, atol=1e-12)
    assert wrap_angle(np.array([3 * math.pi / 2]))[0] == pytest.approx(-math.pi / 2)


# ================================================================== hover and limits
@pytest.mark.parametrize("name", NAMES)
def test_zero_error_commands_hover(name: str) -> None:
    c = cascade(name)
    v = c.vehicle
    est = level_state(3, yaw_rad=0.7)
    out, nxt = c.step(c.initial_state(est), est, hold(3), None, 1 / AUTOPILOT_HZ)
    thrust = v.kf_n_per_radps2 * (out.rotor_speed_radps**2).sum(axis=1)
    np.testing.assert_allclose(thrust, v.mass_kg * G, rtol=1e-6)
    np.testing.assert_allclose(out.rotor_speed_radps, v.hover_rotor_speed_radps, rtol=1e-9)
    np.testing.assert_allclose(out.torque_nm, 0.0, atol=1e-12)
    assert not (out.tilt_limited | out.thrust_limited | out.mixer_saturated).any()
    np.testing.assert_allclose(nxt.yaw_sp_rad, 0.7)  # held
    np.testing.assert_allclose(nxt.vel_integral_m, 0.0)


@settings(max_examples=40, deadline=None)
@given(
    q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: sum(x * x for x in q) > 0.1
    ),
    vel=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
    rates=st.lists(st.floats(-20, 20), min_size=3, max_size=3),
    track=st.floats(-10, 10),
    speed=st.floats(0, 1e4),
    alt=st.floats(-1e4, 1e4),
    wind=st.lists(st.floats(-30, 30), min_size=2, max_size=2),
)
def test_limits_hold_on_huge_commands(q, vel, rates, track, speed, alt, wind) -> None:
    c = cascade("x500")
    v = c.vehicle
    rot = quat_xyzw_to_rotmat(np.array([q]))
    est = EstimatedState(np.array([[0.0, 0.0, 10.0]]), np.array([vel]), rot, np.array([rates]))
    cmd = CascadeCommand(np.array([track]), np.array([speed]), np.array([alt]))
    state = c.initial_state(est)
    for _ in range(3):  # a few steps so the integrators and D terms are exercised
        out, state = c.step(state, est, cmd, np.array([wind]), 1 / AUTOPILOT_HZ)
    assert out.tilt_cmd_rad[0] <= v.max_tilt_rad + 1e-9
    assert v.min_thrust_n - 1e-9 <= out.thrust_n[0] <= v.max_thrust_n + 1e-9
    assert np.all(out.rotor_speed_radps >= v.min_rotor_speed_radps * (1 - 1e-12))
    assert np.all(out.rotor_speed_radps <= v.max_rotor_speed_radps * (1 + 1e-12))
    assert abs(out.rate_cmd_radps[0, 2]) <= c.config.max_yaw_rate_radps + 1e-12
    assert np.all(np.isfinite(out.rotor_speed_radps))
    reserve = c.config.thrust_reserve * (v.max_thrust_n - v.min_thrust_n)
    specific_thrust = np.linalg.norm(out.accel_cmd_mps2[0] + [0, 0, G])
    assert specific_thrust <= (v.max_thrust_n - reserve) / v.mass_kg * (1 + 1e-9)
    assert out.accel_cmd_mps2[0, 2] + G >= (v.min_thrust_n + reserve) / v.mass_kg * (1 - 1e-9)


def test_anti_windup_bounds_the_integrators() -> None:
    """A drone stuck on the ground (the state never changes) under a large error for 20 s."""
    c = cascade("matrice300")
    g = c.gains
    est = level_state(2, z_m=0.0)
    est = replace(est, rates_body_radps=np.array([[0.3, -0.2, 0.1], [0.0, 0.0, 0.0]]))
    cmd = CascadeCommand(np.array([0.0, 2.0]), np.array([20.0, 5.0]), np.array([50.0, -20.0]))
    state = c.initial_state(est)
    for _ in range(int(20 * AUTOPILOT_HZ)):
        _out, state = c.step(state, est, cmd, None, 1 / AUTOPILOT_HZ)
    i_v = np.abs(state.vel_integral_m)
    assert np.all(g.vel_xy.ki * i_v[:, :2] <= g.vel_xy.i_limit * (1 + 1e-12))
    assert np.all(g.vz.ki * i_v[:, 2] <= g.vz.i_limit * (1 + 1e-12))
    i_r = np.abs(state.rate_integral_rad)
    assert np.all(g.rate_rp.ki * i_r[:, :2] <= g.rate_rp.i_limit * (1 + 1e-12))
    assert np.all(g.rate_yaw.ki * i_r[:, 2] <= g.rate_yaw.i_limit * (1 + 1e-12))
    assert np.any(i_v > 0)  # the test exercises the integrators at all


def test_dt_must_match_the_design_rate() -> None:
    c = cascade("x500")
    est = level_state(1)
    with pytest.raises(ValueError, match="48 Hz"):
        c.step(c.initial_state(est), est, hold(1), None, 1 / 50)


def test_same_inputs_same_outputs() -> None:
    c = cascade("crazyflie")
    rng = np.random.default_rng(11)
    n = 8
    pos, vel, quat = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    est = EstimatedState(pos, vel, quat_xyzw_to_rotmat(quat), rng.normal(size=(n, 3)))
    cmd = CascadeCommand(rng.uniform(-3, 3, n), rng.uniform(0, 5, n), rng.uniform(0, 20, n))
    wind = rng.normal(size=(n, 2))

    def run() -> tuple[np.ndarray, CascadeState]:
        s = c.initial_state(est)
        for _ in range(5):
            out, s = c.step(s, est, cmd, wind, 1 / AUTOPILOT_HZ)
        return out.rotor_speed_radps, s

    (a, sa), (b, sb) = run(), run()
    assert np.array_equal(a, b) and np.array_equal(sa.rate_integral_rad, sb.rate_integral_rad)
    # vectorised == one drone at a time
    single = [
        Cascade.step(c, c.initial_state(_one(est, i)), _one(est, i), _one_cmd(cmd, i), wind[i : i + 1], 1 / AUTOPILOT_HZ)[0].rotor_speed_radps[0]
        for i in range(n)
    ]  # fmt: skip
    first, _ = c.step(c.initial_state(est), est, cmd, wind, 1 / AUTOPILOT_HZ)
    np.testing.assert_allclose(first.rotor_speed_radps, np.array(single), rtol=1e-12)


def test_runner_flies_the_steps_of_cascade_step_bit_for_bit() -> None:
    """CascadeRunner (the plant's in-place loop) gives Cascade.step's rotor speeds, thrust
    and state exactly, period after period, with the state moving (inputs change each
    period, a wind estimate and None alternate: both gain sets)."""
    c = cascade("matrice300")
    rng = np.random.default_rng(5)
    n = 3
    est0 = level_state(n)
    state = c.initial_state(est0)
    runner = CascadeRunner(c, state, 1 / AUTOPILOT_HZ)
    for j in range(12):
        quat = np.column_stack([rng.normal(0, 0.05, (n, 3)), np.ones(n)])
        pos = rng.normal(0, 2, (n, 3)) + np.array([0.0, 0.0, 10.0])
        est = EstimatedState(pos, rng.normal(0, 3, (n, 3)), quat_xyzw_to_rotmat(quat),
                             rng.normal(0, 0.3, (n, 3)))  # fmt: skip
        cmd = CascadeCommand(rng.uniform(-3, 3, n), rng.uniform(0, 12, n), np.full(n, 12.0))
        wind = rng.normal(0, 4, (n, 2)) if j % 3 else None
        out, state = c.step(state, est, cmd, wind, 1 / AUTOPILOT_HZ)
        runner.step(est, cmd, wind)
        assert np.array_equal(runner.rotor_speed_radps, out.rotor_speed_radps)
        assert np.array_equal(runner.thrust_world_n, out.thrust_world_n)
        assert np.array_equal(runner.output.rate_cmd_radps, out.rate_cmd_radps)
        got = runner.state
        for a, b in zip(
            (got.vel_integral_m, got.rate_integral_rad, got.prev_rates_radps, got.yaw_sp_rad),
            (state.vel_integral_m, state.rate_integral_rad, state.prev_rates_radps,
             state.yaw_sp_rad),
            strict=True,
        ):  # fmt: skip
            assert np.array_equal(a, b)
    assert np.any(state.vel_integral_m != 0) and np.any(state.rate_integral_rad != 0)
    with pytest.raises(ValueError, match="48 Hz"):
        CascadeRunner(c, state, 1 / 50)


def _one(est: EstimatedState, i: int) -> EstimatedState:
    s = slice(i, i + 1)
    return EstimatedState(est.pos_m[s], est.vel_mps[s], est.rot[s], est.rates_body_radps[s])


def _one_cmd(cmd: CascadeCommand, i: int) -> CascadeCommand:
    s = slice(i, i + 1)
    return CascadeCommand(cmd.track_rad[s], cmd.ground_speed_mps[s], cmd.altitude_m[s])


# ================================================================== crab angle
def test_crab_geometry_by_hand() -> None:
    """Wind FROM 090° (from the east) at 8 m/s: w = (-8, 0). Track north (ψ = π/2).

    The command fixes the GROUND speed s = 12: v_air = v_g - w = (8, 12), so the nose points
    east of north by atan(8/12) = 33.69° (crab angle -33.69°, nose right of the track,
    into the wind) and the air speed is sqrt(8² + 12²) = 14.42 m/s. The textbook
    asin(8/12) = 41.81° is the case of a fixed AIR speed of 12: ground speed sqrt(12² - 8²).
    """
    w = np.array([[-8.0, 0.0], [-8.0, 0.0]])
    track = np.full(2, math.pi / 2)
    v_air, heading = crab_compensate(track, np.array([12.0, math.sqrt(80.0)]), w)
    np.testing.assert_allclose(v_air[0], [8.0, 12.0])
    assert wrap_angle(heading - track)[0] == pytest.approx(-math.atan(8 / 12))
    assert math.degrees(math.atan(8 / 12)) == pytest.approx(33.69, abs=0.01)
    assert np.hypot(*v_air[0]) == pytest.approx(14.422, abs=1e-3)
    assert np.hypot(*v_air[1]) == pytest.approx(12.0)
    assert wrap_angle(heading - track)[1] == pytest.approx(-math.asin(8 / 12))  # 41.81°

    # the cascade points the nose along v_air; without compensation along the track
    c = cascade("x500")
    est = level_state(1)
    cmd = CascadeCommand(np.array([math.pi / 2]), np.array([12.0]), np.array([10.0]))
    out, _ = c.step(c.initial_state(est), est, cmd, w[:1], 1 / AUTOPILOT_HZ)
    assert out.yaw_sp_rad[0] == pytest.approx(math.atan2(12, 8))
    c_off = cascade("x500", CascadeConfig(crab_compensation=False))
    out, _ = c_off.step(c_off.initial_state(est), est, cmd, w[:1], 1 / AUTOPILOT_HZ)
    assert out.yaw_sp_rad[0] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(out.air_velocity_cmd_mps[0], [0.0, 12.0], atol=1e-12)
    c_hold = cascade("x500", CascadeConfig(yaw_mode=YawMode.HOLD))
    out, _ = c_hold.step(c_hold.initial_state(est), est, cmd, w[:1], 1 / AUTOPILOT_HZ)
    assert out.yaw_sp_rad[0] == 0.0


# ================================================================== numpy closed loop
def _rodrigues(w: np.ndarray, dt: float) -> np.ndarray:
    th = np.linalg.norm(w, axis=1)
    k = w / np.maximum(th, 1e-15)[:, None]
    kx = np.zeros((len(w), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    a = (th * dt)[:, None, None]
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * (kx @ kx)


def fly(
    c: Cascade,
    cmd: CascadeCommand,
    t_end_s: float,
    wind_mps: tuple[float, float] = (0.0, 0.0),
    z0_m: float = 0.0,
    estimate_wind: bool = False,
) -> dict[str, np.ndarray]:
    """Rigid body + rotor lag, semi-implicit Euler at 240 Hz; the cascade at 48 Hz, each
    command acting one autopilot period late (as in the design model). One drone."""
    v = c.vehicle
    every = round(PHYSICS_HZ / AUTOPILOT_HZ)
    dt = 1 / PHYSICS_HZ
    pos = np.array([[0.0, 0.0, z0_m]])
    vel = np.zeros((1, 3))
    rot = np.eye(3)[None].copy()
    w = np.zeros((1, 3))
    omega = c.hover_rotor_speed_radps(1)
    pending = applied = omega
    inertia, inertia_inv = v.inertia_kgm2, np.linalg.inv(v.inertia_kgm2)
    lag = 1 - math.exp(-dt / v.motor_tau_s)
    wind3 = np.array([wind_mps[0], wind_mps[1], 0.0])
    state = c.initial_state(EstimatedState(pos, vel, rot, w))
    est_wind = WindEstimator(1, 1 / AUTOPILOT_HZ, WindNoise(q=0.05, r=0.5))
    prev_vel = vel.copy()
    log: dict[str, list] = {"t": [], "pos": [], "vel": [], "wind": [], "yaw": []}
    for k in range(round(t_end_s * PHYSICS_HZ)):
        if k % every == 0:
            est = EstimatedState(pos.copy(), vel.copy(), rot.copy(), w.copy())
            wind_in = est_wind.estimate_mps if estimate_wind else None
            out, state = c.step(state, est, cmd, wind_in, 1 / AUTOPILOT_HZ)
            if estimate_wind:  # air velocity from the thrust/drag balance
                acc = (vel - prev_vel) * AUTOPILOT_HZ
                v_air, ok = air_velocity_from_thrust(
                    out.thrust_world_n,
                    acc,
                    v.mass_kg,
                    v.drag_coeff_xy_n_per_mps2,
                    0.05 * v.weight_n,
                )
                est_wind.update(vel[:, :2], v_air, ok)
            prev_vel = vel.copy()
            applied, pending = pending, out.rotor_speed_radps
            for key, val in (("t", k * dt), ("pos", pos[0].copy()), ("vel", vel[0].copy()),
                             ("wind", est_wind.estimate_mps[0]), ("yaw", out.yaw_sp_rad[0])):  # fmt: skip
                log[key].append(val)
        omega = omega + lag * (applied - omega)
        thrust = v.kf_n_per_radps2 * omega**2
        p = v.rotor_pos_m
        torque = np.column_stack(
            [thrust @ p[:, 1], -(thrust @ p[:, 0]), -(v.km_nm_per_radps2 * omega**2) @ v.rotor_spin]
        )
        v_air = vel - wind3
        h = np.hypot(v_air[:, 0], v_air[:, 1])[:, None]
        drag = np.column_stack(
            [-v.drag_coeff_xy_n_per_mps2 * h * v_air[:, :2],
             -v.drag_coeff_z_n_per_mps2 * np.abs(v_air[:, 2:]) * v_air[:, 2:]]
        )  # fmt: skip
        acc = (rot[:, :, 2] * thrust.sum(axis=1, keepdims=True) + drag) / v.mass_kg - [0, 0, G]
        w_dot = (torque - np.cross(w, w @ inertia.T)) @ inertia_inv.T
        vel = vel + acc * dt
        pos = pos + vel * dt
        w = w + w_dot * dt
        rot = rot @ _rodrigues(w, dt)
    return {key: np.array(val) for key, val in log.items()}


@pytest.mark.parametrize("name", ["matrice300", "crazyflie"])
def test_closed_loop_altitude_step_settles(name: str) -> None:
    c = cascade(name)
    log = fly(c, CascadeCommand(np.zeros(1), np.zeros(1), np.array([10.0])), 10.0)
    z = log["pos"][:, 2]
    t = log["t"]
    climb_s = 10.0 / c.config.max_climb_mps  # the climb is rate-limited
    assert np.all(np.abs(z[t > climb_s + 5.0] - 10.0) < 0.2)  # within 2 % by 8.3 s
    assert z.max() < 10.5  # no large overshoot
    assert np.all(np.abs(log["pos"][:, :2]) < 1e-6)  # no lateral motion from a vertical step


@pytest.mark.parametrize("name", ["matrice300", "crazyflie"])
def test_closed_loop_velocity_step_settles(name: str) -> None:
    c = cascade(name)
    speed = min(5.0, c.vehicle.max_speed_mps)
    log = fly(c, log_cmd(speed), 8.0)
    t, vel = log["t"], log["vel"]
    late = t > 5.0
    assert np.all(np.abs(vel[late, 1] - speed) < 0.05 * speed)  # north, within 5 % after 5 s
    # the nose turns 90° (east to north) while the drone tilts; the roll/pitch torques act
    # through the motor lag on body axes that have yawed meanwhile: a transient coupling
    assert np.all(np.abs(vel[:, 0]) < 0.1 * speed)
    assert np.all(np.abs(vel[late, 0]) < 0.01 * speed)
    assert vel[:, 1].max() < 1.2 * speed
    assert np.all(np.abs(log["pos"][:, 2]) < 0.3)  # altitude held through the acceleration
    # with the yaw held the axes decouple exactly
    held = fly(cascade(name, CascadeConfig(yaw_mode=YawMode.HOLD)), log_cmd(speed), 3.0)
    assert np.all(np.abs(held["vel"][:, 0]) < 1e-9)


def log_cmd(speed: float) -> CascadeCommand:
    return CascadeCommand(np.array([math.pi / 2]), np.array([speed]), np.array([0.0]))


def test_small_altitude_step_matches_the_linear_prediction() -> None:
    """The nonlinear closed loop follows the design model for a step below the climb limit."""
    c = cascade("x500")
    log = fly(c, CascadeCommand(np.zeros(1), np.zeros(1), np.array([10.5])), 6.0, z0_m=10.0)
    _t_pred, z_pred = predicted_altitude_step(c.vehicle, c.gains, 0.5, log["t"])
    err = log["pos"][:, 2] - 10.0 - z_pred
    assert np.sqrt(np.mean(err**2)) < 0.003  # m (measured 0.4 mm); the step itself is 0.5 m


def test_closed_loop_crosswind_with_estimator_holds_the_track() -> None:
    """5 m/s wind to the north, track east at 10 m/s: the estimator (thrust/drag model) finds
    the wind within 3 s, the crab keeps the cross-track error small; without compensation
    the drone drifts until the velocity integrator catches up."""
    c = cascade("x500")
    cmd = CascadeCommand(np.zeros(1), np.array([10.0]), np.array([10.0]))
    on = fly(c, cmd, 15.0, wind_mps=(0.0, 5.0), z0_m=10.0, estimate_wind=True)
    late = on["t"] > 3.0
    assert np.all(np.linalg.norm(on["wind"][late] - [0.0, 5.0], axis=1) < 1.0)
    assert np.abs(on["pos"][:, 1]).max() < 0.5
    assert on["yaw"][-1] == pytest.approx(-math.atan2(5.0, 10.0), abs=0.02)  # nose into the wind
    off = fly(
        cascade("x500", CascadeConfig(crab_compensation=False)),
        cmd,
        15.0,
        wind_mps=(0.0, 5.0),
        z0_m=10.0,
    )
    assert np.abs(off["pos"][:, 1]).max() > 4 * np.abs(on["pos"][:, 1]).max()


@pytest.mark.parametrize(
    ("crab", "wind", "feeds"), [(True, True, True), (True, False, False), (False, True, False)]
)
def test_the_wind_fed_forward_selects_the_trimming_velocity_integrator(
    crab: bool, wind: bool, feeds: bool
) -> None:
    """Hovering on the setpoint with a stored integral: a_xy = ki · ∫e, and ki is
    ``vel_xy_wind_ff``'s exactly when a wind estimate is fed forward (crab on, estimate given).
    """
    c = cascade("matrice300", CascadeConfig(crab_compensation=crab))
    g = c.gains
    est = level_state(1)
    state = replace(c.initial_state(est), vel_integral_m=np.array([[2.0, -1.0, 0.0]]))
    w = np.zeros((1, 2)) if wind else None  # zero wind: no drag feed-forward either way
    out, nxt = c.step(state, est, hold(1), w, 1 / AUTOPILOT_HZ)
    ki = (g.vel_xy_wind_ff if feeds else g.vel_xy).ki
    np.testing.assert_allclose(out.accel_cmd_mps2[0, :2], ki * np.array([2.0, -1.0]), rtol=1e-12)
    np.testing.assert_allclose(nxt.vel_integral_m[0, :2], [2.0, -1.0], rtol=1e-12)
    assert g.vel_xy_wind_ff.ki < 0.3 * g.vel_xy.ki  # the two differ: the test can tell
