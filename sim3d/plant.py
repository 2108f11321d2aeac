"""The physics plant: the paper's swarm flying PyBullet multirotors (software in the loop).

:class:`PhysicsPlant` implements :class:`chaoswarm.core.plant.Plant`; the mission reaches it by
the ``chaoswarm.plants`` entry point ``physics`` and never imports it by name. One
:meth:`PhysicsPlant.step` is one mission tick (``mission.tick_s``); inside it runs the
multi-rate loop of the vehicles, written out in one place (:meth:`PhysicsPlant.step`):

=====================  =========================  =============================================
rate                   where                      what
=====================  =========================  =============================================
mission tick (10 Hz)   ``step`` entry / exit      engine commands → uplink (one packet per
                                                  drone); nav solution → downlink (one packet
                                                  per drone); downlink → :class:`Observation`
GNSS epochs (5 Hz)     ``Navigation.epoch``       fix per drone → navigation error
autopilot (48 Hz)      ``_autopilot``             uplink → command; navigation solution; wind
                                                  estimate; geofence and obstacle guard; crab
                                                  angle; cascade → rotor speeds; wind sampled
                                                  at the drones for the drag
physics (240 Hz)       ``MultirotorSwarm.step``   motor lag, thrust, torque, drag on v − w,
                                                  rotor power, contacts; faults at their step
=====================  =========================  =============================================

All rates are integer step counts of the physics rate (``physics.autopilot_hz`` must divide
``physics.physics_hz``; the tick must be a whole number of physics steps; GNSS epochs fall
on the first physics step at or after j / rate_hz).

The units it wires (each with its own tests): :mod:`sim3d.navigation` (GNSS + baro →
navigation solution), :mod:`sim3d.guards` (obstacle guard, geofence, neighbour guard),
:mod:`sim3d.telemetry` (links and relay), :mod:`sim3d.autopilots` (cascades and wind
estimate), :mod:`sim3d.faults` (faults and events), :mod:`sim3d.spawn` and
:mod:`sim3d.metrics` (the per-tick log, figures and series).

Choices (also in docs/sitl.md):

* **Spawn.** Drones start airborne at ``spec.altitude_m`` over ``spec.start_pos_m``,
  heading ``spec.start_heading_rad``, at rest, rotors at hover speed: the mission is the
  survey leg, not the take-off. Points closer than :data:`SPAWN_SEPARATION_M` to another
  drone's (the grid can give two drones one cell) are moved apart; points too close to a
  disc move out of it.
* **Drag and wind at the autopilot rate.** The drag term (on the airspeed v − w) and the
  state checks are refreshed every autopilot period (``aero_every`` = physics/autopilot),
  so the wind is sampled at the drones once per autopilot step; the rotor terms, power and
  contacts run every physics step. The true state is read at the same instants and pushed
  into the GNSS receiver there, which interpolates linearly between pushes (at 48 Hz the
  interpolation error of a position is below a millimetre).
* **Navigation (onboard).** Attitude and body rates: the true ones (IMU + attitude
  filter). Horizontal velocity and position: the last GNSS fix, propagated to *now* by
  the IMU, as a delayed-state EKF (PX4 EKF2) produces: the fix's noise and bias stay, its
  lag does not, and its velocity error integrates over the time since the fix's epoch
  (a few cm between fixes; the dead-reckoning drift in a GNSS dropout, linear in time).
  Altitude: the truth plus a white baro-like noise of :data:`BARO_SIGMA_M`.
* **What the swarm sees.** The autopilot streams its navigation solution at the mission
  tick rate, as real autopilots do (GNSS fused with the IMU): one downlink packet per live
  drone per tick, ``(t, x, y, v_e, v_n, fix_age_s)``, sent at the tick boundary. The
  ground station takes the newest packet that arrived during the tick; a packet whose fix
  is older than :attr:`PhysicsPlant.nav_timeout_s` (max(0.5 s, 2.5 fix periods): two
  lost fixes in a row never silence a drone) says 'no fix': it updates nothing and the
  drone is not ``reporting`` (a GNSS dropout thus shows at the ground station after the
  timeout, and the engine dead-reckons the drone). ``Observation.pos_m`` is the newest
  usable position; heading and speed come from its velocity (below
  :data:`HEADING_MIN_SPEED_MPS` the previous reported heading is kept); ``active`` =
  alive and not landed. Before the first tick the ground station holds a fix taken on
  the ground link before the mission (reporting True at t = 0).
* **Links.** One :class:`~sim3d.link.DelayLine` per drone per direction (stream
  ``Stream.LINK``, index (direction, drone)), at physics-step resolution, FIFO. A lost
  command leaves the drone flying its last one. The engine's swarm-wide redirect is not
  a packet of its own: it changes the per-drone commands, which go up *every tick*, so
  while the redirect's goal is being flown (its cooldown t_r) it is retransmitted every
  tick — t_r is its retransmission window. Measured: ``uplink_*`` counters, and
  ``redirect_window_miss_rate``, the fraction of (drone, tick) windows of length t_r
  (θ₀'s t_r) in which a live drone received no command at all.
* **Wind estimate and crab angle.** :class:`autopilot.wind_estimator.ScaledWindEstimator` is fed
  z = v_ground,nav − v_air, v_air inverted from the thrust/drag balance; it updates once
  per new GNSS fix (the only new information about v_ground; at the autopilot rate for a
  ``perfect`` receiver). The cascade turns the engine's ground track into a yaw setpoint
  with the crab angle and feeds drag forward on the air velocity; with
  ``autopilot.crab_compensation = false`` it takes the wind as zero (its ground-velocity
  integrator then absorbs the wind alone).
* **Obstacle guard.** The engine avoids obstacles on the grid's terms (instant turns, a
  blocked move slides along the wall); the physical drone turns at ~30°/s at cruise and
  hit a disc in 4 of 10 60-s missions flown without help. An onboard collision
  prevention (:class:`sim3d.guards.ObstacleGuard`, like PX4's) caps the commanded approach speed
  toward each disc to what the drone can still stop from, and brakes harder when the
  drone already closes faster than that (:func:`cap_approach`); ``obstacle_guard=False``
  turns it off. ``guard_steps`` counts the autopilot steps it changed a command.
* **Geofence.** The same cap on Ω's outline and hole rings (:func:`geofence_velocity`,
  segments precomputed in :class:`BoundarySegments`), on the navigation solution, with a
  margin of :data:`GEOFENCE_MARGIN_M` + 3 ``nav_sigma_m``; inside the margin the command
  is pulled back. The obstacle guard acts after it (a touch is a crash, a breach of the
  margin is not). ``geofence=False`` turns it off; ``geofence_steps`` counts its
  interventions and ``max_outside_m`` is the largest true excursion outside Ω.
* **Neighbour guard** (on by default; ``autopilot.neighbour_guard``). The engine separates the
  drones on the grid's terms (SAFE_DISTANCE at the 10 Hz tick, instant turns); a physical
  pair closing at up to 24 m/s cannot follow its last-moment push. Each drone treats every
  other flying drone as a moving disc of radius span_i/2 + span_j/2 +
  :data:`NEIGHBOUR_MARGIN_M` + 3√2 ``nav_sigma_m`` and caps its velocity *relative* to it
  with the obstacle guard's braking law (:class:`sim3d.guards.NeighbourGuard`). What a
  drone knows of the others is the swarm's shared telemetry, relayed by the ground station
  in every command packet (the newest nav reports it holds: one downlink and one uplink
  hop, their latency and loss), extrapolated to now with the reported velocity; its own
  position and velocity are its navigation solution. It acts after the fence and before
  the obstacle guard (whose perfect range sensor has the last word); armed per tick only
  when some pair can meet (:meth:`sim3d.guards.NeighbourGuard.arm`);
  ``neighbour_guard_steps`` counts its interventions.
* **Land mode** (:mod:`sim3d.landing`). ``Commands.land`` is latched at the tick (not sent
  through the uplink): the drone flies to its launch point, descends by
  :data:`chaoswarm.core.plant.DESCENT` through the cascade, touches down and is disarmed
  (out as ``disabled``, no crash), with an event ``landed`` (touchdown speed, hard-landing
  flag). ``Observation.wind_est_mps`` carries the onboard wind estimates at the tick.
* **Failures.** A non-finite state (a NaN from a model) raises
  :class:`chaoswarm.core.errors.SimulationFailure` with the reason; an inverted or runaway
  drone is out like a crash, and crashes (ground impact, obstacle, collision) take the
  drone out as events while the rest fly on.

Metrics (:meth:`PhysicsPlant.extra_metrics`, :mod:`sim3d.metrics`): ``crashes``, ``wind_estimate_error_mps``
(RMS |ŵ − w| at the flying drones over the second half of the mission),
``track_error_deg`` (RMS angle between the ground track the autopilot is flying — the
delivered command after the guard — and the true ground track, in *steady flight*:
flying, faster than :data:`TRACK_MIN_SPEED_MPS` commanded and flown, after
:data:`TRACK_TRANSIENT_S`, the command held within :data:`TRACK_HELD_DEG` for
:data:`TRACK_HELD_S` and the true acceleration below :data:`TRACK_STEADY_ACCEL_MPS2`:
the bias the wind leaves, which is what crab compensation is for), ``track_error_all_deg``
(the same over every counted sample, turns included), ``rtf``, ``energy_wh``, the link
figures, ``guard_steps``, ``geofence_steps``, ``max_outside_m``, ``reporting_fraction``
(reporting ticks / flying ticks), ``report_error_m_mean`` / ``_p95`` (reported against
true position at the reporting ticks), ``downlink_no_fix``, ``min_separation_m`` (the
closest true approach of two flying drones at the tick boundaries, with
``min_separation_samples``) and ``model_mismatch`` (the scenario's fraction).

* **Model mismatch** (no inverse crime). Each drone's true mass (inertia scaled with it),
  body drag and rotor kf, km are the nominal ones times 1 + U(−m, m), m =
  ``physics.model_mismatch`` (default 0.1), drawn per drone from ``Stream.MISMATCH``
  (:func:`sim3d.mismatch.draw_true_airframes`). Only the bodies get them (the Airframes handed to
  :class:`MultirotorSwarm`, and PyBullet's body mass, which comes from the URDF); the
  guards, the cascades, their gain design and the wind estimator keep the nominal ones.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from autopilot.cascade import CascadeCommand
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.plant import Commands, Event, Observation, PlantSpec, Truth
from chaoswarm.core.rng import Stream, rng_for

from .autopilots import Autopilots
from .faults import EventLog, FaultSchedule
from .gnss import GnssParams
from .guards import (
    GEOFENCE_MARGIN_M,
    NEIGHBOUR_MARGIN_M,
    BoundarySegments,
    CommandVelocity,
    DroneBodies,
    Geofence,
    NeighbourGuard,
    ObstacleGuard,
    braking_speed_mps,
    cap_approach,
    geofence_velocity,
)
from .landing import LandMode
from .metrics import (
    TRACK_MIN_SPEED_MPS,
    TRACK_TRANSIENT_S,
    TickLog,
    TickLogBook,
    TickSample,
    flight_metrics,
    min_pair_distance,
    window_stats,
)
from .metrics import series as log_series
from .mismatch import Mismatch
from .multirotor import DroneStatus, MultirotorSwarm, OutReason
from .navigation import BARO_SIGMA_M, Navigation, gnss_params_from_config
from .spawn import spawn_apart, spawn_clear
from .telemetry import HEADING_MIN_SPEED_MPS, Telemetry
from .wind import ConstantWind, NoWind, WindField, wind_from_config
from .world import World, check_rates

__all__ = [
    "BARO_SIGMA_M",
    "GEOFENCE_MARGIN_M",
    "HEADING_MIN_SPEED_MPS",
    "NEIGHBOUR_MARGIN_M",
    "TRACK_MIN_SPEED_MPS",
    "TRACK_TRANSIENT_S",
    "BoundarySegments",
    "PhysicsPlant",
    "braking_speed_mps",
    "cap_approach",
    "geofence_velocity",
    "gnss_params_from_config",
]

_FLYING = int(DroneStatus.FLYING)
_CRASH_REASONS = frozenset(
    {OutReason.GROUND_IMPACT, OutReason.OBSTACLE, OutReason.COLLISION}
    | {OutReason.NON_FINITE, OutReason.DIVERGED, OutReason.INVERTED}
)


def _world_of(spec: PlantSpec) -> World:
    """The mission's PyBullet world: its rate, integrator sub-steps and obstacle cylinders."""
    pc = spec.stages.physics
    return World(
        pc.physics_hz,
        obstacles=spec.area.obstacles,
        obstacle_height_m=pc.obstacle_height_m,
        substeps=pc.substeps,
    )


