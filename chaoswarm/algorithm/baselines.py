"""Classic coverage planners the paper never compared against, flown through the same plant.

Each baseline is a :class:`chaoswarm.mission.loop.Planner`: it reads only the observation
(reported positions) and the shared coverage grid, and outputs heading / speed /
altitude commands, exactly like the chaotic engine. θ is ignored.

* ``lawnmower`` — boustrophedon coverage (Choset 2000), in
  :mod:`chaoswarm.algorithm.lawnmower`: one serpentine tour of lanes one swath apart over
  the free area, cut into equal-length pieces, one per drone, each flown from its end
  nearest the drone's launch; the strips a lost or returning drone leaves are re-planned
  among the drones that remain. ``lawnmower_static`` flies the same plan and never
  re-plans.
* ``random`` — a random walk: a uniform random heading held for ``leg_s`` seconds, a new
  one at once when the drone is blocked (Brownian-like search, the usual null model).
* ``random_search`` — a random billiard: a uniform random heading, kept until the free area
  ends within a look-ahead of the drone (a wall, a hole, an obstacle), then a new one drawn
  until it points into free space: no timer, so the track is long straight chords, the
  closest a drone comes to the independently scattered track of Koopman's random search
  (its POD follows 1 − e^(−C); docs/sar.md).
* ``levy`` — a Lévy walk (Viswanathan et al. 1999): leg lengths from a power law
  p(l) ∝ l^−μ with μ = 2, l ≥ l_min = the scan width, truncated at the territory
  diagonal; uniform random headings.
* ``frontier`` — greedy nearest-frontier exploration (Yamauchi 1997): a frontier cell
  is an unscanned free cell next to a scanned one; each drone heads, along the
  shortest 8-connected grid path, for the nearest frontier cell not already claimed by
  another drone (within a scan width of its target).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order

from chaoswarm.algorithm.baseline_base import BaselinePlanner, WaypointFollower
from chaoswarm.algorithm.lawnmower import Lawnmower, LawnmowerStatic
from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import Params
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.plant import Commands, Observation, PlantSpec


class RandomWalk(BaselinePlanner):
    """Uniform random heading every ``leg_s``; re-drawn at once when blocked."""

    leg_s: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self.t_leg = np.zeros(self.setup.fleet.n)

    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands:
        blocked = self._blocked(obs, dt_s)
        self.t_leg += dt_s
        new = (self.t_leg >= self.leg_s) | blocked
        if new.any():
            self.heading[new] = self.rng.uniform(-math.pi, math.pi, int(new.sum()))
            self.t_leg[new] = 0.0
        return self._commands(obs)


class RandomSearch(BaselinePlanner):
    """Random billiard: a uniform random heading until the free area ends ahead of the drone."""

    #: redraws per tick for a drone whose new heading points out of the free area as well
    max_draws: int = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        fleet = self.setup.fleet
        territory = self.grid.territory
        self._free_xy = territory.free_xy
        self._cruise = fleet.cruise_speed_mps

    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands:
        # Look two steps ahead, and at least one cell: a bounce before the wall, on either plant.
        ahead_m = np.maximum(2.0 * self._cruise * dt_s, self.grid.cell_size_m)
        bad = self._blocked(obs, dt_s) | ~self._clear_ahead(obs.pos_m, self.heading, ahead_m)
        bad &= obs.active
        for _ in range(self.max_draws):
            if not bad.any():
                break
            self.heading[bad] = self.rng.uniform(-math.pi, math.pi, int(bad.sum()))
            bad &= ~self._clear_ahead(obs.pos_m, self.heading, ahead_m)
        return self._commands(obs)

    def _clear_ahead(
        self,
        pos_m: NDArray[np.float64],
        heading_rad: NDArray[np.float64],
        ahead_m: NDArray[np.float64],
    ) -> NDArray[np.bool_]:
        """(n,) whether the point ``ahead_m`` (n,) m along each heading is in the free area."""
        x = pos_m[:, 0] + ahead_m * np.cos(heading_rad)
        y = pos_m[:, 1] + ahead_m * np.sin(heading_rad)
        return self._free_xy(x, y)


class LevyWalk(BaselinePlanner):
    """Lévy walk: power-law leg lengths (μ = 2), uniform headings."""

    mu: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.setup.fleet.n
        x0, y0, x1, y1 = self.setup.area.bounds_m
        self.l_min = float(np.min(self.setup.fleet.scan_width_m))
        self.l_max = math.hypot(x1 - x0, y1 - y0)
        self.remaining = np.zeros(n)

    def _draw_lengths(self, k: int) -> NDArray[np.float64]:
        # Inverse-CDF of the power law truncated to [l_min, l_max] (μ ≠ 1).
        u = self.rng.random(k)
        a, b, e = self.l_min ** (1 - self.mu), self.l_max ** (1 - self.mu), 1.0 / (1 - self.mu)
        return (a + u * (b - a)) ** e

    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands:
        blocked = self._blocked(obs, dt_s)
        self.remaining -= self.setup.fleet.cruise_speed_mps * dt_s
        new = (self.remaining <= 0) | blocked
        if new.any():
            k = int(new.sum())
            self.heading[new] = self.rng.uniform(-math.pi, math.pi, k)
            self.remaining[new] = self._draw_lengths(k)
        return self._commands(obs)


class Frontier(WaypointFollower):
    """Greedy nearest-frontier exploration along 8-connected grid paths."""

    replan_s: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        g = self.grid
        free = g.free.ravel()
        ny, nx = g.ny, g.nx
        rows, cols = [], []
        idx = np.arange(ny * nx).reshape(ny, nx)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dy == 0 and dx == 0:
                    continue
                a = idx[max(0, -dy) : ny - max(0, dy), max(0, -dx) : nx - max(0, dx)]
                b = idx[max(0, dx) : nx - max(0, -dx) if dx < 0 else nx,]
                b = idx[max(0, dy) : ny + min(0, dy), max(0, dx) : nx + min(0, dx)]
                a, b = a.ravel(), b.ravel()
                ok = free[a] & free[b]
                rows.append(a[ok])
                cols.append(b[ok])
        r, c = np.concatenate(rows), np.concatenate(cols)
        self.graph = csr_matrix((np.ones(len(r)), (r, c)), shape=(ny * nx, ny * nx))
        self.t_plan = np.full(self.setup.fleet.n, np.inf)
        self.targets = np.full(self.setup.fleet.n, -1)

    def _frontier(self) -> NDArray[np.bool_]:
        g = self.grid
        scanned = g.scanned
        if not scanned.any():
            return g.unscanned
        near = ndimage.binary_dilation(scanned, structure=np.ones((3, 3), bool))
        f = near & g.unscanned
        return f if f.any() else g.unscanned

    def _plan(self, i: int, obs: Observation, taken: list[NDArray]) -> None:
        g = self.grid
        iy, ix = g.cell_of(obs.pos_m[i : i + 1])
        src = int(iy[0] * g.nx + ix[0])
        if not g.free.ravel()[src]:
            fy, fx = np.nonzero(g.free)
            k = np.argmin((fy - iy[0]) ** 2 + (fx - ix[0]) ** 2)
            src = int(fy[k] * g.nx + fx[k])
        order, pred = breadth_first_order(self.graph, src, directed=False, return_predecessors=True)
        frontier = self._frontier().ravel()
        cand = order[frontier[order]]  # BFS order == non-decreasing hop distance
        w = float(self.setup.fleet.scan_width_m[i])
        target = -1
        for cell in cand[:5000]:
            p = g.cell_center(np.array([cell // g.nx]), np.array([cell % g.nx]))[0]
            if all(np.linalg.norm(p - q) >= w for q in taken):
                target = int(cell)
                break
        if target < 0 and len(cand):
            target = int(cand[0])
        if target < 0:
            self.routes[i] = np.zeros((0, 2))
            return
        path = [target]
        while path[-1] != src and pred[path[-1]] >= 0:
            path.append(int(pred[path[-1]]))
        path = np.asarray(path[::-1][1:] or [target])
        self.routes[i] = g.cell_center(path // g.nx, path % g.nx)
        self.idx[i] = 0
        self.targets[i] = target
        self.t_plan[i] = 0.0

    def _route_done(self, i: int, obs: Observation) -> None:
        self.t_plan[i] = np.inf

    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands:
        blocked = self._blocked(obs, dt_s)
        self.t_plan += dt_s
        scanned = self.grid.scanned.ravel()
        taken: list[NDArray] = []
        for i in np.flatnonzero(obs.active):
            stale = (
                self.targets[i] < 0
                or scanned[self.targets[i]]
                or self.t_plan[i] >= self.replan_s
                or blocked[i]
            )
            if stale:
                self._plan(i, obs, taken)
            if self.targets[i] >= 0:
                t = self.targets[i]
                taken.append(
                    self.grid.cell_center(
                        np.array([t // self.grid.nx]), np.array([t % self.grid.nx])
                    )[0]
                )
        self._follow(obs, dt_s)
        return self._commands(obs)


_BASELINES = {
    Mode.LAWNMOWER: Lawnmower,
    Mode.LAWNMOWER_STATIC: LawnmowerStatic,
    Mode.RANDOM: RandomWalk,
    Mode.RANDOM_SEARCH: RandomSearch,
    Mode.LEVY: LevyWalk,
    Mode.FRONTIER: Frontier,
}


def make_baseline(mode: Mode, setup: PlantSpec, grid: CoverageGrid, rng: np.random.Generator):
    """The baseline planner for ``mode``."""
    return _BASELINES[mode](setup, grid, rng)
