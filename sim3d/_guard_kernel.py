"""The obstacle guard's sparse scan compiled per drone (numba): :meth:`sim3d.guards.ObstacleGuard.apply`.

Why compiled: at three drones and three discs the scan in Python floats (the pairs'
stopping-distance test, the braking speed and the cap of the few pairs left) cost ~15 µs
an autopilot step in list conversions and interpreted arithmetic, ~4 % of
``bench/sitl_speed.py``'s mission; this loop does the same arithmetic in a microsecond.

Bit-identical to the Python scan it replaces and to the dense numpy form
(:meth:`~sim3d.guards.ObstacleGuard.dense`, the reference and the fallback): the same IEEE
operations in the same order (numba emits no fused multiply-adds without ``fastmath``;
``sqrt`` is correctly rounded everywhere). Python's ``max(a, b)`` keeps ``a`` unless
``b > a`` (so a NaN first argument survives, a NaN second one does not): written out as that
comparison. As in the scan, a drone capped by two discs at once or a NaN excess is left to
the dense form (the kernel returns 2): its ``einsum`` sum order is not reproduced.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["obstacle_kernel"]


@njit(cache=True, inline="always")
def _py_max(a: float, b: float) -> float:  # pragma: no cover - compiled
    """Python's ``max(a, b)``: ``b`` only if ``b > a``."""
    return b if b > a else a


@njit(cache=True)
def obstacle_kernel(
    pos: np.ndarray,
    vel: np.ndarray,
    speed: np.ndarray,
    v_cmd: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    guard_r: np.ndarray,
    brake: np.ndarray,
    reaction_s: float,
    skip_rel: float,
    skip_abs_m: float,
    out: np.ndarray,
    capped: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Cap each drone's command ``v_cmd`` (n, 2) m/s toward the discs (centres ``cx``, ``cy``
    (m,), guard radii ``guard_r`` (n, m), m) it may reach, from true ``pos``, ``vel`` (n, 3)
    and the commanded ``speed`` (n,); ``brake`` (n,) m/s².

    Returns 0 when no (drone, disc) pair is within its stopping distance (nothing
    evaluated), 2 when a drone needs two corrections or an excess is NaN (the caller runs
    the dense form), else 1 with ``capped`` (n,) marking the drones whose command changed
    and ``out`` (n, 2) their capped velocities, m/s.
    """
    n = pos.shape[0]
    tr2 = reaction_s * reaction_s
    any_pair = False
    for i in range(n):
        capped[i] = False
    for i in range(n):
        px, py = pos[i, 0], pos[i, 1]
        nx, ny = vel[i, 0], vel[i, 1]
        vx, vy = v_cmd[i, 0], v_cmd[i, 1]
        a_i = brake[i]
        f = _py_max(abs(speed[i]), math.sqrt(nx * nx + ny * ny))
        # _stop_bound_m: f t_r + f² / (2 a), grown by the skip slack
        bound = f * reaction_s + f * f / (2.0 * a_i)
        bound *= 1.0 + skip_rel
        bound += skip_abs_m
        for j in range(cx.shape[0]):
            rx = px - cx[j]
            ry = py - cy[j]
            d = math.sqrt(rx * rx + ry * ry)
            gap = d - guard_r[i, j]
            if not (gap <= bound):
                continue
            any_pair = True
            inv = -1.0 / _py_max(d, 1e-9)  # toward = drone -> disc centre
            ex = rx * inv
            ey = ry * inv
            va = a_i * (math.sqrt(tr2 + 2.0 * _py_max(gap, 0.0) / a_i) - reaction_s)
            u = ex * nx + ey * ny  # brake first (cap_approach)
            if u > va:
                va = 2.0 * va - u
            excess = _py_max(ex * vx + ey * vy - va, 0.0)
            if excess > 0.0:
                if capped[i]:
                    return 2
                capped[i] = True
                out[i, 0] = vx - (excess * ex + 0.0)
                out[i, 1] = vy - (excess * ey + 0.0)
            elif excess != 0.0:
                return 2  # NaN: the dense form decides what it means
    return 1 if any_pair else 0
