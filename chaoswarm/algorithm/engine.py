"""The chaotic area-movement engine (paper: "Chaotic area movement engine").

Every tick, for every drone, vectorised over drones:

1. **Area vector.** Every T_v seconds the unscanned free cells are clustered
   (:func:`largest_cluster`: the partition of :func:`chaoswarm.algorithm.clusters.label_clusters`,
   i.e. the paper's DBSCAN, computing only the largest centroid) and the shared
   heading φ is re-aimed from the centroid of the active drones at the centroid of the
   largest cluster: v = (cos φ, sin φ).
2. **Direction selection.** Candidates are the current heading ψ_i, the preferred
   direction (φ, or the bearing to an escape/redirect target) and n_d *chaotic* headings
   ψ_i + 2π(k + u_k)/n_d, k = 0..n_d−1, where u_k comes from the logistic map
   x ← 4x(1−x) through its conjugacy to the uniform law, u = (2/π)·asin(√x). Each
   candidate is scored by eq. (3)::

       a(k) = w_unscan(k) · b^{1[unscan(k)]} + w_head · cos(θ_k − ψ_i)
              + w_pref · cos(θ_k − φ_pref) − w_block · blocked(k)

   ``w_unscan(k)`` is the fraction of look-ahead samples beyond the drone's own footprint
   that fall on reachable, free, unscanned cells; ``1[unscan(k)]`` says whether the first
   cell beyond the footprint edge (the cell the footprint would enter next) is unscanned
   and reachable; ``blocked(k)`` is the fraction of the ray at or beyond the first cell
   outside Ω or inside an obstacle (boundary awareness). The best candidate θ* wins.
3. **Swarm chemistry**, added as vectors to u(θ*): separation from neighbours within
   SAFE_DISTANCE, cohesion toward the local neighbourhood centroid (× ξ), alignment with
   the neighbours' mean heading (× w_align), and the centroid leash, an EMA pull toward
   the swarm centroid for drones farther than s_max from it. Neighbours come from
   :class:`scipy.spatial.cKDTree` pair queries (all i < j pairs for small swarms: the
   same pairs, cheaper).
4. **Smoothing.** The desired heading ψ̂ = atan2(D) passes through an EMA on the unit
   vector (α_s); the turn toward it is clamped to ±ψ_max per tick.
5. **Anti-jamming.** Every Δt_c: a drone that visited fewer than z unique cells over the
   last ANTI_JAMMING_STUCK_THRESHOLD intervals escapes to a random unscanned free cell;
   if more than τ of the active drones sit in already-scanned cells for
   SWARM_STUCK_CONSECUTIVE checks, one :class:`Redirect` is broadcast (then t_r cooldown).

The engine reads only the :class:`~chaoswarm.core.plant.Observation` and the shared
:class:`~chaoswarm.algorithm.territory.CoverageGrid` (marked by the mission loop from reported
positions); it never sees the truth and never commands positions. docs/engine.md
justifies every choice made where the paper is vague.

Cost: at the paper's n = 3 a tick is bound by numpy's per-call overhead, not by
arithmetic, so the common case (every drone active and reporting) applies no masks,
the ray geometry is prepared once per engine (:class:`_RayPlan`), and a few kernels have
small-n versions on Python floats (:func:`_orbit_checked`, :func:`_swarm_forces_small`).
Each of these gives the same bits as the vectorised code it stands in for (the same IEEE
operations in the same order; transcendental functions always come from numpy), which
``tests/test_speedups.py`` checks down to whole missions. docs/benchmarks.md has the
figures.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, fields
from enum import IntEnum, StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from chaoswarm.algorithm.params import Params
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.plant import Commands, Event, Observation

log = logging.getLogger(__name__)

TWO_PI = 2.0 * math.pi
#: Time comparisons tolerate this much float drift (k · dt accumulates rounding), s.
_T_EPS_S = 1e-6
#: Logistic-map states closer than this to 0, 1 or a fixed point are re-seeded (float guard).
_CHAOS_EPS = 1e-12


# --- value objects ----------------------------------------------------------------------------


class EventKind(StrEnum):
    """What an :class:`EngineEvent` records. Values are the mission's event ``kind`` strings."""

    ESCAPE = "escape"  #: a stuck drone starts an escape toward ``target_m``
    ESCAPE_REACHED = "escape_reached"  #: an escape ended: target reached or its cell scanned
    ESCAPE_TIMEOUT = "escape_timeout"  #: an escape ended at its deadline
    REDIRECT = "redirect"  #: the swarm-wide redirect was issued (drone is None)


@dataclass(frozen=True, slots=True)
class EngineEvent:
    """One engine event; ``drone`` is None for swarm-wide events."""

    t_s: float
    kind: EventKind
    drone: int | None
    target_m: tuple[float, float] | None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t_s": round(float(self.t_s), 6), "kind": self.kind.value}
        if self.drone is not None:
            out["drone"] = int(self.drone)
        if self.target_m is not None:
            out["target_m"] = [float(self.target_m[0]), float(self.target_m[1])]
        return out

    def to_event(self) -> Event:
        """The mission-result form (:class:`chaoswarm.mission.result.Event`)."""
        detail = {} if self.target_m is None else {"target_m": list(map(float, self.target_m))}
        return Event(float(self.t_s), self.kind.value, self.drone, detail)


@dataclass(frozen=True, slots=True)
class Redirect:
    """The swarm-wide broadcast redirect: one global target in unscanned space.

    A value, so a lossy uplink can carry it and deliver it to a subset of drones
    through :meth:`ChaoticEngine.apply_redirect`.
    """

    t_s: float  #: mission time it was issued
    target_m: tuple[float, float]  #: (x, y) target, metres, ENU

    def to_json(self) -> dict[str, Any]:
        return {"t_s": float(self.t_s), "target_m": [float(v) for v in self.target_m]}


class GoalKind(IntEnum):
    """A drone's current goal: free exploration, an escape or a redirect."""

    NONE = 0
    ESCAPE = 1
    REDIRECT = 2


