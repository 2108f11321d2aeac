"""Physics of sim3d.world and sim3d.multirotor in real PyBullet (DIRECT, headless).

Every expected value is derived by hand from the airframe parameters: open-loop rotor
speeds, so the autopilot is not involved here (tests/test_flight_test.py flies it).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.cascade import quat_xyzw_to_rotmat
from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, G_MPS2, available_airframes, load_airframe
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles
from sim3d.multirotor import (
    DroneStatus,
    MultirotorSwarm,
    OutReason,
    ground_effect_factor,
    yaw_from_quat,
)
from sim3d.world import World, check_rates

pytestmark = pytest.mark.physics

MODELS = available_airframes()


def hover_cmd(swarm: MultirotorSwarm) -> np.ndarray:
    """(n, k) every rotor at its airframe's hover speed sqrt(m g / (k kf))."""
    return np.array([[af.hover_rotor_speed_radps] * swarm.k for af in swarm.airframes])


# -- world ------------------------------------------------------------------------------
def test_rate_divisor_check_rejects_50_hz_at_240() -> None:
    with pytest.raises(ScenarioError) as e:
        check_rates(240, 50)
    assert e.value.key == "physics.autopilot_hz" and e.value.value == 50
    assert "an integer divisor of physics_hz = 240" in str(e.value)
    assert check_rates(240, 48, 10) == (5, 24)
    with pytest.raises(ScenarioError, match=r"physics\.engine_hz"):
        check_rates(240, 48, 7)
    with pytest.raises(ScenarioError, match="physics_hz"):
        World(physics_hz=0)
    with pytest.raises(ScenarioError):
        check_rates(240, 2.5)


def test_world_obstacles_are_cylinders_standing_on_the_ground() -> None:
    obs = Obstacles(center_m=np.array([[5.0, -3.0]]), radius_m=np.array([2.0]))
    with World(obstacles=obs, obstacle_height_m=60.0) as w:
        (b,) = w.obstacle_ids
        lo, hi = p.getAABB(b, -1, physicsClientId=w.cid)
        np.testing.assert_allclose(lo, [3.0, -5.0, 0.0], atol=0.05)
        np.testing.assert_allclose(hi, [7.0, -1.0, 60.0], atol=0.05)
        w.step()
        assert w.step_count == 1 and w.t_s == pytest.approx(1 / 240)
    assert w.closed


def test_quaternion_helpers_match_pybullet() -> None:
    rng = np.random.default_rng(3)
    eul = rng.uniform(-1.0, 1.0, size=(5, 3))
    q = np.array([p.getQuaternionFromEuler(e.tolist()) for e in eul])
    r_pb = np.array([np.reshape(p.getMatrixFromQuaternion(qi.tolist()), (3, 3)) for qi in q])
    np.testing.assert_allclose(quat_xyzw_to_rotmat(q), r_pb, atol=1e-12)
    q_yaw = np.array([p.getQuaternionFromEuler([0.0, 0.0, y]) for y in (0.3, -2.0)])
    np.testing.assert_allclose(yaw_from_quat(q_yaw), [0.3, -2.0], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
def test_rotation_matrices_are_proper_rotations(q: list[float]) -> None:
    qa = np.asarray(q)
    if np.linalg.norm(qa) < 1e-3:
        return
    r = quat_xyzw_to_rotmat(qa[None] / np.linalg.norm(qa))[0]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 50.0), st.floats(0.01, 0.5))
def test_ground_effect_is_bounded_and_fades_with_height(z: float, radius: float) -> None:
    g = ground_effect_factor(z, radius)
    assert 1.0 <= g <= 4.0 / 3.0 + 1e-12
    assert ground_effect_factor(z + 0.1, radius) <= g


