"""What every classic baseline planner shares: commands from headings, blocked drones, waypoints.

Split from :mod:`chaoswarm.algorithm.baselines` so that the lawnmower
(:mod:`chaoswarm.algorithm.lawnmower`) and the other baselines build on one follower.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.plant import Commands, Event, Observation, PlantSpec


def heading_to(pos: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
    """Heading from ``pos`` to ``target``, rad (any broadcastable (..., 2) arrays, metres)."""
    d = target - pos
    return np.arctan2(d[..., 1], d[..., 0])


@dataclass
class BaselinePlanner:
    """A planner that sets a heading per drone and flies it at cruise speed and search altitude."""

    setup: PlantSpec
    grid: CoverageGrid
    rng: np.random.Generator

    def __post_init__(self) -> None:
        n = self.setup.fleet.n
        self.heading = self.setup.start_heading_rad.copy()
        self.last_pos: NDArray[np.float64] | None = None
        self.altitude = np.full(n, self.setup.altitude_m)
        self._events: list[Event] = []

    def drain_events(self) -> list[Event]:
        out, self._events = self._events, []
        return out

    def _blocked(self, obs: Observation, dt_s: float) -> NDArray[np.bool_]:
        """Drones that moved less than a tenth of their commanded step (pressed on a wall)."""
        if self.last_pos is None:
            blocked = np.zeros(len(obs.pos_m), bool)
        else:
            moved = np.linalg.norm(obs.pos_m - self.last_pos, axis=1)
            blocked = moved < 0.1 * self.setup.fleet.cruise_speed_mps * dt_s
        self.last_pos = obs.pos_m.copy()
        return blocked & obs.active

    def _commands(self, obs: Observation) -> Commands:
        speed = np.where(obs.active, self.setup.fleet.cruise_speed_mps, 0.0)
        return Commands(self.heading.copy(), speed, self.altitude.copy())


class WaypointFollower(BaselinePlanner):
    """Flies each drone along its own waypoint list."""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.routes: list[NDArray[np.float64]] = [
            np.zeros((0, 2)) for _ in range(self.setup.fleet.n)
        ]
        self.idx = np.zeros(self.setup.fleet.n, dtype=int)
        self.reach_m = max(0.5 * self.grid.cell_size_m, 2.0)

    def _follow(self, obs: Observation, dt_s: float) -> None:
        for i in np.flatnonzero(obs.active):
            route = self.routes[i]
            while self.idx[i] < len(route) and np.linalg.norm(
                route[self.idx[i]] - obs.pos_m[i]
            ) < max(self.reach_m, self.setup.fleet.cruise_speed_mps[i] * dt_s):
                self.idx[i] += 1
            if self.idx[i] >= len(route):
                self._route_done(i, obs)
                route = self.routes[i]
            if len(route):
                self.heading[i] = heading_to(obs.pos_m[i], route[min(self.idx[i], len(route) - 1)])

    def _route_done(self, i: int, obs: Observation) -> None:
        self.routes[i] = self.routes[i][::-1].copy()
        self.idx[i] = 0
