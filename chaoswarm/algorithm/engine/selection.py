"""Direction selection: chaotic candidates scored by eq. (3), a preference term and blocking."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.engine.chaos import logistic_orbit
from chaoswarm.algorithm.engine.drone_params import DroneParams
from chaoswarm.algorithm.engine.rays import RayPlan, attractiveness, sample_planned_rays
from chaoswarm.algorithm.engine.values import EngineConstants, GoalKind
from chaoswarm.algorithm.params import Params
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.angles import TWO_PI, wrap_angle

#: GoalKind values as plain ints (an IntEnum attribute lookup costs more than the compare).
_GOAL_NONE = int(GoalKind.NONE)
_K_FLOAT: dict[int, NDArray[np.float64]] = {}


def _k_float(nd: int) -> NDArray[np.float64]:
    """(nd,) 0.0 .. nd − 1 (cached): the sector index k of the chaotic candidates."""
    k = _K_FLOAT.get(nd)
    if k is None:
        k = _K_FLOAT[nd] = np.arange(nd, dtype=np.float64)
    return k


class DirectionSelector:
    """θ* per drone: the best of ψ, the preferred direction and n_d chaotic headings.

    Holds what selection needs across ticks: one logistic-map state per drone (seeded
    once from ``rng``) and the ray plan of the fixed footprints.

    Parameters
    ----------
    grid
        The shared coverage grid (read only).
    footprint_m
        (n,) footprint radii, metres.
    constants
        The engine constants (look-ahead, ray cap, weights).
    rng
        The engine's stream: seeds the chaotic states now, re-seeds degenerate ones later.
    """

    def __init__(
        self,
        grid: CoverageGrid,
        footprint_m: NDArray[np.float64],
        constants: EngineConstants,
        rng: np.random.Generator,
    ) -> None:
        self.grid = grid
        self.c = constants
        self._rng = rng
        longest = float(footprint_m.max(initial=0.0)) + constants.lookahead_m
        #: samples per ray: about one per cell, at least 4, at most ray_samples_max
        self.n_ray_samples = int(
            np.clip(math.ceil(longest / grid.cell_size_m), 4, max(4, constants.ray_samples_max))
        )
        self.plan = RayPlan(grid, footprint_m, constants.lookahead_m, self.n_ray_samples)
        #: (n,) logistic-map states in (0, 1), one per drone
        self.chaos_x = rng.uniform(0.01, 0.99, footprint_m.shape[0])

    def select(
        self,
        upd: NDArray[np.intp] | None,
        theta: Params | DroneParams,
        own_cell: NDArray[np.int64],
        psi_rad: NDArray[np.float64],
        pos_m: NDArray[np.float64],
        goal: NDArray[np.int8],
        goal_target_m: NDArray[np.float64],
        phi: float | None,
    ) -> NDArray[np.float64]:
        """θ* (m,) for drones ``upd`` (None: all), radians in [−π, π).

        ``psi_rad`` (n,), ``pos_m`` (n, 2), ``goal`` (n,) and ``goal_target_m`` (n, 2)
        are the whole swarm's; ``own_cell`` (m,) the flat cells of the drones ``upd``;
        ``phi`` the area vector, radians (None: no preference).
        """
        if upd is None:
            psi, pos, chaos, goal_k, plan = psi_rad, pos_m, self.chaos_x, goal, self.plan
        else:
            psi, pos, chaos, goal_k = psi_rad[upd], pos_m[upd], self.chaos_x[upd], goal[upd]
            plan = self.plan.subset(upd)
        m = psi.shape[0]
        nd_all = theta.n_directions()
        per_drone = isinstance(nd_all, np.ndarray)
        if per_drone:  # DroneParams: every drone draws max n_d; the surplus is masked below
            nd_i = nd_all if upd is None else nd_all[upd]
            nd = int(nd_i.max())
        else:
            nd = nd_all
        u, x_new = logistic_orbit(chaos, nd, self._rng)  # (nd, m)
        if upd is None:
            self.chaos_x = x_new
        else:
            self.chaos_x[upd] = x_new
        in_goal = goal_k != _GOAL_NONE
        cand = np.empty((m, nd + 2))
        cand[:, 0] = psi
        if per_drone:
            k = _k_float(nd)[None, :]
            chaotic = psi[:, None] + TWO_PI * (k + u.T) / nd_i[:, None]
            # A drone with n_d < max has copies of ψ (candidate 0) in the surplus slots:
            # equal scores, and argmax keeps the first, so they never win.
            cand[:, 2:] = np.where(k < nd_i[:, None], chaotic, psi[:, None])
        else:
            cand[:, 2:] = psi[:, None] + TWO_PI * (_k_float(nd)[None, :] + u.T) / nd
        c = self.c
        if np.count_nonzero(in_goal):
            pref = np.full(m, np.nan)
            pref_w = np.zeros(m)
            if phi is not None:
                pref[:] = phi
                pref_w[:] = c.w_area
            gi = upd[in_goal] if upd is not None else np.flatnonzero(in_goal)
            to_t = goal_target_m[gi] - pos[in_goal]
            pref[in_goal] = np.arctan2(to_t[:, 1], to_t[:, 0])
            pref_w[in_goal] = c.w_goal
            pref = np.where(np.isnan(pref), psi, pref)
            cand[:, 1] = pref
            pref_term = pref_w[:, None] * np.cos(cand - pref[:, None])
        elif phi is not None:
            cand[:, 1] = phi
            pref_term = c.w_area * np.cos(cand - phi)
        else:  # no preference: θ_1 = ψ and a zero term (dropped: it cannot move the argmax)
            cand[:, 1] = psi
            pref_term = None
        rays = sample_planned_rays(self.grid, plan, pos, cand, own_cell)
        b = theta.b
        if per_drone:
            b = (b if upd is None else b[upd])[:, None]
        score = attractiveness(rays.w_unscan, rays.entry_unscanned, cand, psi, b, c.w_head)
        if pref_term is not None:
            score = score + pref_term
        score = score - c.w_block * rays.blocked
        best = score.argmax(axis=1)
        return wrap_angle(cand[np.arange(m), best])
