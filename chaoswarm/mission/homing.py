"""Return to launch: when a drone must go home, how it flies there, and when a mission ends.

Each tick, for every searching drone, :class:`HomeEnergy` predicts the energy to fly home
(its launch point) and land, from the airframe's power model (Zeng et al.,
:mod:`chaoswarm.plants.energy`) at the return airspeed, the distance home and the wind the
drone has estimated (``Observation.wind_est_mps``; the wind triangle gives the ground
speed). When the energy left less that prediction reaches the reserve
(``mission.battery_reserve`` × ``battery_wh``), :class:`Homing` takes the drone off the
search: the planner sees it inactive (so the engine and the baselines re-spread the
others, as after a drone loss), and its commands are replaced by a flight home and a land
command. The formulas and the margin are in docs/sar.md, "Return to launch".
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.plant import DESCENT, Commands, DescentProfile, Event, Observation
from chaoswarm.plants.energy import FleetPower, PowerModel

#: the prediction is multiplied by 1 + this: power-model error, wind changes on the way home
RETURN_MARGIN = 0.1
#: near home the commanded speed is min(v_return, sqrt(2 a d), d / τ): braking at a, then an
#: exponential approach with time constant τ, s
APPROACH_TAU_S = 1.5
APPROACH_DECEL_MPS2 = 2.0  #: a: the braking the approach asks for, m/s² (a multirotor's few)
#: ... and the land command goes up only below this reported speed (no overshoot), m/s
LAND_MAX_SPEED_MPS = 2.0
#: the land command goes up once the reported distance home is below max(this, 3 σ_nav), m
LAND_RADIUS_M = 2.0
#: the reserve check runs at most this far apart while the slack is large, s (see Homing)
CHECK_MAX_GAP_S = 5.0

SEARCHING, RETURNING, LANDING, DOWN = 0, 1, 2, 3  #: a drone's phase (DOWN: landed or lost)


def ground_speed_mps(
    airspeed_mps: NDArray[np.float64],
    track_rad: NDArray[np.float64],
    wind_mps: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Ground speed along ``track_rad`` at ``airspeed_mps`` in ``wind_mps``: the wind triangle.

    With u the unit track vector, the air velocity is g u − w and |g u − w| = V_a, so
    g = w·u + sqrt(V_a² − (w × u)²): a crosswind costs ground speed both ways, a head wind
    subtracts. Where the air speed cannot hold the track against the wind (no g > 0) the
    result is 0.

    Parameters
    ----------
    airspeed_mps, track_rad
        (n,) air speed V_a, m/s, and the ground track to hold (ENU math angle), rad.
    wind_mps
        (n, 2) wind (east, north), m/s.
    """
    ux, uy = np.cos(track_rad), np.sin(track_rad)
    w_along = wind_mps[:, 0] * ux + wind_mps[:, 1] * uy
    w_cross = wind_mps[:, 0] * uy - wind_mps[:, 1] * ux
    disc = airspeed_mps**2 - w_cross**2
    g = w_along + np.sqrt(np.maximum(disc, 0.0))
    return np.where(disc > 0.0, np.maximum(g, 0.0), 0.0)


@dataclass(frozen=True, slots=True)
class ReturnLeg:
    """The predicted flight home of n drones (each field (n,))."""

    ground_speed_mps: NDArray[np.float64]  #: commanded ground speed home (0: cannot make it)
    airspeed_mps: NDArray[np.float64]  #: air speed flown at that ground speed
    energy_wh: NDArray[np.float64]  #: energy to fly home and land, margin included, Wh
    power_w: NDArray[np.float64]  #: electrical power at that air speed, W


@functools.lru_cache(maxsize=64)
def _max_range_speed_mps(model: PowerModel) -> float:
    """The model's maximum-range speed, m/s (a pure function of the frozen model: searched
    once per airframe, not once per drone and mission)."""
    return model.max_range_speed_mps()


