"""The grid plant: kinematic drones over Ω with turn-rate and speed limits and energy use.

Each tick (``step(commands, dt_s)``), vectorised over drones:

1. Heading turns toward the commanded heading along the shorter arc, by at most
   ``fleet.max_turn_rate_radps · dt``.
2. Speed is ``clip(commanded, 0, fleet.max_speed_mps)`` (instantaneous: no acceleration).
3. The drone moves ``speed · dt`` along its new heading. A move is allowed when the whole
   segment lies inside Ω and clear of every obstacle (segment test, so a long step cannot
   tunnel through a thin obstacle or a corner of Ω) and the end point is free.
   A blocked move is a *contact*: the drone then tries to slide along one axis component of
   the move (the larger component first, then the other); if both are blocked it stays put
   (a *stall*). Contacts and stalls are counted per drone. The heading state keeps the
   turned heading (the vehicle's own heading); the reported speed is the actual ground speed.
4. Electrical energy P(v)·dt is integrated per drone, P the Zeng et al. power model at the
   actual ground speed (no wind on the grid: airspeed = ground speed; a drone pressed
   against a wall hovers). When a drone's remaining energy runs out within the step it flies
   only the part of the step it can afford, then lands: ``active`` becomes False, speed 0,
   energy used = battery, altitude 0, and a battery-empty event ``(t_s, drone)`` is logged.

Altitude commands are ignored: the grid is 2-D; airborne drones are at ``altitude_m``.

Cost: the exact segment test (shapely) runs only where a conservative clearance bound
cannot decide: a :class:`ClearanceRaster` lower bound on the distance to ∂Ω and the
obstacles, then the exact distance of the start point; a move shorter than the bound is
free. The bounds never accept a move the exact test would refuse, so results are
unchanged (``tests/test_speedups.py``). The energy check skips the per-drone flight time
while every drone can afford a whole step at an upper bound of its power.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import shapely
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import Territory
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.plant import Commands, Event, Observation, PlantSpec, Truth
from chaoswarm.plants.energy import PowerModel

_TWO_PI = 2.0 * math.pi


def wrap_angle_rad(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap angles to [-π, π)."""
    return (np.asarray(a) + math.pi) % _TWO_PI - math.pi


