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

Faults (``[[faults]]``, as on the physics plant): a drone loss switches the drone off at the
first step starting at or after ``at_s`` (inactive and silent, an event ``drone_loss``). The
grid has no receiver or links, so a GNSS dropout and a link blackout are modelled by their
effect on the swarm: no report arrives (``reporting`` False) from that drone, or from every
drone, for steps starting in [from_s, to_s); the drones fly on (events ``gnss_dropout`` and
``link_blackout`` at ``from_s``).

Landing (``Commands.land``): a drone told to land stops where it is (speed 0, so it draws
hover power P(0)), descends by :data:`chaoswarm.core.plant.DESCENT` (1.5 m/s, then
0.5 m/s below 3 m) and, at the touchdown instant within the step, becomes inactive with an
event ``landed`` (``touchdown_mps`` = the profile's slow speed, ``distance_from_launch_m``).
A land command is latched: the descent goes on whatever later commands say.

Cost: moves are resolved by :class:`chaoswarm.plants.moves.MoveResolver` (exact segment
test only where a conservative clearance bound cannot decide). The energy check skips the
per-drone flight time while every drone can afford a whole step at an upper bound of its
power (:class:`chaoswarm.plants.energy.FleetPower`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import Territory
from chaoswarm.core.angles import wrap_angle
from chaoswarm.core.config import (
    DroneLoss,
    FaultConfig,
    GnssDropout,
    LinkBlackout,
    check_fault_drones,
)
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.plant import DESCENT, Commands, Event, Observation, PlantSpec, Truth
from chaoswarm.plants.energy import FleetPower, PowerModel
from chaoswarm.plants.moves import MoveResolver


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
        faults: Sequence[FaultConfig] = (),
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
        self.power_models: tuple[PowerModel, ...] = tuple(models)
        self._power = FleetPower(models, fleet.max_speed_mps)

        self._t_s = float(start_t_s)
        self._pos_m = pos
        self._heading_rad = wrap_angle(heading)
        self._speed_mps = (
            np.zeros(n)
            if start_speed_mps is None
            else np.clip(np.asarray(start_speed_mps, dtype=np.float64), 0.0, fleet.max_speed_mps)
        )
        self._vel_mps = np.zeros((n, 2))
        self._active = np.ones(n, dtype=bool)
        self._energy_wh = np.zeros(n)
        self._distance_m = np.zeros(n)
        self._events: list[tuple[float, int]] = []
        self._n_drained = 0
        self._moves = MoveResolver(territory, n)
        self._start_m = pos.copy()
        self._height_m = np.full(n, self.altitude_m)  #: (n,) height above ground, m
        self._landing = np.zeros(n, dtype=bool)  #: (n,) descending on a land command
        self._landed: list[Event] = []
        self._faults = GridFaults(faults, n)

    @classmethod
    def from_spec(cls, spec: PlantSpec) -> GridPlant:
        """The plant for a prepared mission; power models from each drone's airframe."""
        return cls(
            spec.area,
            spec.fleet,
            spec.start_pos_m,
            spec.start_heading_rad,
            spec.altitude_m,
            faults=spec.faults,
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
            reporting=self._active & self._faults.reporting(self._t_s),
            energy_wh=self._energy_wh.copy(),
        )

    def step(self, commands: Commands, dt_s: float) -> Observation:
        """Advance ``dt_s`` seconds under ``commands``; return the new observation."""
        cmd_heading, cmd_speed = self._checked_commands(commands, dt_s)
        n = self.n_drones
        lost = self._faults.lost_by(self._t_s, self._active)
        if lost is not None:  # switched off: no landing, no energy, no report
            self._active = self._active & ~lost
            self._speed_mps = np.where(lost, 0.0, self._speed_mps)
            self._height_m = np.where(lost, 0.0, self._height_m)
        act = self._active
        all_act = np.count_nonzero(act) == n

        # 1. Turn along the shorter arc, rate-limited (maximum/minimum: np.clip's values).
        lim = self.fleet.max_turn_rate_radps * dt_s
        turn = np.minimum(np.maximum(wrap_angle(cmd_heading - self._heading_rad), -lim), lim)
        heading = wrap_angle(self._heading_rad + turn)
        if not all_act:
            heading = np.where(act, heading, self._heading_rad)

        # 2. Speed limit.
        speed = np.minimum(np.maximum(cmd_speed, 0.0), self.fleet.max_speed_mps)
        if not all_act:
            speed = np.where(act, speed, 0.0)

        landing = self._latch_landing(commands.land, act)
        if landing is not None:  # a landing drone hovers down where it is
            speed = np.where(landing, 0.0, speed)

        # 3. Time each drone can still fly in this step on its remaining energy.
        t_fly, runs_out = self._flight_time(speed, act, all_act, dt_s)
        if landing is not None:  # ... and a landing drone flies only until touchdown
            t_down = np.where(landing, DESCENT.time_to_ground_s(self._height_m), np.inf)
            t_fly = np.minimum(t_fly, t_down)

        # 4. Move with boundary/obstacle handling.
        step_len = speed * t_fly
        delta = np.empty((n, 2))
        delta[:, 0] = step_len * np.cos(heading)
        delta[:, 1] = step_len * np.sin(heading)
        moved = self._moves.resolve(self._pos_m, delta, act)
        disp = moved - self._pos_m
        dist = np.hypot(disp[:, 0], disp[:, 1])
        ground_speed = np.divide(dist, t_fly, out=np.zeros(n), where=t_fly > 0.0)

        # 5. Energy at the speed actually flown.
        empty = self._use_energy(ground_speed, t_fly, runs_out, act, all_act)
        if landing is not None:
            empty = empty | self._descend(landing, t_fly, t_down, empty)
        n_empty = np.count_nonzero(empty)

        self._pos_m = moved
        self._heading_rad = heading
        self._distance_m = self._distance_m + dist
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

    def _latch_landing(
        self, land: NDArray[np.bool_] | None, act: NDArray[np.bool_]
    ) -> NDArray[np.bool_] | None:
        """(n,) drones descending this step (a land command is latched); None: nobody."""
        if land is not None:
            self._landing |= np.asarray(land, dtype=bool).reshape(-1) & act
        if not self._landing.any():
            return None
        return self._landing & act

    def _descend(
        self,
        landing: NDArray[np.bool_],
        t_fly: NDArray[np.float64],
        t_down: NDArray[np.float64],
        empty: NDArray[np.bool_],
    ) -> NDArray[np.bool_]:
        """Lower the landing drones by the step's flight time; (n,) who touched down.

        A drone whose battery ran out on the way down is a battery-empty drone, not a landing.
        """
        self._height_m = np.where(
            landing, DESCENT.height_after(self._height_m, t_fly), self._height_m
        )
        down = landing & (t_down <= t_fly) & ~empty
        for i in np.flatnonzero(down):
            d = float(np.hypot(*(self._pos_m[i] - self._start_m[i])))
            detail = {"touchdown_mps": DESCENT.slow_mps, "distance_from_launch_m": round(d, 6)}
            self._landed.append(Event(self._t_s + float(t_down[i]), "landed", int(i), detail))
        self._landing &= ~(down | empty)
        self._height_m[down | empty] = 0.0
        return down

    def _checked_commands(
        self, commands: Commands, dt_s: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(n,) commanded headings and speeds; raises on a bad dt or a non-finite command."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a finite number > 0, got {dt_s!r}")
        n = self.n_drones
        cmd_heading = np.asarray(commands.heading_rad, dtype=np.float64).reshape(-1)
        cmd_speed = np.asarray(commands.speed_mps, dtype=np.float64).reshape(-1)
        if cmd_heading.shape != (n,) or cmd_speed.shape != (n,):
            raise ValueError(f"commands must have shape ({n},)")
        act = self._active
        if np.count_nonzero(act) == n:
            h_act, v_act = cmd_heading, cmd_speed
        else:
            h_act, v_act = cmd_heading[act], cmd_speed[act]
        if not (
            np.count_nonzero(np.isfinite(h_act)) == h_act.size
            and np.count_nonzero(np.isfinite(v_act)) == v_act.size
        ):
            raise SimulationFailure("non-finite heading or speed command for an active drone")
        return cmd_heading, cmd_speed

    def _flight_time(
        self, speed: NDArray[np.float64], act: NDArray[np.bool_], all_act: bool, dt_s: float
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_] | None]:
        """(n,) time each drone can fly in this step, s, and who runs out (None: nobody can)."""
        n = self.n_drones
        remaining_wh = np.maximum(self.fleet.battery_wh - self._energy_wh, 0.0)
        if all_act and np.count_nonzero(3600.0 * remaining_wh >= dt_s * self._power.bound_w) == n:
            # Every drone can afford the whole step even at the power bound: t_fly = dt
            # exactly as min(dt, 3600·E/P) would give, without evaluating P.
            return np.full(n, dt_s), None
        p_cmd_w = self._power.electric_power_w(speed)
        t_fly = np.where(act, np.minimum(dt_s, 3600.0 * remaining_wh / p_cmd_w), 0.0)
        return t_fly, act & (t_fly < dt_s)

    def _use_energy(
        self,
        ground_speed: NDArray[np.float64],
        t_fly: NDArray[np.float64],
        runs_out: NDArray[np.bool_] | None,
        act: NDArray[np.bool_],
        all_act: bool,
    ) -> NDArray[np.bool_]:
        """Integrate P(v)·t_fly into the energy used; log landings; return (n,) who lands."""
        used_wh = self._power.electric_power_w(ground_speed) * t_fly / 3600.0
        battery = self.fleet.battery_wh
        if all_act:
            energy = self._energy_wh + used_wh
            empty = energy >= battery
            if runs_out is not None:
                empty |= runs_out
        else:
            energy = np.where(act, self._energy_wh + used_wh, self._energy_wh)
            empty = act & (runs_out | (energy >= battery))
        if np.count_nonzero(empty):
            # A landing drone has used its whole battery by definition (see the module docstring).
            energy = np.where(empty, battery, energy)
            for i in np.flatnonzero(empty):  # a few events per mission, not per tick
                self._events.append((self._t_s + float(t_fly[i]), int(i)))
        self._energy_wh = energy
        return empty

    def truth(self) -> Truth:
        """True state; airborne drones at ``altitude_m``, landed ones at 0."""
        n = self.n_drones
        pos = np.empty((n, 3))
        pos[:, :2] = self._pos_m
        pos[:, 2] = np.where(self._active, self._height_m, 0.0)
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
            "contacts": float(self._moves.contacts.sum()),
            "stalls": float(self._moves.stalls.sum()),
            "battery_empty": float(len(self._events)),
        }

    def drain_events(self) -> list[Event]:
        """Battery-empty landings and commanded landings since the last call, as events."""
        new = self._events[self._n_drained :]
        self._n_drained = len(self._events)
        landed, self._landed = self._landed, []
        return [Event(t, "battery_empty", d) for t, d in new] + landed + self._faults.drain()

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
        return self._moves.contacts.copy()

    @property
    def stalls(self) -> NDArray[np.int64]:
        """(n,) blocked steps where no sliding move was possible either (drone stayed put)."""
        return self._moves.stalls.copy()

    @property
    def battery_events(self) -> list[tuple[float, int]]:
        """Battery-empty landings as (t_s, drone index), in time order per step."""
        return list(self._events)


