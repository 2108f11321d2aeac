"""The compiled kernels of sim3d.multirotor against their numpy specification.

``_rotation_kernel``, ``_aero_kernel`` and ``_block_kernel`` replace some 40 small numpy
calls per autopilot tick. The numpy forms below are the readable specification (they are
the code the kernels replaced); the kernels must equal them to round-off on random
inputs, including drones that are out and padded rotors. numpy's matmul/einsum sum in an
order that depends on the BLAS build and the array size, so "round-off" means a few ulp
of the magnitude, not bit for bit; where the order is the same (the lag, the energy
accumulation, the clip) the test asks for bitwise equality. The last tests fly real
PyBullet: a drone that goes out inside a held block must leave the others exactly on
their single-step trajectories, with their forces still applied on every step.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.cascade import quat_xyzw_to_rotmat
from chaoswarm.core.airframes import load_airframe
from sim3d.multirotor import (
    MultirotorSwarm,
    _aero_kernel,
    _block_kernel,
    _rotation_kernel,
)
from sim3d.world import World

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def _random_state(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 13) rows [pos, unit quat, vel, omega_world] of flight-like magnitudes."""
    x = np.empty((n, 13))
    x[:, 0:3] = rng.normal(0.0, 200.0, (n, 3))
    q = rng.normal(size=(n, 4))
    x[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 7:10] = rng.normal(0.0, 10.0, (n, 3))
    x[:, 10:13] = rng.normal(0.0, 2.0, (n, 3))
    return x


