"""Rotor aerodynamics of the physics plant: momentum theory, Glauert inflow, H-force.

Hand-derived values (Leishman, Principles of Helicopter Aerodynamics, ch. 2-5)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from chaoswarm.core import rotor as law
from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, G_MPS2, load_airframe
from chaoswarm.core.rotor import BLADE_LIFT_SLOPE_PER_RAD, VRS_FIT
from sim3d.multirotor import (
    MultirotorSwarm,
    induced_velocity_ratio,
    rotor_thrust,
)
from sim3d.world import World

RHO = AIR_DENSITY_KGPM3


# -- the induced-velocity ratio ----------------------------------------------------------
def test_glauert_level_flight_solves_x4_plus_a2x2_equals_1() -> None:
    # c = 0: x² (a² + x²) = 1 → x² = (−a² + sqrt(a⁴ + 4)) / 2
    for a in (0.0, 0.5, 1.0, 2.0, 5.0):
        x2 = 0.5 * (-a * a + math.sqrt(a**4 + 4.0))
        assert induced_velocity_ratio(a, 0.0) == pytest.approx(math.sqrt(x2), rel=1e-12)


def test_axial_climb_is_the_momentum_theory_root() -> None:
    # a = 0: x (c + x) = 1 → x = −c/2 + sqrt(c²/4 + 1)
    for c in (0.1, 1.0, 3.0):
        assert induced_velocity_ratio(0.0, c) == pytest.approx(
            -c / 2 + math.sqrt(c * c / 4 + 1), rel=1e-12
        )


def test_descent_uses_the_vrs_fit_then_the_windmill_branch() -> None:
    k0, k1, k2, k3, k4 = VRS_FIT
    c = -1.0
    assert induced_velocity_ratio(0.0, c) == pytest.approx((k0 - k1 + k2 - k3 + k4) / k0)
    assert induced_velocity_ratio(0.0, -1e-12) == pytest.approx(1.0, abs=1e-9)  # continuous
    assert induced_velocity_ratio(0.0, -4.0) == pytest.approx(2.0 - math.sqrt(3.0))
    # the vortex ring raises v_i above hover: the peak of the measured curve
    assert induced_velocity_ratio(0.0, -1.0) > 1.5


# -- the plant ---------------------------------------------------------------------------
def _one(af, vel=(0.0, 0.0, 0.0), wind=None):
    """Power of a level drone at hover rotor speed, set moving at ``vel``, on the step after
    (its refresh reads the state the first step left) and that state's velocity."""
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]])
        p.resetBaseVelocity(s.body_ids[0], list(vel), [0, 0, 0], physicsClientId=w.cid)
        cmd = np.full((1, s.k), af.hover_rotor_speed_radps)
        s.step(cmd, wind)
        v = s.state().vel_mps[0]
        s.step(cmd, wind)
        return s.power_w[0], s, v


@pytest.mark.parametrize("model", ["x500", "matrice300"])
def test_one_rotor_hover_power_is_momentum_theory_ideal_power_plus_profile(model: str) -> None:
    af = load_airframe(model)
    power, _, _ = _one(af)
    # one rotor: T = W / n, v_h = sqrt(T / (2 ρ π R²)), ideal P = T v_h
    t = af.weight_n / af.n_rotors
    r = af.rotor_radius_m
    v_h = math.sqrt(t / (2.0 * RHO * math.pi * r * r))
    ideal = t * v_h
    profile = af.profile_drag_coeff / 8.0 * RHO * af.blade_solidity * math.pi * r**2
    profile *= (af.hover_rotor_speed_radps * r) ** 3
    per_rotor = ((1.0 + af.induced_power_factor) * ideal + profile) / af.powertrain_efficiency
    assert power == pytest.approx(af.n_rotors * per_rotor, rel=1e-12)
    if model == "x500":  # v_h of the X500 (2.0 kg, 10-in props): 6.28 m/s by hand
        assert v_h == pytest.approx(math.sqrt(2.0 * G_MPS2 / 4 / (2 * RHO * math.pi * r * r)))