class GridFaults:
    """The scenario's faults on the grid: drone losses by time, and report gaps.

    Parameters
    ----------
    faults
        The scenario's ``[[faults]]``.
    n
        Drones.

    Raises
    ------
    ScenarioError
        A fault naming a drone that does not exist.
    """

    def __init__(self, faults: Sequence[FaultConfig], n: int) -> None:
        self._loss: list[tuple[float, int]] = []  #: (at_s, drone), in time order
        self._gaps: list[tuple[float, float, int | None]] = []  #: (from_s, to_s, drone or all)
        self._events: list[Event] = []
        check_fault_drones(faults, n)
        for f in faults:
            drone = getattr(f, "drone", None)  # None: a link blackout silences every drone
            if isinstance(f, DroneLoss):
                self._loss.append((float(f.at_s), int(f.drone)))
            elif isinstance(f, GnssDropout | LinkBlackout):
                self._gaps.append((float(f.from_s), float(f.to_s), drone))
                kind = "gnss_dropout" if isinstance(f, GnssDropout) else "link_blackout"
                detail = {"to_s": float(f.to_s)}
                self._events.append(Event(float(f.from_s), kind, drone, detail))
        self._loss.sort()
        self._n = n

    def lost_by(self, t_s: float, active: NDArray[np.bool_]) -> NDArray[np.bool_] | None:
        """(n,) drones switched off at a step starting at ``t_s``; None: nobody (the usual case)."""
        if not self._loss or self._loss[0][0] > t_s + 1e-9:
            return None
        lost = np.zeros(self._n, dtype=bool)
        while self._loss and self._loss[0][0] <= t_s + 1e-9:
            _, d = self._loss.pop(0)
            if active[d]:
                lost[d] = True
                self._events.append(
                    Event(round(t_s, 9), "drone_loss", d, {})
                )  # t_s is a running sum
        return lost

    def reporting(self, t_s: float) -> NDArray[np.bool_] | bool:
        """Which drones' reports arrive at ``t_s`` (True for all outside every gap)."""
        if not self._gaps:
            return True
        ok = np.ones(self._n, dtype=bool)
        for lo, hi, d in self._gaps:
            if lo <= t_s < hi:
                ok[slice(None) if d is None else d] = False
        return ok

    def drain(self) -> list[Event]:
        """Fault events since the last call."""
        out, self._events = self._events, []
        return out
