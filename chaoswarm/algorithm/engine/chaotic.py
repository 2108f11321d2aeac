"""The engine that composes the stages: area vector, selection, forces, smoothing, anti-jamming."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.engine.antijam import T_EPS_S, AntiJamming
from chaoswarm.algorithm.engine.area import AreaVector
from chaoswarm.algorithm.engine.chemistry import SwarmChemistry
from chaoswarm.algorithm.engine.drone_params import DroneParams
from chaoswarm.algorithm.engine.heading import smooth_heading, unit
from chaoswarm.algorithm.engine.selection import DirectionSelector
from chaoswarm.algorithm.engine.values import EngineConstants, EngineEvent, GoalKind, Redirect
from chaoswarm.algorithm.params import Params
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.angles import wrap_angle
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.plant import Commands, Event, Observation

_GOAL_NONE = int(GoalKind.NONE)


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
        safe_distance_inflation_m: float = 0.0,
    ) -> None:
        if not (math.isfinite(safe_distance_inflation_m) and safe_distance_inflation_m >= 0):
            raise ScenarioError(
                "safe_distance_inflation_m", safe_distance_inflation_m, "a finite number >= 0"
            )
        self.safe_distance_inflation_m = float(safe_distance_inflation_m)
        self.grid = grid
        self.fleet = fleet
        self.c = c = constants if constants is not None else EngineConstants()
        n = fleet.n
        self.n = n
        alt = np.asarray(altitude_m, dtype=np.float64)
        if alt.ndim == 0:
            alt = np.full(n, float(alt))
        if alt.shape != (n,) or not np.all(np.isfinite(alt)) or np.any(alt < 0):
            raise ScenarioError("altitude_m", altitude_m, f"a finite number >= 0 or {n} of them")
        self._alt = alt.copy()
        self._cruise = np.asarray(fleet.cruise_speed_mps, dtype=np.float64)
        self._vmax = np.maximum(np.asarray(fleet.max_speed_mps, dtype=np.float64), self._cruise)
        footprint_m = np.asarray(fleet.scan_radius_m, dtype=np.float64)
        #: candidate selection (holds the chaotic states: the one rng draw at construction)
        self.selector = DirectionSelector(grid, footprint_m, c, rng)
        self.chemistry = SwarmChemistry(
            n, c.neighbour_radius_m, c.sep_gain_max, c.leash_alpha, grid.cell_size_m
        )
        self.area = AreaVector(grid)
        #: every engine event so far, in order
        self.events: list[EngineEvent] = []
        self.jam = AntiJamming(grid, n, c, rng, self.events)
        self._drained = 0
        self._started = False
        self._t_s = 0.0
        self._pos = np.zeros((n, 2))
        self._hdg_obs = np.zeros(n)
        self._psi = np.zeros(n)  # last commanded heading
        self._u_ema = np.zeros((n, 2))
        self._speed = self._cruise.copy()
        self._active = np.ones(n, bool)

    # --- read-only views ----------------------------------------------------------------------
    @property
    def n_ray_samples(self) -> int:
        """Samples per look-ahead ray."""
        return self.selector.n_ray_samples

    @property
    def area_vector_rad(self) -> float | None:
        """φ, the shared area-vector heading; None before the first update or when all is scanned."""
        return self.area.phi

    @property
    def area_target_m(self) -> NDArray[np.float64] | None:
        """(2,) centroid of the largest unscanned cluster at the last area-vector update."""
        t = self.area.target_m
        return None if t is None else t.copy()

    @property
    def position_estimate_m(self) -> NDArray[np.float64]:
        """(n, 2) last reported positions, dead-reckoned along the last command while silent."""
        return self._pos.copy()

    @property
    def goal_kind(self) -> NDArray[np.int8]:
        """(n,) :class:`GoalKind` of every drone."""
        return self.jam.goal.copy()

    @property
    def goal_target_m(self) -> NDArray[np.float64]:
        """(n, 2) current escape/redirect targets (meaningless where goal_kind is NONE)."""
        return self.jam.goal_target.copy()

    def drain_events(self) -> list[Event]:
        """Events since the last call, as mission :class:`~chaoswarm.core.plant.Event` (Planner API)."""
        new = self.events[self._drained :]
        self._drained = len(self.events)
        return [e.to_event() for e in new]

    # --- the tick -----------------------------------------------------------------------------
    def step(self, obs: Observation, theta: Params | DroneParams, dt_s: float) -> Commands:
        """One engine tick: observation + θ → heading / speed / altitude commands.

        Parameters
        ----------
        obs
            Reported telemetry; arrays (n,) / (n, 2).
        theta
            The current θ: one for all drones, or one per drone (:class:`DroneParams`,
            mode ``adaptive_local``).
        dt_s
            Tick length, s (dead reckoning of silent drones).

        Raises
        ------
        ValueError
            On arrays of the wrong shape or dt_s ≤ 0.
        SimulationFailure
            On a non-finite reported position or heading.
        """
        upd, all_active = self._ingest(obs, theta, dt_s)
        t, active = self._t_s, self._active
        own_cell = self.jam.log_cells(self._pos, upd)
        if t >= self.area.next_s - T_EPS_S:
            self.area.update(self._pos, active)
            self.area.next_s = t + theta.T_v_s
        self.jam.update_goals(t, self._pos, active)
        if t >= self.jam.next_check_s - T_EPS_S:
            self.jam.check(t, theta, self._pos, active, self.area)
            self.jam.next_check_s = t + theta.dt_c_s
        forces = self.chemistry.forces(
            self._pos,
            self._hdg_obs,
            active,
            all_active,
            self.c.safe_distance_m + self.safe_distance_inflation_m,
            theta.s_max_cells,
        )
        if upd is None or upd.size:
            self._steer(upd, theta, own_cell, forces)
        if not all_active:
            self._speed[~active] = 0.0
        return Commands(self._psi.copy(), self._speed.copy(), self._alt.copy())

    def apply_redirect(self, redirect: Redirect, mask: NDArray[np.bool_] | None = None) -> int:
        """Deliver ``redirect`` to the drones in ``mask`` (default: all); return how many took it.

        Only active drones that are not escaping take it (an escape is a more specific
        order for a drone known to be stuck). The goal's deadline counts from delivery.
        """
        return self.jam.apply_redirect(redirect, mask, self._active, self._t_s)

    # --- internals ----------------------------------------------------------------------------
    def _ingest(
        self, obs: Observation, theta: Params | DroneParams, dt_s: float
    ) -> tuple[NDArray[np.intp] | None, bool]:
        """Check ``obs`` and take in the reports; dead-reckon silent drones.

        Returns the reporting drones (None: all of them, the common tick, on which no mask
        is applied anywhere: most of the per-call numpy overhead at small n) and whether
        every drone is active.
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
            self._pos[:] = pos_obs
            self._hdg_obs[:] = hdg_obs
            return None, all_active
        self._pos[rep] = pos_obs[rep]
        self._hdg_obs[rep] = hdg_obs[rep]
        return np.flatnonzero(rep), all_active

    def _start(self, obs: Observation, theta: Params | DroneParams) -> None:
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
        self.jam.start(t, self._pos, self._active, theta.dt_c_s)
        self.area.next_s = t

    def _steer(
        self,
        upd: NDArray[np.intp] | None,
        theta: Params | DroneParams,
        own_cell: NDArray[np.int64],
        forces: tuple[NDArray[np.float64], ...],
    ) -> None:
        """New heading and speed commands of the reporting drones ``upd`` (None: all)."""
        jam = self.jam
        sel = self.selector.select(
            upd, theta, own_cell, self._psi, self._pos, jam.goal, jam.goal_target, self.area.phi
        )
        goal = jam.goal if upd is None else jam.goal[upd]
        in_goal = goal != _GOAL_NONE
        any_goal = np.count_nonzero(in_goal) > 0
        psi_hat = self._desired_heading(upd, theta, sel, forces, in_goal if any_goal else None)
        if upd is None:
            u_ema, psi, cruise, vmax = self._u_ema, self._psi, self._cruise, self._vmax
        else:
            u_ema, psi = self._u_ema[upd], self._psi[upd]
            cruise, vmax = self._cruise[upd], self._vmax[upd]
        psi_max = theta.psi_max_rad
        if upd is not None and isinstance(psi_max, np.ndarray):  # per-drone θ
            psi_max = psi_max[upd]
        u_new, psi_new = smooth_heading(u_ema, psi_hat, psi, self.c.alpha_s, psi_max)
        at_max = any_goal and self.c.goal_at_max_speed
        speed = np.where(in_goal, vmax, cruise) if at_max else cruise
        if upd is None:
            self._u_ema, self._psi = u_new, psi_new
            self._speed[:] = speed
        else:
            self._u_ema[upd], self._psi[upd] = u_new, psi_new
            self._speed[upd] = speed

    def _desired_heading(
        self,
        upd: NDArray[np.intp] | None,
        theta: Params | DroneParams,
        sel: NDArray[np.float64],
        forces: tuple[NDArray[np.float64], ...],
        in_goal: NDArray[np.bool_] | None,
    ) -> NDArray[np.float64]:
        """ψ̂ (m,): the heading of u(θ*) plus the weighted forces (only separation in a goal)."""
        sep, coh, ali, leash = forces if upd is None else (f[upd] for f in forces)
        c = self.c
        xi = theta.xi
        if isinstance(xi, np.ndarray):  # per-drone θ: ξ (n,) -> (m, 1)
            xi = (xi if upd is None else xi[upd])[:, None]
        free_part = xi * c.w_coh * coh + c.w_align * ali + c.w_leash * leash
        if in_goal is not None:  # during an escape/redirect only separation acts
            free_part = np.where(in_goal, 0.0, 1.0)[:, None] * free_part
        d_vec = unit(sel) + c.w_sep * sep + free_part
        return np.where(
            np.hypot(d_vec[:, 0], d_vec[:, 1]) > 1e-12, np.arctan2(d_vec[:, 1], d_vec[:, 0]), sel
        )