# -- rotor model ------------------------------------------------------------------------
@pytest.mark.parametrize("model", MODELS)
def test_open_loop_hover_thrust_is_weight_and_the_drone_stays(model: str) -> None:
    af = load_airframe(model)
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 10.0]])
        for _ in range(240):
            s.step(hover_cmd(s))
        assert s.thrust_n[0] == pytest.approx(af.mass_kg * G_MPS2, rel=1e-9)
        pos, vel, _quat, omega = s.state()
        assert abs(pos[0, 2] - 10.0) < 1e-6 and np.abs(vel).max() < 1e-6
        assert np.abs(omega).max() < 1e-9
        # Momentum theory in hover: P = [κ W v_h + n (δ/8) ρ s π R² (ω_h R)³] / η with
        # v_h = sqrt(W / (2 ρ n π R²)), integrated over 1 s.
        rho, r = AIR_DENSITY_KGPM3, af.rotor_radius_m
        v_h = math.sqrt(af.weight_n / (2.0 * rho * af.n_rotors * math.pi * r**2))
        p_profile = af.profile_drag_coeff / 8.0 * rho * af.blade_solidity * math.pi * r**2
        p_profile *= af.n_rotors * (af.hover_rotor_speed_radps * r) ** 3
        p_w = (1.0 + af.induced_power_factor) * af.weight_n * v_h + p_profile
        p_w /= af.powertrain_efficiency
        # δ was fitted so that this equals the URDF's k km ω_h³ (to its rounding)
        km_power = af.n_rotors * af.km_nm_per_radps2 * af.hover_rotor_speed_radps**3
        assert p_w * af.powertrain_efficiency == pytest.approx(km_power, rel=1e-3)
        assert s.power_w[0] == pytest.approx(p_w, rel=1e-9)
        assert s.energy_wh[0] == pytest.approx(p_w / 3600.0, rel=1e-9)


def test_motor_lag_is_the_exact_first_order_discretisation() -> None:
    af = load_airframe("x500")
    w_h = af.hover_rotor_speed_radps
    w_c = 0.8 * af.max_rotor_speed_radps
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 50.0]])
        a = math.exp(-w.dt_s / af.motor_tau_s)
        s.step(np.full((1, 4), w_c))
        np.testing.assert_allclose(s.rotor_speed_radps, w_c + (w_h - w_c) * a, rtol=1e-12)
        n_tau = round(af.motor_tau_s * w.physics_hz)
        for _ in range(n_tau - 1):
            s.step(np.full((1, 4), w_c))
        frac = (s.rotor_speed_radps[0, 0] - w_h) / (w_c - w_h)  # 1 − e^{−n dt / τ}
        assert frac == pytest.approx(1.0 - math.exp(-n_tau * w.dt_s / af.motor_tau_s), rel=1e-12)
        # Commands are clipped to the airframe's range.
        for _ in range(240):
            s.step(np.full((1, 4), 1e9))
        assert s.rotor_speed_radps.max() <= af.max_rotor_speed_radps


def test_yaw_and_roll_torques_have_the_documented_signs() -> None:
    """CCW rotors (spin +1) faster: reaction −km ω² on the body, so the body yaws CW (ω_z < 0)."""
    af = load_airframe("matrice300")
    w_h = af.hover_rotor_speed_radps
    spin = af.rotor_spin
    # Same total thrust: ω_ccw² = (1 + e) ω_h², ω_cw² = (1 − e) ω_h².
    e = 0.05
    w_yaw = np.where(spin > 0, w_h * math.sqrt(1 + e), w_h * math.sqrt(1 - e))[None, :]
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 20.0]], initial_rotor_speed_radps=w_yaw)
        t = 0.5
        for _ in range(round(t * w.physics_hz)):
            s.step(w_yaw)
        tau_z = -np.sum(spin * af.km_nm_per_radps2 * w_yaw[0] ** 2)
        expected = tau_z / af.inertia_kgm2[2, 2] * t  # ω_z(t) = τ t / I_zz
        omega = s.state().omega_body_radps[0]
        assert tau_z < 0 and omega[2] == pytest.approx(expected, rel=1e-3)
        assert abs(s.state().pos_m[0, 2] - 20.0) < 1e-6  # total thrust unchanged
    # Rotors on the left (y > 0) faster: positive roll about body x.
    left = af.rotor_pos_m[:, 1] > 0
    w_roll = np.where(left, w_h * 1.01, w_h * 0.99)[None, :]
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 20.0]], initial_rotor_speed_radps=w_roll)
        for _ in range(12):
            s.step(w_roll)
        assert s.state().omega_body_radps[0, 0] > 0