def _rotor_consts(af):
    """(k0, k_λ, 2 ρ A) of one rotor of ``af``, from the hand formulas of docs/physics.md."""
    r = af.rotor_radius_m
    two_rho_a = 2.0 * RHO * math.pi * r * r
    kl = RHO * math.pi * r**3 * af.blade_solidity * BLADE_LIFT_SLOPE_PER_RAD / 4.0
    k0 = af.kf_n_per_radps2 + kl * math.sqrt(af.kf_n_per_radps2 / two_rho_a)
    return k0, kl, two_rho_a


def _axial_thrust(af, w, vc):
    """Combined blade-element / momentum thrust in axial flight, closed form: with
    s = V_c + v_i, T = 2ρA (s − V_c) s = k0 ω² − k_λ ω s, a quadratic in s."""
    k0, kl, a2 = _rotor_consts(af)
    b = kl * w - a2 * vc
    s = (-b + math.sqrt(b * b + 4.0 * a2 * k0 * w * w)) / (2.0 * a2)
    return k0 * w * w - kl * w * s, s - vc


@pytest.mark.parametrize("model", ["crazyflie", "x500", "matrice300"])
def test_static_thrust_is_kf_omega_squared_at_every_rotor_speed(model: str) -> None:
    af = load_airframe(model)
    k0, kl, a2 = _rotor_consts(af)
    for w in (0.3, 1.0, 1.4):
        w *= af.hover_rotor_speed_radps
        t, vi = rotor_thrust(k0 * w * w, kl * w, 0.0, 0.0, a2, 0.0)
        assert t == pytest.approx(af.kf_n_per_radps2 * w * w, rel=1e-12)
        assert vi == pytest.approx(math.sqrt(t / a2), rel=1e-12)  # v_h


@pytest.mark.parametrize("vc", [-0.5, 0.5, 2.0, 5.0])
def test_axial_flight_thrust_is_the_closed_form_bemt_momentum_root(vc: float) -> None:
    af = load_airframe("x500")
    k0, kl, a2 = _rotor_consts(af)
    w = af.hover_rotor_speed_radps
    t, vi = rotor_thrust(k0 * w * w, kl * w, 0.0, vc, a2, 0.0)
    if vc > 0:
        t_ref, vi_ref = _axial_thrust(af, w, vc)
        assert t == pytest.approx(t_ref, rel=1e-10) and vi == pytest.approx(vi_ref, rel=1e-10)
        assert t < af.kf_n_per_radps2 * w * w  # climbing at fixed ω loses thrust
    else:  # slow descent (the VRS fit): a consistent root, more thrust than at hover
        assert t == pytest.approx(k0 * w * w - kl * w * (vc + vi), rel=1e-9)
        assert t > af.kf_n_per_radps2 * w * w


def test_level_flight_gains_translational_lift_the_quartic_root() -> None:
    """u_z = 0: (k0 ω² (1 + 3/2 μ²) − k_λ ω v)² = (2ρA)² v² (V² + v²), a quartic in v."""
    af = load_airframe("matrice300")
    k0, kl, a2 = _rotor_consts(af)
    w = af.hover_rotor_speed_radps
    for speed in (2.0, 5.0, 10.0):
        base = k0 * w * w * (1.0 + 1.5 * (speed / (w * af.rotor_radius_m)) ** 2)
        t, vi = rotor_thrust(base, kl * w, speed, 0.0, a2, 0.0)
        c2, c1 = (kl * w) ** 2, -2.0 * base * kl * w
        roots = np.roots([a2 * a2, 0.0, a2 * a2 * speed**2 - c2, -c1, -base * base])
        v = [x.real for x in roots if abs(x.imag) < 1e-9 and x.real > 0 and base > kl * w * x.real]
        assert len(v) == 1 and vi == pytest.approx(v[0], rel=1e-9)
        assert t == pytest.approx(base - kl * w * vi, rel=1e-12)
        assert t > af.kf_n_per_radps2 * w * w  # translational lift