class GridPlant:
    """Kinematic plant over a :class:`Territory` for the drones of a :class:`Fleet`.

    Parameters
    ----------
    territory
        Ω with its obstacles.
    fleet
        Per-drone limits (``max_speed_mps``, ``max_turn_rate_radps``, ``battery_wh``).
    start_pos_m
        (n, 2) start positions, metres; each must be free (inside Ω, outside obstacles).
    start_heading_rad
        (n,) start headings, ENU math angle.
    altitude_m
        Flight altitude of every airborne drone, metres (> 0).
    power_models
        Either one :class:`PowerModel` per drone (length n), or a mapping from airframe
        name (``fleet.model[i]``) to its model; ``None`` builds each from
        :func:`chaoswarm.core.airframes.load_airframe`.
    start_speed_mps
        (n,) speed reported before the first step; default 0.
    start_t_s
        Mission time at construction, seconds.

    Raises
    ------
    ScenarioError
        On a start position that is not free, shapes that do not match the fleet, a
        non-positive altitude, or a model without a power model.
    """

    name = "grid"

    def __init__(
        self,
        territory: Territory,
        fleet: Fleet,
        start_pos_m: NDArray[np.float64],
        start_heading_rad: NDArray[np.float64],
        altitude_m: float,
        power_models: Sequence[PowerModel] | Mapping[str, PowerModel] | None = None,
        *,
        start_speed_mps: NDArray[np.float64] | None = None,
        start_t_s: float = 0.0,
    ) -> None:
        n = fleet.n
        pos = np.array(start_pos_m, dtype=np.float64)
        if pos.shape != (n, 2) or not np.all(np.isfinite(pos)):
            raise ScenarioError("fleet.start_pos_m", pos.tolist(), f"{n} finite [x, y] points")
        free = territory.free_xy(pos[:, 0], pos[:, 1])
        if not np.all(free):
            i = int(np.flatnonzero(~free)[0])
            raise ScenarioError(
                f"fleet.start_pos_m[{i}]", pos[i].tolist(), "a point inside Ω, outside obstacles"
            )
        heading = np.array(start_heading_rad, dtype=np.float64).reshape(-1)
        if heading.shape != (n,) or not np.all(np.isfinite(heading)):
            raise ScenarioError("fleet.start_heading_rad", heading.tolist(), f"{n} finite angles")
        if not (math.isfinite(altitude_m) and altitude_m > 0.0):
            raise ScenarioError("mission.altitude_m", altitude_m, "a number > 0")

        self.territory = territory
        self.fleet = fleet
        self.altitude_m = float(altitude_m)
        models = self._resolve_power_models(fleet, power_models)
        col = lambda f: np.array([getattr(m, f) for m in models], dtype=np.float64)
        self._p0_w = col("p0_w")
        self._pi_w = col("pi_w")
        self._u_tip_mps = col("u_tip_mps")
        self._v0_mps = col("v0_mps")
        self._parasite = col("parasite_coeff_w_per_mps3")
        self._efficiency = col("efficiency")
        self.power_models: tuple[PowerModel, ...] = tuple(models)

        self._t_s = float(start_t_s)
        self._pos_m = pos
        self._heading_rad = wrap_angle_rad(heading)
        self._speed_mps = (
            np.zeros(n)
            if start_speed_mps is None
            else np.clip(np.asarray(start_speed_mps, dtype=np.float64), 0.0, fleet.max_speed_mps)
        )
        self._vel_mps = np.zeros((n, 2))
        self._active = np.ones(n, dtype=bool)
        self._energy_wh = np.zeros(n)
        self._distance_m = np.zeros(n)
        self._contacts = np.zeros(n, dtype=np.int64)
        self._stalls = np.zeros(n, dtype=np.int64)
        self._events: list[tuple[float, int]] = []
        self._n_drained = 0
        # Obstacles as arrays for the vectorised segment test.
        self._obs_c = np.asarray(territory.obstacles.center_m, dtype=np.float64).reshape(-1, 2)
        self._obs_r = np.asarray(territory.obstacles.radius_m, dtype=np.float64).reshape(-1)
        self._clearance = ClearanceRaster(territory)
        # Power-model constants hoisted out of the per-tick evaluation (same arithmetic).
        self._two_v0_sq = 2.0 * self._v0_mps**2
        self._u_tip_sq = self._u_tip_mps**2
        # An upper bound on the electrical power at any speed the plant can fly, W: while
        # every drone has the energy for a whole step at this power, no drone can run out
        # within the step, and the per-drone flight-time computation is skipped.
        grid_v = np.linspace(0.0, 1.0, 257)[:, None] * fleet.max_speed_mps[None, :]
        self._p_bound_w = 2.0 * np.max(self._electric_power_w(grid_v), axis=0) + 1.0

    @classmethod
    def from_spec(cls, spec: PlantSpec) -> GridPlant:
        """The plant for a prepared mission; power models from each drone's airframe."""
        return cls(
            spec.area,
            spec.fleet,
            spec.start_pos_m,
            spec.start_heading_rad,
            spec.altitude_m,
        )

    @staticmethod
    def _resolve_power_models(
        fleet: Fleet, power_models: Sequence[PowerModel] | Mapping[str, PowerModel] | None
    ) -> list[PowerModel]:
        if power_models is None:
            from chaoswarm.core.airframes import load_airframe

            cache = {m: PowerModel.from_airframe(load_airframe(m)) for m in set(fleet.model)}
            return [cache[m] for m in fleet.model]
        if isinstance(power_models, Mapping):
            missing = sorted(set(fleet.model) - set(power_models))
            if missing:
                raise ScenarioError(
                    "fleet.model",
                    missing[0],
                    "a model with a power model: " + ", ".join(power_models),
                )
            return [power_models[m] for m in fleet.model]
        models = list(power_models)
        if len(models) != fleet.n:
            raise ScenarioError(
                "power_models", len(models), f"one power model per drone ({fleet.n})"
            )
        return models

    # --- Plant protocol ---------------------------------------------------------------
    @property
    def n_drones(self) -> int:
        return self.fleet.n

    def observe(self) -> Observation:
        """Reported = true state on the grid; every active drone reports."""
        return Observation(
            t_s=self._t_s,
            pos_m=self._pos_m.copy(),
            heading_rad=self._heading_rad.copy(),
            speed_mps=self._speed_mps.copy(),
            active=self._active.copy(),
            reporting=self._active.copy(),
            energy_wh=self._energy_wh.copy(),
        )

    def step(self, commands: Commands, dt_s: float) -> Observation:
        """Advance ``dt_s`` seconds under ``commands``; return the new observation."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a finite number > 0, got {dt_s!r}")
        n = self.n_drones
        cmd_heading = np.asarray(commands.heading_rad, dtype=np.float64).reshape(-1)
        cmd_speed = np.asarray(commands.speed_mps, dtype=np.float64).reshape(-1)
        if cmd_heading.shape != (n,) or cmd_speed.shape != (n,):
            raise ValueError(f"commands must have shape ({n},)")
        act = self._active
        all_act = np.count_nonzero(act) == n
        h_act, v_act = (cmd_heading, cmd_speed) if all_act else (cmd_heading[act], cmd_speed[act])
        if not (
            np.count_nonzero(np.isfinite(h_act)) == h_act.size
            and np.count_nonzero(np.isfinite(v_act)) == v_act.size
        ):
            raise SimulationFailure("non-finite heading or speed command for an active drone")

        # 1. Turn along the shorter arc, rate-limited (maximum/minimum: np.clip's values).
        lim = self.fleet.max_turn_rate_radps * dt_s
        turn = np.minimum(np.maximum(wrap_angle_rad(cmd_heading - self._heading_rad), -lim), lim)
        heading = wrap_angle_rad(self._heading_rad + turn)
        if not all_act:
            heading = np.where(act, heading, self._heading_rad)

        # 2. Speed limit.
        speed = np.minimum(np.maximum(cmd_speed, 0.0), self.fleet.max_speed_mps)
        if not all_act:
            speed = np.where(act, speed, 0.0)

        # 3. Time each drone can still fly in this step on its remaining energy.
        remaining_wh = np.maximum(self.fleet.battery_wh - self._energy_wh, 0.0)
        if all_act and np.count_nonzero(3600.0 * remaining_wh >= dt_s * self._p_bound_w) == n:
            # Every drone can afford the whole step even at the power bound: t_fly = dt
            # exactly as min(dt, 3600·E/P) would give, without evaluating P.
            t_fly = np.full(n, dt_s)
            runs_out = None
        else:
            p_cmd_w = self._electric_power_w(speed)
            t_fly = np.where(act, np.minimum(dt_s, 3600.0 * remaining_wh / p_cmd_w), 0.0)
            runs_out = act & (t_fly < dt_s)

        # 4. Move with boundary/obstacle handling.
        step_len = speed * t_fly
        delta = np.empty((n, 2))
        delta[:, 0] = step_len * np.cos(heading)
        delta[:, 1] = step_len * np.sin(heading)
        moved = self._resolve_moves(delta, act)
        disp = moved - self._pos_m
        dist = np.hypot(disp[:, 0], disp[:, 1])
        ground_speed = np.divide(dist, t_fly, out=np.zeros(n), where=t_fly > 0.0)

        # 5. Energy at the speed actually flown.
        used_wh = self._electric_power_w(ground_speed) * t_fly / 3600.0
        if all_act:
            energy = self._energy_wh + used_wh
            empty = energy >= self.fleet.battery_wh
            if runs_out is not None:
                empty |= runs_out
        else:
            energy = np.where(act, self._energy_wh + used_wh, self._energy_wh)
            empty = act & (runs_out | (energy >= self.fleet.battery_wh))
        n_empty = np.count_nonzero(empty)
        if n_empty:
            # A landing drone has used its whole battery by definition (see the module docstring).
            energy = np.where(empty, self.fleet.battery_wh, energy)
            for i in np.flatnonzero(empty):  # a few events per mission, not per tick
                self._events.append((self._t_s + float(t_fly[i]), int(i)))

        self._pos_m = moved
        self._heading_rad = heading
        self._distance_m = self._distance_m + dist
        self._energy_wh = energy
        if all_act:
            self._vel_mps = disp / dt_s
        else:
            self._vel_mps = np.where(act[:, None], disp / dt_s, 0.0)
        if n_empty or not all_act:
            self._active = act & ~empty
            self._speed_mps = np.where(self._active, ground_speed, 0.0)
        else:
            self._speed_mps = ground_speed
        self._t_s += dt_s
        return self.observe()

    def truth(self) -> Truth:
        """True state; airborne drones at ``altitude_m``, landed ones at 0."""
        n = self.n_drones
        pos = np.empty((n, 3))
        pos[:, :2] = self._pos_m
        pos[:, 2] = np.where(self._active, self.altitude_m, 0.0)
        vel = np.zeros((n, 3))
        vel[:, :2] = self._vel_mps
        return Truth(pos_m=pos, vel_mps=vel, active=self._active.copy())

    @property
    def observes_truth(self) -> bool:
        """The grid plant reports exact positions: observation and truth are one."""
        return True

    @property
    def nav_sigma_m(self) -> float:
        """Exact positions: no navigation error."""
        return 0.0

    def series(self) -> dict[str, NDArray[np.float64]]:
        """No plant series beyond the mission's own."""
        return {}

    def extra_metrics(self) -> dict[str, float]:
        """Totals over the fleet: boundary/obstacle contacts, stalls, battery-empty landings."""
        return {
            "contacts": float(self._contacts.sum()),
            "stalls": float(self._stalls.sum()),
            "battery_empty": float(len(self._events)),
        }

    def drain_events(self) -> list[Event]:
        """Battery-empty landings since the last call, as mission events."""
        new = self._events[self._n_drained :]
        self._n_drained = len(self._events)
        return [Event(t, "battery_empty", d) for t, d in new]

    def close(self) -> None:
        """Nothing to release."""

    # --- extra read-only state --------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Mission time, seconds."""
        return self._t_s

    @property
    def energy_wh(self) -> NDArray[np.float64]:
        """(n,) electrical energy used so far, Wh."""
        return self._energy_wh.copy()

    @property
    def distance_m(self) -> NDArray[np.float64]:
        """(n,) horizontal distance flown, metres."""
        return self._distance_m.copy()

    @property
    def contacts(self) -> NDArray[np.int64]:
        """(n,) steps whose straight move was blocked by Ω's boundary or an obstacle."""
        return self._contacts.copy()

    @property
    def stalls(self) -> NDArray[np.int64]:
        """(n,) blocked steps where no sliding move was possible either (drone stayed put)."""
        return self._stalls.copy()

    @property
    def battery_events(self) -> list[tuple[float, int]]:
        """Battery-empty landings as (t_s, drone index), in time order per step."""
        return list(self._events)

    # --- internals --------------------------------------------------------------------
    def _electric_power_w(self, speed_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Electrical power at ``speed_mps`` (n,) or (k, n), W: shaft power / efficiency.

        The same operations as :func:`chaoswarm.plants.energy.shaft_power_w` in the same order
        (so bit-identical), with the per-airframe constants 2·v0² and U_tip² precomputed.
        """
        v = np.abs(speed_mps)
        v2 = v**2
        x = v2 / self._two_v0_sq
        induced_ratio = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
        profile = self._p0_w * (1.0 + 3.0 * v2 / self._u_tip_sq)
        p = profile + self._pi_w * induced_ratio + self._parasite * v**3
        return p / self._efficiency

    def _segments_free(
        self, start: NDArray[np.float64], end: NDArray[np.float64], *, point_stage: bool = True
    ) -> NDArray[np.bool_]:
        """(k,) True where the segment start→end lies in Ω, clear of obstacles, end free.

        A segment that starts well inside (its length below the start point's clearance
        to ∂Ω and to every obstacle) is free without the exact test; the exact test runs
        on the rest only. The shortcut never says "free" where the exact test would not.
        ``point_stage=False`` skips the exact point clearance (slides along a wall, whose
        start is closer to the wall than the slide is long, would only fail it).
        """
        k = start.shape[0]
        if k == 0:
            return np.zeros(0, dtype=bool)
        d = end - start
        length = np.hypot(d[:, 0], d[:, 1])
        ok = self._clearance.clear_m(start) > length
        if np.count_nonzero(ok) == k:
            return ok
        # Second stage: the exact clearance of the start point (shapely distance to ∂Ω,
        # analytic for the circles), then the full segment test only where even that fails.
        rest = np.flatnonzero(~ok)
        if point_stage:
            ok[rest] = self._clearance.exact_clear_m(start[rest]) > length[rest]
            if np.count_nonzero(ok) == k:
                return ok
            rest = np.flatnonzero(~ok)
        ok[rest] = self._segments_free_exact(start[rest], end[rest])
        return ok

    def _segments_free_exact(
        self, start: NDArray[np.float64], end: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """The exact segment test: shapely containment of the segment and end point, obstacles.

        The same predicates as ``free_xy(end) & contains(Ω, segment) & clear of every
        obstacle``, evaluated cheapest first and the shapely segment test only where the
        others pass (a blocked move usually ends outside Ω or in an obstacle).
        """
        x, y = end[:, 0], end[:, 1]
        ok = shapely.contains_xy(self.territory.polygon, x, y)
        if self._obs_r.size:
            # Obstacles.contains_xy's test, (x − cx)² + (y − cy)² ≤ r², for all obstacles at once.
            ox, oy = self._obs_c[:, 0], self._obs_c[:, 1]
            inside = (x[:, None] - ox) ** 2 + (y[:, None] - oy) ** 2 <= self._obs_r * self._obs_r
            ok &= ~np.logical_or.reduce(inside, axis=1)
            d = end - start  # (k, 2)
            rel = self._obs_c[None, :, :] - start[:, None, :]  # (k, m, 2)
            dd = np.maximum(np.add.reduce(d * d, axis=1), 1e-300)[:, None]
            t = np.minimum(np.maximum(np.einsum("kmi,ki->km", rel, d) / dd, 0.0), 1.0)
            closest = start[:, None, :] + t[..., None] * d[:, None, :]
            dist2 = np.add.reduce((closest - self._obs_c[None, :, :]) ** 2, axis=-1)
            ok &= np.logical_and.reduce(dist2 > self._obs_r[None, :] ** 2, axis=1)
        idx = np.flatnonzero(ok)
        if idx.size:
            seg = np.empty((idx.size, 2, 2))
            seg[:, 0] = start[idx]
            seg[:, 1] = end[idx]
            ok[idx] = shapely.contains(self.territory.polygon, shapely.linestrings(seg))
        return ok

    def _resolve_moves(
        self, delta: NDArray[np.float64], act: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        """New positions after the straight move or a slide; counts contacts and stalls."""
        pos = self._pos_m
        moving = act & (np.add.reduce(np.abs(delta), axis=1) > 0.0)
        n_moving = np.count_nonzero(moving)
        if n_moving == pos.shape[0]:  # the common tick: everyone moves
            ok = self._segments_free(pos, pos + delta)
            if np.count_nonzero(ok) == ok.size:
                return pos + delta
            idx = np.arange(pos.shape[0])
        else:
            idx = np.flatnonzero(moving)
            ok = self._segments_free(pos[idx], pos[idx] + delta[idx])
        new = pos.copy()
        new[idx[ok]] = pos[idx[ok]] + delta[idx[ok]]
        blocked = idx[~ok]
        if blocked.size == 0:
            return new
        self._contacts[blocked] += 1
        # Slide: the larger axis component first, then the other. Both slides of every
        # blocked drone are tested in one exact call (the tests are pure predicates, so
        # testing the second slide where the first succeeds changes nothing); near a wall
        # the clearance shortcuts would only fail, so they are skipped.
        d = delta[blocked]  # (b, 2)
        b = blocked.size
        big = np.argmax(np.abs(d), axis=1)  # 0 = x, 1 = y (ties: x)
        rows = np.arange(b)
        slides = np.zeros((2, b, 2))
        slides[0, rows, big] = d[rows, big]
        slides[1, rows, 1 - big] = d[rows, 1 - big]
        nonzero = np.add.reduce(np.abs(slides), axis=2) > 0.0  # (2, b)
        start = pos[blocked]
        ok_s = np.zeros((2, b), dtype=bool)
        k = np.flatnonzero(nonzero.ravel())
        if k.size:
            s2 = slides.reshape(-1, 2)[k]
            p2 = start[k % b]
            ok_s.ravel()[k] = self._segments_free_exact(p2, p2 + s2)
        unresolved = np.ones(b, dtype=bool)
        for attempt in (0, 1):
            good = np.flatnonzero(unresolved & ok_s[attempt])
            new[blocked[good]] = start[good] + slides[attempt, good]
            unresolved[good] = False
        self._stalls[blocked[unresolved]] += 1
        return new


#: Safety margin of the clearance shortcut, metres: far above float rounding at any
#: territory size, far below anything a drone can resolve.
_CLEARANCE_MARGIN_M = 1e-6
#: Raster cells along the territory's longer side for the clearance shortcut.
_CLEARANCE_CELLS = 128
#: Rings with at most this many edges are measured in numpy (cheaper than GEOS there).
_NUMPY_RING_EDGES_MAX = 64


def _distance_to_rings(
    polygon: shapely.Polygon, x: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(k,) distance of points (x, y) to the polygon's rings (outer and holes), metres."""
    rings = [np.asarray(polygon.exterior.coords)] + [
        np.asarray(r.coords) for r in polygon.interiors
    ]
    a = np.concatenate([r[:-1] for r in rings])  # (S, 2) edge starts
    if a.shape[0] > _NUMPY_RING_EDGES_MAX:
        return shapely.distance(polygon.boundary, shapely.points(x, y))
    e = np.concatenate([r[1:] for r in rings]) - a  # (S, 2) edge vectors
    ee = np.maximum(np.einsum("si,si->s", e, e), 1e-300)
    best = np.full(x.shape, np.inf)
    for (ax, ay), (ex, ey), l2 in zip(a, e, ee, strict=True):
        rx, ry = x - ax, y - ay
        t = np.clip((rx * ex + ry * ey) / l2, 0.0, 1.0)
        dx, dy = rx - t * ex, ry - t * ey
        np.minimum(best, dx * dx + dy * dy, out=best)
    return np.sqrt(best)


class ClearanceRaster:
    """A conservative lower bound on the free clearance around any point of Ω.

    The territory's bounding box is cut into square cells of side h (``cells`` along the
    longer side). For a cell with centre c inside Ω, the stored value is

        min(d(c, ∂Ω), min_k(|c − c_k| − r_k)) − h/√2 − margin

    (∂Ω includes the holes' rings; c_k, r_k the obstacles); cells whose centre is outside
    Ω store −∞. Every point p of the cell is within h/√2 of c, so a segment from p no
    longer than the value lies strictly inside Ω and strictly outside every obstacle.
    """

    def __init__(self, territory: Territory, cells: int = _CLEARANCE_CELLS) -> None:
        x0, y0, x1, y1 = territory.bounds_m
        h = max(x1 - x0, y1 - y0) / cells
        nx = max(1, math.ceil((x1 - x0) / h))
        ny = max(1, math.ceil((y1 - y0) / h))
        cx, cy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * h, y0 + (np.arange(ny) + 0.5) * h)
        cx, cy = cx.ravel(), cy.ravel()
        inside = shapely.contains_xy(territory.polygon, cx, cy)
        clear = np.full(cx.shape, -np.inf)
        if inside.any():
            px, py = cx[inside], cy[inside]
            d = _distance_to_rings(territory.polygon, px, py)
            obs = territory.obstacles
            for (ox, oy), r in zip(obs.center_m, obs.radius_m, strict=True):
                d = np.minimum(d, np.hypot(px - ox, py - oy) - r)
            clear[inside] = d - h * math.sqrt(0.5) - _CLEARANCE_MARGIN_M
        self.territory = territory
        self._rings = territory.polygon.boundary
        obs = territory.obstacles
        self._obs_x = np.asarray(obs.center_m, dtype=np.float64).reshape(-1, 2)[:, 0].copy()
        self._obs_y = np.asarray(obs.center_m, dtype=np.float64).reshape(-1, 2)[:, 1].copy()
        self._obs_r = np.asarray(obs.radius_m, dtype=np.float64).reshape(-1)
        self.cell_m = h
        self.origin_m = np.array([x0, y0])
        self.nx, self.ny = nx, ny
        self._hi = np.array([nx - 1, ny - 1], dtype=np.intp)
        self.values_m = clear.reshape(ny, nx)
        self._flat = clear

    def clear_m(self, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k,) guaranteed clearance at each (k, 2) position, metres (−∞: unknown)."""
        ij = np.floor((pos_m - self.origin_m) / self.cell_m).astype(np.intp)
        np.maximum(ij, 0, out=ij)
        np.minimum(ij, self._hi, out=ij)
        return self._flat[ij[:, 1] * self.nx + ij[:, 0]]

    def exact_clear_m(self, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k,) clearance of each (k, 2) position to ∂Ω and the obstacles minus the margin, metres.

        −∞ for a position outside Ω. Costs a shapely distance per point: the second
        stage, for the few positions whose raster bound is too coarse.
        """
        x, y = pos_m[:, 0], pos_m[:, 1]
        d = shapely.distance(self._rings, shapely.points(pos_m))
        if self._obs_r.size:
            to_obs = np.hypot(x[:, None] - self._obs_x, y[:, None] - self._obs_y) - self._obs_r
            d = np.minimum(d, np.minimum.reduce(to_obs, axis=1))
        d -= _CLEARANCE_MARGIN_M
        d[~shapely.contains_xy(self.territory.polygon, x, y)] = -np.inf
        return d
