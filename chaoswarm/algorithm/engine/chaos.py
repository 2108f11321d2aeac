"""The chaotic candidate source: the logistic map conjugated to the uniform law."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

#: Logistic-map states closer than this to 0, 1 or a fixed point are re-seeded (float guard).
_CHAOS_EPS = 1e-12


def logistic_orbit(
    x: NDArray[np.float64], steps: int, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Iterate the fully chaotic logistic map x ← 4x(1−x) and map the orbit to [0, 1).

    The map is ergodic on (0, 1) with invariant density 1/(π√(x(1−x))) and Lyapunov
    exponent ln 2; u = (2/π)·asin(√x) conjugates it to the tent map, whose invariant law
    is uniform, so the returned u are uniformly distributed along a typical orbit.

    In floating point an orbit can land on 0 (0.5 → 1 → 0) or on the fixed point 3/4;
    such states are re-seeded from ``rng`` (this almost never happens).

    Parameters
    ----------
    x
        (n,) states in (0, 1), one per drone.
    steps
        Iterations, one per chaotic candidate.
    rng
        Used only to re-seed degenerate states.

    Returns
    -------
    u, x_new
        (steps, n) conjugated iterates in [0, 1], and the (n,) final states.
    """
    x = np.array(x, dtype=np.float64)
    n = x.shape[0]
    if steps > 0 and n:
        # Fast path: iterate without re-seeding while checking the guard; only if a state
        # is degenerate somewhere is the orbit redone step by step below (same values and
        # the same rng draws as without the fast path).
        fast = _orbit_checked(x, steps)
        if fast is not None:
            return fast
    u = np.empty((steps, n))
    for k in range(steps):
        x_next = 4.0 * x * (1.0 - x)
        bad = (
            (x_next < _CHAOS_EPS) | (x_next > 1.0 - _CHAOS_EPS) | (np.abs(x_next - x) < _CHAOS_EPS)
        )
        if bad.any():
            x_next[bad] = rng.uniform(0.01, 0.99, int(bad.sum()))
        x = x_next
        u[k] = (2.0 / math.pi) * np.arcsin(np.sqrt(x))
    return u, x


#: Orbits with at most this many values (drones × steps) are iterated on Python floats:
#: x ← 4x(1−x) is two IEEE multiplications and a subtraction either way, so the values
#: are bit-identical to numpy's, without numpy's per-call cost on tiny arrays.
_PY_ORBIT_MAX = 256
_CHAOS_HI = 1.0 - _CHAOS_EPS


def _orbit_checked(
    x: NDArray[np.float64], steps: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`logistic_orbit`'s result if no state of the orbit is degenerate, else None.

    Degenerate: an iterate < ε, > 1 − ε, or within ε of its predecessor (the guard's
    test, evaluated exactly as there).
    """
    n = x.shape[0]
    if n * steps <= _PY_ORBIT_MAX:
        rows = []
        eps, hi = _CHAOS_EPS, _CHAOS_HI
        for v in x.tolist():
            row = []
            for _ in range(steps):
                w = 4.0 * v * (1.0 - v)
                d = w - v
                if w < eps or w > hi or -eps < d < eps:  # |w − v| < ε
                    return None
                row.append(w)
                v = w
            rows.append(row)
        orbit_t = np.array(rows, dtype=np.float64)  # (n, steps), C order
        # Elementwise on a contiguous array: the same values as on the (steps, n) layout.
        u = (2.0 / math.pi) * np.arcsin(np.sqrt(orbit_t))
        return u.T, orbit_t[:, -1].copy()
    full = np.empty((steps + 1, n))
    full[0] = x
    for k in range(steps):
        cur = full[k]
        full[k + 1] = 4.0 * cur * (1.0 - cur)
    orbit = full[1:]
    if (
        np.minimum.reduce(orbit, axis=None) < _CHAOS_EPS
        or np.maximum.reduce(orbit, axis=None) > _CHAOS_HI
        or np.minimum.reduce(np.abs(orbit - full[:-1]), axis=None) < _CHAOS_EPS
    ):
        return None
    return (2.0 / math.pi) * np.arcsin(np.sqrt(orbit)), full[-1].copy()
