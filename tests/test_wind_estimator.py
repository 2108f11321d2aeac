"""Wind estimator: the vectorised kernel equals filterpy, converges, respects `valid`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.wind_estimator import (
    Backend,
    ScaledWindEstimator,
    WindEstimator,
    WindNoise,
    air_velocity_from_thrust,
)


def noisy_run(
    est: WindEstimator, wind: np.ndarray, sigma: float, steps: int, seed: int, p_valid: float = 1.0
) -> list[np.ndarray]:
    """Feed z = v_ground - v_air = wind + noise (v_air random per step, cancels exactly)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        v_air = rng.uniform(-10, 10, (est.n, 2))
        v_ground = v_air + wind + rng.normal(0.0, sigma, (est.n, 2))
        est.update(v_ground, v_air, rng.random(est.n) < p_valid)
        out.append(est.estimate_mps)
    return out


def test_vectorised_kernel_equals_filterpy() -> None:
    n, wind = 7, np.array([3.0, -2.0])
    a = WindEstimator(n, 0.1, WindNoise(q=0.02, r=0.8, p0=9.0), backend=Backend.VECTORISED)
    b = WindEstimator(n, 0.1, WindNoise(q=0.02, r=0.8, p0=9.0), backend=Backend.FILTERPY)
    ra = noisy_run(a, wind, 1.0, 60, seed=5, p_valid=0.7)
    rb = noisy_run(b, wind, 1.0, 60, seed=5, p_valid=0.7)
    np.testing.assert_allclose(np.array(ra), np.array(rb), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-12, atol=1e-15)


def test_converges_to_a_constant_wind() -> None:
    """σ = 1 m/s measurement noise at 10 Hz: every one of 50 drones is within 1 m/s of the
    true wind after 3 s (30 updates; measured 1.3 s) and stays there; steady RMS ~0.2 m/s."""
    n, wind = 50, np.array([6.0, -3.0])
    est = WindEstimator(n, 0.1, WindNoise(q=0.01, r=1.0))
    history = np.array(noisy_run(est, wind, 1.0, 300, seed=1))
    err = np.linalg.norm(history - wind, axis=2)  # (steps, n)
    assert err[0].max() > 1.0  # starts far away (a test that can fail)
    assert err[30:].max() < 1.0
    assert np.sqrt(np.mean(err[200:] ** 2)) < 0.35
    # the reported covariance is honest: 2σ² ≈ mean squared error
    var = np.trace(est.covariance, axis1=1, axis2=2).mean()
    assert 0.3 * var < np.mean(err[200:] ** 2) < 3.0 * var


def test_invalid_drones_only_predict() -> None:
    est = WindEstimator(3, 0.5, WindNoise(q=0.04, r=1.0, p0=4.0))
    valid = np.array([True, False, True])
    for _ in range(10):
        est.update(np.full((3, 2), 5.0), np.zeros((3, 2)), valid)
    x, p = est.estimate_mps, est.covariance
    np.testing.assert_array_equal(x[1], [0.0, 0.0])
    np.testing.assert_allclose(p[1], (4.0 + 10 * 0.04 * 0.5) * np.eye(2))  # P + n q dt
    assert np.all(x[[0, 2]] > 4.0)


def test_joseph_form_keeps_the_covariance_symmetric_positive() -> None:
    est = WindEstimator(4, 0.02, WindNoise(q=1e-6, r=100.0, p0=1e6))  # badly scaled on purpose
    noisy_run(est, np.array([1.0, 1.0]), 10.0, 2000, seed=3)
    p = est.covariance
    np.testing.assert_allclose(p, np.swapaxes(p, 1, 2), rtol=0, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(p) > 0)


def test_crab_angle_from_the_estimate() -> None:
    """Converged on a wind from the east (w = (-8, 0)): a 12 m/s ground track to the north
    needs the nose atan(8/12) = 33.7° east of north (crab -33.7°)."""
    est = WindEstimator(2, 0.1, WindNoise(q=0.01, r=0.25))
    noisy_run(est, np.array([-8.0, 0.0]), 0.5, 200, seed=9)
    crab = est.crab_angle_rad(np.full(2, math.pi / 2), np.full(2, 12.0))
    np.testing.assert_allclose(crab, -math.atan(8 / 12), atol=math.radians(2.0))


def test_same_inputs_same_outputs() -> None:
    a = noisy_run(
        WindEstimator(5, 0.1, WindNoise(q=0.01, r=1.0)), np.array([1.0, 2.0]), 1.0, 50, seed=4
    )
    b = noisy_run(
        WindEstimator(5, 0.1, WindNoise(q=0.01, r=1.0)), np.array([1.0, 2.0]), 1.0, 50, seed=4
    )
    np.testing.assert_array_equal(np.array(a), np.array(b))


def test_bad_configuration_and_shapes() -> None:
    with pytest.raises(ValueError, match=r"WindNoise q = 0\.0"):
        WindEstimator(3, 0.1, WindNoise(q=0.0, r=1.0))
    with pytest.raises(ValueError, match="p0_scale = nan"):
        WindNoise(q=0.1, r=1.0, p0_scale=float("nan"))
    with pytest.raises(ValueError, match="WindEstimator n = 0"):
        WindEstimator(0, 0.1, WindNoise(q=0.1, r=1.0))
    with pytest.raises(ValueError, match=r"ScaledWindEstimator dt_s = -0\.1"):
        ScaledWindEstimator(3, -0.1, WindNoise(q=0.1, r=1.0))
    est = WindEstimator(3, 0.1, WindNoise(q=0.1, r=1.0))
    with pytest.raises(ValueError, match="n = 3"):
        est.update(np.zeros((2, 2)), np.zeros((2, 2)))


def test_air_velocity_from_thrust_by_hand() -> None:
    """c = 0.1 N/(m/s)², steady flight (a = 0) at 10 m/s east through still air: drag is 10 N
    to the west, so the thrust's horizontal part is 10 N east -> v_air = (10, 0)."""
    v_air, ok = air_velocity_from_thrust(
        np.array([[10.0, 0.0, 50.0], [0.0, 0.0, 50.0]]), np.zeros((2, 3)), 5.0, 0.1, min_drag_n=0.5
    )
    np.testing.assert_allclose(v_air, [[10.0, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(ok, [True, False])
    with pytest.raises(ValueError, match="drag"):
        air_velocity_from_thrust(np.zeros((1, 2)), np.zeros((1, 2)), 1.0, 0.0)


@settings(max_examples=50, deadline=None)
@given(
    v=st.tuples(st.floats(-30, 30), st.floats(-30, 30)),
    a=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    c=st.floats(0.001, 1.0),
    m=st.floats(0.02, 50.0),
)
def test_air_velocity_inverts_the_drag_model(v, a, c, m) -> None:
    v_air = np.array([v])
    drag = -c * np.linalg.norm(v_air) * v_air
    thrust_xy = m * np.array([a]) - drag  # m a = F_thrust + F_drag
    back, _ = air_velocity_from_thrust(thrust_xy, np.array([a]), m, c)
    np.testing.assert_allclose(back, v_air, rtol=1e-6, atol=1e-6)