# -- aerodynamics ------------------------------------------------------------------------
@pytest.mark.parametrize("aero_every", [1, 5])
def test_drag_on_airspeed_pushes_a_hovering_drone_downwind(aero_every: int) -> None:
    """Still drone in a 10 m/s wind toward +x: F = c_xy |v_a| v_a + n k_h ω_h |v_a| (body
    drag and the rotors' H-force) with v_a = −10 x̂, so +x."""
    af = load_airframe("matrice300")
    wind = np.array([[10.0, 0.0, 0.0]])
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]], aero_every=aero_every)
        steps = 120
        for _ in range(steps):
            s.step(hover_cmd(s), wind)
        vel = s.state().vel_mps[0]
        # Hand integration of m dv/dt = c (10 − v)² + n k_h ω_h (10 − v) at the same step
        # (semi-implicit Euler).
        v, dt = 0.0, w.dt_s
        kh_total = af.n_rotors * af.rotor_drag_coeff_kg_per_rad * af.hover_rotor_speed_radps
        for k in range(steps):
            if k % aero_every == 0:
                f = af.drag_coeff_xy_n_per_mps2 * (10.0 - v) ** 2 + kh_total * (10.0 - v)
            v += f / af.mass_kg * dt
        assert vel[0] > 0 and vel[0] == pytest.approx(v, rel=2e-3)
        assert abs(vel[1]) < 1e-9
        # Vertical airspeed: a drone falling through still air feels drag upward.
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]], aero_every=aero_every)
        for _ in range(60):
            s.step(np.zeros((1, 4)))  # idle rotors: it falls
        assert s.state().vel_mps[0, 2] < 0
        s.step(np.zeros((1, 4)))
        # Net vertical acceleration exceeds −g only because of thrust at idle and drag.
        assert s.state().vel_mps[0, 2] > -G_MPS2 * s.t_s


def test_ground_effect_factor_and_its_clipping() -> None:
    r = 0.25
    assert ground_effect_factor(r, r) == pytest.approx(16.0 / 15.0)  # 1 / (1 − 1/16)
    assert ground_effect_factor(0.0, r) == pytest.approx(4.0 / 3.0)  # clipped at z = R/2
    assert ground_effect_factor(100.0, r) == pytest.approx(1.0, abs=1e-5)
    af = load_airframe("x500")
    z0 = 0.3
    out = []
    for ge in (False, True):
        with World() as w:
            s = MultirotorSwarm(w, [af], [[0.0, 0.0, z0]], ground_effect=ge)
            for _ in range(48):
                s.step(hover_cmd(s))
            out.append(s.state().pos_m[0, 2])
    # All rotors at z0 (z_m = 0): thrust = (g_e − 1) m g extra, so Δz ≈ ½ (g_e − 1) g t².
    ge = ground_effect_factor(z0, af.rotor_radius_m)
    assert out[0] == pytest.approx(z0, abs=1e-6)
    assert out[1] - z0 == pytest.approx(0.5 * (ge - 1.0) * G_MPS2 * 0.2**2, rel=0.1)


