"""The plant interface: what the swarm commands and what it can measure.

The engine, analyser and controller talk to a :class:`Plant` only. The grid plant
(:mod:`chaoswarm.plants.grid`) and the physics plant (:mod:`sim3d.plant`, reached by the
``chaoswarm.plants`` entry point) implement it, so the algorithm runs unchanged on
either.

Conventions: local ENU frame in metres; headings are mathematical angles in radians,
0 = east (+x), counter-clockwise positive, so a heading ψ points along (cos ψ, sin ψ).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.config import (
    AutopilotConfig,
    FaultConfig,
    GnssConfig,
    LinkConfig,
    PhysicsConfig,
    WindConfig,
)
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.geometry import Area


@dataclass(frozen=True, slots=True)
class Commands:
    """One tick of commands for n drones. The engine never commands positions."""

    heading_rad: NDArray[np.float64]  #: (n,) desired ground-track heading
    speed_mps: NDArray[np.float64]  #: (n,) desired ground speed
    altitude_m: NDArray[np.float64]  #: (n,) desired altitude above ground
    #: (n,) land now (the plant descends by :data:`DESCENT`, then the drone is inactive
    #: with an event ``landed``); None: nobody lands
    land: NDArray[np.bool_] | None = None


@dataclass(frozen=True, slots=True)
class Observation:
    """What the swarm can measure at time t: reported telemetry, never ground truth."""

    t_s: float  #: mission time of the observation
    pos_m: NDArray[np.float64]  #: (n, 2) reported horizontal position (GNSS after downlink)
    heading_rad: NDArray[np.float64]  #: (n,) reported ground-track heading
    speed_mps: NDArray[np.float64]  #: (n,) reported ground speed
    active: NDArray[np.bool_]  #: (n,) alive, airborne, with battery left
    reporting: NDArray[np.bool_]  #: (n,) a fresh report arrived (False in dropouts / loss)
    energy_wh: NDArray[np.float64]  #: (n,) energy used so far
    #: (n, 2) wind each drone has estimated (east, north), m/s; None: no estimate (calm)
    wind_est_mps: NDArray[np.float64] | None = None


@dataclass(frozen=True, slots=True)
class DescentProfile:
    """How a plant lands a drone on :attr:`Commands.land`: a vertical-speed schedule.

    Down at ``fast_mps`` above ``slow_below_m``, at ``slow_mps`` below it (the touchdown
    speed), as PX4's land mode does (MPC_Z_VEL_MAX_DN, then MPC_LAND_SPEED below
    MPC_LAND_ALT2). The grid plant follows it exactly; the physics plant's land mode
    (``sim3d.landing``) ramps its altitude setpoint by it; the return-to-launch energy
    prediction (``chaoswarm.mission.homing``) times the descent by it.
    """

    fast_mps: float = 1.5  #: descent speed high up, m/s
    slow_mps: float = 0.5  #: descent speed near the ground (touchdown), m/s
    slow_below_m: float = 3.0  #: height where the slow phase starts, m

    def rate_mps(self, height_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) descent speed at ``height_m`` (n,), m/s (> 0)."""
        return np.where(np.asarray(height_m) > self.slow_below_m, self.fast_mps, self.slow_mps)

    def time_to_ground_s(self, height_m: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Time to descend from ``height_m`` to 0, s: (h − h_s)⁺/v_fast + min(h, h_s)/v_slow."""
        h = np.maximum(np.asarray(height_m, dtype=np.float64), 0.0)
        fast = np.maximum(h - self.slow_below_m, 0.0)
        return fast / self.fast_mps + np.minimum(h, self.slow_below_m) / self.slow_mps

    def height_after(
        self, height_m: NDArray[np.float64], dt_s: NDArray[np.float64] | float
    ) -> NDArray[np.float64]:
        """(n,) height after descending for ``dt_s`` (scalar or (n,)) from ``height_m``, m
        (0 once landed)."""
        t = np.maximum(self.time_to_ground_s(height_m) - dt_s, 0.0)  # time still to go
        t_slow = self.slow_below_m / self.slow_mps
        fast_t = np.maximum(t - t_slow, 0.0)
        return (
            self.slow_below_m * (fast_t > 0.0)
            + fast_t * self.fast_mps
            + np.minimum(t, t_slow) * self.slow_mps * (fast_t <= 0.0)
        )


#: the descent every plant flies on a land command
DESCENT = DescentProfile()


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth for logging and metrics only; the engine never sees it."""

    pos_m: NDArray[np.float64]  #: (n, 3) true position, ENU
    vel_mps: NDArray[np.float64]  #: (n, 3) true velocity, ENU
    active: NDArray[np.bool_]  #: (n,)


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened during a mission."""

    t_s: float
    kind: str  #: "escape", "redirect", "rule", "battery_empty", "crash", ...
    drone: int | None = None
    detail: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"t_s": round(float(self.t_s), 6), "kind": self.kind}
        if self.drone is not None:
            out["drone"] = int(self.drone)
        if self.detail:
            out.update(self.detail)
        return out


@dataclass(frozen=True, slots=True)
class PhysicsStages:
    """The physics plant's own tables: ``[physics]``, ``[wind]``, ``[gnss]``, ``[link]`` and
    ``[autopilot]`` of the scenario (the grid plant reads none of them)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)


