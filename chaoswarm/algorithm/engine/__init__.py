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
   :class:`scipy.spatial.cKDTree` pair queries (up to 8 drones: a scalar loop over all
   i < j pairs, bit-identical).
4. **Smoothing.** The desired heading ψ̂ = atan2(D) passes through an EMA on the unit
   vector (α_s); the turn toward it is clamped to ±ψ_max per tick.
5. **Anti-jamming.** Every Δt_c: a drone that visited fewer than z unique cells over the
   last ANTI_JAMMING_STUCK_THRESHOLD intervals escapes to a random unscanned free cell;
   if more than τ of the active drones sit in already-scanned cells for
   SWARM_STUCK_CONSECUTIVE checks, one :class:`Redirect` is broadcast (then t_r cooldown).

Modules: :mod:`.values` (events, redirect, constants), :mod:`.area` (clusters, φ),
:mod:`.chaos` (logistic map), :mod:`.rays` (look-ahead rays, eq. (3)), :mod:`.selection`
(θ*), :mod:`.chemistry` (forces, leash), :mod:`.heading` (smoothing), :mod:`.antijam`
(escapes, redirect, goals) and :mod:`.chaotic` (:class:`ChaoticEngine`, which composes
them).

The engine reads only the :class:`~chaoswarm.core.plant.Observation` and the shared
:class:`~chaoswarm.algorithm.territory.CoverageGrid` (marked by the mission loop from reported
positions); it never sees the truth and never commands positions. docs/engine.md
justifies every choice made where the paper is vague.

Cost: at the paper's n = 3 a tick is bound by numpy's per-call overhead, not by
arithmetic, so the common case (every drone active and reporting) applies no masks,
the ray geometry is prepared once per engine (:class:`.rays.RayPlan`), and two kernels
have small-n versions on Python floats (``chaos._orbit_checked`` for ≤ 256 orbit values,
``chemistry._swarm_forces_small`` for ≤ 8 drones). Each gives the same bits as the
vectorised code it stands in for (the same IEEE operations in the same order;
transcendental functions always come from numpy), which ``tests/test_speedups.py`` checks
down to whole missions. Each buys about 10 % of a paper mission's wall time
(``bench/mission_speed.py``; docs/benchmarks.md has the figures).
"""

from chaoswarm.algorithm.engine.area import AreaVector, LargestCluster, largest_cluster
from chaoswarm.algorithm.engine.chaos import logistic_orbit
from chaoswarm.algorithm.engine.chaotic import ChaoticEngine
from chaoswarm.algorithm.engine.chemistry import SwarmChemistry, neighbour_pairs, swarm_forces
from chaoswarm.algorithm.engine.drone_params import DroneParams
from chaoswarm.algorithm.engine.heading import smooth_heading, unit
from chaoswarm.algorithm.engine.rays import RaySample, attractiveness, sample_rays
from chaoswarm.algorithm.engine.selection import DirectionSelector
from chaoswarm.algorithm.engine.values import (
    EngineConstants,
    EngineEvent,
    EventKind,
    GoalKind,
    Redirect,
)

__all__ = [
    "AreaVector",
    "ChaoticEngine",
    "DirectionSelector",
    "DroneParams",
    "EngineConstants",
    "EngineEvent",
    "EventKind",
    "GoalKind",
    "LargestCluster",
    "RaySample",
    "Redirect",
    "SwarmChemistry",
    "attractiveness",
    "largest_cluster",
    "logistic_orbit",
    "neighbour_pairs",
    "sample_rays",
    "smooth_heading",
    "swarm_forces",
    "unit",
]