def _shared_command_velocity(*guards: ObstacleGuard | Geofence | NeighbourGuard) -> CommandVelocity:
    """One autopilot step's command velocity, shared by the guards (the plant clears it
    every step)."""
    shared = CommandVelocity()
    for guard in guards:
        guard.command_velocity = shared
    return shared


class PhysicsPlant:
    """n PyBullet multirotors flying the swarm's commands through links, GNSS and wind.

    Build with :meth:`from_spec`. See the module docstring for the loop and the choices.

    Parameters
    ----------
    spec
        The mission's plant spec: territory (obstacles become cylinders), fleet (airframes,
        battery), launch positions and headings, altitude, and the scenario's
        ``[physics]``, ``[wind]``, ``[gnss]``, ``[link]``, ``[autopilot]`` and ``[[faults]]``.
    obstacle_guard
        Run the onboard obstacle guard (:class:`sim3d.guards.ObstacleGuard`). On by
        default, as on a real survey drone; off shows what the engine alone does.
    geofence
        Run the onboard geofence (:class:`sim3d.guards.Geofence` on Ω's outline and holes).
        On by default; off shows how far the engine's commands carry a drone out of Ω.
    neighbour_guard
        Run the onboard neighbour guard (:class:`sim3d.guards.NeighbourGuard`, on the
        relayed telemetry). On by default, like the other guards; off leaves separation to
        the engine alone, as in the paper.

    Raises
    ------
    ScenarioError
        Rates that do not divide, a fault naming a drone that does not exist, a bad GNSS
        or wind value.
    """

    name = "physics"

    def __init__(
        self,
        spec: PlantSpec,
        *,
        obstacle_guard: bool = True,
        geofence: bool = True,
        neighbour_guard: bool = True,
    ) -> None:
        pc = spec.stages.physics
        (self._ap_every,) = check_rates(pc.physics_hz, pc.autopilot_hz)
        self._spec = spec
        self._n = n = spec.fleet.n
        self.physics_hz = int(pc.physics_hz)
        self.autopilot_hz = int(pc.autopilot_hz)
        self._dt = 1.0 / self.physics_hz
        self._k = 0  # global physics step
        self._world = _world_of(spec)
        airframes = [load_airframe(m) for m in spec.fleet.model]
        bodies = DroneBodies.of(airframes)
        self._obstacle = ObstacleGuard(spec.area.obstacles, bodies, enabled=obstacle_guard)
        gnss = gnss_params_from_config(spec.stages.gnss)
        self._fence = Geofence(spec.area.polygon, bodies, gnss.total_sigma_m, enabled=geofence)
        self._nbr = NeighbourGuard(bodies, gnss.total_sigma_m, enabled=neighbour_guard)
        self._cmd_vel = _shared_command_velocity(self._obstacle, self._fence, self._nbr)
        # The bodies fly the drawn airframes; guards, cascades and the estimator the nominal.
        self.mismatch = Mismatch.draw(airframes, float(pc.model_mismatch), int(spec.seed))
        self._swarm = self._spawn(airframes, bodies.half_span_m, gnss)
        wind: WindField = wind_from_config(
            spec.stages.wind,
            rng=rng_for(int(spec.seed), Stream.WIND),
            altitude_m=float(spec.altitude_m),
            dt_s=1.0 / self.autopilot_hz,
        )
        # A steady uniform field is sampled once (_start), the hot loop then skips it: None.
        self._wind = None if isinstance(wind, ConstantWind | NoWind) else wind
        self._link = Telemetry(
            spec.stages.link, n, self.physics_hz, spec.tick_s, int(spec.seed),
            np.asarray(spec.start_heading_rad, dtype=np.float64), float(spec.altitude_m),
            timeout_s=self._nav.timeout_s, relay=self._nbr.enabled,
        )  # fmt: skip
        self._faults = FaultSchedule(
            spec.faults, n, self.physics_hz, self._nav.receiver, self._link
        )
        self._events = EventLog()
        self._landing = LandMode(self._swarm, self.autopilot_hz, self._events)
        self._start(wind)

    def _spawn(
        self, airframes: list, half_span: NDArray[np.float64], gnss: GnssParams
    ) -> MultirotorSwarm:
        """The bodies at their spawn points (:mod:`sim3d.spawn`), rotors at hover; the
        cascades (:class:`Autopilots`) and the sensors (:class:`Navigation`) on them."""
        spec = self._spec
        segments = self._fence.segments
        start_xy = spawn_apart(
            np.asarray(spec.start_pos_m, dtype=np.float64),
            np.asarray(spec.start_heading_rad, dtype=np.float64).reshape(-1),
            half_span, segments, spec.area.obstacles,
        )  # fmt: skip
        start_xy = spawn_clear(start_xy, half_span, spec.area.obstacles)
        start = np.column_stack([start_xy, np.full(self._n, float(spec.altitude_m))])
        rate = gnss.rate_hz
        period = 1.0 / self.autopilot_hz if rate is None else 1.0 / rate
        self._ap = Autopilots(
            spec.fleet,
            airframes,
            self.autopilot_hz,
            spec.stages.autopilot.crab_compensation,
            period,
        )
        swarm = MultirotorSwarm(
            self._world,
            self.mismatch.true_airframes,
            start,
            start_yaw_rad=spec.start_heading_rad,
            battery_wh=spec.fleet.battery_wh,
            initial_rotor_speed_radps=self._ap.rotor_cmd.copy(),
            ground_effect=spec.stages.physics.ground_effect,
            aero_every=self._ap_every,
        )
        self.mismatch.apply_body_masses(self._world.cid, swarm.body_ids)
        self._nav = Navigation(gnss, swarm, self.physics_hz, self.autopilot_hz, int(spec.seed))
        return swarm

    def _start(self, wind: WindField) -> None:
        """Initial state and wind, first fix, the pre-flight reports, the first log sample."""
        nav, link, ap = self._nav, self._link, self._ap
        truth = nav.truth
        truth.read(0)
        nav.pos, nav.vel = truth.pos.copy(), truth.vel.copy()
        ap.start(nav, truth)
        self._wind_now = wind.velocity(0.0, truth.pos)
        nav.epoch(0)
        # The pre-flight fix, taken on the ground link before the mission starts.
        link.rep_pos = nav.horizontal(0)[0][:, :2].copy()
        ap.fly_track, ap.fly_speed = link.cmd_track, link.cmd_speed
        self._obs = self._observe(np.ones(self._n, dtype=bool))
        if self._nbr.enabled:  # the pre-flight reports, on the ground link before take-off
            self._nbr.views = [link.snapshot(self._obs.active)] * self._n
        self._wall_s = 0.0
        self._book = TickLogBook()
        self._log_tick()

    # -- construction --------------------------------------------------------------------
    @classmethod
    def from_spec(
        cls,
        spec: PlantSpec,
        *,
        obstacle_guard: bool | None = None,
        geofence: bool | None = None,
        neighbour_guard: bool | None = None,
    ) -> PhysicsPlant:
        """The plant for ``spec`` (the ``chaoswarm.plants`` entry point calls this).

        Each guard defaults to the scenario's ``autopilot.obstacle_guard``,
        ``autopilot.geofence`` and ``autopilot.neighbour_guard`` (True if absent).
        """
        ac = spec.stages.autopilot
        if obstacle_guard is None:
            obstacle_guard = ac.obstacle_guard
        if geofence is None:
            geofence = bool(getattr(ac, "geofence", True))
        if neighbour_guard is None:
            neighbour_guard = bool(getattr(ac, "neighbour_guard", True))
        return cls(
            spec,
            obstacle_guard=obstacle_guard,
            geofence=geofence,
            neighbour_guard=neighbour_guard,
        )

    @property
    def n_drones(self) -> int:
        return self._n

    @property
    def world(self) -> World:
        return self._world

    @property
    def swarm(self) -> MultirotorSwarm:
        return self._swarm

    @property
    def wind_estimate_mps(self) -> NDArray[np.float64]:
        """(n, 2) onboard wind estimates (east, north), m/s."""
        return self._ap.wind_estimate_mps.copy()

    @property
    def gnss_params(self) -> GnssParams:
        """The receiver model."""
        return self._nav.params

    @property
    def nav_sigma_m(self) -> float:
        """Per-axis σ of the position the swarm sees, m (the mission's optional 3σ inflation)."""
        return self._nav.nav_sigma_m

    @property
    def nav_timeout_s(self) -> float:
        """Telemetry whose fix is older than this reports 'no fix' (reporting False), s."""
        return self._nav.timeout_s

    @property
    def neighbour_guard(self) -> bool:
        """Whether the neighbour guard runs (the obstacle guard and the fence: ``_obstacle``,
        ``_fence``)."""
        return self._nbr.enabled

    # -- the tick: the multi-rate loop ---------------------------------------------------
    def step(self, commands: Commands, dt_s: float) -> Observation:
        """Fly one mission tick of ``commands``; return what the ground station received.

        Parameters
        ----------
        commands
            (n,) ground-track headings (rad), ground speeds (m/s), altitudes (m): the
            engine's output at the ground station, sent up the uplink now.
        dt_s
            Tick length, s; a whole number of physics steps.

        Raises
        ------
        SimulationFailure
            A non-finite or diverged state, with the drone and the reason.
        """
        n_steps = round(dt_s * self.physics_hz)
        if n_steps < 1 or abs(n_steps - dt_s * self.physics_hz) > 1e-6:
            raise ScenarioError(
                "mission.tick_s", dt_s, f"a whole number of physics steps (1/{self.physics_hz} s)"
            )
        wall0 = time.perf_counter()
        k0 = self._k
        k_end = k0 + n_steps
        swarm, nav, faults = self._swarm, self._nav, self._faults
        # mission tick: the engine's commands go up; the guards arm for the tick
        self._link.uplink_send(k0, commands, swarm.alive, self._obs.active)
        self._landing.command(commands.land, swarm.alive)  # land mode (sim3d/landing.py)
        self._arm(dt_s)
        ap_every, fault_steps = self._ap_every, faults.steps
        k = k0
        while k < k_end:
            if k in fault_steps:  # scenario faults, at their physics step
                self._events.events.extend(faults.inject(k, swarm, self._dt))
            if k >= nav.next_fix_k:  # GNSS epochs, at the receiver's rate -> downlink
                nav.epoch(k)
            if k % ap_every == 0:  # autopilot_hz: uplink -> nav -> wind est. -> cascade
                self._autopilot(k)
            # physics_hz: hold the rotor command (and the drag on v - w) until the next event
            nxt = min(k_end, (k // ap_every + 1) * ap_every, nav.next_fix_k)
            if fault_steps:
                nxt = min(nxt, faults.next_k(k))
            swarm.step(self._ap.rotor_cmd, self._wind_now, nxt - k)
            k = nxt
        self._k = k_end
        if nav.every_ap or k_end >= nav.next_fix_k:
            nav.epoch(k_end)  # the fix at the tick boundary (perfect: always)
        # mission tick: every drone's nav solution goes down, and what is due comes out
        pos, vel = nav.horizontal(k_end)
        self._link.downlink_send(k_end, pos, vel, nav.fix_t_s, swarm.alive)
        self._obs = self._observe(self._link.downlink_receive(k_end))
        self._events.events.extend(faults.due(k_end * self._dt))
        self._events.collect(swarm)
        self._log_tick()
        self._wall_s += time.perf_counter() - wall0
        return self._obs

    def _arm(self, dt_s: float) -> None:
        """Arm each guard for this tick only if some drone could reach its hazard in it."""
        v = self._link.fastest_speed(self._ap.fly_speed, self._ap.v_top)
        self._fence.arm(self._nav.pos[:, :2], v, dt_s)
        truth = self._nav.truth
        truth.read(self._k)
        self._obstacle.arm(truth.pos, v, dt_s)
        if self._nbr.enabled:
            fly = np.flatnonzero(self._swarm.status == _FLYING).tolist()
            self._nbr.arm(self._k * self._dt, fly, v, truth.pos[:, :2], dt_s)

    def _autopilot(self, k: int) -> None:
        """One autopilot period: take delivered commands, navigate, estimate wind, guard,
        run the cascades, sample the wind for the next period's drag."""
        nav = self._nav
        truth = nav.truth
        truth.read(k)
        pos, vel = truth.pos, truth.vel
        self._link.uplink_receive(k, self._nbr.views)
        nav.solve(k)  # the last fix propagated by the IMU (lag-free), baro z
        self._ap.estimate_wind(truth, nav, self._swarm.alive)
        track, speed, alt = self._landing.setpoints(k * self._dt, nav, truth, self._link)
        self._cmd_vel.clear()  # the delivered command arrays were rewritten in place
        if self._fence.near:
            self._fence.note_outside(pos[:, :2], self._swarm.alive)
            if self._fence.enabled:
                track, speed = self._fence.apply(nav.pos[:, :2], nav.vel[:, :2], track, speed)
        # The neighbour guard acts before the obstacle guard: its view of the others is
        # relayed telemetry (late, GNSS errors), the obstacle guard's range sensor is exact.
        if self._nbr.armed:
            flying = self._swarm.status == _FLYING  # (n,) bool, as the compiled scan takes it
            track, speed = self._nbr.apply(k * self._dt, flying, nav.pos, nav.vel, track, speed)
        # The obstacle guard acts last: where a disc comes closer to the outline than the
        # two margins together there is no command satisfying both, and a touch is a crash
        # while a breach of the fence's margin is not.
        if self._obstacle.armed:
            track, speed = self._obstacle.apply(pos, vel, track, speed)
        self._ap.fly(CascadeCommand(track, speed, alt), nav, truth)
        # The wind at the drones, for the drag of the next autopilot period.
        if self._wind is not None:
            self._wind_now = self._wind.velocity(k * self._dt, pos)

    def _observe(self, arrived: NDArray[np.bool_]) -> Observation:
        active = self._swarm.status == _FLYING
        # The wind estimate rides in the constructor (dataclasses.replace costs ~10 µs a tick).
        wind = self._ap.wind_estimate_mps.copy()
        return self._link.observation(
            self._k * self._dt, arrived, active, self._swarm.energy_wh, wind
        )

    def _log_tick(self) -> None:
        """Record the per-tick sample of the metrics and series (at the tick boundary)."""
        truth = self._nav.truth
        truth.read(self._k)
        flying = self._swarm.status == _FLYING
        if not self._fence.near:  # else the autopilot steps log it at 48 Hz
            self._fence.note_outside(truth.pos[:, :2], flying)
        obs, ap = self._obs, self._ap
        d = obs.pos_m - truth.pos[:, :2]
        self._book.append(
            TickSample(
                t=self._k * self._dt,
                alive=flying,
                vel=truth.vel[:, :2].copy(),
                z=truth.pos[:, 2].copy(),
                cmd_track=ap.fly_track.copy(),
                cmd_speed=ap.fly_speed.copy(),
                wind_est=ap.wind_estimate_mps,
                wind_true=self._wind_now[:, :2].copy(),
                reporting=obs.reporting.copy(),
                report_err=np.hypot(d[:, 0], d[:, 1]),
                min_sep=min_pair_distance(truth.pos, flying),
            )
        )

    # -- the Plant protocol ----------------------------------------------------------------
    def observe(self) -> Observation:
        """The last observation (the ground station's view), without advancing time."""
        return self._obs

    def truth(self) -> Truth:
        """True positions and velocities (ENU) and which drones are flying."""
        truth = self._nav.truth
        truth.read(self._k)
        return Truth(truth.pos.copy(), truth.vel.copy(), self._swarm.status == _FLYING)

    @property
    def observes_truth(self) -> bool:
        """The swarm sees GNSS fixes through a lossy link, not the truth."""
        return False

    def drain_events(self) -> list[Event]:
        """Crashes, injected faults and empty batteries since the last call."""
        return self._events.drain()

    def tick_log(self) -> TickLog:
        """The per-tick log so far (one sample per tick boundary, t = 0 included)."""
        return self._book.stacked()[0]

    def extra_metrics(self) -> dict[str, float]:
        """Plant figures (all finite; a figure with no sample is 0 and its count says so)."""
        t_end = self._k * self._dt
        log, errors = self._book.stacked()
        flight = flight_metrics(log, t_end, errors)
        links = self._link.counts()
        window_s = float(self._spec.redirect_window_s)
        miss, windows, max_gap = window_stats(log, self._link.deliveries, self._dt, window_s)
        events = self._swarm.crash_events
        out: dict[str, float] = {
            "crashes": int(sum(1 for e in events if e.reason in _CRASH_REASONS)),
            "battery_empty": int(sum(1 for e in events if e.reason is OutReason.BATTERY_EMPTY)),
        }
        out |= {k: flight[k] for k in list(flight)[:5]}  # wind and track figures
        out["rtf"] = float(t_end / self._wall_s) if self._wall_s > 0 else 0.0
        out["energy_wh"] = float(np.sum(self._swarm.energy_wh))
        out |= links
        out |= {
            "redirect_window_s": window_s,
            "redirect_windows": int(windows),
            "redirect_window_miss_rate": float(miss / windows) if windows else 0.0,
            "uplink_max_gap_s": float(max_gap),
            "nav_sigma_m": self.nav_sigma_m,
            "nav_timeout_s": float(self.nav_timeout_s),
            "downlink_no_fix": int(self._link.n_no_fix),
            "guard_steps": int(self._obstacle.hits.sum()),
            "geofence_steps": int(self._fence.hits.sum()),
            "neighbour_guard_steps": int(self._nbr.hits.sum()),
            "geofence_margin_m": float(self._fence.margin_m),
            "max_outside_m": float(self._fence.max_outside_m.max()),
            "model_mismatch": self.mismatch.fraction,
        }
        out |= {k: flight[k] for k in list(flight)[5:]}  # reports against the truth
        return out

    def series(self) -> dict[str, NDArray[np.float64]]:
        """Per-tick series for plots, aligned with the mission's ``time_s``."""
        return log_series(*self._book.stacked())

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        self._world.close()