@dataclass(frozen=True, slots=True)
class EngineConstants:
    """Fixed engine constants (not adapted). The scenario's ``[engine]`` table maps onto these.

    Weights are dimensionless and relative to the unit vector of the selected heading
    (magnitude 1) and to eq. (3)'s scores (w_unscan · b ∈ [0, b]). docs/engine.md has the
    reasoning behind every default.
    """

    #: SAFE_DISTANCE, m: separation acts on neighbours closer than this. 15 m keeps two
    #: 40 m-wide footprints overlapping by at most ~60 % while leaving room for GNSS error.
    safe_distance_m: float = 15.0
    #: eq. (3) heading-change weight, dimensionless (paper: 0.15).
    w_head: float = 0.15
    #: alignment weight, dimensionless (paper: 0.35).
    w_align: float = 0.35
    #: heading EMA factor per tick, dimensionless in (0, 1] (paper: 0.25).
    alpha_s: float = 0.25
    #: ANTI_JAMMING_STUCK_THRESHOLD: length of the stuck window, in check intervals Δt_c.
    anti_jamming_stuck_threshold: int = 3
    #: SWARM_STUCK_CONSECUTIVE: consecutive checks above τ before a redirect (paper: 4).
    swarm_stuck_consecutive: int = 4
    #: look-ahead ray length beyond the drone's footprint edge, m.
    lookahead_m: float = 60.0
    #: most samples per ray, count; rays are sampled about once per cell up to this cap.
    ray_samples_max: int = 32
    #: weight of the area-vector preference cos(θ_k − φ), dimensionless (< w_head: soft).
    w_area: float = 0.10
    #: weight of the target-bearing preference during an escape/redirect, dimensionless.
    w_goal: float = 1.0
    #: penalty per unit blocked fraction of a candidate's ray, dimensionless.
    w_block: float = 1.0
    #: separation weight, dimensionless; the push per neighbour is SAFE/d − 1.
    w_sep: float = 1.0
    #: cap on the per-neighbour separation gain SAFE/d − 1, dimensionless.
    sep_gain_max: float = 10.0
    #: cohesion weight, dimensionless; multiplied by ξ and by |centroid − p| / radius ≤ 1.
    w_coh: float = 0.3
    #: neighbourhood radius for cohesion and alignment, m.
    neighbour_radius_m: float = 60.0
    #: centroid-leash weight, dimensionless.
    w_leash: float = 1.0
    #: centroid-leash EMA factor per tick, dimensionless in (0, 1].
    leash_alpha: float = 0.2
    #: an escape/redirect ends within this distance of its target, m.
    escape_arrival_m: float = 10.0
    #: an escape/redirect ends this long after it started if not reached, s.
    goal_timeout_s: float = 30.0
    #: fly escapes/redirects at the drone's max speed (True) or at cruise speed (False).
    goal_at_max_speed: bool = False
    #: scan events a drone's cell must have had to count as "already scanned" in the
    #: swarm-stuck check, count (1 would count the drone's own fresh pass).
    stuck_cell_visits_min: int = 2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            key = f"engine.{f.name}"
            if f.type in ("bool", bool):
                if not isinstance(v, bool):
                    raise ScenarioError(key, v, "true or false")
                continue
            if f.type in ("int", int):
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ScenarioError(key, v, "an integer >= 1")
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ScenarioError(key, v, "a finite number")
            if f.name in ("alpha_s", "leash_alpha"):
                if not 0.0 < v <= 1.0:
                    raise ScenarioError(key, v, "a number in (0, 1]")
            elif f.name.endswith("_m") or f.name.endswith("_s") or f.name == "sep_gain_max":
                if v <= 0.0:
                    raise ScenarioError(key, v, "a number > 0")
            elif v < 0.0:
                raise ScenarioError(key, v, "a number >= 0")

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, slots=True)
class StepDiagnostics:
    """Intermediate quantities of the last tick, for tests, plots and logs.

    Arrays are (n,) or (n, 2); entries of drones that were not updated (inactive or not
    reporting) are NaN.
    """

    t_s: float
    selected_rad: NDArray[np.float64]  #: (n,) θ*, the argmax of the scores
    desired_rad: NDArray[np.float64]  #: (n,) ψ̂, the heading of u(θ*) + forces
    separation: NDArray[np.float64]  #: (n, 2) separation vector (before w_sep)
    cohesion: NDArray[np.float64]  #: (n, 2) cohesion vector (before ξ·w_coh)
    alignment: NDArray[np.float64]  #: (n, 2) alignment vector (before w_align)
    leash: NDArray[np.float64]  #: (n, 2) leash vector after its EMA (before w_leash)
    area_vector_rad: float | None  #: φ, None while no unscanned cell is left


@dataclass(frozen=True, slots=True)
class RaySample:
    """Look-ahead samples of each drone's candidate headings; arrays are (n, K)."""

    w_unscan: NDArray[np.float64]  #: reachable unscanned fraction beyond the footprint
    entry_unscanned: NDArray[np.bool_]  #: 1[unscan(k)]: the next cell beyond the footprint
    blocked: NDArray[np.float64]  #: fraction of the ray at/after the first non-free cell


@dataclass(frozen=True, slots=True)
class LargestCluster:
    """The largest 8-connected cluster of a mask (the cluster the area vector aims at)."""

    labels: NDArray[np.int32]  #: (ny, nx) 0 background, 1..k clusters (as label_clusters)
    label: int  #: 1-based label of the largest cluster (ties: lowest label)
    size_cells: int  #: its size, cells
    centroid_m: NDArray[np.float64]  #: (2,) mean of its cell centres, metres
    count: int  #: number of clusters, C_u


# --- pure kernels -----------------------------------------------------------------------------

#: GoalKind values as plain ints (an IntEnum attribute lookup costs more than the compare).
_GOAL_NONE = int(GoalKind.NONE)
_K_FLOAT: dict[int, NDArray[np.float64]] = {}


def _k_float(nd: int) -> NDArray[np.float64]:
    """(nd,) 0.0 .. nd − 1 (cached): the sector index k of the chaotic candidates."""
    k = _K_FLOAT.get(nd)
    if k is None:
        k = _K_FLOAT[nd] = np.arange(nd, dtype=np.float64)
    return k


def _identity(a: NDArray[Any]) -> NDArray[Any]:
    return a


_EIGHT = np.ones((3, 3), dtype=bool)