# -- energy -----------------------------------------------------------------------------
def test_empty_battery_takes_only_that_drone_out() -> None:
    af = load_airframe("x500")
    p_w = af.hover_shaft_power_w / af.powertrain_efficiency
    battery = np.array([p_w * 0.5 / 3600.0, af.battery_wh])  # drone 0: 0.5 s of hover
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]], battery_wh=battery)
        for _ in range(240):
            s.step(hover_cmd(s))
        assert s.alive.tolist() == [False, True]
        (ev,) = s.crash_events
        assert ev.reason is OutReason.BATTERY_EMPTY and ev.drone == 0
        assert ev.t_s == pytest.approx(0.5, abs=2 / 240)
        assert s.energy_wh[0] == pytest.approx(battery[0], abs=p_w / 240 / 3600 * 1.01)


# -- crashes ------------------------------------------------------------------------------
def test_a_drone_blown_into_an_obstacle_crashes_and_the_other_flies_on() -> None:
    af = load_airframe("matrice300")
    obs = Obstacles(center_m=np.array([[6.0, 0.0]]), radius_m=np.array([1.5]))
    with World(obstacles=obs) as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 20.0], [0, 30.0, 20.0]])
        wind = np.array([[30.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        for _ in range(3 * 240):
            s.step(hover_cmd(s), wind)
        assert s.alive.tolist() == [False, True]
        (ev,) = s.crash_events
        assert ev.reason is OutReason.OBSTACLE and ev.drone == 0 and ev.speed_mps > 1.0
        assert s.status[1] == DroneStatus.FLYING
        assert abs(s.state().pos_m[1, 2] - 20.0) < 1e-6
        assert s.state().pos_m[0, 0] < 6.0 - 1.5  # removed where it hit
        assert len(p.getContactPoints(physicsClientId=w.cid)) == 0


def test_two_drones_colliding_are_both_out() -> None:
    af = load_airframe("x500")
    with World() as w:
        start = [[-2.0, 0, 10.0], [2.0, 0, 10.0], [0.0, 20.0, 10.0]]
        s = MultirotorSwarm(w, [af] * 3, start)
        wind = np.array([[15.0, 0, 0], [-15.0, 0, 0], [0, 0, 0]])
        for _ in range(2 * 240):
            s.step(hover_cmd(s), wind)
        assert s.alive.tolist() == [False, False, True]
        assert {e.reason for e in s.crash_events} == {OutReason.COLLISION}
        # The wrecks leave the world: nothing touches any more, the third hovers on.
        assert len(p.getContactPoints(physicsClientId=w.cid)) == 0
        assert abs(s.state().pos_m[2, 2] - 10.0) < 0.1


def test_hard_ground_impact_is_a_crash_and_a_soft_touchdown_a_landing() -> None:
    af = load_airframe("x500")
    with World() as w:
        # Drone 0: idle rotors from 4 m, hits at ~8 m/s. Drone 1: 2 % under hover from
        # 0.5 m: touches at well under 2 m/s and lands.
        s = MultirotorSwarm(w, [af, af], [[0, 0, 4.0], [10, 0, 0.5]])
        cmd = hover_cmd(s)
        cmd[0] = 0.0
        cmd[1] *= math.sqrt(0.98)
        for _ in range(3 * 240):
            s.step(cmd)
        assert s.out_reason[0] is OutReason.GROUND_IMPACT
        assert s.crash_events[0].speed_mps > 2.0
        assert s.status[1] == DroneStatus.LANDED and s.alive[1]
        # Full hover-plus thrust lifts the landed drone off again.
        cmd[1] = af.hover_rotor_speed_radps * 1.1
        for _ in range(120):
            s.step(cmd)
        assert s.status[1] == DroneStatus.FLYING


# -- failures ---------------------------------------------------------------------------
def test_nan_command_marks_that_drone_failed_and_the_rest_fly_on() -> None:
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]])
        cmd = hover_cmd(s)
        cmd[0, 2] = np.nan
        for _ in range(48):
            s.step(cmd)
        assert s.out_reason[0] is OutReason.NON_FINITE and s.alive[1]
        assert np.isfinite(s.state().pos_m).all()
        assert abs(s.state().pos_m[1, 2] - 10.0) < 1e-6


