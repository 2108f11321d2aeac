"""Swarm chemistry: separation, cohesion, alignment from neighbour pairs, and the centroid leash."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from chaoswarm.algorithm.engine.heading import unit
from chaoswarm.core.angles import TWO_PI


def neighbour_pairs(
    pos_m: NDArray[np.float64], radius_m: float
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
    """All pairs (i < j) closer than or at ``radius_m``, via a KD-tree: O(n log n + pairs).

    pos (n, 2) metres. Returns i (p,), j (p,) and the distances d (p,), metres, sorted
    by (i, j).
    """
    pos_m = np.asarray(pos_m, dtype=np.float64)
    if pos_m.shape[0] < 2:
        e = np.zeros(0, np.intp)
        return e, e, np.zeros(0)
    pairs = cKDTree(pos_m).query_pairs(radius_m, output_type="ndarray")
    if pairs.shape[0] == 0:
        e = np.zeros(0, np.intp)
        return e, e, np.zeros(0)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    i = pairs[order, 0].astype(np.intp)
    j = pairs[order, 1].astype(np.intp)
    d = np.linalg.norm(pos_m[i] - pos_m[j], axis=1)
    return i, j, d


def swarm_forces(
    pos_m: NDArray[np.float64],
    heading_rad: NDArray[np.float64],
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    d_m: NDArray[np.float64],
    *,
    safe_distance_m: float,
    neighbour_radius_m: float,
    sep_gain_max: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Separation, cohesion and alignment vectors from neighbour pairs.

    * separation_i = Σ_{j: d < SAFE} min(SAFE/d − 1, sep_gain_max) · (p_i − p_j)/d;
    * cohesion_i = (mean of neighbour positions − p_i) / neighbour_radius (|·| ≤ 1);
    * alignment_i = mean of the neighbours' heading unit vectors (|·| ≤ 1);

    where neighbours are the pairs with d ≤ neighbour_radius. Coincident drones (d = 0)
    are pushed apart along a direction fixed by their indices (deterministic).

    Parameters
    ----------
    pos_m
        (m, 2) positions, metres.
    heading_rad
        (m,) headings used for alignment, radians.
    i, j, d_m
        Pairs from :func:`neighbour_pairs` (any radius ≥ both radii) and their distances.

    Returns
    -------
    separation, cohesion, alignment
        Three (m, 2) arrays, unweighted.
    """
    m = pos_m.shape[0]
    sep = np.zeros((m, 2))
    coh = np.zeros((m, 2))
    ali = np.zeros((m, 2))
    if i.size == 0:
        return sep, coh, ali
    diff = pos_m[i] - pos_m[j]  # (p, 2), from j to i
    tiny = d_m < 1e-9
    if np.count_nonzero(tiny):  # coincident: a fixed, index-dependent direction
        with np.errstate(divide="ignore", invalid="ignore"):
            direction = diff / d_m[:, None]
        ang = TWO_PI * ((0.6180339887498949 * (i[tiny] + 1) * (j[tiny] + 1)) % 1.0)
        direction[tiny] = unit(ang)
    else:
        direction = diff / d_m[:, None]
    # Sums over pairs go through one bincount per side over keys c·index + column: per
    # (drone, column) the same weights are summed in the same order as one bincount per
    # column would sum them.
    close = d_m < safe_distance_m
    if np.count_nonzero(close):
        # d ≥ 1e-12 after the maximum: no division by zero to silence.
        gain = np.minimum(safe_distance_m / np.maximum(d_m[close], 1e-12) - 1.0, sep_gain_max)
        push = (gain[:, None] * direction[close]).ravel()
        ic2 = ((2 * i[close])[:, None] + _AXES).ravel()
        jc2 = ((2 * j[close])[:, None] + _AXES).ravel()
        sep = (np.bincount(ic2, push, 2 * m) - np.bincount(jc2, push, 2 * m)).reshape(m, 2)
    near = d_m <= neighbour_radius_m
    n_near = np.count_nonzero(near)
    if n_near:
        ii, jj = (i, j) if n_near == near.size else (i[near], j[near])
        # Columns: x, y, cos ψ, sin ψ, 1 (the 1s count neighbours; exact in float).
        q = np.empty((m, 5))
        q[:, :2] = pos_m
        q[:, 2] = np.cos(heading_rad)
        q[:, 3] = np.sin(heading_rad)
        q[:, 4] = 1.0
        ii5 = ((5 * ii)[:, None] + _COLS5).ravel()
        jj5 = ((5 * jj)[:, None] + _COLS5).ravel()
        acc = (
            np.bincount(ii5, q[jj].ravel(), 5 * m) + np.bincount(jj5, q[ii].ravel(), 5 * m)
        ).reshape(m, 5)
        coh, ali = _cohesion_alignment(acc, pos_m, neighbour_radius_m, coh, ali)
    return sep, coh, ali