def largest_cluster(
    mask: NDArray[np.bool_], origin_m: NDArray[np.float64], cell_size_m: float
) -> LargestCluster | None:
    """The largest 8-connected cluster of ``mask`` and its centroid; None if mask is empty.

    The same partition as :func:`chaoswarm.algorithm.clusters.label_clusters` (the same
    ``ndimage.label`` call with the full 3×3 structure, i.e. the paper's DBSCAN with
    eps ∈ [1, 2) cells and min_samples = 1), but only the largest cluster's centroid is
    computed, from row/column projections of its mask: about 3× cheaper on 10⁶ cells
    (9–12 ms against 30–33 ms) than centroids of every cluster. ``tests/test_engine.py`` checks it against
    label_clusters.

    Parameters
    ----------
    mask
        (ny, nx) cells to cluster (the unscanned free cells).
    origin_m
        (2,) lower-left grid corner, metres.
    cell_size_m
        Cell edge, metres.
    """
    labels, k = ndimage.label(mask, structure=_EIGHT)
    if k == 0:
        return None
    sizes = np.bincount(labels.ravel(), minlength=k + 1)
    sizes[0] = 0
    big = int(np.argmax(sizes))  # ties → lowest label, as Clusters.largest()
    n = int(sizes[big])
    sel = labels == big
    ny, nx = mask.shape
    mx = float(np.count_nonzero(sel, axis=0) @ np.arange(nx)) / n
    my = float(np.count_nonzero(sel, axis=1) @ np.arange(ny)) / n
    centroid = np.array(
        [origin_m[0] + (mx + 0.5) * cell_size_m, origin_m[1] + (my + 0.5) * cell_size_m]
    )
    return LargestCluster(labels.astype(np.int32, copy=False), big, n, centroid, int(k))