@dataclass(frozen=True, slots=True)
class PlantSpec:
    """Everything a plant needs to start a mission: the draw of one trial and the plant's config.

    Built by :meth:`chaoswarm.mission.draw.MissionSetup.plant_spec`; identical across the
    modes of a paired trial. A plant knows no scenario file: only this.
    """

    seed: int  #: the trial seed (the plant's disturbance streams derive from it)
    area: Area  #: Ω with its obstacles
    fleet: Fleet
    start_pos_m: NDArray[np.float64]  #: (n, 2) launch positions
    start_heading_rad: NDArray[np.float64]  #: (n,) launch headings
    altitude_m: float  #: commanded search altitude above ground
    tick_s: float  #: the mission tick (one :meth:`Plant.step`)
    redirect_window_s: float  #: θ's t_r at launch: the window a redirect must reach a drone in
    stages: PhysicsStages = field(default_factory=PhysicsStages)
    faults: tuple[FaultConfig, ...] = ()  #: both plants fly them


@runtime_checkable
class Plant(Protocol):
    """A vehicle model under the swarm: grid kinematics or PyBullet physics.

    Everything the mission loop uses is here; a capability a plant lacks is an explicit
    empty answer (no events, no series, a navigation σ of 0), never a missing method.
    """

    name: str

    @property
    def n_drones(self) -> int: ...

    @property
    def observes_truth(self) -> bool:
        """True when observations are the ground truth (claimed coverage is true coverage)."""
        ...

    @property
    def nav_sigma_m(self) -> float:
        """Per-axis σ of the positions the swarm observes, m (0 for exact positions)."""
        ...

    def observe(self) -> Observation:
        """The current observation, without advancing time."""
        ...

    def step(self, commands: Commands, dt_s: float) -> Observation:
        """Execute one tick of heading/speed/altitude commands; return what the swarm can measure."""
        ...

    def truth(self) -> Truth:
        """True state, for ground-truth coverage, plots and metrics."""
        ...

    def drain_events(self) -> list[Event]:
        """Plant events (crashes, faults, empty batteries) since the last call."""
        ...

    def extra_metrics(self) -> dict[str, float]:
        """Plant-specific summary figures (e.g. crashes, RTF); empty for none."""
        ...

    def series(self) -> dict[str, NDArray[np.float64]]:
        """Per-tick plant series for plots, aligned with the mission's times; empty for none."""
        ...

    def close(self) -> None:
        """Release resources (a PyBullet client)."""
        ...


class PlantFactory(Protocol):
    """Builds the plant of one mission from its spec (``GridPlant.from_spec``, ...)."""

    def __call__(self, spec: PlantSpec) -> Plant: ...