def _rotations(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = x.shape[0]
    rot9, omega_b = np.empty((n, 9)), np.empty((n, 3))
    _rotation_kernel(x, rot9, omega_b)
    return rot9, omega_b


def _assert_within(a: np.ndarray, b: np.ndarray, tol: np.ndarray | float) -> None:
    """|a − b| <= tol elementwise (tol broadcast: a few ulp of each row's magnitude)."""
    err = np.abs(a - b)
    bound = np.broadcast_to(tol, err.shape)
    assert (err <= bound).all(), f"max error {err.max():.3g}, worst ratio {(err / bound).max():.3g}"


# -- the numpy specification -------------------------------------------------------------
def drag_numpy(vel, wind, neg_drag_c, rot):
    """F_b = Rᵀ F_w, F_w = −c_xy |v_a,h| v_a,h − c_z |v_a,z| v_a,z (the replaced code)."""
    v_air = vel - wind
    coef = np.abs(v_air)
    coef[:, :2] = np.hypot(v_air[:, 0], v_air[:, 1])[:, None]
    coef *= neg_drag_c
    coef *= v_air
    return np.matmul(coef[:, None, :], rot)[:, 0, :]


def block_numpy(cmd, w0, wmin, wmax, lag, wpw2, wpw, held6, pabcd, wh, energy, battery, m):
    """The replaced numpy block: lag, wrench, power, energy of m held steps."""
    n, k = cmd.shape
    lag_pow = lag[None, :, None] ** np.arange(1, m + 1, dtype=np.float64)[:, None, None]
    wc = np.minimum(np.maximum(cmd, wmin), wmax)
    w = (w0 - wc) * np.broadcast_to(lag_pow, (m, n, k))
    w += wc
    w2 = w * w
    wrench = np.matmul(w2.transpose(1, 0, 2), wpw2).transpose(1, 0, 2)
    wrench += np.matmul(w.transpose(1, 0, 2), wpw).transpose(1, 0, 2) + held6
    pa, pb, pc, pd = pabcd
    power = np.maximum(((pa * w + pb) * w + pc) * w + pd, 0.0).sum(axis=2)
    e = power * wh
    e[0] += energy
    np.add.accumulate(e, axis=0, out=e)
    return wrench, power, e, w[-1], bool((e[-1] >= battery).any())


def _exact_verdict(x, rot9, alive, max_pos, max_speed):
    """Which alive drones the exact checks (_check_divergence) take out."""
    finite = np.isfinite(x).all(axis=1)
    with np.errstate(invalid="ignore"):
        far = np.abs(x[:, 0:3]).max(axis=1) > max_pos
        fast = np.einsum("ni,ni->n", x[:, 7:10], x[:, 7:10]) > max_speed**2
        inverted = rot9[:, 8] < 0.0
    return alive & (~finite | far | fast | inverted)


# -- rotation ----------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(seed=SEEDS, n=st.integers(min_value=1, max_value=40))
def test_rotation_kernel_equals_the_autopilots_rotmat_and_the_body_rate(seed: int, n: int) -> None:
    x = _random_state(np.random.default_rng(seed), n)
    rot9, omega_b = _rotations(x)
    rot = rot9.reshape(n, 3, 3)
    # the autopilot's formula (normalised, 1 - 2(y² + z²) form): equal to a few ulp
    np.testing.assert_allclose(rot, quat_xyzw_to_rotmat(x[:, 3:7]), rtol=0, atol=2e-15)
    omega_ref = np.einsum("nji,nj->ni", rot, x[:, 10:13])
    scale = np.abs(x[:, 10:13]).sum(axis=1, keepdims=True)
    _assert_within(omega_b, omega_ref, 4e-16 * scale)
    # an independent fact, not the same formula: R is a proper rotation
    np.testing.assert_allclose(
        rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-14)


def test_rotation_kernel_turns_body_x_to_the_yaw_heading() -> None:
    yaw = 0.3
    x = np.zeros((1, 13))
    x[0, 3:7] = p.getQuaternionFromEuler([0.0, 0.0, yaw])
    x[0, 10:13] = [0.0, 0.0, 0.5]  # yaw rate: the same about world and body z
    rot9, omega_b = _rotations(x)
    np.testing.assert_allclose(
        rot9.reshape(3, 3)[:, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-15
    )
    np.testing.assert_allclose(omega_b[0], [0.0, 0.0, 0.5], atol=1e-15)


# -- drag and the divergence screen ------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(seed=SEEDS, n=st.integers(min_value=1, max_value=40))
def test_aero_kernel_equals_the_numpy_drag(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    x = _random_state(rng, n)
    rot9, _ = _rotations(x)
    wind = rng.normal(0.0, 5.0, (n, 3))
    c = rng.uniform(0.0, 0.5, (n, 2))
    neg_c = -np.column_stack([c[:, 0], c[:, 0], c[:, 1]])
    neg_c[rng.random(n) < 0.3] = 0.0  # drones that are out: no drag
    aero6 = np.full((n, 6), 7.0)
    flags = _aero_kernel(x, wind, neg_c, rot9, np.ones(n, bool), 1e5, 1e4, False, aero6)
    ref = drag_numpy(x[:, 7:10], wind, neg_c, rot9.reshape(n, 3, 3))
    assert flags == 0
    scale = np.abs(x[:, 7:10] - wind).max(axis=1, keepdims=True) ** 2 * np.abs(neg_c).max()
    _assert_within(aero6[:, :3], ref, 1e-15 * scale)
    np.testing.assert_array_equal(aero6[:, 3:], 7.0)  # the torque columns are not touched


def test_aero_kernel_reports_a_nan_wind_and_writes_it_for_the_caller_to_clean() -> None:
    x = _random_state(np.random.default_rng(3), 3)
    x[:, 3:7] = [0.0, 0.0, 0.0, 1.0]  # level: the state passes the screen
    rot9, _ = _rotations(x)
    wind = np.zeros((3, 3))
    wind[1, 0] = np.nan
    aero6 = np.zeros((3, 6))
    flags = _aero_kernel(
        x, wind, -np.full((3, 3), 0.1), rot9, np.ones(3, bool), 1e5, 1e4, True, aero6
    )
    assert flags == 2
    assert np.isnan(aero6[1, :3]).all() and np.isfinite(aero6[[0, 2], :3]).all()


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS, n=st.integers(min_value=1, max_value=12))
def test_divergence_screen_flags_every_drone_the_exact_check_takes_out(seed: int, n: int) -> None:
    """Conservative: exact says "out" for an alive drone ⇒ the screen flags (returns 1)."""
    rng = np.random.default_rng(seed)
    max_pos, max_speed = 100.0, 20.0
    x = _random_state(rng, n)
    x[:, 0:3] = rng.uniform(-1.02, 1.02, (n, 3)) * max_pos  # around the limits
    x[:, 7:10] = rng.uniform(-0.7, 0.7, (n, 3)) * max_speed
    on_edge = rng.random(n) < 0.3  # |v| within a few ulp of the limit
    v = x[on_edge, 7:10]
    x[on_edge, 7:10] = v / np.linalg.norm(v, axis=1, keepdims=True) * np.nextafter(max_speed, 0.0)
    bad = rng.random((n, 13)) < 0.03
    x[bad] = rng.choice([np.nan, np.inf, -np.inf], size=int(bad.sum()))
    rot9, _ = _rotations(x)
    alive = rng.random(n) < 0.8
    aero6 = np.zeros((n, 6))
    screen = 1.0 - 1e-9  # the swarm's margin
    flags = _aero_kernel(
        x,
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        rot9,
        alive,
        max_pos,
        max_speed**2 * screen,
        True,
        aero6,
    )
    exact = _exact_verdict(x, rot9, alive, max_pos, max_speed)
    if exact.any():
        assert flags == 1
    if flags == 1:
        np.testing.assert_array_equal(aero6, 0.0)  # a flagged call writes nothing


def test_divergence_screen_passes_clean_states_and_ignores_drones_that_are_out() -> None:
    rng = np.random.default_rng(5)
    x = _random_state(rng, 10)
    x[:, 3:7] = [0.0, 0.0, 0.0, 1.0]  # level: R₂₂ = 1
    x[:, 7:10] = np.clip(x[:, 7:10], -20.0, 20.0)  # |v| <= 34.7 m/s
    x[3] = np.nan  # a drone that is out keeps its last (here garbage) state
    rot9, _ = _rotations(x)
    alive = np.ones(10, bool)
    alive[3] = False
    aero6 = np.zeros((10, 6))
    args = (x, np.zeros((10, 3)), np.zeros((10, 3)), rot9, alive, 1e5, 100.0**2)
    assert _aero_kernel(*args, True, aero6) in (0, 2)  # 2: the out drone's 0 · NaN drag
    alive[3] = True
    assert _aero_kernel(*args, True, aero6) == 1


# -- the held block ----------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(
    seed=SEEDS, n=st.integers(min_value=1, max_value=12), m=st.integers(min_value=1, max_value=8)
)
def test_block_kernel_equals_the_numpy_block(seed: int, n: int, m: int) -> None:
    """Random rotors, a padded hexa layout, and drones that are out (ω range 0, ω = 0)."""
    rng = np.random.default_rng(seed)
    k = 6
    n_rot = rng.choice([4, 6], size=n)
    pad = np.arange(k)[None, :] >= n_rot[:, None]
    out = rng.random(n) < 0.25
    wmin = np.where(pad, 0.0, rng.uniform(50.0, 150.0, (n, 1)))
    wmax = np.where(pad, 0.0, rng.uniform(800.0, 1200.0, (n, 1)))
    wmin[out] = wmax[out] = 0.0
    cmd = rng.uniform(-100.0, 1400.0, (n, k))  # some clipped at either end
    w0 = np.where(pad, 0.0, rng.uniform(0.0, 1200.0, (n, k)))
    w0[out] = 0.0
    lag = rng.uniform(0.5, 0.999, n)
    wpw2 = rng.normal(0.0, 1e-5, (n, k, 6))
    wpw2[pad] = 0.0
    wpw = rng.normal(0.0, 1e-3, (n, k, 6))  # the inflow term, linear in ω
    wpw[pad] = 0.0
    held6 = rng.normal(0.0, 2.0, (n, 6))
    held6[out] = 0.0
    kme = np.where(pad, 0.0, rng.uniform(1e-8, 1e-6, (n, 1)))
    # b (climb) of either sign, so that some rotors windmill (clipped at 0), c, d >= 0
    kb = np.where(pad, 0.0, rng.uniform(-1e-3, 1e-3, (n, 1)))
    kc = np.where(pad, 0.0, rng.uniform(0.0, 1e-2, (n, 1)))
    kd = np.where(pad | out[:, None], 0.0, rng.uniform(0.0, 1.0, (n, 1)))
    pabcd = np.ascontiguousarray(np.stack(np.broadcast_arrays(kme, kb, kc, kd)))
    wh = 1.0 / 240.0 / 3600.0
    energy = rng.uniform(0.0, 50.0, n)
    battery = energy + rng.uniform(-0.01, 0.02, n)
    wrench, power, e = np.empty((m, n, 6)), np.empty((m, n)), np.empty((m, n))
    w_end = np.empty((n, k))
    lag_pow = lag[None, :] ** np.arange(1, m + 1, dtype=np.float64)[:, None]
    empty = _block_kernel(
        cmd, w0, wmin, wmax, lag_pow, wpw2, wpw, held6, pabcd, wh, energy, battery, wrench,
        power, e, w_end,
    )  # fmt: skip
    ref = block_numpy(cmd, w0, wmin, wmax, lag, wpw2, wpw, held6, pabcd, wh, energy, battery, m)
    np.testing.assert_array_equal(w_end, ref[3])  # same operations, same order
    w2max = (np.maximum(wmax, w0) ** 2).max(axis=1)[None, :, None]
    _assert_within(wrench, ref[0], 1e-15 * (w2max * 6 * 1e-5 * 8 + 2e4))
    np.testing.assert_allclose(power, ref[1], rtol=1e-15, atol=0)
    np.testing.assert_allclose(e, ref[2], rtol=1e-15, atol=0)
    if not np.any(np.abs(e[-1] - battery) < 1e-12):  # clear of the knife edge
        assert empty == ref[4]
    # drones that are out get no rotor wrench or power, and keep their energy
    np.testing.assert_array_equal(wrench[:, out], 0.0)
    np.testing.assert_array_equal(power[:, out], 0.0)
    np.testing.assert_array_equal(e[:, out], np.broadcast_to(energy[out], (m, int(out.sum()))))


def test_block_energy_is_the_step_ordered_sum_bit_for_bit() -> None:
    """E_j = E + P_1 dt + ... + P_j dt, each P a rotor-ordered sum: exact, as numpy's."""
    cmd = np.array([[600.0, 610.0, 590.0, 605.0]])
    w0 = np.array([[580.0, 580.0, 580.0, 580.0]])
    lag, kme, wh, m = 0.93, 3.1e-7, 1.0 / 240.0 / 3600.0, 5
    lag_pow = np.array([[lag ** float(j)] for j in range(1, m + 1)])
    wrench, power, e, w_end = (
        np.empty((m, 1, 6)),
        np.empty((m, 1)),
        np.empty((m, 1)),
        np.empty((1, 4)),
    )
    _block_kernel(
        cmd, w0, np.zeros((1, 4)), np.full((1, 4), 1e4), lag_pow, np.zeros((1, 4, 6)),
        np.zeros((1, 4, 6)), np.zeros((1, 6)),
        np.stack([np.full((1, 4), kme), np.zeros((1, 4)), np.zeros((1, 4)), np.zeros((1, 4))]),
        wh, np.array([1.25]), np.array([1e9]), wrench, power, e, w_end,
    )  # fmt: skip
    e_ref = 1.25
    for j in range(m):
        p_ref = 0.0
        for c, a in zip(cmd[0], w0[0], strict=True):
            w = (a - c) * lag_pow[j, 0] + c
            p_ref += max(((kme * w + 0.0) * w + 0.0) * w + 0.0, 0.0)
        e_ref += p_ref * wh
        assert power[j, 0] == p_ref and e[j, 0] == e_ref


# -- real PyBullet: a drone out inside a held block --------------------------------------
def _fly(block: int) -> tuple[list[tuple[str, int, float]], np.ndarray, np.ndarray, float]:
    """Four x500s: 0 and 1 collide inside a block, 3's battery empties inside a block,
    2 flies on in a crosswind, yawing. REMOVE policy: the block's force rows shrink
    mid-block. Returns the events, drone 2's [pos, vel, quat, omega_body], the energies
    and drone 3's battery."""
    af = load_airframe("x500")
    w0 = af.hover_rotor_speed_radps
    kme = af.km_nm_per_radps2 / af.powertrain_efficiency
    battery = np.full(4, af.battery_wh)
    with World() as w:
        battery[3] = 7.5 * 4 * kme * w0**3 * w.dt_s / 3600.0  # runs out on step 8
        s = MultirotorSwarm(
            w,
            [af] * 4,
            [[-2.0, 0.0, 10.0], [2.0, 0.3, 10.0], [0.0, 10.0, 10.0], [0.0, -10.0, 10.0]],
            aero_every=5,
            battery_wh=battery,
        )
        p.resetBaseVelocity(s.body_ids[0], [8.0, 0, 0], [0, 0, 0], physicsClientId=w.cid)
        p.resetBaseVelocity(s.body_ids[1], [-8.0, 0, 0], [0, 0, 0], physicsClientId=w.cid)
        cmd = np.full((4, 4), w0)
        cmd[2] *= [1.02, 1.02, 0.98, 0.98]  # the CCW pair faster: a yawing survivor
        wind = np.array([[0.0, 0, 0], [0.0, 0, 0], [3.0, -1.0, 0.0], [0.0, 0, 0]])
        for _ in range(90 // block):
            s.step(cmd, wind, block)
        events = [(e.reason.value, e.drone, e.t_s) for e in s.crash_events]
        survivor = np.concatenate([a[2] for a in s.state()])
        return events, survivor, s.energy_wh, float(battery[3])


def test_a_drone_out_inside_a_block_leaves_the_others_on_their_single_step_path() -> None:
    single = _fly(1)
    held = _fly(5)
    assert sorted((r, d) for r, d, _ in single[0]) == [
        ("battery_empty", 3),
        ("collision", 0),
        ("collision", 1),
    ]
    assert held[0] == single[0]  # same events at the same physics step
    steps = {d: round(t * 240.0) for _, d, t in held[0]}
    assert steps[3] == 8 and steps[0] % 5 != 0  # both inside a block
    # The survivor's forces and torques after the exits are its own, on every step:
    np.testing.assert_allclose(held[1], single[1], rtol=1e-9, atol=1e-12)
    assert abs(held[1][-1]) > 0.05  # it yaws (rad/s): the torque rows were applied
    np.testing.assert_allclose(held[2], single[2], rtol=1e-12)
    # No energy after the step the battery ran out on (8 of the 7.5 steps it held).
    assert held[3] <= held[2][3] < held[3] * 8.1 / 7.5
