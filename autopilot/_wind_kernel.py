"""The wind estimator's measurement compiled per drone (numba): the period's acceleration,
:func:`autopilot.wind_estimator.thrust_over_period`,
:func:`~autopilot.wind_estimator.air_velocity_from_specific_force` and
:func:`~autopilot.wind_estimator.steady_flight` in one loop.

Why compiled: at a few drones the numpy forms are some forty calls of ~1–3 µs each on
arrays of a dozen values, once per GNSS fix (~2 % of ``bench/sitl_speed.py``'s mission);
this loop does the arithmetic in a microsecond.

Bit-identical to the numpy forms, which stay the reference
(``tests/test_fast_paths.py`` compares them on random states, bit for bit): the same IEEE
operations in the same order (numba emits no fused multiply-adds without ``fastmath``;
``hypot`` and ``sqrt`` are the C library's, as numpy's). A row norm is numpy's
``add.reduce`` of the squares, (x² + y²) + z²; ``np.maximum`` propagates NaN, written out
as comparisons that do the same; ``np.where`` becomes an ``if`` on the same test.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["wind_measurement_kernel"]


@njit(cache=True)
def wind_measurement_kernel(
    thrust: np.ndarray,
    rot: np.ndarray,
    vel: np.ndarray,
    prev_vel: np.ndarray,
    omega_b: np.ndarray,
    drag_per_mass: np.ndarray,
    dt_s: float,
    gravity_mps2: float,
    min_airspeed_mps: float,
    max_accel_mps2: float,
    max_tilt_rate_radps: float,
    v_air: np.ndarray,
    ok: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Per drone: a = (v − v_prev) / Δt; the thrust ``thrust`` (n, 3) N with its direction
    averaged with the body z of ``rot`` (n, 3, 3); the nominal-drag air velocity into
    ``v_air`` (n, 2) m/s (``drag_per_mass`` (n,) β, 1/m); into ``ok`` (n,) whether it is
    valid (T_z > 0, air speed ≥ ``min_airspeed_mps``) and the flight steady (|a_xy| <
    ``max_accel_mps2``, |ω_xy| of ``omega_b`` < ``max_tilt_rate_radps``)."""
    for d in range(thrust.shape[0]):
        a0 = (vel[d, 0] - prev_vel[d, 0]) / dt_s
        a1 = (vel[d, 1] - prev_vel[d, 1]) / dt_s
        a2 = (vel[d, 2] - prev_vel[d, 2]) / dt_s
        # thrust_over_period
        t0, t1, t2 = thrust[d, 0], thrust[d, 1], thrust[d, 2]
        mag = math.sqrt((t0 * t0 + t1 * t1) + t2 * t2)
        on = mag > 0
        den = mag if on else 1.0
        m0 = t0 / den + rot[d, 0, 2]
        m1 = t1 / den + rot[d, 1, 2]
        m2 = t2 / den + rot[d, 2, 2]
        mid_norm = math.sqrt((m0 * m0 + m1 * m1) + m2 * m2)
        if on and mid_norm > 0:
            f = mag / mid_norm
            t0, t1, t2 = m0 * f, m1 * f, m2 * f
        # air_velocity_from_specific_force
        up = t2 > 0
        num = a2 + gravity_mps2
        scale = num / t2 if up else 0.0
        dx = t0 * scale - a0
        dy = t1 * scale - a1
        d_norm = math.hypot(dx, dy)
        if not (d_norm != d_norm or d_norm >= 1e-300):  # np.maximum(d_norm, 1e-300)
            d_norm = 1e-300
        root = math.sqrt(drag_per_mass[d] * d_norm)
        vx, vy = dx / root, dy / root
        v_air[d, 0] = vx
        v_air[d, 1] = vy
        valid = up and math.hypot(vx, vy) >= min_airspeed_mps
        # steady_flight
        steady = math.hypot(a0, a1) < max_accel_mps2
        steady = steady and math.hypot(omega_b[d, 0], omega_b[d, 1]) < max_tilt_rate_radps
        ok[d] = valid and steady