def test_a_diverging_state_is_a_failure_with_its_reason() -> None:
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]])
        p.resetBaseVelocity(s.body_ids[0], [500.0, 0, 0], [0, 0, 0], physicsClientId=w.cid)
        for _ in range(10):
            s.step(hover_cmd(s))
        assert s.out_reason[0] is OutReason.DIVERGED and s.alive[1]
        assert "|v|" in s.crash_events[0].detail
        q = p.getQuaternionFromEuler([math.pi, 0.0, 0.0])
        p.resetBasePositionAndOrientation(s.body_ids[1], [5, 0, 10.0], q, physicsClientId=w.cid)
        s.step(hover_cmd(s))
        assert s.out_reason[1] is OutReason.INVERTED


def test_bad_inputs_are_scenario_errors() -> None:
    af = load_airframe("x500")
    with World() as w:
        with pytest.raises(ScenarioError, match="start_pos_m"):
            MultirotorSwarm(w, [af], [[0, 0]])
        with pytest.raises(ScenarioError, match="aero_every"):
            MultirotorSwarm(w, [af], [[0, 0, 1.0]], aero_every=0)
        s = MultirotorSwarm(w, [af], [[0, 0, 1.0]])
        with pytest.raises(ScenarioError, match="rotor_speed_cmd"):
            s.step(np.zeros((2, 4)))


# -- reproducibility --------------------------------------------------------------------
def _trajectory(read_every: int) -> np.ndarray:
    afs = [load_airframe(m) for m in ("matrice300", "x500", "crazyflie")]
    rng = np.random.default_rng(11)
    with World() as w:
        s = MultirotorSwarm(w, afs, [[0, 0, 5.0], [4, 0, 5.0], [8, 0, 5.0]], aero_every=5)
        h = hover_cmd(s)
        out = []
        for k in range(480):
            cmd = h * (1.0 + 0.02 * rng.standard_normal(h.shape))
            s.step(cmd, np.array([[3.0, 1.0, 0.0]] * 3))
            if k % read_every == 0:
                out.append(np.concatenate([a.ravel() for a in s.state()]))
        return np.concatenate([np.concatenate([a.ravel() for a in s.state()]), s.energy_wh])


def test_same_inputs_give_the_same_trajectory_bitwise_and_reading_changes_nothing() -> None:
    a = _trajectory(read_every=1000)
    b = _trajectory(read_every=1000)
    c = _trajectory(read_every=1)  # reading the state every step must not perturb the physics
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() == c.tobytes()


def test_holding_a_command_for_a_block_equals_single_steps_to_round_off() -> None:
    afs = [load_airframe("x500"), load_airframe("crazyflie")]
    cmds = [
        np.array([[650.0, 560.0, 600.0, 590.0], [1500.0, 1530.0, 1510.0, 1520.0]]),
        np.array([[560.0, 620.0, 600.0, 580.0], [1540.0, 1500.0, 1520.0, 1510.0]]),
    ]
    wind = np.array([[4.0, -2.0, 0.0], [1.0, 0.5, 0.0]])
    out = []
    for block in (False, True):
        with World() as w:
            s = MultirotorSwarm(w, afs, [[0, 0, 10.0], [5, 0, 10.0]], aero_every=5)
            for c in cmds * 3:  # 7-step holds straddle the 5-step aero refresh
                if block:
                    s.step(c, wind, 7)
                else:
                    for _ in range(7):
                        s.step(c, wind)
            assert w.step_count == 42
            out.append((np.concatenate([a.ravel() for a in s.state()]), s.energy_wh))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-12)


