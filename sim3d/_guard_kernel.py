"""The obstacle and neighbour guards' sparse scans compiled per drone (numba):
:meth:`sim3d.guards.ObstacleGuard.apply`, :meth:`sim3d.guards.NeighbourGuard.apply`.

Why compiled: at three drones the scans in Python floats (the pairs' stopping-distance
test, the braking speed and the cap of the few pairs left) cost ~10–15 µs an autopilot
step each in list conversions and interpreted arithmetic, together ~8 % of
``bench/sitl_speed.py``'s mission; these loops do the same arithmetic in a microsecond.
The neighbour scan's distances are Python's ``math.hypot``, which is not the C library's:
:func:`py_hypot` reproduces CPython's algorithm operation for operation (tested against
``math.hypot`` bit for bit).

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

__all__ = ["hypot_matches_python", "neighbour_kernel", "obstacle_kernel", "py_hypot"]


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


_T27 = 134217729.0  # 2**27 + 1: Veltkamp's split of a double into two 26-bit halves


@njit(cache=True, inline="always")
def _split_sq(
    x: float, csum: float, frac1: float, frac2: float, frac3: float
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    """One coordinate's exact square into CPython's running (csum, frac1, frac2, frac3)."""
    t = x * _T27
    hi = t - (t - x)
    lo = x - hi
    x = hi * hi
    old = csum
    csum += x
    frac1 += (old - csum) + x
    x = 2.0 * hi * lo
    old = csum
    csum += x
    frac2 += (old - csum) + x
    frac3 += lo * lo
    return csum, frac1, frac2, frac3


@njit(cache=True)
def py_hypot(a: float, b: float) -> float:  # pragma: no cover - compiled
    """CPython 3.11's ``math.hypot(a, b)`` (``vector_norm`` of Modules/mathmodule.c: exact
    squares by Veltkamp splitting, a compensated sum, one Newton correction), operation for
    operation: the C library's ``hypot`` (numba's, numpy's) differs from it in the last bit
    for ~0.5 % of inputs, and the neighbour guard's Python scan uses ``math.hypot``.

    Returns −1.0 for a subnormal largest coordinate (below 2⁻¹⁰²⁴: CPython rescales there,
    not reproduced): the caller then runs the Python scan.
    """
    x0, x1 = abs(a), abs(b)
    mx = x1 if x1 > x0 else x0
    if mx == math.inf or x0 == math.inf or x1 == math.inf:
        return math.inf
    if x0 != x0 or x1 != x1:
        return math.nan
    if mx == 0.0:
        return mx
    _m, max_e = math.frexp(mx)
    if max_e < -1023:
        return -1.0
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2, frac3 = _split_sq(x0 * scale, 1.0, 0.0, 0.0, 0.0)
    csum, frac1, frac2, frac3 = _split_sq(x1 * scale, csum, frac1, frac2, frac3)
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * _T27
    hi = t - (t - h)
    lo = h - hi
    x = -hi * hi
    old = csum
    csum += x
    frac1 += (old - csum) + x
    x = -2.0 * hi * lo
    old = csum
    csum += x
    frac2 += (old - csum) + x
    x = -lo * lo
    old = csum
    csum += x
    frac3 += (old - csum) + x
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + x / (2.0 * h)) / scale


@njit(cache=True)
def neighbour_kernel(
    t_s: float,
    flying: np.ndarray,
    has_view: np.ndarray,
    t_rep: np.ndarray,
    q: np.ndarray,
    w: np.ndarray,
    live: np.ndarray,
    nav_pos: np.ndarray,
    v_cmd: np.ndarray,
    nav_vel: np.ndarray,
    brake: np.ndarray,
    radius: np.ndarray,
    reaction_s: float,
    skip_rel: float,
    skip_abs_m: float,
    pairs: np.ndarray,
    out: np.ndarray,
    capped: np.ndarray,
) -> tuple[int, int, int]:  # pragma: no cover - compiled
    """The neighbour guard's scan and cap (:meth:`sim3d.guards.NeighbourGuard._pairs`, then
    :func:`sim3d.guards._cap_pairs`), the Python scan's operations in its order.

    Drone i (``flying``, ``has_view`` (n,) bool) sees neighbour j where its view puts it:
    ``t_rep`` (n, n) report times, s, ``q``, ``w`` (n, n, 2) reported positions, m, and
    velocities, m/s, ``live`` (n, n) bool (row i: drone i's view). ``nav_pos``, ``nav_vel``
    (n, ≥ 2) the navigation solution, ``v_cmd`` (n, 2) the command, m/s; ``brake`` (n,)
    m/s²; ``radius`` (n, n) the pair's disc radius, m.

    Returns (status, p, c): the p pairs kept, as rows (drone, u_x, u_y, allowed approach
    speed) of ``pairs`` (n², 4); status 1: ``capped`` (n,) marks the c drones whose command
    changed, ``out`` (n, 2) their velocities; 2: a drone capped twice or a NaN excess (the
    caller runs the dense cap on the pairs); 3: a subnormal hypot (:func:`py_hypot`; the
    caller runs the Python scan). p = 0: nothing to cap.
    """
    n = flying.shape[0]
    tr2 = reaction_s * reaction_s
    p = 0
    for i in range(n):
        capped[i] = False
    for i in range(n):
        if not flying[i] or not has_view[i]:
            continue
        px, py = nav_pos[i, 0], nav_pos[i, 1]
        h_c = py_hypot(v_cmd[i, 0], v_cmd[i, 1])
        h_n = py_hypot(nav_vel[i, 0], nav_vel[i, 1])
        if h_c < 0.0 or h_n < 0.0:
            return 3, 0, 0
        f = _py_max(h_c, h_n)
        a_i = brake[i]
        for j in range(n):
            if j == i or not live[i, j]:
                continue
            age = t_s - t_rep[i, j]
            wx, wy = w[i, j, 0], w[i, j, 1]
            rx = q[i, j, 0] + wx * age - px  # drone i -> where it believes drone j is
            ry = q[i, j, 1] + wy * age - py
            d = py_hypot(rx, ry)
            h_w = py_hypot(wx, wy)
            if d < 0.0 or h_w < 0.0:
                return 3, 0, 0
            gap = d - radius[i, j]
            fast = f + h_w  # _stop_bound_m
            bound = fast * reaction_s + fast * fast / (2.0 * a_i)
            bound *= 1.0 + skip_rel
            bound += skip_abs_m
            if gap > bound:
                continue
            inv = 1.0 / _py_max(d, 1e-9)
            ex, ey = rx * inv, ry * inv
            va = a_i * (math.sqrt(tr2 + 2.0 * _py_max(gap, 0.0) / a_i) - reaction_s)
            pairs[p, 0] = i
            pairs[p, 1] = ex
            pairs[p, 2] = ey
            pairs[p, 3] = va + ex * wx + ey * wy  # relative cap on the own velocity
            p += 1
    status, c = _cap_scanned(pairs, p, nav_vel, v_cmd, out, capped)
    return status, p, c


@njit(cache=True)
def _cap_scanned(
    pairs: np.ndarray,
    p: int,
    nav_vel: np.ndarray,
    v_cmd: np.ndarray,
    out: np.ndarray,
    capped: np.ndarray,
) -> tuple[int, int]:  # pragma: no cover - compiled
    """:func:`sim3d.guards._cap_pairs` on the first ``p`` rows of ``pairs`` (brake first on
    the own velocity ``nav_vel``): (1, drones capped) into ``out``/``capped``, or (2, ·)
    for a drone capped twice or a NaN excess."""
    c = 0
    for k in range(p):
        i = int(pairs[k, 0])
        ex, ey, va = pairs[k, 1], pairs[k, 2], pairs[k, 3]
        u = ex * nav_vel[i, 0] + ey * nav_vel[i, 1]
        if u > va:
            va = 2.0 * va - u
        vx, vy = v_cmd[i, 0], v_cmd[i, 1]
        excess = _py_max(ex * vx + ey * vy - va, 0.0)
        if excess > 0.0:
            if capped[i]:
                return 2, c
            capped[i] = True
            c += 1
            out[i, 0] = vx - (excess * ex + 0.0)
            out[i, 1] = vy - (excess * ey + 0.0)
        elif excess != 0.0:
            return 2, c
    return 1, c


@njit(cache=True)
def _hypots(x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    for i in range(x.shape[0]):
        out[i] = py_hypot(x[i], y[i])


_MATCHES: list[bool] = []  # the check below, once per process


def hypot_matches_python() -> bool:
    """Whether :func:`py_hypot` is this interpreter's ``math.hypot`` on 4 096 probe pairs
    (CPython 3.11's algorithm is reproduced; another version may round differently, and
    the neighbour guard then keeps its Python scan). Where the C library's hypot differs
    from CPython 3.11's in ~0.5 % of pairs, 4 096 probes miss a differing algorithm with
    odds of ~1e-9."""
    if not _MATCHES:
        rng = np.random.default_rng(20261218)
        x = rng.normal(0.0, 30.0, 4096)
        y = rng.normal(0.0, 30.0, 4096) * rng.uniform(0.0, 2.0, 4096)
        got = np.empty(4096)
        _hypots(x, y, got)
        want = [math.hypot(a, b) for a, b in zip(x.tolist(), y.tolist(), strict=True)]
        _MATCHES.append(got.tolist() == want)
    return _MATCHES[0]
