"""The held-command block of sim3d.multirotor.MultirotorSwarm.step in real PyBullet.

``step(cmd, wind, n)`` evaluates the motor lag, wrench, power and energy of all n steps in
one numpy pass and then only calls PyBullet per step. These tests pin what that fast path
promises: the energy is the step-by-step sum of the closed-form lag bit for bit, contacts
are still classified on every physics step inside a block, and the buffers reused between
reads never leak into arrays handed out.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, load_airframe
from sim3d.multirotor import BLADE_LIFT_SLOPE_PER_RAD, MultirotorSwarm, OutReason
from sim3d.world import World

pytestmark = pytest.mark.physics


def hover_cmd(swarm: MultirotorSwarm) -> np.ndarray:
    return np.array([[af.hover_rotor_speed_radps] * swarm.k for af in swarm.airframes])


def _still_air_consts(af):
    """(k0, k_λ, v_h per ω, P0 / ω³) of one rotor (docs/physics.md)."""
    rho, r = AIR_DENSITY_KGPM3, af.rotor_radius_m
    vh_per_w = math.sqrt(af.kf_n_per_radps2 / (2.0 * rho * math.pi * r**2))
    kl = rho * math.pi * r**3 * af.blade_solidity * BLADE_LIFT_SLOPE_PER_RAD / 4.0
    p0 = af.profile_drag_coeff / 8.0 * rho * af.blade_solidity * math.pi * r**5
    return af.kf_n_per_radps2 + kl * vh_per_w, kl, vh_per_w, p0


def test_block_energy_is_the_hand_summed_closed_form_lag_bit_for_bit() -> None:
    """E = Σ_j Σ_i P(ω_ij) dt, ω_ij = ω_c + (ω_0 − ω_c) λ^j, summed in step order, with the
    inflow held from the refresh at ω_0: P = (κ v_i (k0 ω² − k_λ v_i ω) + P0/ω³ ω³) / η."""
    af = load_airframe("x500")
    w0 = af.hover_rotor_speed_radps
    cmd = np.array([[w0 * 1.05, w0 * 0.97, w0 * 1.01, w0 * 0.99]])
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0, 0, 20.0]], aero_every=5)
        s.step(cmd, None, 5)
        energy, power, omega = s.energy_wh[0], s.power_w[0], s.rotor_speed_radps[0]
    lag = math.exp(-w.dt_s / af.motor_tau_s)
    k0, kl, vh_per_w, p0 = _still_air_consts(af)
    vi = vh_per_w * w0  # still air, at rest: v_i = v_h at the refresh's ω
    kappa, eta = 1.0 + af.induced_power_factor, af.powertrain_efficiency
    e_ref = 0.0
    for j in range(1, 6):
        om = [(w0 - c) * lag ** float(j) + c for c in cmd[0]]
        p_ref = 0.0
        for x in om:  # a short rotor axis, in order
            p_ref += (kappa * vi * (k0 * x * x - kl * vi * x) + p0 * x**3) / eta
        e_ref += p_ref * (w.dt_s / 3600.0)
    assert energy == pytest.approx(e_ref, rel=1e-12)  # the same sum, in step order
    assert power == pytest.approx(p_ref, rel=1e-12)
    np.testing.assert_array_equal(omega, om)
    hover = (kappa * vi * af.kf_n_per_radps2 * w0**2 + p0 * w0**3) / eta
    assert energy == pytest.approx(5 * w.dt_s / 3600.0 * 4 * hover, rel=0.05)


def test_thrust_after_a_block_is_the_blade_element_thrust_at_the_held_inflow() -> None:
    af = load_airframe("matrice300")
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 20.0], [6, 0, 20.0]], aero_every=5)
        cmd = hover_cmd(s) * np.array([[1.02], [0.98]])
        s.step(cmd, None, 5)
        om = s.rotor_speed_radps
        k0, kl, vh_per_w, _ = _still_air_consts(af)
        vi = vh_per_w * af.hover_rotor_speed_radps  # held from the refresh at hover speed
        np.testing.assert_allclose(s.thrust_n, (k0 * om**2 - kl * vi * om).sum(axis=1), rtol=1e-12)
        # not the static kf ω² of the new speeds: the inflow is held over the block
        assert abs(s.thrust_n[0] / (af.kf_n_per_radps2 * (om[0] ** 2).sum()) - 1) > 1e-3
        # The lag moved the rotors 5 steps towards the command, not all the way.
        lag5 = math.exp(-5 * w.dt_s / af.motor_tau_s)
        np.testing.assert_allclose(om, cmd + (hover_cmd(s) - cmd) * lag5, rtol=1e-12)


def _glancing_pass(block: int) -> tuple[list[tuple[str, int, float]], np.ndarray]:
    """Two x500s passing 0.5 m apart at 16 m/s closing speed: a 3-4 step contact."""
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(
            w,
            [af, af],
            [[-2.0, 0.0, 10.0], [2.0, 0.5, 10.0]],
            aero_every=5,
        )
        p.resetBaseVelocity(s.body_ids[0], [8.0, 0, 0], [0, 0, 0], physicsClientId=w.cid)
        p.resetBaseVelocity(s.body_ids[1], [-8.0, 0, 0], [0, 0, 0], physicsClientId=w.cid)
        for _ in range(120 // block):
            s.step(hover_cmd(s), None, block)
        events = [(e.reason.value, e.drone, e.t_s) for e in s.crash_events]
        return events, s.energy_wh


def test_a_contact_shorter_than_a_block_is_caught_on_its_own_step() -> None:
    """Contacts are classified after every physics step inside a held block.

    A glancing drone-drone contact lasts only 3-4 physics steps; checking once per 5-step
    block would miss it about half the time. Held blocks must report the same events, at
    the same physics step, as single steps, and stop the energy there.
    """
    single, e_single = _glancing_pass(1)
    held, e_held = _glancing_pass(5)
    assert [r for r, _, _ in single] == ["collision", "collision"]
    assert held == single
    np.testing.assert_allclose(e_held, e_single, rtol=1e-12)
    step = round(held[0][2] * 240)
    assert step % 5 != 0  # it was caught inside a block, not at a block end


def test_handed_out_arrays_never_alias_the_reused_buffers() -> None:
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]], aero_every=5)
        rot0, st0 = s.rotation(), s.state()
        rot0_copy = rot0.copy()
        st0_copy = [a.copy() for a in st0]
        rot0[:] = np.nan  # scribbling on a handed-out array changes nothing inside
        cmd = hover_cmd(s) * np.array([[1.0, 1.1, 1.0, 1.1], [1.0, 1.0, 1.0, 1.0]])
        for _ in range(6):
            s.step(cmd, np.array([[3.0, 0, 0]] * 2), 5)
            s.state()
        assert np.isfinite(s.rotation()).all()
        assert not np.array_equal(s.rotation()[0], rot0_copy[0])  # drone 0 yawed
        for a, b in zip(st0, st0_copy, strict=True):  # later reads did not rewrite them
            np.testing.assert_array_equal(a, b)


def test_nan_wind_on_one_drone_leaves_no_nan_in_the_held_force() -> None:
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(w, [af, af], [[0, 0, 10.0], [5, 0, 10.0]], aero_every=5)
        wind = np.array([[np.nan, 0.0, 0.0], [2.0, 0.0, 0.0]])
        s.step(hover_cmd(s), wind, 5)
        assert s.out_reason[0] is OutReason.NON_FINITE and s.alive[1]
        assert np.isfinite(s.thrust_n).all()
        for _ in range(10):
            s.step(hover_cmd(s), np.array([[0.0, 0, 0], [2.0, 0, 0]]), 5)
        pos = s.state().pos_m
        assert np.isfinite(pos).all() and pos[1, 0] > 5.0  # blown downwind, still flying


@settings(max_examples=6, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=7), min_size=3, max_size=8))
def test_any_split_into_held_blocks_matches_single_steps(blocks: list[int]) -> None:
    afs = [load_airframe("x500"), load_airframe("crazyflie")]
    cmd = np.array([[620.0, 580.0, 600.0, 595.0], [1530.0, 1505.0, 1515.0, 1520.0]])
    wind = np.array([[4.0, -2.0, 0.0], [1.0, 0.5, 0.0]])
    out = []
    for held in (False, True):
        with World() as w:
            s = MultirotorSwarm(w, afs, [[0, 0, 10.0], [5, 0, 10.0]], aero_every=5)
            for b in blocks:
                if held:
                    s.step(cmd, wind, b)
                else:
                    for _ in range(b):
                        s.step(cmd, wind)
            assert w.step_count == sum(blocks)
            out.append((np.concatenate([a.ravel() for a in s.state()]), s.energy_wh))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-12)
