"""Anti-jamming: escapes of stuck drones, the swarm-wide redirect, and the goals they set.

Every Δt_c a drone that visited fewer than z unique cells over the last
ANTI_JAMMING_STUCK_THRESHOLD intervals escapes to a random unscanned free cell; if more
than τ of the active drones sit in already-scanned cells for SWARM_STUCK_CONSECUTIVE
checks, one :class:`Redirect` goes to every active drone that is not escaping (then a t_r
cooldown). A goal (escape or redirect) ends on arrival, when its cell gets scanned, or at
its deadline.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.engine.area import AreaVector
from chaoswarm.algorithm.engine.drone_params import DroneParams
from chaoswarm.algorithm.engine.values import (
    EngineConstants,
    EngineEvent,
    EventKind,
    GoalKind,
    Redirect,
)
from chaoswarm.algorithm.params import Params
from chaoswarm.algorithm.territory import CoverageGrid

log = logging.getLogger(__name__)

#: Time comparisons tolerate this much float drift (k · dt accumulates rounding), s.
T_EPS_S = 1e-6
_GOAL_NONE = int(GoalKind.NONE)


class AntiJamming:
    """The stuck window, the swarm-stuck counter and every drone's goal.

    Parameters
    ----------
    grid
        The shared coverage grid (read only).
    n
        Number of drones.
    constants
        The engine constants (window length, timeouts, thresholds).
    rng
        The engine's stream (escape targets).
    events
        The engine's event list; escapes, their ends and redirects are appended to it.
    """

    def __init__(
        self,
        grid: CoverageGrid,
        n: int,
        constants: EngineConstants,
        rng: np.random.Generator,
        events: list[EngineEvent],
    ) -> None:
        self.grid = grid
        self.n = n
        self.c = constants
        self._rng = rng
        self.events = events
        self._ncell = grid.nx * grid.ny
        self.goal = np.zeros(n, np.int8)  #: (n,) GoalKind of every drone
        self.goal_target = np.zeros((n, 2))  #: (n, 2) goal targets, metres
        self.goal_cell = np.zeros(n, np.int64)  #: (n,) flat cell of each goal target
        self.goal_deadline = np.zeros(n)  #: (n,) goal deadlines, s
        self._last_cell = np.zeros(n, np.int64)
        self._cur_log: list[NDArray[np.int64]] = []
        self._logs: deque[NDArray[np.int64]] = deque(maxlen=constants.anti_jamming_stuck_threshold)
        self._reported_in_interval = np.zeros(n, bool)
        self._judge = np.zeros(n, np.int64)  # consecutive judgeable intervals
        self._swarm_consecutive = 0
        self._redirect_after_s = -math.inf
        #: mission time of the next check, s (the engine's schedule)
        self.next_check_s = 0.0

    def flat_cell(self, pos_m: NDArray[np.float64]) -> NDArray[np.int64]:
        """(m,) flat cell indices of positions (m, 2), metres."""
        return self.grid.flat_cell_of(pos_m).astype(np.int64, copy=False)

    def start(
        self, t_s: float, pos_m: NDArray[np.float64], active: NDArray[np.bool_], dt_c_s: float
    ) -> None:
        """First tick: log the start cells (pos (n, 2), metres); the first check is Δt_c later."""
        self._last_cell[:] = self.flat_cell(pos_m)
        a = np.flatnonzero(active)
        self._cur_log = [a.astype(np.int64) * self._ncell + self._last_cell[a]]
        self.next_check_s = t_s + dt_c_s

    def log_cells(
        self, pos_m: NDArray[np.float64], upd: NDArray[np.intp] | None
    ) -> NDArray[np.int64]:
        """Record cell changes of reporting drones (``upd``; None: all) for the stuck window.

        ``pos_m`` (n, 2) metres. Returns the (m,) flat cells of those drones.
        """
        if upd is None:
            cells = self.flat_cell(pos_m)
            changed = cells != self._last_cell
            if np.count_nonzero(changed):
                ic = np.flatnonzero(changed)
                self._cur_log.append(ic.astype(np.int64) * self._ncell + cells[changed])
                self._last_cell[ic] = cells[changed]
            self._reported_in_interval[:] = True
            return cells
        if upd.size == 0:
            return np.zeros(0, np.int64)
        cells = self.flat_cell(pos_m[upd])
        changed = cells != self._last_cell[upd]
        if np.count_nonzero(changed):
            ic = upd[changed]
            self._cur_log.append(ic.astype(np.int64) * self._ncell + cells[changed])
            self._last_cell[ic] = cells[changed]
        self._reported_in_interval[upd] = True
        return cells

    def apply_redirect(
        self,
        redirect: Redirect,
        mask: NDArray[np.bool_] | None,
        active: NDArray[np.bool_],
        t_s: float,
    ) -> int:
        """Deliver ``redirect`` at ``t_s`` to the active drones in ``mask`` (None: all); return how many took it.

        Escaping drones do not take it (an escape is a more specific order for a drone
        known to be stuck). The goal's deadline counts from delivery.
        """
        m = active.copy() if mask is None else np.asarray(mask, dtype=bool) & active
        m &= self.goal != GoalKind.ESCAPE
        idx = np.flatnonzero(m)
        if idx.size == 0:
            return 0
        target = np.asarray(redirect.target_m, dtype=np.float64)
        iy, ix = self.grid.cell_of(target[None, :])
        self.goal[idx] = GoalKind.REDIRECT
        self.goal_target[idx] = target
        self.goal_cell[idx] = int(iy[0]) * self.grid.nx + int(ix[0])
        self.goal_deadline[idx] = t_s + self.c.goal_timeout_s
        self._judge[idx] = 0
        return int(idx.size)

    def update_goals(self, t: float, pos_m: NDArray[np.float64], active: NDArray[np.bool_]) -> None:
        """End escapes/redirects that arrived, whose target got scanned, or that timed out."""
        if not np.count_nonzero(self.goal):  # GoalKind.NONE == 0
            return
        g = np.flatnonzero(self.goal != _GOAL_NONE)
        d = np.linalg.norm(pos_m[g] - self.goal_target[g], axis=1)
        scanned = self.grid.visits.reshape(-1)[self.goal_cell[g]] > 0
        reached = (d <= self.c.escape_arrival_m) | scanned
        timeout = (t >= self.goal_deadline[g] - T_EPS_S) & ~reached
        end = reached | timeout | ~active[g]
        for k in np.flatnonzero(end & active[g] & (self.goal[g] == GoalKind.ESCAPE)):
            kind = EventKind.ESCAPE_REACHED if reached[k] else EventKind.ESCAPE_TIMEOUT
            tgt = self.goal_target[g[k]]
            self.events.append(EngineEvent(t, kind, int(g[k]), (float(tgt[0]), float(tgt[1]))))
        ended = g[end]
        self.goal[ended] = GoalKind.NONE
        self._judge[ended] = 0

    def check(
        self,
        t: float,
        theta: Params | DroneParams,
        pos_m: NDArray[np.float64],
        active: NDArray[np.bool_],
        area: AreaVector,
    ) -> None:
        """One anti-jamming check (every Δt_c): individual escapes, then the swarm redirect."""
        a = self._close_interval(active)
        self._escape_stuck(t, theta)
        # Swarm level: fraction of active drones in already-scanned cells.
        if a.size == 0:
            self._swarm_consecutive = 0
            return
        cells_a = self.flat_cell(pos_m[a])
        visits = self.grid.visits.reshape(-1)[cells_a]
        frac = float(np.count_nonzero(visits >= self.c.stuck_cell_visits_min)) / a.size
        self._swarm_consecutive = self._swarm_consecutive + 1 if frac > theta.tau else 0
        if (
            self._swarm_consecutive >= self.c.swarm_stuck_consecutive
            and t >= self._redirect_after_s - T_EPS_S
        ):
            target = area.redirect_target()
            if target is None:
                return
            r = Redirect(t, (float(target[0]), float(target[1])))
            self._swarm_consecutive = 0
            self._redirect_after_s = t + theta.t_r_s
            self.events.append(EngineEvent(t, EventKind.REDIRECT, None, r.target_m))
            log.debug("t=%.2f s: redirect to %s (in-scanned %.2f)", t, r.target_m, frac)
            self.apply_redirect(r, None, active, t)

    def _close_interval(self, active: NDArray[np.bool_]) -> NDArray[np.intp]:
        """Close the check interval: push its cell log, count judgeable intervals; return the active drones."""
        self._logs.append(np.concatenate(self._cur_log) if self._cur_log else np.zeros(0, np.int64))
        # A drone is judged only after k_win whole intervals reporting, active and goal-free.
        ok = active & self._reported_in_interval & (self.goal == GoalKind.NONE)
        self._judge = np.where(ok, self._judge + 1, 0)
        a = np.flatnonzero(active)
        self._cur_log = [a.astype(np.int64) * self._ncell + self._last_cell[a]]
        self._reported_in_interval[:] = False
        return a

    def _escape_stuck(self, t: float, theta: Params | DroneParams) -> None:
        """Send every judged drone with fewer than z unique cells in the window to an unscanned cell."""
        n = self.n
        keys = np.unique(np.concatenate(list(self._logs)))
        unique_cells = np.bincount(keys // self._ncell, minlength=n)[:n]
        k_win = self.c.anti_jamming_stuck_threshold
        stuck = np.flatnonzero((self._judge >= k_win) & (unique_cells < theta.zone_cells()))
        if not stuck.size:
            return
        cells = self._sample_unscanned(stuck.size)
        if cells is None:
            return
        iy, ix = np.divmod(cells, self.grid.nx)
        targets = self.grid.cell_center(iy, ix)
        self.goal[stuck] = GoalKind.ESCAPE
        self.goal_target[stuck] = targets
        self.goal_cell[stuck] = cells
        self.goal_deadline[stuck] = t + self.c.goal_timeout_s
        self._judge[stuck] = 0
        for d, tg in zip(stuck, targets, strict=True):
            self.events.append(
                EngineEvent(t, EventKind.ESCAPE, int(d), (float(tg[0]), float(tg[1])))
            )
        log.debug("t=%.2f s: %d stuck drone(s) escape", t, stuck.size)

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