def test_a_drone_going_out_inside_a_block_gets_no_more_thrust_or_energy() -> None:
    af = load_airframe("x500")
    p_w = af.hover_shaft_power_w / af.powertrain_efficiency
    battery = np.array([p_w * (0.5 + 2.5 / 240) / 3600.0, af.battery_wh])  # runs out mid-block
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]], battery_wh=battery)
        for _ in range(48):
            s.step(hover_cmd(s), None, 5)
        (ev,) = s.crash_events
        assert ev.reason is OutReason.BATTERY_EMPTY
        assert ev.t_s == pytest.approx(0.5 + 3 / 240, abs=1e-9)  # the exact step, not the block
        assert s.energy_wh[0] == pytest.approx(p_w * ev.t_s / 3600.0, rel=1e-9)
        assert s.power_w[0] == 0.0 and s.rotor_speed_radps[0].max() == 0.0
        assert abs(s.state().pos_m[1, 2] - 10.0) < 1e-6


def test_the_contact_screen_never_skips_a_step_with_a_contact_that_matters() -> None:
    """The block's contact query is skipped only where sim3d.multirotor._ContactScreen
    proves no drone can touch the ground, an obstacle or another drone. Flown into all
    three (a drone blown into a cylinder, two blown into each other, one dropped onto the
    ground), every physics step whose screen said quiet has no drone contact in
    PyBullet's own query after it; the screen says quiet far from everything and not in
    the last steps before each contact."""
    from sim3d.multirotor import _CONTACT_TOL_M

    af = load_airframe("x500")
    obs = Obstacles(center_m=np.array([[8.0, 0.0]]), radius_m=np.array([1.5]))
    with World(obstacles=obs) as w:
        start = [[0, 0, 10.0], [-3.0, 30.0, 10.0], [3.0, 30.0, 10.0], [0, -30.0, 3.0]]
        s = MultirotorSwarm(w, [af] * 4, start)
        wind = np.array([[20.0, 0, 0], [15.0, 0, 0], [-15.0, 0, 0], [0, 0, 0]])
        cmd = hover_cmd(s)
        cmd[3] = 0.0  # idle rotors: falls 3 m
        quiet_steps = 0
        for k in range(3 * 240):
            s.state()  # the cache at this step (reading never changes the physics)
            quiet = s._screen.quiet(s._s, w.step_count, s._st.alive, s.dt_s)
            s.step(cmd, wind)
            drones = set(s.body_ids)
            hits = [
                c for c in p.getContactPoints(physicsClientId=w.cid)
                if (c[1] in drones or c[2] in drones) and c[8] <= _CONTACT_TOL_M
            ]  # fmt: skip
            assert not (quiet and hits), f"step {k}: quiet, but {len(hits)} contacts"
            quiet_steps += quiet
        assert s.alive.tolist() == [False, False, False, False]
        assert {e.reason for e in s.crash_events} == {
            OutReason.OBSTACLE,
            OutReason.COLLISION,
            OutReason.GROUND_IMPACT,
        }
        assert quiet_steps > 50  # far from everything at the start


def test_true_state_is_state_and_rotation_in_one_read() -> None:
    """MultirotorSwarm.true_state (the navigation's per-step read) gives state()'s position,
    velocity and body rates and rotation(), bit for bit, as copies of its own."""
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]], start_yaw_rad=[0.3, -1.0])
        wind = np.array([[6.0, -2.0, 0.0], [0.0, 4.0, 0.0]])
        cmd = hover_cmd(s)
        cmd[:, 0] *= 1.02  # one rotor faster: the bodies turn
        for _ in range(30):
            s.step(cmd, wind)
        pos, vel, omega_b, rot = s.true_state()
        ref = s.state()
        for a, b in zip((pos, vel, omega_b, rot), (ref.pos_m, ref.vel_mps, ref.omega_body_radps,
                                                     s.rotation()), strict=True):  # fmt: skip
            assert np.array_equal(a, b)
        assert np.any(omega_b != 0.0) and np.any(vel != 0.0)  # it moved and turned
        pos[:] = 0.0
        assert np.array_equal(s.true_state()[0], ref.pos_m)  # a copy, not the cache