def test_effective_climb_sensitivity_is_the_hand_derivative() -> None:
    """dT/dV_c at hover, climbing = −k_λ ω / (2 (1 + K)), K = k_λ ω / (4 ρ A v_h) (by hand:
    dT = −k_λ ω ds and dT = 2ρA v_h (2 ds − dV_c) at s = v_h): the number docs/physics.md
    compares with RotorPy's k_z."""
    af = load_airframe("crazyflie")
    k0, kl, a2 = _rotor_consts(af)
    w = af.hover_rotor_speed_radps
    h = 1e-5  # one-sided: the climb branch (descent is the measured VRS fit)
    tp, _ = rotor_thrust(k0 * w * w, kl * w, 0.0, 2 * h, a2, 0.0)
    tm, _ = rotor_thrust(k0 * w * w, kl * w, 0.0, h, a2, 0.0)
    vh = math.sqrt(af.kf_n_per_radps2 * w * w / a2)
    big_k = kl * w / (2.0 * a2 * vh)
    assert (tp - tm) / h == pytest.approx(-kl * w / (2.0 * (1.0 + big_k)), rel=1e-3)


def test_plant_climb_at_fixed_rotor_speed_loses_thrust_and_draws_t_times_inflow() -> None:
    af = load_airframe("x500")
    _, s_hover, _ = _one(af)
    p_climb, s, v = _one(af, vel=(0.0, 0.0, 2.0))
    vc = v[2]  # 2 m/s less one step of vertical drag
    w = af.hover_rotor_speed_radps
    t, vi = _axial_thrust(af, w, vc)
    n = af.n_rotors
    assert s.thrust_n[0] == pytest.approx(n * t, rel=1e-9)
    assert s_hover.thrust_n[0] == pytest.approx(af.weight_n, rel=1e-12)
    profile = af.profile_drag_coeff / 8.0 * RHO * af.blade_solidity * math.pi
    profile *= af.rotor_radius_m**5 * w**3
    kappa = 1.0 + af.induced_power_factor
    ref = n * ((kappa * vi + vc) * t + profile) / af.powertrain_efficiency
    assert p_climb == pytest.approx(ref, rel=1e-9)


def test_fast_descent_windmills_and_the_motors_draw_no_negative_power() -> None:
    af = load_airframe("x500")
    power, _, _ = _one(af, vel=(0.0, 0.0, -40.0))
    assert power == pytest.approx(0.0, abs=1e-12)


def test_h_force_is_linear_in_rotor_speed_and_in_plane_airspeed() -> None:
    af = load_airframe("matrice300")
    # wind along +x on a still, level drone: u = −wind; the held aero force minus the body
    # drag is the H-force n k_h ω (wind), pushing downwind
    wind = np.array([[3.0, 0.0, 0.0]])
    _, s, v = _one(af, wind=wind)
    air = 3.0 - v[0]  # the drone has drifted downwind for one step
    h = s._s.aero_body[0, 0] - af.drag_coeff_xy_n_per_mps2 * air**2
    kh = af.rotor_drag_coeff_kg_per_rad
    assert h == pytest.approx(af.n_rotors * kh * af.hover_rotor_speed_radps * air, rel=1e-9)
    assert abs(s._s.aero_body[0, 1]) < 1e-12


