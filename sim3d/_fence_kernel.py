"""The geofence's cap compiled per drone (numba): :func:`sim3d.guards.geofence_velocity`.

Why compiled: at a few drones and a handful of boundary segments the numpy form is about
forty calls of ~1–3 µs each on (n, s) arrays of a dozen values (~100 µs an autopilot
step, ~7 % of ``bench/sitl_speed.py``'s mission); this loop does the same arithmetic in a
few microseconds.

Bit-identical to the numpy form (:func:`sim3d.guards._geofence_dense`, the reference and
the fallback): every value is computed by the same IEEE operations in the same order
(numba emits no fused multiply-adds without ``fastmath``; ``hypot`` and ``sqrt`` are the
C library's, as numpy's). ``np.maximum``/``np.minimum`` propagate NaN, written here as
comparisons that do the same. The one thing not reproduced is numpy's ``einsum`` sum of the
corrections of several segments (its order depends on the SIMD lanes): a drone capped by
two or more segments, or a NaN excess, makes the kernel return 1 and the caller runs the
numpy form (``tests/test_fast_paths.py`` compares both on random states, bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["contains_kernel", "distance_kernel", "fence_kernel"]


@njit(cache=True, inline="always")
def _nan_max(a: float, b: float) -> float:  # pragma: no cover - compiled
    """np.maximum: NaN if either is NaN."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@njit(cache=True, inline="always")
def _nan_min(a: float, b: float) -> float:  # pragma: no cover - compiled
    """np.minimum: NaN if either is NaN."""
    if a != a or b != b:
        return math.nan
    return a if a <= b else b