_COLS5 = np.arange(5, dtype=np.intp)

#: Up to this many drones, :meth:`ChaoticEngine._forces` runs :func:`_swarm_forces_small`
#: (Python floats) instead of :func:`neighbour_pairs` + :func:`swarm_forces`.
_PY_FORCES_MAX = 8


def _cohesion_alignment(
    acc: NDArray[np.float64],
    pos_m: NDArray[np.float64],
    neighbour_radius_m: float,
    coh: NDArray[np.float64],
    ali: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cohesion and alignment from the per-drone neighbour sums ``acc`` (m, 5).

    ``acc`` columns: Σ neighbour x, y, Σ neighbour heading cos, sin, neighbour count.
    Drones without neighbours keep the zeros already in ``coh`` / ``ali`` (m, 2).
    """
    m = acc.shape[0]
    count = acc[:, 4:5]
    if np.count_nonzero(count) == m:
        return (acc[:, :2] / count - pos_m) / neighbour_radius_m, acc[:, 2:4] / count
    has = count[:, 0] > 0
    cnt = count[has]
    coh[has] = (acc[has, :2] / cnt - pos_m[has]) / neighbour_radius_m
    ali[has] = acc[has, 2:4] / cnt
    return coh, ali


def _swarm_forces_small(
    pos_m: NDArray[np.float64],
    heading_rad: NDArray[np.float64],
    pair_radius_m: float,
    *,
    safe_distance_m: float,
    neighbour_radius_m: float,
    sep_gain_max: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`neighbour_pairs` + :func:`swarm_forces` for a handful of drones, on Python floats.

    The same IEEE operations in the same order (pairs in (i, j) order, d² = dx² + dy²,
    √ correctly rounded, each bincount's running sum from 0.0), so the results are
    bit-identical to the vectorised kernels (``tests/test_speedups.py`` checks it);
    cos/sin of the headings still come from numpy. A few dozen float operations instead
    of about sixty numpy calls per tick at n = 3. Returns None when two drones coincide
    (d < 1e-9): the vectorised kernel handles that case.
    """
    m = pos_m.shape[0]
    xy = pos_m.tolist()
    r2 = pair_radius_m * pair_radius_m
    pairs = []
    for a in range(m):
        xa, ya = xy[a]
        for b in range(a + 1, m):
            xb, yb = xy[b]
            dx = xa - xb
            dy = ya - yb
            d2 = dx * dx + dy * dy
            if d2 <= r2:
                d = math.sqrt(d2)
                if d < 1e-9:
                    return None
                pairs.append((a, b, dx, dy, d))
    sep = np.zeros((m, 2))
    coh = np.zeros((m, 2))
    ali = np.zeros((m, 2))
    if not pairs:
        return sep, coh, ali
    # Separation: sum over the i side minus sum over the j side, as two bincounts.
    si = [[0.0, 0.0] for _ in range(m)]
    sj = [[0.0, 0.0] for _ in range(m)]
    any_close = False
    for a, b, dx, dy, d in pairs:
        if d < safe_distance_m:
            any_close = True
            gain = min(safe_distance_m / max(d, 1e-12) - 1.0, sep_gain_max)
            px = gain * (dx / d)
            py = gain * (dy / d)
            si[a][0] += px
            si[a][1] += py
            sj[b][0] += px
            sj[b][1] += py
    if any_close:
        sep = np.array(si) - np.array(sj)
    near = [(a, b) for a, b, _, _, d in pairs if d <= neighbour_radius_m]
    if near:
        c = np.cos(heading_rad).tolist()
        s = np.sin(heading_rad).tolist()
        q = [(xy[k][0], xy[k][1], c[k], s[k], 1.0) for k in range(m)]
        ai = [[0.0] * 5 for _ in range(m)]
        aj = [[0.0] * 5 for _ in range(m)]
        for a, b in near:
            qa, qb = q[a], q[b]
            ra, rb = ai[a], aj[b]
            for col in range(5):
                ra[col] += qb[col]
                rb[col] += qa[col]
        acc = np.array(ai) + np.array(aj)  # (m, 5)
        coh, ali = _cohesion_alignment(acc, pos_m, neighbour_radius_m, coh, ali)
    return sep, coh, ali


_AXES = np.array([0, 1], dtype=np.intp)


class SwarmChemistry:
    """The four swarm-chemistry vectors of a tick, with the centroid leash's EMA state.

    Parameters
    ----------
    n
        Number of drones.
    neighbour_radius_m
        Cohesion/alignment radius, metres.
    sep_gain_max
        Cap on the per-neighbour separation gain, dimensionless.
    leash_alpha
        Leash EMA factor per tick, in (0, 1].
    cell_size_m
        Coverage cell edge, metres (s_max is in cells).
    """

    def __init__(
        self,
        n: int,
        neighbour_radius_m: float,
        sep_gain_max: float,
        leash_alpha: float,
        cell_size_m: float,
    ) -> None:
        self.n = n
        self.neighbour_radius_m = neighbour_radius_m
        self.sep_gain_max = sep_gain_max
        self.leash_alpha = leash_alpha
        self.cell_size_m = cell_size_m
        #: (n, 2) leash EMA state (0 for inactive drones)
        self.leash = np.zeros((n, 2))

    def forces(
        self,
        pos_m: NDArray[np.float64],
        heading_rad: NDArray[np.float64],
        active: NDArray[np.bool_],
        all_active: bool,
        safe_m: float,
        s_max_cells: float | NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], ...]:
        """Separation, cohesion, alignment and (EMA) leash for all drones, (n, 2) each.

        ``pos_m`` (n, 2) metres and ``heading_rad`` (n,) are the engine's estimates;
        ``safe_m`` is SAFE_DISTANCE plus its inflation, metres. Inactive drones get zeros.
        """
        n = self.n
        if all_active:
            act = None
            pa = pos_m
        else:
            act = np.flatnonzero(active)
            self.leash[~active] = 0.0
            if act.size == 0:
                return np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), self.leash.copy()
            pa = pos_m[act]
        radius = max(self.neighbour_radius_m, safe_m)
        hdg = heading_rad if act is None else heading_rad[act]
        kw = dict(
            safe_distance_m=safe_m,
            neighbour_radius_m=self.neighbour_radius_m,
            sep_gain_max=self.sep_gain_max,
        )
        small = (
            _swarm_forces_small(pa, hdg, radius, **kw) if pa.shape[0] <= _PY_FORCES_MAX else None
        )
        if small is not None:
            s, c, a = small
        else:
            i, j, d = neighbour_pairs(pa, radius)
            s, c, a = swarm_forces(pa, hdg, i, j, d, **kw)
        if act is None:
            sep, coh, ali = s, c, a
        else:
            sep = np.zeros((n, 2))
            coh = np.zeros((n, 2))
            ali = np.zeros((n, 2))
            sep[act], coh[act], ali[act] = s, c, a
        self._update_leash(pa, act, s_max_cells)
        return sep, coh, ali, self.leash.copy()

    def _update_leash(
        self,
        pa: NDArray[np.float64],
        act: NDArray[np.intp] | None,
        s_max_cells: float | NDArray[np.float64],
    ) -> None:
        """EMA of a unit pull toward the swarm centroid, fed only beyond s_max (pa (m, 2), metres)."""
        to_c = np.add.reduce(pa, axis=0) / pa.shape[0] - pa  # the mean, as np.mean computes it
        dist = np.hypot(to_c[:, 0], to_c[:, 1])
        if act is not None and isinstance(s_max_cells, np.ndarray):  # per-drone θ
            s_max_cells = s_max_cells[act]
        out = dist > s_max_cells * self.cell_size_m
        beta = self.leash_alpha
        if np.count_nonzero(out):
            raw = np.zeros_like(to_c)
            raw[out] = to_c[out] / dist[out, None]
            feed = beta * raw
        else:
            feed = 0.0  # β · 0: the same sum (x + 0.0) without the zero array
        if act is None:
            self.leash = (1.0 - beta) * self.leash + feed
        else:
            self.leash[act] = (1.0 - beta) * self.leash[act] + feed