# -- step accuracy (issue #12 item 4) ----------------------------------------------------
def _step_accuracy():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "step_accuracy.py"
    spec = importlib.util.spec_from_file_location("step_accuracy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_roll_and_climb_steps_match_the_rigid_body_solution_at_the_default_rate() -> None:
    """Constant torque: p = α t; φ = ½ α t² with semi-implicit Euler's error dt/t
    (φ_n = ½ α dt² n (n + 1)): 1/96 with the default 2 integrator sub-steps at 240 Hz over
    0.2 s (the ≤ 2 % criterion), 1/48 with one. (p is exact to 2e-5: the +0.04 % thrust of
    the differential climbs a little, which the static formula ignores.) The climb within
    0.5 % of the ODE with the inflow-dependent thrust, integrated by scipy."""
    mod = _step_accuracy()
    with World(240) as w:
        assert w.substeps == 2  # the default that the criterion is met with
    for sub, err in ((2, 1.0 / 96.0), (1, 1.0 / 48.0)):
        rate, rate_ref, phi, phi_ref = mod.roll_step(240, substeps=sub)
        assert rate == pytest.approx(rate_ref, rel=1e-4)
        assert phi / phi_ref - 1.0 == pytest.approx(err, rel=2e-3)
    dz, dz_ref = mod.climb_step(240, substeps=2)
    assert dz == pytest.approx(dz_ref, rel=0.005)


def test_rotor_thrust_is_the_root_from_any_start_and_continuous_at_zero_axial_flow() -> None:
    """Newton (u_z >= 0) and the secant (u_z < 0, vortex-ring fit) give the root of
    T = base − k_λ ω (u_z + v_i(T)) from cold and warm starts, checked against brentq on the
    momentum relation; the two branches meet at u_z = 0."""
    from scipy.optimize import brentq

    af = load_airframe("matrice300")
    k0, kl, a2 = _rotor_consts(af)
    w = 1.1 * af.hover_rotor_speed_radps
    base, klw = k0 * w * w, kl * w
    for uxy in (0.0, 3.0, 12.0):
        for uz in (0.0, 0.7, 4.0):

            def h(t, uxy=uxy, uz=uz):
                vi = 0.0
                if t > 0:  # Glauert: v_i from 2ρA v sqrt(u_xy² + (u_z + v)²) = T
                    vi = brentq(lambda v: a2 * v * math.hypot(uxy, uz + v) - t, 0.0, 100.0)
                return t - (base - klw * (uz + vi))

            t_ref = brentq(h, 1e-9, base)
            for v0 in (0.0, 1.0, 30.0):
                t, _ = rotor_thrust(base, klw, uxy, uz, a2, v0)
                assert t == pytest.approx(t_ref, rel=1e-9), (uxy, uz, v0)
    above, _ = rotor_thrust(base, klw, 2.0, 1e-9, a2, 0.0)
    below, _ = rotor_thrust(base, klw, 2.0, -1e-9, a2, 0.0)
    assert below == pytest.approx(above, rel=1e-7)


# -- the sub-steps key -------------------------------------------------------------------
def test_substeps_default_bounds_and_a_bad_value_on_the_command_line(
    tmp_path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pathlib import Path

    from chaoswarm.app.cli import main
    from chaoswarm.core.config import PhysicsConfig
    from chaoswarm.core.errors import ScenarioError

    assert PhysicsConfig().substeps == 2
    for bad in (0, 17, True):
        with pytest.raises(ScenarioError, match="substeps"):
            PhysicsConfig(substeps=bad)
        with pytest.raises(ScenarioError, match=r"physics\.substeps"):
            World(240, substeps=bad)
    scn = Path(__file__).resolve().parents[1] / "scenarios" / "sitl_calm.toml"
    out = tmp_path / "out"
    code = main(["run", str(scn), "--set", "physics.substeps=0", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "physics.substeps" in err, err
    assert not out.exists()


def test_the_integrator_is_deterministic_per_substeps_and_two_differ_from_one() -> None:
    """The same sub-steps give the same flight bit for bit; 2 sub-steps another one."""
    af = load_airframe("x500")
    runs = []
    for sub in (1, 1, 2):
        with World(240, substeps=sub) as w:
            s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]])
            cmd = np.full((1, s.k), 1.01 * af.hover_rotor_speed_radps)
            s.step(cmd, None, 48)
            runs.append(np.concatenate([a[0] for a in s.state()]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])  # two sub-steps integrate differently


def test_the_compiled_laws_are_the_plain_python_laws() -> None:
    """sim3d compiles chaoswarm.core.rotor's own source: same values on both plants."""
    import sim3d.multirotor as m

    rng = np.random.default_rng(7)
    for _ in range(300):
        base, klw = rng.uniform(0.05, 30.0), rng.uniform(0.0, 0.5)
        uxy, uz = rng.uniform(0.0, 20.0), rng.uniform(-15.0, 10.0)
        a2, v0 = rng.uniform(0.01, 2.0), rng.choice([0.0, rng.uniform(0.1, 8.0)])
        assert m.rotor_thrust(base, klw, uxy, uz, a2, v0) == law.rotor_thrust(
            base, klw, uxy, uz, a2, v0
        )
        a, c = rng.uniform(0.0, 5.0), rng.uniform(-4.0, 3.0)
        assert m.induced_velocity_ratio(a, c) == law.induced_velocity_ratio(a, c)
    assert m.edgewise_thrust_n(0.02, 300.0, 5e4) == law.edgewise_thrust_n(0.02, 300.0, 5e4)
    assert m.rotor_thrust is not law.rotor_thrust  # compiled, not the interpreter's