@njit(cache=True, inline="always")
def _to_segment(
    x: float, y: float, ax: float, ay: float, dx: float, dy: float, inv_len2: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """``BoundarySegments._components`` for one (position, segment): the vector (wx, wy)
    from the position to the segment's nearest point and that point's parameter t."""
    rx = x - ax
    ry = y - ay
    t = rx * dx
    t += ry * dy
    t *= inv_len2
    t = _nan_min(_nan_max(t, 0.0), 1.0)
    wx = t * dx
    wx -= rx
    wy = t * dy
    wy -= ry
    return wx, wy, t


@njit(cache=True, inline="always")
def _argmin(d: np.ndarray) -> int:  # pragma: no cover - compiled
    """np.argmin: the index of the first minimum (the first NaN if there is one)."""
    best = 0
    for j in range(1, d.shape[0]):
        if d[best] == d[best] and (d[j] < d[best] or d[j] != d[j]):
            best = j
    return best


@njit(cache=True, inline="always")
def _allowed(
    gap: float, a: float, t_r2: float, reaction_s: float, pull_floor: float, return_s: float
) -> float:  # pragma: no cover - compiled
    """The allowed approach speed of a gap: the braking speed (``braking_speed_mps``, t_r2
    = t_r²) plus the pull-back min(max(gap, pull_floor), 0) / return_s."""
    g = _nan_max(gap, 0.0)
    v_allow = a * (math.sqrt(t_r2 + 2.0 * g / a) - reaction_s)
    pull = _nan_min(_nan_max(gap, pull_floor), 0.0)
    pull /= return_s
    return v_allow + pull


@njit(cache=True)
def fence_kernel(
    xy: np.ndarray,
    vel: np.ndarray,
    vel_now: np.ndarray,
    use_now: bool,
    ax: np.ndarray,
    ay: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    inv_len2: np.ndarray,
    inside: np.ndarray,
    all_inside: bool,
    margin_m: float,
    brake: np.ndarray,
    reaction_s: float,
    return_s: float,
    pull_floor: float,
    out: np.ndarray,
    hit: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """:func:`sim3d.guards.geofence_velocity` into ``out`` (n, 2) and ``hit`` (n,).

    ``pull_floor`` = −return_max_mps · return_s. Returns 0, or 1 when a drone takes two
    or more corrections (or a NaN): the caller then runs the numpy form.
    """
    n = xy.shape[0]
    s = ax.shape[0]
    t_r = reaction_s * reaction_s
    wxs = np.empty(s)
    wys = np.empty(s)
    ts = np.empty(s)
    ds = np.empty(s)
    for i in range(n):
        x, y = xy[i, 0], xy[i, 1]
        for j in range(s):
            wx, wy, t = _to_segment(x, y, ax[j], ay[j], dx[j], dy[j], inv_len2[j])
            wxs[j], wys[j], ts[j], ds[j] = wx, wy, t, math.hypot(wx, wy)
        near = -1 if all_inside or inside[i] else _argmin(ds)
        a = brake[i]
        vx, vy = vel[i, 0], vel[i, 1]
        n_corr = 0
        cx = 0.0
        cy = 0.0
        for j in range(s):
            d = ds[j]
            inv = 1.0 / _nan_max(d, 1e-9)
            ux = wxs[j] * inv
            uy = wys[j] * inv
            gap = d - margin_m
            if near >= 0:  # outside Ω: pulled back across the nearest segment only
                ux, uy = -ux, -uy
                gap = -d - margin_m if j == near else math.inf
            if ts[j] <= 0.0 and inside[i]:
                gap = math.inf  # vertex held by the previous segment
            v_allow = _allowed(gap, a, t_r, reaction_s, pull_floor, return_s)
            if use_now:  # brake first (cap_approach)
                u = ux * vel_now[i, 0]
                u += uy * vel_now[i, 1]
                if u > v_allow:
                    v_allow = 2.0 * v_allow - u
            excess = ux * vx
            excess += uy * vy
            excess -= v_allow
            excess = _nan_max(excess, 0.0)
            if excess != excess:
                return 1
            if excess > 0.0:
                n_corr += 1
                if n_corr > 1:
                    return 1
                # + 0.0: the dense sum starts from +0.0, so a -0.0 product comes out +0.0
                cx = excess * ux + 0.0
                cy = excess * uy + 0.0
        hit[i] = n_corr > 0
        out[i, 0] = vx - cx
        out[i, 1] = vy - cy
    return 0


@njit(cache=True)
def distance_kernel(
    xy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    inv_len2: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """:meth:`sim3d.guards.BoundarySegments.distance_m` into ``out`` (n,): the smallest
    distance to a segment, by the operations of ``_components`` (NaN propagates as in
    ``np.min``)."""
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        best = math.inf
        for j in range(ax.shape[0]):
            wx, wy, _t = _to_segment(x, y, ax[j], ay[j], dx[j], dy[j], inv_len2[j])
            best = _nan_min(best, math.hypot(wx, wy))
        out[i] = best


@njit(cache=True)
def contains_kernel(
    xy: np.ndarray, edges: np.ndarray, margin_m: float, out: np.ndarray
) -> bool:  # pragma: no cover - compiled
    """Strictly-inside test of the (n, 2) points ``xy`` against the rings' ``edges`` (e, 4)
    (x0, y0, x1, y1: every edge of every ring, its vertices as the rings give them) into
    ``out`` (n,), by the crossing number (even-odd over the outline and the holes).

    Returns False, with ``out`` unspecified, unless every answer is certain: each point
    finite and farther than ``margin_m`` from every edge. Then the answer is exact: the
    y comparisons are exact, and the x of a crossing, off by a few ulp of the coordinates,
    lies farther than the point's distance to the edge (≥ ``margin_m``, many orders above
    those ulp) from the point, so no rounding can move it across the point.
    """
    m2 = margin_m * margin_m
    for i in range(xy.shape[0]):
        px, py = xy[i, 0], xy[i, 1]
        if not (math.isfinite(px) and math.isfinite(py)):
            return False
        inside = False
        for j in range(edges.shape[0]):
            x0, y0, x1, y1 = edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
            ex, ey = x1 - x0, y1 - y0
            rx, ry = px - x0, py - y0
            len2 = ex * ex + ey * ey
            t = 0.0
            if len2 > 0.0:
                t = min(max((rx * ex + ry * ey) / len2, 0.0), 1.0)
            wx, wy = rx - t * ex, ry - t * ey
            if wx * wx + wy * wy <= m2:
                return False
            if (y0 > py) != (y1 > py) and px < x0 + (py - y0) * ex / ey:
                inside = not inside
        out[i] = inside
    return True