def wrap_angle(a: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Wrap angles to [−π, π), radians."""
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi


def unit(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """(…, 2) unit vectors (cos, sin) of angles (…,)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    out = np.empty((*a.shape, 2))  # cheaper than np.stack on the tiny arrays of a tick
    out[..., 0] = np.cos(a)
    out[..., 1] = np.sin(a)
    return out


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


#: Up to this many drones, neighbour pairs come from all i < j pairs (a few numpy calls)
#: instead of a KD-tree, whose construction alone costs more at small n.
_BRUTE_PAIRS_MAX = 48
_TRIU: dict[int, tuple[NDArray[np.intp], NDArray[np.intp]]] = {}


def _triu_pairs(m: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """All (i, j), i < j < m, in (i, j) order (cached per m)."""
    ij = _TRIU.get(m)
    if ij is None:
        iu, ju = np.triu_indices(m, k=1)
        ij = _TRIU[m] = (iu.astype(np.intp), ju.astype(np.intp))
    return ij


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
    if pos_m.shape[0] <= _BRUTE_PAIRS_MAX:
        # d² ≤ r², as the KD-tree tests; d as np.linalg.norm computes it (√ of Σ squares).
        iu, ju = _triu_pairs(pos_m.shape[0])
        diff = pos_m[iu] - pos_m[ju]
        d2 = np.add.reduce(diff * diff, axis=1)
        near = d2 <= radius_m * radius_m
        return iu[near], ju[near], np.sqrt(d2[near])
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
    bit-identical to the vectorised kernels (``tests/test_engine_speed.py`` checks it);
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


def sample_rays(
    grid: CoverageGrid,
    pos_m: NDArray[np.float64],
    cand_rad: NDArray[np.float64],
    footprint_m: NDArray[np.float64],
    lookahead_m: float,
    n_samples: int,
) -> RaySample:
    """Sample each candidate heading's look-ahead ray on the coverage grid.

    Samples lie at distances (footprint + lookahead)·(s+1)/n_samples, s = 0..n_samples−1.
    A sample is *reachable* while every sample before it (and itself) is on a free cell;
    a drone that is itself off the free cells (GNSS error, drift) judges every sample on
    its own, so the rays leading back into Ω score best. Samples within the drone's own
    footprint (already scanned by it) do not count toward w_unscan.

    Parameters
    ----------
    grid
        The shared coverage grid (read only).
    pos_m
        (n, 2) positions, metres.
    cand_rad
        (n, K) candidate headings, radians.
    footprint_m
        (n,) footprint radius, metres.
    lookahead_m
        Ray length beyond the footprint edge, metres.
    n_samples
        Samples per ray.
    """
    plan = _RayPlan(grid, np.asarray(footprint_m, dtype=np.float64), lookahead_m, n_samples)
    pos_m = np.asarray(pos_m, dtype=np.float64)
    return _sample_rays(grid, plan, pos_m, np.asarray(cand_rad, dtype=np.float64), None)


class _RayPlan:
    """What :func:`sample_rays` needs that depends only on the footprints and the grid.

    Built once per engine (footprints, look-ahead and sample count are fixed), so a tick
    only evaluates the rays. ``free`` is the grid's free mask padded by ``pad`` cells of
    "not free" on every side: the shifted, truncated sample coordinates index it directly,
    with no bounds mask.
    """

    __slots__ = (
        "beyond",
        "box_hi",
        "dist_c3",
        "first",
        "first0",
        "footprint_m",
        "free",
        "grid",
        "n_beyond",
        "n_samples",
        "nxp",
        "nyp",
        "pad",
        "shift",
    )

    def __init__(
        self,
        grid: CoverageGrid,
        footprint_m: NDArray[np.float64],
        lookahead_m: float,
        n_samples: int,
    ) -> None:
        inv = 1.0 / grid.cell_size_m
        frac = (np.arange(n_samples) + 1.0) / n_samples  # (m,)
        dist_m = (footprint_m + lookahead_m)[:, None] * frac[None, :]  # (n, m)
        dist_c = dist_m * inv  # in cells
        self.grid = grid
        self.n_samples = n_samples
        self.footprint_m = footprint_m
        self.dist_c3 = dist_c[:, None, :]  # (n, 1, m)
        # Work in cell units, shifted by `pad` cells, so that truncation equals floor for
        # every sample inside the grid (saves a np.floor pass over the (n, K, m) arrays);
        # a value still negative after the shift is outside the grid whichever way it rounds.
        self.pad = pad = math.ceil(float(dist_c.max(initial=0.0))) + 2
        beyond = dist_m > footprint_m[:, None]  # (n, m); the last sample is always beyond
        self.beyond = beyond
        self.n_beyond = np.count_nonzero(beyond, axis=1)[:, None]  # (n, 1) ≥ 1
        self.first = np.argmax(beyond, axis=1)  # (n,) first sample past the footprint
        n = footprint_m.shape[0]
        self.first0 = int(self.first[0]) if n and np.all(self.first == self.first[0]) else None
        self.nxp = grid.nx + 2 * pad
        self.nyp = grid.ny + 2 * pad
        free = np.zeros((self.nyp, self.nxp), dtype=bool)
        free[pad : pad + grid.ny, pad : pad + grid.nx] = grid.free
        self.free = free.ravel()
        self.shift = pad * grid.nx + pad  # padded (row, col) → unpadded flat index
        self.box_hi = grid.origin_m + grid.cell_size_m * np.array([grid.nx, grid.ny])

    def subset(self, idx: NDArray[np.intp]) -> _RayPlan:
        """The plan of drones ``idx`` (the pad follows their rays, as sample_rays would)."""
        return _RayPlan.__new__(_RayPlan)._from(self, idx, self.footprint_m[idx])

    def _from(self, full: _RayPlan, idx: NDArray[np.intp], fp: NDArray[np.float64]) -> _RayPlan:
        g = full.grid
        self.grid = g
        self.n_samples = full.n_samples
        self.footprint_m = fp
        self.dist_c3 = full.dist_c3[idx]
        pad = math.ceil(float(self.dist_c3.max(initial=0.0))) + 2
        self.beyond = full.beyond[idx]
        self.n_beyond = full.n_beyond[idx]
        self.first = full.first[idx]
        self.first0 = (
            int(self.first[0]) if idx.size and np.all(self.first == self.first[0]) else None
        )
        self.box_hi = full.box_hi
        if pad == full.pad:
            self.pad, self.nxp, self.nyp, self.free, self.shift = (
                full.pad,
                full.nxp,
                full.nyp,
                full.free,
                full.shift,
            )
        else:
            self.pad = pad
            self.nxp = g.nx + 2 * pad
            self.nyp = g.ny + 2 * pad
            free = np.zeros((self.nyp, self.nxp), dtype=bool)
            free[pad : pad + g.ny, pad : pad + g.nx] = g.free
            self.free = free.ravel()
            self.shift = pad * g.nx + pad
        return self


def _sample_rays(
    grid: CoverageGrid,
    plan: _RayPlan,
    pos_m: NDArray[np.float64],
    cand_rad: NDArray[np.float64],
    own_cell: NDArray[np.intp] | None,
) -> RaySample:
    """:func:`sample_rays` for a prepared plan; ``own_cell`` (n,) = grid.flat_cell_of(pos)."""
    n, k = cand_rad.shape
    m = plan.n_samples
    inv = 1.0 / grid.cell_size_m
    cs = np.empty((2, n, k))  # (cos, sin) of the candidates
    np.cos(cand_rad, out=cs[0])
    np.sin(cand_rad, out=cs[1])
    g = (pos_m - grid.origin_m) * inv + plan.pad  # (n, 2) shifted cell coordinates
    # Padded cell indices (unpadded + pad), x and y at once: in [2, n + 2·pad − 2] for a
    # drone inside the grid's box; a drone outside it is clamped onto the padding, which
    # is "not free".
    ixy = (g.T[:, :, None, None] + cs[:, :, :, None] * plan.dist_c3).astype(np.intp)
    ix, iy = ixy[0], ixy[1]  # (n, K, m) each
    inbox = (pos_m >= grid.origin_m) & (pos_m < plan.box_hi)  # (n, 2)
    all_in = np.count_nonzero(inbox) == inbox.size
    if not all_in:
        np.maximum(ix, 0, out=ix)
        np.minimum(ix, plan.nxp - 1, out=ix)
        np.maximum(iy, 0, out=iy)
        np.minimum(iy, plan.nyp - 1, out=iy)
    free = plan.free[iy * plan.nxp + ix]
    flat = iy * grid.nx + ix
    flat -= plan.shift  # the unpadded index wherever the sample is free
    unscanned = free & (grid.visits.reshape(-1).take(flat, mode="clip") == 0)
    if own_cell is None:
        own_cell = grid.flat_cell_of(pos_m)
    own_free = grid.free.reshape(-1)[own_cell]
    if not all_in:
        own_free &= inbox[:, 0] & inbox[:, 1]
    # Reachable = the prefix of free samples.
    ok = np.logical_and.accumulate(free, axis=2)
    if np.count_nonzero(own_free) != n:
        ok = np.where(own_free[:, None, None], ok, free)
    good = ok & unscanned
    first0 = plan.first0
    if first0 is not None:  # one footprint size: a slice, no mask pass
        w_unscan = np.add.reduce(good[:, :, first0:], axis=2, dtype=np.intp) / plan.n_beyond
        entry = good[:, :, first0]
    else:
        w_unscan = (
            np.add.reduce(good & plan.beyond[:, None, :], axis=2, dtype=np.intp) / plan.n_beyond
        )
        entry = np.take_along_axis(
            good, np.broadcast_to(plan.first[:, None, None], (n, k, 1)), axis=2
        )[:, :, 0]
    blocked = 1.0 - np.add.reduce(ok, axis=2, dtype=np.intp) / m
    return RaySample(w_unscan, entry, blocked)


def attractiveness(
    w_unscan: NDArray[np.float64],
    entry_unscanned: NDArray[np.bool_],
    cand_rad: NDArray[np.float64],
    psi_rad: NDArray[np.float64],
    b: float,
    w_head: float,
) -> NDArray[np.float64]:
    """Eq. (3): a(k) = w_unscan(k) · b^{1[unscan(k)]} + w_head · cos(θ_k − ψ_i).

    w_unscan, entry_unscanned, cand (n, K); psi (n,). Returns (n, K).
    """
    return w_unscan * np.where(entry_unscanned, b, 1.0) + w_head * np.cos(
        cand_rad - np.asarray(psi_rad)[:, None]
    )


def smooth_heading(
    u_ema: NDArray[np.float64],
    desired_rad: NDArray[np.float64],
    prev_rad: NDArray[np.float64],
    alpha_s: float,
    psi_max_rad: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """EMA on the desired unit vector, then a turn clamped to ±ψ_max.

    u ← (1 − α_s)·u + α_s·(cos ψ̂, sin ψ̂); ψ = ψ_prev + clip(wrap(atan2 u − ψ_prev), ±ψ_max).
    The EMA runs on the unit vector so that ±π is no discontinuity.

    Parameters
    ----------
    u_ema
        (n, 2) EMA state.
    desired_rad
        (n,) ψ̂, radians.
    prev_rad
        (n,) previous commanded heading, radians.

    Returns
    -------
    u_new, heading_rad
        (n, 2) new EMA state and (n,) new command in [−π, π).
    """
    u_new = (1.0 - alpha_s) * u_ema + alpha_s * unit(desired_rad)
    norm = np.hypot(u_new[:, 0], u_new[:, 1])
    # Exactly opposite inputs can cancel; then follow ψ̂ itself.
    target = np.where(norm > 1e-12, np.arctan2(u_new[:, 1], u_new[:, 0]), desired_rad)
    # maximum/minimum: np.clip's values without its per-call overhead.
    turn = np.minimum(np.maximum(wrap_angle(target - prev_rad), -psi_max_rad), psi_max_rad)
    return u_new, wrap_angle(prev_rad + turn)


# --- the engine -------------------------------------------------------------------------------


class ChaoticEngine:
    """The paper's chaotic area-movement engine with swarm-chemistry forces and anti-jamming.

    Parameters
    ----------
    grid
        Shared coverage grid; the mission loop marks it from reported positions before
        every :meth:`step`. Read only here.
    fleet
        Per-drone cruise/max speeds and scan widths.
    constants
        Fixed engine constants.
    rng
        The engine's random stream (chaotic-map seeds, escape targets).
    altitude_m
        Commanded altitude, metres: a scalar or one per drone (n,).
    auto_apply_redirects
        True: a redirect applies to every active drone at once. False: it is queued in
        :attr:`outbox` for a link to deliver through :meth:`apply_redirect`.
    safe_distance_inflation_m
        Added to SAFE_DISTANCE, metres: the paper's 3σ navigation-error margin. Public
        and mutable (:attr:`safe_distance_inflation_m`) so a mission can set it late.
    """

    def __init__(
        self,
        grid: CoverageGrid,
        fleet: Fleet,
        constants: EngineConstants | None,
        rng: np.random.Generator,
        altitude_m: float | NDArray[np.float64],
        *,
        auto_apply_redirects: bool = True,
        safe_distance_inflation_m: float = 0.0,
    ) -> None:
        if not (math.isfinite(safe_distance_inflation_m) and safe_distance_inflation_m >= 0):
            raise ScenarioError(
                "safe_distance_inflation_m", safe_distance_inflation_m, "a finite number >= 0"
            )
        self.safe_distance_inflation_m = float(safe_distance_inflation_m)
        self.grid = grid
        self.fleet = fleet
        self.c = constants if constants is not None else EngineConstants()
        self._rng = rng
        self.auto_apply_redirects = auto_apply_redirects
        n = fleet.n
        self.n = n
        alt = np.asarray(altitude_m, dtype=np.float64)
        if alt.ndim == 0:
            alt = np.full(n, float(alt))
        if alt.shape != (n,) or not np.all(np.isfinite(alt)) or np.any(alt < 0):
            raise ScenarioError("altitude_m", altitude_m, f"a finite number >= 0 or {n} of them")
        self._alt = alt.copy()
        self._footprint_m = np.asarray(fleet.scan_radius_m, dtype=np.float64)
        self._cruise = np.asarray(fleet.cruise_speed_mps, dtype=np.float64)
        self._vmax = np.maximum(np.asarray(fleet.max_speed_mps, dtype=np.float64), self._cruise)
        longest = float(self._footprint_m.max(initial=0.0)) + self.c.lookahead_m
        #: samples per ray: about one per cell, at least 4, at most ray_samples_max
        self.n_ray_samples = int(
            np.clip(math.ceil(longest / grid.cell_size_m), 4, max(4, self.c.ray_samples_max))
        )
        self._ncell = grid.nx * grid.ny
        self._plan = _RayPlan(grid, self._footprint_m, self.c.lookahead_m, self.n_ray_samples)
        # One chaotic state per drone, seeded once from the rng.
        self._chaos_x = rng.uniform(0.01, 0.99, n)
        self._started = False
        self._t_s = 0.0
        self._pos = np.zeros((n, 2))
        self._hdg_obs = np.zeros(n)
        self._psi = np.zeros(n)  # last commanded heading
        self._u_ema = np.zeros((n, 2))
        self._speed = self._cruise.copy()
        self._active = np.ones(n, bool)
        self._leash = np.zeros((n, 2))
        # goals (escape / redirect)
        self._goal = np.zeros(n, np.int8)
        self._goal_target = np.zeros((n, 2))
        self._goal_cell = np.zeros(n, np.int64)
        self._goal_deadline = np.zeros(n)
        # anti-jamming bookkeeping
        self._last_cell = np.zeros(n, np.int64)
        self._cur_log: list[NDArray[np.int64]] = []
        self._logs: deque[NDArray[np.int64]] = deque(maxlen=self.c.anti_jamming_stuck_threshold)
        self._reported_in_interval = np.zeros(n, bool)
        self._judge = np.zeros(n, np.int64)  # consecutive judgeable intervals
        self._swarm_consecutive = 0
        self._redirect_after_s = -math.inf
        self._next_check_s = 0.0
        # area vector
        self._next_area_s = 0.0
        self._phi: float | None = None
        self._area_target: NDArray[np.float64] | None = None
        self._clusters: LargestCluster | None = None
        self.events: list[EngineEvent] = []
        self._drained = 0
        self.outbox: list[Redirect] = []
        self.last_diagnostics: StepDiagnostics | None = None
        self.last_in_scanned_frac: float | None = None

    # --- read-only views ----------------------------------------------------------------------
    @property
    def area_vector_rad(self) -> float | None:
        """φ, the shared area-vector heading; None before the first update or when all is scanned."""
        return self._phi

    @property
    def area_target_m(self) -> NDArray[np.float64] | None:
        """(2,) centroid of the largest unscanned cluster at the last area-vector update."""
        return None if self._area_target is None else self._area_target.copy()

    @property
    def position_estimate_m(self) -> NDArray[np.float64]:
        """(n, 2) last reported positions, dead-reckoned along the last command while silent."""
        return self._pos.copy()

    @property
    def goal_kind(self) -> NDArray[np.int8]:
        """(n,) :class:`GoalKind` of every drone."""
        return self._goal.copy()

    @property
    def goal_target_m(self) -> NDArray[np.float64]:
        """(n, 2) current escape/redirect targets (meaningless where goal_kind is NONE)."""
        return self._goal_target.copy()

    def drain_events(self) -> list[Event]:
        """Events since the last call, as :class:`chaoswarm.mission.result.Event` (mission Planner API)."""
        new = self.events[self._drained :]
        self._drained = len(self.events)
        return [e.to_event() for e in new]

    def pop_redirects(self) -> list[Redirect]:
        """Redirects queued for a link (only when ``auto_apply_redirects`` is False)."""
        out, self.outbox = self.outbox, []
        return out

    # --- the tick -----------------------------------------------------------------------------
    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands:
        """One engine tick: observation + θ → heading / speed / altitude commands.

        Parameters
        ----------
        obs
            Reported telemetry; arrays (n,) / (n, 2).
        theta
            The current θ.
        dt_s
            Tick length, s (dead reckoning of silent drones).

        Raises
        ------
        ValueError
            On arrays of the wrong shape or dt_s ≤ 0.
        SimulationFailure
            On a non-finite reported position or heading.
        """
        n = self.n
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        pos_obs = np.asarray(obs.pos_m, dtype=np.float64)
        if pos_obs.shape != (n, 2) or np.shape(obs.heading_rad) != (n,):
            raise ValueError(f"observation shapes {pos_obs.shape}, expected ({n}, 2) and ({n},)")
        t = float(obs.t_s)
        active = np.asarray(obs.active, dtype=bool)
        rep = np.asarray(obs.reporting, dtype=bool) & active
        hdg_obs = np.asarray(obs.heading_rad, dtype=np.float64)
        # The common tick has every drone active and reporting: then no mask is applied
        # anywhere below (upd is None), which saves most of the per-call numpy overhead
        # at small n. Values are the same as through the masks.
        all_rep = np.count_nonzero(rep) == n
        all_active = all_rep or np.count_nonzero(active) == n
        if all_rep:
            p_rep, h_rep = pos_obs, hdg_obs
        else:
            p_rep, h_rep = pos_obs[rep], hdg_obs[rep]
        if not (
            np.count_nonzero(np.isfinite(p_rep)) == p_rep.size
            and np.count_nonzero(np.isfinite(h_rep)) == h_rep.size
        ):
            raise SimulationFailure(f"non-finite reported position or heading at t = {t:g} s")
        self._t_s = t
        self._active = active
        if not self._started:
            self._start(obs, theta)
        elif not all_rep:
            # Silent drones are dead-reckoned along their last command.
            silent = active & ~rep
            self._pos[silent] += (self._speed[silent] * dt_s)[:, None] * unit(self._psi[silent])
        if all_rep:
            upd = None
            self._pos[:] = pos_obs
            self._hdg_obs[:] = hdg_obs
        else:
            upd = np.flatnonzero(rep)
            self._pos[rep] = pos_obs[rep]
            self._hdg_obs[rep] = hdg_obs[rep]
        own_cell = self._log_cells(upd)

        if t >= self._next_area_s - _T_EPS_S:
            self._update_area_vector(active)
            self._next_area_s = t + theta.T_v_s
        self._update_goals(t, active)
        if t >= self._next_check_s - _T_EPS_S:
            self._check(t, theta, active)
            self._next_check_s = t + theta.dt_c_s

        sep, coh, ali, leash = self._forces(theta, active, all_active)
        if all_rep:
            selected = desired = None
        else:
            selected = np.full(n, np.nan)
            desired = np.full(n, np.nan)
        if upd is None or upd.size:
            sub = _identity if upd is None else (lambda a: a[upd])
            sel = self._select(upd, theta, own_cell)
            in_goal = sub(self._goal) != _GOAL_NONE
            any_goal = np.count_nonzero(in_goal) > 0
            free_part = (
                theta.xi * self.c.w_coh * sub(coh)
                + self.c.w_align * sub(ali)
                + self.c.w_leash * sub(leash)
            )
            if any_goal:  # during an escape/redirect only separation acts
                free_part = np.where(in_goal, 0.0, 1.0)[:, None] * free_part
            d_vec = unit(sel) + self.c.w_sep * sub(sep) + free_part
            psi_hat = np.where(
                np.hypot(d_vec[:, 0], d_vec[:, 1]) > 1e-12,
                np.arctan2(d_vec[:, 1], d_vec[:, 0]),
                sel,
            )
            u_new, psi_new = smooth_heading(
                sub(self._u_ema), psi_hat, sub(self._psi), self.c.alpha_s, theta.psi_max_rad
            )
            if any_goal and self.c.goal_at_max_speed:
                speed = np.where(in_goal, sub(self._vmax), sub(self._cruise))
            else:
                speed = sub(self._cruise)
            if upd is None:
                self._u_ema, self._psi = u_new, psi_new
                self._speed[:] = speed
                selected, desired = sel, psi_hat
            else:
                self._u_ema[upd], self._psi[upd] = u_new, psi_new
                self._speed[upd] = speed
                selected[upd] = sel
                desired[upd] = psi_hat
        if not all_active:
            self._speed[~active] = 0.0
            keep = active[:, None]
            nan2 = np.full((n, 2), np.nan)
            sep, coh, ali, leash = (np.where(keep, v, nan2) for v in (sep, coh, ali, leash))
        self.last_diagnostics = StepDiagnostics(
            t_s=t,
            selected_rad=selected,
            desired_rad=desired,
            separation=sep,
            cohesion=coh,
            alignment=ali,
            leash=leash,
            area_vector_rad=self._phi,
        )
        return Commands(self._psi.copy(), self._speed.copy(), self._alt.copy())

    # --- redirect hook ------------------------------------------------------------------------
    def apply_redirect(self, redirect: Redirect, mask: NDArray[np.bool_] | None = None) -> int:
        """Deliver ``redirect`` to the drones in ``mask`` (default: all); return how many took it.

        Only active drones that are not escaping take it (an escape is a more specific
        order for a drone known to be stuck). The goal's deadline counts from delivery.
        """
        m = self._active.copy() if mask is None else np.asarray(mask, dtype=bool) & self._active
        m &= self._goal != GoalKind.ESCAPE
        idx = np.flatnonzero(m)
        if idx.size == 0:
            return 0
        target = np.asarray(redirect.target_m, dtype=np.float64)
        iy, ix = self.grid.cell_of(target[None, :])
        self._goal[idx] = GoalKind.REDIRECT
        self._goal_target[idx] = target
        self._goal_cell[idx] = int(iy[0]) * self.grid.nx + int(ix[0])
        self._goal_deadline[idx] = self._t_s + self.c.goal_timeout_s
        self._judge[idx] = 0
        return int(idx.size)

    # --- internals ----------------------------------------------------------------------------
    def _start(self, obs: Observation, theta: Params) -> None:
        self._started = True
        t = float(obs.t_s)
        pos = np.asarray(obs.pos_m, dtype=np.float64)
        finite = np.all(np.isfinite(pos), axis=1)
        if not np.all(finite[self._active]):
            raise SimulationFailure(
                f"no finite start position for every active drone at t = {t:g} s"
            )
        self._pos[:] = np.where(finite[:, None], pos, 0.0)  # inactive drones never matter
        h = wrap_angle(np.asarray(obs.heading_rad, dtype=np.float64))
        self._psi[:] = np.where(np.isfinite(h), h, 0.0)
        self._hdg_obs[:] = self._psi
        self._u_ema[:] = unit(self._psi)
        self._last_cell[:] = self._flat_cell(self._pos)
        a = np.flatnonzero(self._active)
        self._cur_log = [a.astype(np.int64) * self._ncell + self._last_cell[a]]
        self._next_check_s = t + theta.dt_c_s
        self._next_area_s = t

    def _flat_cell(self, pos_m: NDArray[np.float64]) -> NDArray[np.int64]:
        return self.grid.flat_cell_of(pos_m).astype(np.int64, copy=False)

    def _log_cells(self, upd: NDArray[np.intp] | None) -> NDArray[np.int64]:
        """Record cell changes of reporting drones (``upd``; None: all) for the stuck window.

        Returns the (m,) flat cells of those drones.
        """
        if upd is None:
            cells = self._flat_cell(self._pos)
            changed = cells != self._last_cell
            if np.count_nonzero(changed):
                ic = np.flatnonzero(changed)
                self._cur_log.append(ic.astype(np.int64) * self._ncell + cells[changed])
                self._last_cell[ic] = cells[changed]
            self._reported_in_interval[:] = True
            return cells
        if upd.size == 0:
            return np.zeros(0, np.int64)
        cells = self._flat_cell(self._pos[upd])
        changed = cells != self._last_cell[upd]
        if np.count_nonzero(changed):
            ic = upd[changed]
            self._cur_log.append(ic.astype(np.int64) * self._ncell + cells[changed])
            self._last_cell[ic] = cells[changed]
        self._reported_in_interval[upd] = True
        return cells

    def _update_area_vector(self, active: NDArray[np.bool_]) -> None:
        """Re-aim φ from the active drones' centroid at the largest unscanned cluster."""
        g = self.grid
        cl = largest_cluster(g.unscanned, g.origin_m, g.cell_size_m)
        self._clusters = cl
        if cl is None:
            self._phi = None
            self._area_target = None
            return
        self._area_target = cl.centroid_m.copy()
        if not active.any():
            return
        v = self._area_target - self._pos[active].mean(axis=0)
        if math.hypot(v[0], v[1]) > 1e-9:  # else keep the previous φ
            self._phi = math.atan2(v[1], v[0])
        elif self._phi is None:
            self._phi = 0.0

    def _forces(
        self, theta: Params, active: NDArray[np.bool_], all_active: bool
    ) -> tuple[NDArray[np.float64], ...]:
        """Separation, cohesion, alignment and (EMA) leash for all drones, (n, 2) each."""
        n = self.n
        if all_active:
            act = None
            pa = self._pos
        else:
            act = np.flatnonzero(active)
            self._leash[~active] = 0.0
            if act.size == 0:
                return np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), self._leash.copy()
            pa = self._pos[act]
        safe_m = self.c.safe_distance_m + self.safe_distance_inflation_m
        radius = max(self.c.neighbour_radius_m, safe_m)
        hdg = self._hdg_obs if act is None else self._hdg_obs[act]
        kw = dict(
            safe_distance_m=safe_m,
            neighbour_radius_m=self.c.neighbour_radius_m,
            sep_gain_max=self.c.sep_gain_max,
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
        # Centroid leash: EMA of a unit pull toward the swarm centroid, fed only beyond s_max.
        to_c = np.add.reduce(pa, axis=0) / pa.shape[0] - pa  # the mean, as np.mean computes it
        dist = np.hypot(to_c[:, 0], to_c[:, 1])
        s_max_m = theta.s_max_cells * self.grid.cell_size_m
        out = dist > s_max_m
        beta = self.c.leash_alpha
        if np.count_nonzero(out):
            raw = np.zeros_like(to_c)
            raw[out] = to_c[out] / dist[out, None]
            feed = beta * raw
        else:
            feed = 0.0  # β · 0: the same sum (x + 0.0) without the zero array
        if act is None:
            self._leash = (1.0 - beta) * self._leash + feed
        else:
            self._leash[act] = (1.0 - beta) * self._leash[act] + feed
        return sep, coh, ali, self._leash.copy()

    def _select(
        self, upd: NDArray[np.intp] | None, theta: Params, own_cell: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """θ* for drones ``upd`` (None: all): chaotic candidates scored by eq. (3) + preference − blocking."""
        if upd is None:
            psi, pos, chaos, goal_k, plan = (
                self._psi,
                self._pos,
                self._chaos_x,
                self._goal,
                self._plan,
            )
        else:
            psi, pos, chaos, goal_k = (
                self._psi[upd],
                self._pos[upd],
                self._chaos_x[upd],
                self._goal[upd],
            )
            plan = self._plan.subset(upd)
        m = psi.shape[0]
        nd = theta.n_directions()
        u, x_new = logistic_orbit(chaos, nd, self._rng)  # (nd, m)
        if upd is None:
            self._chaos_x = x_new
        else:
            self._chaos_x[upd] = x_new
        goal = goal_k != _GOAL_NONE
        cand = np.empty((m, nd + 2))
        cand[:, 0] = psi
        cand[:, 2:] = psi[:, None] + TWO_PI * (_k_float(nd)[None, :] + u.T) / nd
        if np.count_nonzero(goal):
            pref = np.full(m, np.nan)
            pref_w = np.zeros(m)
            if self._phi is not None:
                pref[:] = self._phi
                pref_w[:] = self.c.w_area
            gi = upd[goal] if upd is not None else np.flatnonzero(goal)
            to_t = self._goal_target[gi] - pos[goal]
            pref[goal] = np.arctan2(to_t[:, 1], to_t[:, 0])
            pref_w[goal] = self.c.w_goal
            pref = np.where(np.isnan(pref), psi, pref)
            cand[:, 1] = pref
            pref_term = pref_w[:, None] * np.cos(cand - pref[:, None])
        elif self._phi is not None:
            cand[:, 1] = self._phi
            pref_term = self.c.w_area * np.cos(cand - self._phi)
        else:  # no preference: θ_1 = ψ and a zero term (dropped: it cannot move the argmax)
            cand[:, 1] = psi
            pref_term = None
        rays = _sample_rays(self.grid, plan, pos, cand, own_cell)
        score = attractiveness(
            rays.w_unscan, rays.entry_unscanned, cand, psi, theta.b, self.c.w_head
        )
        if pref_term is not None:
            score = score + pref_term
        score = score - self.c.w_block * rays.blocked
        best = score.argmax(axis=1)
        return wrap_angle(cand[np.arange(m), best])

    def _update_goals(self, t: float, active: NDArray[np.bool_]) -> None:
        """End escapes/redirects that arrived, whose target got scanned, or that timed out."""
        if not np.count_nonzero(self._goal):  # GoalKind.NONE == 0
            return
        g = np.flatnonzero(self._goal != _GOAL_NONE)
        d = np.linalg.norm(self._pos[g] - self._goal_target[g], axis=1)
        scanned = self.grid.visits.reshape(-1)[self._goal_cell[g]] > 0
        reached = (d <= self.c.escape_arrival_m) | scanned
        timeout = (t >= self._goal_deadline[g] - _T_EPS_S) & ~reached
        end = reached | timeout | ~active[g]
        for k in np.flatnonzero(end & active[g] & (self._goal[g] == GoalKind.ESCAPE)):
            kind = EventKind.ESCAPE_REACHED if reached[k] else EventKind.ESCAPE_TIMEOUT
            tgt = self._goal_target[g[k]]
            self.events.append(EngineEvent(t, kind, int(g[k]), (float(tgt[0]), float(tgt[1]))))
        ended = g[end]
        self._goal[ended] = GoalKind.NONE
        self._judge[ended] = 0

    def _check(self, t: float, theta: Params, active: NDArray[np.bool_]) -> None:
        """One anti-jamming check (every Δt_c): individual escapes, then the swarm redirect."""
        n = self.n
        k_win = self.c.anti_jamming_stuck_threshold
        self._logs.append(np.concatenate(self._cur_log) if self._cur_log else np.zeros(0, np.int64))
        # A drone is judged only after k_win whole intervals reporting, active and goal-free.
        ok = active & self._reported_in_interval & (self._goal == GoalKind.NONE)
        self._judge = np.where(ok, self._judge + 1, 0)
        a = np.flatnonzero(active)
        self._cur_log = [a.astype(np.int64) * self._ncell + self._last_cell[a]]
        self._reported_in_interval[:] = False
        keys = np.unique(np.concatenate(list(self._logs)))
        unique_cells = np.bincount(keys // self._ncell, minlength=n)[:n]
        stuck = np.flatnonzero((self._judge >= k_win) & (unique_cells < theta.zone_cells()))
        if stuck.size:
            cells = self._sample_unscanned(stuck.size)
            if cells is not None:
                iy, ix = np.divmod(cells, self.grid.nx)
                targets = self.grid.cell_center(iy, ix)
                self._goal[stuck] = GoalKind.ESCAPE
                self._goal_target[stuck] = targets
                self._goal_cell[stuck] = cells
                self._goal_deadline[stuck] = t + self.c.goal_timeout_s
                self._judge[stuck] = 0
                for d, tg in zip(stuck, targets, strict=True):
                    self.events.append(
                        EngineEvent(t, EventKind.ESCAPE, int(d), (float(tg[0]), float(tg[1])))
                    )
                log.debug("t=%.2f s: %d stuck drone(s) escape", t, stuck.size)
        # Swarm level: fraction of active drones in already-scanned cells.
        if a.size == 0:
            self.last_in_scanned_frac = None
            self._swarm_consecutive = 0
            return
        cells_a = self._flat_cell(self._pos[a])
        visits = self.grid.visits.reshape(-1)[cells_a]
        frac = float(np.count_nonzero(visits >= self.c.stuck_cell_visits_min)) / a.size
        self.last_in_scanned_frac = frac
        self._swarm_consecutive = self._swarm_consecutive + 1 if frac > theta.tau else 0
        if (
            self._swarm_consecutive >= self.c.swarm_stuck_consecutive
            and t >= self._redirect_after_s - _T_EPS_S
        ):
            target = self._redirect_target()
            if target is None:
                return
            r = Redirect(t, (float(target[0]), float(target[1])))
            self._swarm_consecutive = 0
            self._redirect_after_s = t + theta.t_r_s
            self.events.append(EngineEvent(t, EventKind.REDIRECT, None, r.target_m))
            log.debug("t=%.2f s: redirect to %s (in-scanned %.2f)", t, r.target_m, frac)
            if self.auto_apply_redirects:
                self.apply_redirect(r)
            else:
                self.outbox.append(r)

    def _sample_unscanned(self, k: int) -> NDArray[np.int64] | None:
        """k flat indices of unscanned free cells, uniformly at random; None if none is left.

        Rejection sampling over the whole grid (64 tries per target), falling back to an
        enumeration of the unscanned cells: both are exactly uniform over them.
        """
        free = self.grid.free.reshape(-1)
        visits = self.grid.visits.reshape(-1)
        draws = self._rng.integers(0, self._ncell, size=(k, 64))
        ok = free[draws] & (visits[draws] == 0)
        has = ok.any(axis=1)
        chosen = draws[np.arange(k), np.argmax(ok, axis=1)].astype(np.int64)
        if not has.all():
            pool = np.flatnonzero(free & (visits == 0))
            if pool.size == 0:
                return None
            chosen[~has] = self._rng.choice(pool, size=int((~has).sum()))
        return chosen

    def _redirect_target(self) -> NDArray[np.float64] | None:
        """The unscanned cell of the largest unscanned cluster nearest to that cluster's centroid.

        Uses the clusters of the last area-vector update (≤ T_v old), restricted to cells
        still unscanned; relabels when none of them is left. The centroid itself is not
        used because a non-convex cluster's centroid can lie on scanned ground or in an
        obstacle.
        """
        g = self.grid
        unsc = g.unscanned
        for attempt in range(2):
            cl = self._clusters
            if cl is None or attempt == 1:
                cl = largest_cluster(unsc, g.origin_m, g.cell_size_m)
                self._clusters = cl
            if cl is None:
                continue
            idx = np.flatnonzero((cl.labels == cl.label).reshape(-1) & unsc.reshape(-1))
            if idx.size == 0:
                continue
            iy, ix = np.divmod(idx, g.nx)
            centres = g.cell_center(iy, ix)
            c = cl.centroid_m
            best = int(np.argmin(np.sum((centres - c) ** 2, axis=1)))
            return centres[best]
        return None


__all__ = [
    "ChaoticEngine",
    "EngineConstants",
    "EngineEvent",
    "EventKind",
    "GoalKind",
    "LargestCluster",
    "RaySample",
    "Redirect",
    "StepDiagnostics",
    "attractiveness",
    "largest_cluster",
    "logistic_orbit",
    "neighbour_pairs",
    "sample_rays",
    "smooth_heading",
    "swarm_forces",
    "unit",
    "wrap_angle",
]
