"""Rotor aerodynamics of the physics plant: momentum theory, Glauert inflow, H-force.

Hand-derived values (Leishman, Principles of Helicopter Aerodynamics, ch. 2-5)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, G_MPS2, load_airframe
from sim3d.multirotor import VRS_FIT, MultirotorSwarm, induced_velocity_ratio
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


def test_climb_adds_thrust_times_climb_rate_and_lowers_the_induced_power() -> None:
    af = load_airframe("x500")
    p_hover, _, _ = _one(af)
    p_climb, _, v = _one(af, vel=(0.0, 0.0, 2.0))
    vc = v[2]  # 2 m/s less one step of vertical drag
    t = af.weight_n / af.n_rotors
    r = af.rotor_radius_m
    v_h = math.sqrt(t / (2.0 * RHO * math.pi * r * r))
    c = vc / v_h
    v_i = v_h * (-c / 2 + math.sqrt(c * c / 4 + 1))
    kappa = 1.0 + af.induced_power_factor
    d = af.n_rotors * t * (kappa * (v_i - v_h) + vc) / af.powertrain_efficiency
    assert p_climb - p_hover == pytest.approx(d, rel=1e-9)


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
    """Constant torque: p = α t exactly; φ = ½ α t² with semi-implicit Euler's error dt/t
    (φ_n = ½ α dt² n (n + 1)), 1/48 at 240 Hz over 0.2 s. Climb within 0.5 % of the
    quadratic-drag closed form."""
    mod = _step_accuracy()
    rate, rate_ref, phi, phi_ref = mod.roll_step(240)
    assert rate == pytest.approx(rate_ref, rel=1e-12)
    assert phi / phi_ref - 1.0 == pytest.approx(1.0 / 48.0, rel=1e-6)
    dz, dz_ref = mod.climb_step(240)
    assert dz == pytest.approx(dz_ref, rel=0.005)