class HomeEnergy:
    """The energy a drone needs to fly home and land, from its airframe's power model.

    Return airspeed V_a: the airframe's maximum-range speed (least energy per metre in
    still air), capped at the drone's ``max_speed_mps``. The ground speed g comes from the
    wind triangle (:func:`ground_speed_mps`), capped at ``max_speed_mps`` too (then the
    air speed is |g u − w|). Energy::

        E = (1 + margin) [ P(V_air) (d / g + π / ω)                 cruise, and a turn-about
                         + P(0) (t_approach + t_descent(h)) ]       approach, descent

        t_approach = g / (2 a) + τ ln⁺(min(g, 2 a τ) τ / r)

    P the electrical power of the Zeng et al. model, d the distance home along the path,
    ω the turn rate (a drone flying away first turns round: π/ω at cruise power);
    t_approach the time the approach speed min(g, sqrt(2 a d), d/τ) adds to d/g: braking
    at a from g costs g/(2a) more than cruising the same distance, and the exponential
    part closes the last v τ metres (v = min(g, 2aτ), where the two laws meet) to the land
    radius r in τ ln(v τ / r); charged at hover power, the most any speed below V_a draws.
    t_descent is the time :data:`chaoswarm.core.plant.DESCENT` takes from height
    h (at hover power: an upper bound, a descent needs less induced power than a hover).

    Parameters
    ----------
    models
        (n) the drones' power models.
    max_speed_mps, turn_rate_radps
        (n,) fastest each drone flies, m/s, and its turn rate, rad/s.
    approach_tau_s, approach_decel_mps2, land_radius_m
        τ, a and r of the approach (:data:`APPROACH_TAU_S`, :data:`APPROACH_DECEL_MPS2`,
        :data:`LAND_RADIUS_M`).
    margin
        Relative margin on the prediction (:data:`RETURN_MARGIN`).
    descent
        The landing profile the plants fly.
    """

    def __init__(
        self,
        models: Sequence[PowerModel],
        max_speed_mps: NDArray[np.float64],
        turn_rate_radps: NDArray[np.float64],
        *,
        approach_tau_s: float = APPROACH_TAU_S,
        approach_decel_mps2: float = APPROACH_DECEL_MPS2,
        land_radius_m: float = LAND_RADIUS_M,
        margin: float = RETURN_MARGIN,
        descent: DescentProfile = DESCENT,
    ) -> None:
        self.max_speed_mps = np.asarray(max_speed_mps, dtype=np.float64)
        self.turn_s = np.pi / np.asarray(turn_rate_radps, dtype=np.float64)  #: (n,) π/ω, s
        self.approach_tau_s, self.land_radius_m = float(approach_tau_s), float(land_radius_m)
        self.approach_decel_mps2 = float(approach_decel_mps2)
        self._power = FleetPower(models, self.max_speed_mps)
        best = {m.name: _max_range_speed_mps(m) for m in models}
        #: (n,) return air speed V_a, m/s
        self.airspeed_mps = np.minimum([best[m.name] for m in models], self.max_speed_mps)
        self.hover_w = self._power.electric_power_w(np.zeros(len(models)))  #: (n,) P(0), W
        self.bound_w = self._power.bound_w  #: (n,) upper bound of the power at any speed, W
        self.margin = float(margin)
        self.descent = descent
        n = len(models)
        self._no_wind = np.zeros((n, 2))
        # Calm air: the wind triangle gives g = V_a exactly (sqrt(V_a²) = V_a in IEEE
        # arithmetic), so g, the approach and the descent times are constants per height.
        self._calm_g = np.minimum(
            ground_speed_mps(self.airspeed_mps, np.zeros(n), self._no_wind), self.max_speed_mps
        )
        self._calm_fixed_s: dict[float, NDArray[np.float64]] = {}

    def power_w(self, airspeed_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) electrical power at ``airspeed_mps`` (n,), W."""
        return self._power.electric_power_w(airspeed_mps)

    def leg(
        self,
        distance_m: NDArray[np.float64],
        track_rad: NDArray[np.float64],
        wind_mps: NDArray[np.float64] | None,
        height_m: float,
    ) -> ReturnLeg:
        """The flight home of each drone: (n,) distance and track home, (n, 2) wind (None:
        no estimate, calm), height."""
        calm = wind_mps is None
        if calm:  # no wind estimate: g = V_a along any track (the triangle's exact value)
            wind_mps = self._no_wind
            g = self._calm_g
        else:
            g = ground_speed_mps(self.airspeed_mps, track_rad, wind_mps)
            g = np.minimum(g, self.max_speed_mps)
        air = np.hypot(
            g * np.cos(track_rad) - wind_mps[:, 0], g * np.sin(track_rad) - wind_mps[:, 1]
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            t_cruise = np.where(distance_m > 0.0, distance_m / g, 0.0)  # inf: cannot make it
        fixed_s = self._calm_fixed_s.get(float(height_m)) if calm else None
        if fixed_s is None:
            t_down = self.descent.time_to_ground_s(np.full(distance_m.shape, float(height_m)))
            tau, a = self.approach_tau_s, self.approach_decel_mps2
            v_exp = np.minimum(g, 2.0 * a * tau)  # where sqrt(2 a d) meets d / τ
            t_approach = g / (2.0 * a) + tau * np.log(
                np.maximum(v_exp * tau / self.land_radius_m, 1.0)
            )
            fixed_s = t_approach + t_down
            if calm:  # the same every check: g and the height do not change
                self._calm_fixed_s[float(height_m)] = fixed_s
        p_w = self.power_w(air)
        joules = p_w * (t_cruise + self.turn_s) + self.hover_w * fixed_s
        return ReturnLeg(g, air, (1.0 + self.margin) * joules / 3600.0, p_w)


_NEIGHBOURS = np.array(
    [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx], dtype=np.intp
)  #: (8, 2) the 8 neighbours of a cell, (dy, dx)


def clear_cells(grid: CoverageGrid) -> NDArray[np.bool_]:
    """(ny, nx) cells whose centre and four corners are free: a path between the centres of
    two such neighbours keeps about half a cell from any obstacle or edge of Ω (a path
    through cells that are free only at the centre can graze an obstacle and stall)."""
    ok = grid.free.copy()
    h = 0.5 * grid.cell_size_m
    for sx in (-h, h):
        for sy in (-h, h):
            ok &= grid.territory.free_xy(grid.centers_x + sx, grid.centers_y + sy)
    return ok


class HomePaths:
    """The way home around obstacles: shortest 8-connected paths over the free cells.

    One distance field per drone (Dijkstra from its home cell over the ``free`` cells,
    :func:`clear_cells` in a mission; a diagonal step only where both side cells are free
    too, so a path never cuts an obstacle's corner). A drone heads for the neighbour cell c
    of its own minimising |p − c| + D(c), or straight home once that cell is within one
    diagonal of home; the distance home is that sum (≥ the straight line: the prediction
    stays on the safe side).

    Parameters
    ----------
    free
        (ny, nx) cells a path may use.
    origin_m, cell_m
        (2,) lower-left corner of the grid and the cell edge, m.
    home_m
        (n, 2) home points, m (inside Ω, outside obstacles).
    """

    def __init__(
        self,
        free: NDArray[np.bool_],
        origin_m: NDArray[np.float64],
        cell_m: float,
        home_m: NDArray[np.float64],
    ) -> None:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        ny, nx = free.shape
        self._shape, self._origin, self._cell = (ny, nx), np.asarray(origin_m), float(cell_m)
        self.home_m = np.asarray(home_m, dtype=np.float64)
        home_ij = self._cells(self.home_m)  # (n, 2) iy, ix
        node = free.copy()
        node[home_ij[:, 0], home_ij[:, 1]] = True
        rows, cols, w = [], [], []
        for dy, dx in _NEIGHBOURS:
            a = node[max(0, -dy) : ny - max(0, dy), max(0, -dx) : nx - max(0, dx)]
            b = node[max(0, dy) : ny - max(0, -dy), max(0, dx) : nx - max(0, -dx)]
            ok = a & b
            if dy and dx:  # no corner cutting: both side cells free too
                ok &= node[max(0, -dy) : ny - max(0, dy), max(0, dx) : nx - max(0, -dx)]
                ok &= node[max(0, dy) : ny - max(0, -dy), max(0, -dx) : nx - max(0, dx)]
            iy, ix = np.nonzero(ok)
            iy, ix = iy + max(0, -dy), ix + max(0, -dx)
            rows.append(iy * nx + ix)
            cols.append((iy + dy) * nx + ix + dx)
            w.append(np.full(iy.size, cell_m * np.hypot(dy, dx)))
        graph = coo_matrix(
            (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(ny * nx,) * 2
        ).tocsr()
        home_flat = home_ij[:, 0] * nx + home_ij[:, 1]
        #: (n, ny·nx) path length from each cell centre to the home cell's, m (inf: no path)
        self.field_m = np.atleast_2d(dijkstra(graph, indices=home_flat))

    def _cells(self, pos_m: NDArray[np.float64]) -> NDArray[np.intp]:
        ij = np.floor((pos_m - self._origin) / self._cell).astype(np.intp)[:, ::-1]
        return np.clip(ij, 0, np.array(self._shape) - 1)

    def route(self, pos_m: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(n,) distance home along the path, m, and the track to fly now, rad."""
        ny, nx = self._shape
        n = pos_m.shape[0]
        nb = self._cells(pos_m)[:, None, :] + _NEIGHBOURS[None]  # (n, 8, 2)
        inside = (nb >= 0).all(axis=2) & (nb[..., 0] < ny) & (nb[..., 1] < nx)
        flat = np.where(inside, nb[..., 0] * nx + nb[..., 1], 0)
        field = np.take_along_axis(self.field_m, flat, axis=1)
        field = np.where(inside, field, np.inf)
        centre = self._origin + (nb[..., ::-1] + 0.5) * self._cell  # (n, 8, 2) x, y
        cost = np.hypot(*(centre - pos_m[:, None, :]).transpose(2, 0, 1)) + field
        best = np.argmin(cost, axis=1)
        rows = np.arange(n)
        target = centre[rows, best]
        dist = cost[rows, best]
        near = field[rows, best] <= 1.5 * self._cell  # home is in sight: fly straight there
        d_home = self.home_m - pos_m
        straight = np.hypot(d_home[:, 0], d_home[:, 1])
        target = np.where((near | ~np.isfinite(dist))[:, None], self.home_m, target)
        dist = np.where(near | ~np.isfinite(dist), straight, dist)
        d = target - pos_m
        return dist, np.arctan2(d[:, 1], d[:, 0])


class Homing:
    """Which drones search, which fly home and land, and when the mission ends.

    Parameters
    ----------
    fleet
        The fleet (``battery_wh``, ``max_speed_mps``).
    energy
        The energy-to-home prediction.
    paths
        The way home from anywhere (its ``home_m``: the reported positions at t = 0), or
        a function that builds it when it is first needed.
    home_m
        (n, 2) the home points, m (``paths.home_m``).
    path_bound_m
        An upper bound on the path length home from anywhere less the straight distance,
        m (None: always ask the paths). While even a flight that long leaves every
        searching drone above its reserve, the check needs no path (:meth:`_clear_by_bound`).
    altitude_m
        Search altitude, m (the height the descent starts from).
    reserve
        ``mission.battery_reserve``, a fraction of ``battery_wh``.
    return_to_launch
        ``mission.return_to_launch``; False: drones search until their battery runs out.
    stop_at_coverage
        ``mission.stop_at_coverage`` (None: no coverage stop).
    land_radius_m
        Distance home below which the land command goes up, m.
    """

    def __init__(
        self,
        fleet: Fleet,
        energy: HomeEnergy,
        paths: HomePaths | Callable[[], HomePaths],
        altitude_m: float,
        *,
        reserve: float,
        return_to_launch: bool,
        stop_at_coverage: float | None,
        land_radius_m: float = LAND_RADIUS_M,
        home_m: NDArray[np.float64] | None = None,
        path_bound_m: float | None = None,
    ) -> None:
        n = fleet.n
        self.battery_wh = fleet.battery_wh.copy()
        self.reserve_wh = reserve * self.battery_wh  #: (n,) the reserve, Wh
        self.reserve = float(reserve)
        self.energy = energy
        self._paths = paths if isinstance(paths, HomePaths) else None
        self._build_paths = None if isinstance(paths, HomePaths) else paths
        if home_m is None and self._paths is not None:
            home_m = self._paths.home_m
        self.home_m = None if home_m is None else np.asarray(home_m, dtype=np.float64)
        self.path_bound_m = path_bound_m
        self.altitude_m = float(altitude_m)
        self.return_to_launch = bool(return_to_launch)
        self.stop_at_coverage = stop_at_coverage
        self.land_radius_m = float(land_radius_m)
        self.phase = np.full(n, SEARCHING, dtype=np.int8)  #: (n,) SEARCHING, RETURNING, ...
        self.end: str = "duration"  #: why the mission ended
        self._events: list[Event] = []
        self._n_search = self._n_up = n  # drones searching; not DOWN (a Python int each)
        self._next_check_s = -np.inf  # when the reserve check runs next
        self._route: tuple[Observation, NDArray[np.float64], NDArray[np.float64]] | None = None

    @classmethod
    def for_mission(
        cls,
        mission: Any,
        fleet: Fleet,
        grid: CoverageGrid,
        obs0: Observation,
        altitude_m: float,
        nav_sigma_m: float,
    ) -> Homing:
        """The unit of one mission: ``mission`` is its ``[mission]`` table (MissionConfig),
        ``grid`` its coverage grid (the free cells), ``obs0`` the launch observation."""
        from chaoswarm.core.airframes import load_airframe

        cache = {m: PowerModel.from_airframe(load_airframe(m)) for m in set(fleet.model)}
        land_radius_m = max(LAND_RADIUS_M, 3.0 * nav_sigma_m)
        energy = HomeEnergy(
            [cache[m] for m in fleet.model],
            fleet.max_speed_mps,
            fleet.max_turn_rate_radps,
            land_radius_m=land_radius_m,
        )
        home = np.array(obs0.pos_m, dtype=np.float64)

        def paths() -> HomePaths:
            return HomePaths(clear_cells(grid), grid.origin_m, grid.cell_size_m, home)

        # A shortest path visits a node (a free cell, or a home cell) at most once, each step
        # at most a diagonal; the drone is at most 1.5 diagonals from the first node's centre,
        # and that cell at most the grid's diagonal from home.
        diag_m = math.sqrt(2.0) * grid.cell_size_m
        bound_m = (grid.n_free + fleet.n + 1.5) * diag_m + math.hypot(grid.nx, grid.ny) * diag_m
        return cls(
            fleet, energy, paths, altitude_m,
            reserve=mission.battery_reserve, return_to_launch=mission.return_to_launch,
            stop_at_coverage=mission.stop_at_coverage,
            land_radius_m=land_radius_m, home_m=home, path_bound_m=bound_m,
        )  # fmt: skip

    @property
    def paths(self) -> HomePaths:
        """The way home (built on first use: a mission whose batteries never come near the
        reserve never needs it)."""
        if self._paths is None:
            assert self._build_paths is not None
            self._paths = self._build_paths()
        return self._paths

    # -- per tick ------------------------------------------------------------------------
    def ended(self, obs: Observation, true_coverage: float) -> bool:
        """Take in ``obs`` (returns, landings, losses); True when the mission is over."""
        self._update(obs)
        if self.stop_at_coverage is not None and true_coverage >= self.stop_at_coverage:
            self.end = "coverage"
            return True
        if self._n_up == 0:
            self.end = "battery"  # nobody searches, and nobody is still on the way down
            return True
        return False

    def planner_view(self, obs: Observation) -> Observation:
        """``obs`` with the drones that no longer search marked inactive."""
        if self._n_search == self.phase.size:
            return obs
        return dataclasses.replace(obs, active=obs.active & (self.phase == SEARCHING))

    def commands(self, obs: Observation, cmds: Commands) -> Commands:
        """The planner's ``cmds`` with the returning and landing drones' replaced."""
        if self._n_search == self._n_up:  # nobody returning or landing
            return cmds
        ret = self.phase == RETURNING
        landing = self.phase == LANDING
        d_m, track = self._home_vector(obs)
        leg = self.energy.leg(d_m, track, self._wind(obs), self.altitude_m)
        v_home = np.where(
            leg.ground_speed_mps > 0.0, leg.ground_speed_mps, self.energy.max_speed_mps
        )
        a = self.energy.approach_decel_mps2
        speed = np.minimum(np.minimum(v_home, d_m / APPROACH_TAU_S), np.sqrt(2.0 * a * d_m))
        heading = np.where(ret, track, np.where(landing, obs.heading_rad, cmds.heading_rad))
        return Commands(
            heading_rad=heading,
            speed_mps=np.where(ret, speed, np.where(landing, 0.0, cmds.speed_mps)),
            altitude_m=np.where(ret | landing, self.altitude_m, cmds.altitude_m),
            land=landing,
        )

    def _update(self, obs: Observation) -> None:
        """Phases from this observation: lost or landed drones, arrivals, new returns."""
        phase = self.phase
        if np.count_nonzero(obs.active) != self._n_up:
            phase[~obs.active] = DOWN  # landed, lost, crashed or empty
            self._recount()
        if not self.return_to_launch:
            return
        moving = self._n_up > self._n_search
        due = obs.t_s >= self._next_check_s and self._n_search > 0
        if not (due or moving):
            return
        if moving:
            d_m, track = self._home_vector(obs)
            slow = (d_m < self.land_radius_m) & (obs.speed_mps < LAND_MAX_SPEED_MPS)
            phase[(phase == RETURNING) & slow] = LANDING
        if due and not self._clear_by_bound(obs):
            d_m, track = self._home_vector(obs)
            self._check_reserve(obs, d_m, track)

    def _clear_by_bound(self, obs: Observation) -> bool:
        """True (and the next check scheduled) when no searching drone can have reached its
        reserve even flying home the longest way there is, in calm air (no wind estimate).

        Then the exact check would send nobody home, and the next check, scheduled from
        this smaller slack with the largest power the drones can draw, comes no later than
        the exact check's would: the tick a drone is sent home is the same.
        """
        if self.path_bound_m is None or self.home_m is None or obs.wind_est_mps is not None:
            return False
        pos = np.nan_to_num(np.asarray(obs.pos_m, dtype=np.float64), nan=0.0)
        d_home = self.home_m - pos
        d_ub = np.hypot(d_home[:, 0], d_home[:, 1]) + self.path_bound_m
        e = self.energy
        leg = e.leg(d_ub, np.zeros(d_ub.shape), None, self.altitude_m)
        # 1e-6: the bound leg's power is P(V_a) to a few ulps of the exact leg's P(|g u|)
        slack = self.battery_wh - obs.energy_wh - (1.0 + 1e-6) * leg.energy_wh - self.reserve_wh
        searching = self.phase == SEARCHING
        if not np.all(slack[searching] > 0.0):
            return False
        rate_whps = (
            e.bound_w + (1.0 + e.margin) * e.bound_w * e.max_speed_mps / leg.ground_speed_mps
        ) / 3600.0
        gap = float(np.min(0.5 * slack[searching] / rate_whps[searching], initial=CHECK_MAX_GAP_S))
        self._next_check_s = obs.t_s + gap
        return True

    def _recount(self) -> None:
        self._n_search = int(np.count_nonzero(self.phase == SEARCHING))
        self._n_up = int(np.count_nonzero(self.phase != DOWN))

    def _check_reserve(
        self, obs: Observation, d_m: NDArray[np.float64], track: NDArray[np.float64]
    ) -> None:
        """Send home the searching drones whose energy left less the energy home reached
        the reserve; schedule the next check.

        The next check comes after half the time the smallest slack s = left − E_home −
        reserve can last: s falls at most at (P_bound + (1 + m) P(V_air) v_max / g) / 3600
        Wh/s (the most the drone draws, plus E_home growing as fast as the drone can fly
        away), so no crossing is skipped; at most :data:`CHECK_MAX_GAP_S` apart.
        """
        phase = self.phase
        leg = self.energy.leg(d_m, track, self._wind(obs), self.altitude_m)
        left_wh = self.battery_wh - obs.energy_wh
        slack = left_wh - leg.energy_wh - self.reserve_wh
        go = (phase == SEARCHING) & (slack <= 0.0)
        for i in np.flatnonzero(go):  # a few events per mission
            detail = {
                "predicted_home_wh": round(float(leg.energy_wh[i]), 6),
                "energy_left_wh": round(float(left_wh[i]), 6),
                "distance_home_m": round(float(d_m[i]), 6),
            }
            self._events.append(Event(float(obs.t_s), "return", int(i), detail))
        phase[go] = RETURNING
        self._recount()
        e = self.energy
        with np.errstate(divide="ignore", invalid="ignore"):
            away = (1.0 + e.margin) * leg.power_w * e.max_speed_mps / leg.ground_speed_mps
            rate_whps = (e.bound_w + away) / 3600.0
            last = np.where(phase == SEARCHING, 0.5 * slack / rate_whps, np.inf)
        gap = float(np.min(last, initial=CHECK_MAX_GAP_S))
        self._next_check_s = obs.t_s + (gap if np.isfinite(gap) and gap > 0.0 else 0.0)

    def _home_vector(self, obs: Observation) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(n,) distance and track home from the reported positions, m and rad (once per
        observation: the phase update and the commands share it)."""
        if self._route is None or self._route[0] is not obs:
            pos = np.nan_to_num(np.asarray(obs.pos_m, dtype=np.float64), nan=0.0)
            self._route = (obs, *self.paths.route(pos))
        return self._route[1], self._route[2]

    @staticmethod
    def _wind(obs: Observation) -> NDArray[np.float64] | None:
        w = obs.wind_est_mps
        return None if w is None else np.asarray(w, dtype=np.float64)

    # -- at the end ----------------------------------------------------------------------
    def drain_events(self) -> list[Event]:
        """The ``return`` events since the last call."""
        out, self._events = self._events, []
        return out

    def summary(self, obs: Observation, events: Sequence[Event]) -> dict[str, Any]:
        """The result figures: why the mission ended, returns, energy left, the settings."""
        landed = {e.drone for e in events if e.kind == "landed"}
        empty = sum(1 for e in events if e.kind == "battery_empty")
        left = np.maximum(self.battery_wh - obs.energy_wh, 0.0)
        return {
            "mission_end": self.end,
            "drones_returned": len(landed),
            "depleted_in_air": int(empty),
            "energy_left_wh": float(left.sum()),
            "battery_reserve": self.reserve,
            "battery_reserve_wh": float(self.reserve_wh.sum()),
            "return_to_launch": self.return_to_launch,
            "stop_at_coverage": self.stop_at_coverage,
        }
