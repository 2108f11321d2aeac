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
GNSS epochs (5 Hz)     ``_gnss_epoch``            fix per drone → navigation error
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
* **Wind estimate and crab angle.** :class:`autopilot.wind_estimator.WindEstimator` is fed
  z = v_ground,nav − v_air, v_air inverted from the thrust/drag balance; it updates once
  per new GNSS fix (the only new information about v_ground; at the autopilot rate for a
  ``perfect`` receiver). The cascade turns the engine's ground track into a yaw setpoint
  with the crab angle and feeds drag forward on the air velocity; with
  ``autopilot.crab_compensation = false`` it takes the wind as zero (its ground-velocity
  integrator then absorbs the wind alone).
* **Obstacle guard.** The engine avoids obstacles on the grid's terms (instant turns, a
  blocked move slides along the wall); the physical drone turns at ~30°/s at cruise and
  hit a disc in 4 of 10 60-s missions flown without help. An onboard collision
  prevention (:meth:`PhysicsPlant._guard`, like PX4's) caps the commanded approach speed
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
  with the obstacle guard's braking law (:meth:`PhysicsPlant._neighbour_guard`). What a
  drone knows of the others is the swarm's shared telemetry, relayed by the ground station
  in every command packet (the newest nav reports it holds: one downlink and one uplink
  hop, their latency and loss), extrapolated to now with the reported velocity; its own
  position and velocity are its navigation solution. It acts after the fence and before
  the obstacle guard (whose perfect range sensor has the last word); armed per tick only
  when some pair can meet (:meth:`PhysicsPlant._arm_neighbours`);
  ``neighbour_guard_steps`` counts its interventions.
* **Failures.** A non-finite state (a NaN from a model) raises
  :class:`chaoswarm.core.errors.SimulationFailure` with the reason; an inverted or runaway
  drone is out like a crash, and crashes (ground impact, obstacle, collision) take the
  drone out as events while the rest fly on.

Metrics (:meth:`PhysicsPlant.extra_metrics`): ``crashes``, ``wind_estimate_error_mps``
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
true position at the reporting ticks) and ``downlink_no_fix``.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from autopilot.cascade import (
    Cascade,
    CascadeCommand,
    CascadeConfig,
    CascadeState,
    EstimatedState,
)
from autopilot.wind_estimator import WindEstimator, air_velocity_from_thrust
from chaoswarm.core.airframes import G_MPS2, load_airframe
from chaoswarm.core.config import FaultKind, GnssConfig
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.plant import Commands, Event, Observation, PlantSpec, Truth
from chaoswarm.core.rng import Stream, rng_for

from .flight_test import designed_gains
from .gnss import GnssParams, GnssReceiver
from .gnss import preset as gnss_preset
from .link import DelayLine, Link
from .multirotor import DroneStatus, FailurePolicy, MultirotorSwarm, OutReason
from .vehicle_adapter import vehicle_params
from .wind import ConstantWind, NoWind, WindField, make_wind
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

log = logging.getLogger(__name__)

BARO_SIGMA_M = 0.05  #: white noise of the onboard altitude (baro-like), m
NAV_TIMEOUT_FIXES = 2.5  #: telemetry says 'no fix' once the fix is older than this many periods
NAV_TIMEOUT_MIN_S = 0.5  #: ... but never sooner than this (fast or 'perfect' receivers)
HEADING_MIN_SPEED_MPS = 0.5  #: below this GNSS speed the reported heading is held
TRACK_MIN_SPEED_MPS = 1.0  #: track error counts drones faster than this (commanded and true)
TRACK_TRANSIENT_S = 2.0  #: track error skips the spawn transient (drones start at rest)
TRACK_HELD_DEG = 2.0  #: steady flight: the command stayed within a band this wide ...
TRACK_HELD_S = 1.0  #: ... for this long, and ...
TRACK_STEADY_ACCEL_MPS2 = 0.5  #: ... the true horizontal acceleration is below this
WIND_Q = 0.05  #: wind random-walk intensity of the estimator, (m/s)²/s
WIND_R = 1.0  #: variance of z = v_ground − v_air, (m/s)²
WIND_MIN_AIRSPEED_MPS = 1.0  #: below this airspeed the drag is too small to invert
GUARD_MARGIN_M = 3.0  #: obstacle guard: keep this much air between the airframe and a disc
GUARD_REACTION_S = 0.6  #: guard: reaction time assumed before braking (velocity-loop lag)
GUARD_BRAKE_FRACTION = 0.5  #: guard: braking uses this share of g·tan(max_tilt)
GEOFENCE_MARGIN_M = 2.0  #: geofence: stop this far inside Ω (+ 3σ of the nav error)
GEOFENCE_RETURN_S = 2.0  #: geofence: inside the margin, pull back at (depth / this), ...
GEOFENCE_RETURN_MAX_MPS = 2.0  #: ... at most this fast
NEIGHBOUR_MARGIN_M = 3.0  #: neighbour guard: air kept between two airframes (+ 3√2 σ_nav)
NEIGHBOUR_ARM_SLACK_M = 5.0  #: neighbour guard arming: slack for telemetry age (+ 6√2 σ_nav)
NEIGHBOUR_STALE_S = 1.0  #: neighbour guard: arm every tick while a relayed report is older
SPAWN_CLEARANCE_M = 1.0  #: spawn points closer than span/2 + this to a disc are moved out
SPAWN_SEPARATION_M = 5.0  #: spawn points closer than this to another drone's are moved apart
_UP, _DOWN = 0, 1  #: link directions (the LINK stream's first index)
_CRASH_REASONS = frozenset(
    {OutReason.GROUND_IMPACT, OutReason.OBSTACLE, OutReason.COLLISION}
    | {OutReason.NON_FINITE, OutReason.DIVERGED, OutReason.INVERTED}
)
#: Slack of the guard's and the fence's skip test (:func:`_stop_bound_m`): relative, and m.
#: A (drone, hazard) pair farther than its stopping distance grown by this much provably
#: gets an exactly zero correction from the full computation (see :func:`_stop_bound_m`).
_SKIP_REL = 1e-9
_SKIP_ABS_M = 1e-6
#: Up to this many (drone, hazard) pairs the guard and the fence scan them in plain Python
#: (~0.3 µs a pair); beyond, numpy's fixed ~15 µs of calls is the cheaper scan.
_SCALAR_PAIRS_MAX = 64
#: ``shapely.contains_xy`` minus its Python wrapper (argument juggling and a ``prepare``
#: call per call, ~3 µs of the ~4 µs at three drones); the wrapper's body is this ufunc.
_contains_xy = getattr(getattr(shapely, "lib", None), "contains_xy", shapely.contains_xy)


def gnss_params_from_config(gc: GnssConfig) -> GnssParams:
    """The receiver model of a scenario's ``[gnss]`` table.

    ``sigma_m`` in a scenario is the *total* per-axis horizontal σ (white noise and
    Gauss–Markov bias together, what ``nav_sigma_m`` reports and the 3σ inflation uses):
    the preset's white and bias parts are scaled together to reach it (for ``perfect``,
    which has neither, half of σ is white and the rest bias, as in the noisy presets).
    ``rate_hz``, ``lag_s`` and ``bias_tau_s`` replace the preset's values.
    """
    over: dict[str, Any] = {}
    for key in ("rate_hz", "lag_s", "bias_tau_s"):
        v = getattr(gc, key)
        if v is not None:
            over[key] = float(v)
    base = gnss_preset(gc.preset.value, **over)
    if gc.sigma_m is None:
        return base
    sigma = float(gc.sigma_m)
    total = base.total_sigma_m
    if total > 0:
        white, bias = base.sigma_m * sigma / total, base.bias_sigma_m * sigma / total
        return gnss_preset(gc.preset.value, **over, sigma_m=white, bias_sigma_m=bias)
    white = 0.5 * sigma
    bias = math.sqrt(max(sigma * sigma - white * white, 0.0))
    return gnss_preset(
        gc.preset.value,
        **over,
        sigma_m=white,
        sigma_v_m=1.5 * white,
        bias_sigma_m=bias,
        bias_sigma_v_m=1.5 * bias,
        bias_tau_s=over.get("bias_tau_s", 60.0),
    )


@dataclass(frozen=True, slots=True, eq=False)
class BoundarySegments:
    """The straight segments of Ω's outline and hole rings, for the geofence.

    Precomputed once per territory: segment j runs from ``start_m[j]`` to
    ``start_m[j] + delta_m[j]``. Zero-length segments are dropped. Every vertex is the end
    of exactly one segment and the start of the next (the rings are closed), which
    :func:`geofence_velocity` uses to avoid counting a vertex twice. The polygon itself
    (prepared) answers the inside test.
    """

    start_m: NDArray[np.float64]  #: (s, 2) segment start points, m
    delta_m: NDArray[np.float64]  #: (s, 2) end − start, m
    len2_m2: NDArray[np.float64]  #: (s,) squared lengths, m²
    polygon: Any  #: the shapely polygon (prepared), for :meth:`contains`
    #: contiguous (ax, ay, dx, dy, 1/len²), each (s,): the hot loop's operands
    _cols: tuple[NDArray[np.float64], ...] = field(init=False, repr=False, compare=False)
    #: the same per segment, as Python floats, for the scalar scan of a few drones
    _rows: tuple[tuple[float, float, float, float, float], ...] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        a, d = self.start_m, self.delta_m
        cols = (a[:, 0], a[:, 1], d[:, 0], d[:, 1], 1.0 / self.len2_m2)
        object.__setattr__(self, "_cols", tuple(np.ascontiguousarray(c) for c in cols))
        object.__setattr__(self, "_rows", tuple(map(tuple, np.column_stack(cols).tolist())))

    @classmethod
    def from_polygon(cls, polygon: Any) -> BoundarySegments:
        """Segments of a shapely polygon's exterior and interior rings (holes)."""
        starts, deltas = [], []
        for ring in (polygon.exterior, *polygon.interiors):
            xy = np.asarray(ring.coords, dtype=np.float64)[:, :2]  # closed: last == first
            d = np.diff(xy, axis=0)
            keep = np.hypot(d[:, 0], d[:, 1]) > 1e-9
            starts.append(xy[:-1][keep])
            deltas.append(d[keep])
        a = np.concatenate(starts).reshape(-1, 2)
        d = np.concatenate(deltas).reshape(-1, 2)
        shapely.prepare(polygon)
        return cls(a, d, np.einsum("sj,sj->s", d, d), polygon)

    def nearest(
        self, xy_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Nearest point of every segment to every position.

        Parameters
        ----------
        xy_m
            (n, 2) positions, m.

        Returns
        -------
        to_wall_m, t, dist_m
            (n, s, 2) vector from each position to its nearest point on each segment, m;
            (n, s) that point's parameter along the segment in [0, 1]; (n, s) distances, m.
        """
        wx, wy, t, dist = self._components(xy_m)
        return np.stack([wx, wy], axis=-1), t, dist

    def _components(
        self, xy_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`nearest` as (n, s) components wx, wy, t, dist (no (n, s, 2) temporaries)."""
        ax, ay, dx, dy, inv = self._cols
        rx = xy_m[:, 0:1] - ax
        ry = xy_m[:, 1:2] - ay
        t = rx * dx
        t += ry * dy
        t *= inv
        np.maximum(t, 0.0, out=t)  # = np.clip(t, 0, 1) without its dispatch overhead
        np.minimum(t, 1.0, out=t)
        wx = t * dx
        wx -= rx
        wy = t * dy
        wy -= ry
        return wx, wy, t, np.hypot(wx, wy)

    def distance_m(self, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) distance from each position to the nearest boundary point, m."""
        return self._components(xy_m)[3].min(axis=1)

    def contains(self, xy_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(n,) whether each position is strictly inside Ω (in a hole or on the outline: not).

        ``shapely.contains_xy`` on the prepared polygon (its ufunc, called directly):
        vectorised over the points, and a fraction of a numpy crossing-number test's cost
        at a few drones.
        """
        return _contains_xy(self.polygon, xy_m[:, 0], xy_m[:, 1])

    def outside_m(self, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) distance outside Ω, m (0 for a position inside)."""
        inside = self.contains(xy_m)
        out = np.zeros(inside.shape)
        if not inside.all():
            out[~inside] = self.distance_m(xy_m[~inside])
        return out


def braking_speed_mps(
    gap_m: NDArray[np.float64], brake_mps2: NDArray[np.float64] | float, reaction_s: float
) -> NDArray[np.float64]:
    """Largest approach speed that can still be killed within ``gap_m`` (0 for gap ≤ 0).

    d = v t_r + v² / (2 a)  ⇒  v = a (√(t_r² + 2 d / a) − t_r); shapes broadcast.
    """
    a = np.asarray(brake_mps2, dtype=np.float64)
    g = np.maximum(gap_m, 0.0)
    return a * (np.sqrt(reaction_s * reaction_s + 2.0 * g / a) - reaction_s)


def cap_approach(
    vel_cmd_mps: NDArray[np.float64],
    toward: NDArray[np.float64],
    v_allow_mps: NDArray[np.float64],
    vel_now_mps: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Remove from each command the approach speed toward each hazard beyond its limit.

    The component along ``toward`` above ``v_allow_mps`` is taken out; the rest of the
    command (the slide along the hazard) is kept. The corrections of several hazards
    are summed (exact for orthogonal ones, conservative otherwise).

    *Brake first*: the cascade shares its tilt between braking and the tangential part
    of a command, so a drone that already approaches faster than allowed (u > v_allow,
    from ``vel_now_mps``: after a turn of the engine's command, the velocity lags the
    command by ~0.5 s) brakes too softly if the command only asks for v_allow. The limit
    is then lowered to 2 v_allow − u (the velocity error doubled), so the braking share
    of the acceleration grows with the overspeed.

    Parameters
    ----------
    vel_cmd_mps
        (n, 2) commanded ground velocities, m/s.
    toward
        (n, m, 2) unit vectors from each drone toward each hazard.
    v_allow_mps
        (n, m) largest approach speed allowed toward each hazard, m/s (inf: no limit).
    vel_now_mps
        (n, 2) current velocities (None: the cap uses the command alone).

    Returns
    -------
    vel, hit
        (n, 2) velocities to fly; (n,) whether the command was changed.
    """
    return _cap_xy(vel_cmd_mps, toward[..., 0], toward[..., 1], v_allow_mps, vel_now_mps)


def _cap_xy(
    vel_cmd_mps: NDArray[np.float64],
    ux: NDArray[np.float64],
    uy: NDArray[np.float64],
    v_allow_mps: NDArray[np.float64],
    vel_now_mps: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`cap_approach` on the (n, m) components of ``toward`` (the hot-loop form)."""
    if ux.shape[1] == 0:
        return vel_cmd_mps, np.zeros(ux.shape[0], dtype=bool)
    vx, vy = vel_cmd_mps[:, 0:1], vel_cmd_mps[:, 1:2]
    if vel_now_mps is not None:
        u = ux * vel_now_mps[:, 0:1]
        u += uy * vel_now_mps[:, 1:2]
        v_allow_mps = np.where(u > v_allow_mps, 2.0 * v_allow_mps - u, v_allow_mps)
    excess = ux * vx
    excess += uy * vy
    excess -= v_allow_mps
    np.maximum(excess, 0.0, out=excess)
    hit = excess.max(axis=1) > 0.0
    if not hit.any():
        return vel_cmd_mps, hit
    out = np.empty_like(vel_cmd_mps)
    out[:, 0] = vel_cmd_mps[:, 0] - np.einsum("nm,nm->n", excess, ux)
    out[:, 1] = vel_cmd_mps[:, 1] - np.einsum("nm,nm->n", excess, uy)
    return out, hit


def _heading_velocity(
    track: NDArray[np.float64], speed: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n, 2) ground velocity speed · (cos track, sin track), m/s, without column_stack."""
    v = np.empty((track.shape[0], 2))
    np.cos(track, out=v[:, 0])
    np.sin(track, out=v[:, 1])
    v *= speed[:, None]
    return v


def _stop_bound_m(
    fast_mps: NDArray[np.float64], brake_mps2: NDArray[np.float64], reaction_s: float
) -> NDArray[np.float64]:
    """(n,) a conservative stopping distance f t_r + f² / (2 a) from speed ``fast_mps``, m.

    The skip test of the guard and the fence: a hazard whose gap (distance left to its
    margin) exceeds this bound, with ``fast_mps`` ≥ both |commanded| and |current| speed,
    gets no correction. Why exactly none: the allowed approach speed
    :func:`braking_speed_mps` is the inverse of f ↦ f t_r + f² / (2 a), so at a gap
    beyond the stopping distance it exceeds f, and neither the brake-first rule
    (u ≤ |v_now| < v_allow) nor the cap (û · v_cmd ≤ |v_cmd| < v_allow) can bind. The
    slack (relative :data:`_SKIP_REL`, absolute :data:`_SKIP_ABS_M`) makes that hold in
    floating point too: it puts v_allow above f by ≳ 1e-9 f, orders of magnitude above
    the few-ulp round-off of the dot products and of the square root, so the full
    computation's ``max(excess, 0)`` is an exact 0 for every skipped pair (tested near
    the bound in tests/test_plant_fastpaths.py).
    """
    reach = fast_mps * reaction_s + fast_mps * fast_mps / (2.0 * brake_mps2)
    reach *= 1.0 + _SKIP_REL
    reach += _SKIP_ABS_M
    return reach


def _cap_pairs(
    drone: list[int],
    ux: list[float],
    uy: list[float],
    v_allow: list[float],
    vel_cmd: list[list[float]],
    vel_now: list[list[float]] | None,
) -> dict[int, tuple[float, float]] | None:
    """:func:`_cap_xy` on a sparse list of (drone, hazard) pairs, in plain Python floats.

    The guard and the fence skip the pairs their bound (:func:`_stop_bound_m`) proves
    inert; at three drones a handful of pairs remain, and scalar arithmetic on them costs
    a fraction of the two dozen numpy calls of the dense form. Every operation is the
    dense form's, in its order, on IEEE doubles, so the values are bit-identical.

    Parameters
    ----------
    drone
        (p,) drone index of each pair, non-decreasing (``np.nonzero`` order).
    ux, uy
        (p,) unit vector from the drone toward the hazard.
    v_allow
        (p,) largest approach speed allowed, m/s.
    vel_cmd, vel_now
        (n, ≥ 2) commanded and current velocities, m/s, as nested lists (``vel_now``
        None: the cap uses the command alone).

    Returns
    -------
    dict or None
        Drone → its capped (v_x, v_y), for the drones whose command changed; None when a
        drone needs two or more corrections (or a value is NaN). The dense form sums
        the corrections with ``np.einsum``, whose summation order (SIMD lanes, possibly
        fused multiply-adds) depends on the platform: one nonzero term is exact in any
        order, two or more are left to the dense form so the result stays identical.
    """
    corr: dict[int, tuple[float, float]] = {}
    for i, ex, ey, va in zip(drone, ux, uy, v_allow, strict=True):
        if vel_now is not None:  # brake first (see cap_approach)
            nx, ny = vel_now[i][0], vel_now[i][1]
            u = ex * nx + ey * ny
            if u > va:
                va = 2.0 * va - u
        vx, vy = vel_cmd[i][0], vel_cmd[i][1]
        excess = max(ex * vx + ey * vy - va, 0.0)
        if excess > 0.0:
            if i in corr:
                return None
            # + 0.0: the dense sum starts from +0.0, so a -0.0 product comes out +0.0 there
            corr[i] = (excess * ex + 0.0, excess * ey + 0.0)
        elif excess != 0.0:
            return None  # NaN: the dense form decides what it means
    return {i: (vel_cmd[i][0] - cx, vel_cmd[i][1] - cy) for i, (cx, cy) in corr.items()}


def _capped_track_speed(
    capped: dict[int, tuple[float, float]],
    track: NDArray[np.float64],
    speed: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`_track_speed` for the drones in ``capped`` (drone → capped (v_x, v_y), m/s).

    Returns new (n,) track (rad) and speed (m/s) arrays and (n,) which drones changed.
    Per capped drone, numpy's hypot and arctan2 on scalars: the same loops as on arrays
    (not :mod:`math`'s, which round differently), minus the whole-fleet temporaries.
    """
    new_track, new_speed = track.copy(), speed.copy()
    hit = np.zeros(track.shape[0], dtype=bool)
    for i, (vx, vy) in capped.items():
        s = np.hypot(vx, vy)
        new_speed[i] = s
        if s > 1e-6:  # below 1 µm/s the direction is noise: keep the commanded track
            new_track[i] = np.arctan2(vy, vx)
        hit[i] = True
    return new_track, new_speed, hit


def _track_speed(
    v: NDArray[np.float64],
    hit: NDArray[np.bool_],
    track: NDArray[np.float64],
    speed: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(n,) track (rad) and speed (m/s) of the velocities ``v`` (n, 2) where ``hit``.

    A velocity below 1 µm/s keeps the commanded track (its direction is noise).
    """
    new_speed = np.hypot(v[:, 0], v[:, 1])
    new_track = np.where(new_speed > 1e-6, np.arctan2(v[:, 1], v[:, 0]), track)
    return np.where(hit, new_track, track), np.where(hit, new_speed, speed)


def geofence_velocity(
    xy_m: NDArray[np.float64],
    vel_mps: NDArray[np.float64],
    segments: BoundarySegments,
    margin_m: float,
    brake_mps2: NDArray[np.float64],
    *,
    reaction_s: float = 0.6,
    return_s: float = 2.0,
    return_max_mps: float = 2.0,
    vel_now_mps: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Cap each drone's velocity toward Ω's boundary so that it can stop ``margin_m`` inside.

    Like the obstacle guard, per boundary segment: the component of the commanded
    ground velocity toward the segment's nearest point is limited to the braking speed
    of the distance left to the margin (:func:`braking_speed_mps`); the tangential part
    is kept, so the drone slides along the boundary (the grid plant's slide-along).
    Inside the margin band (or outside Ω) the limit turns negative, gap / ``return_s``
    (at most ``return_max_mps``): the command is pulled back toward the margin line.

    Choices: a drone inside Ω is held off every segment near it (a segment whose nearest
    point is its start vertex is skipped: the previous segment, which ends there, already
    holds that vertex); a drone outside Ω (an overshoot, or a nav error) is only pulled
    back across the nearest segment (the others' nearest points are no walls it can hit).

    Parameters
    ----------
    xy_m
        (n, 2) positions the fence believes (the navigation solution), m.
    vel_mps
        (n, 2) commanded ground velocities, m/s.
    segments
        Ω's boundary.
    margin_m
        Distance from the boundary at which the drone should be stopped, m.
    brake_mps2
        (n,) braking deceleration budget per drone, m/s².
    reaction_s, return_s, return_max_mps
        Reaction time before braking, s; time constant and speed cap of the pull-back.
    vel_now_mps
        (n, 2) current (navigation) velocities for :func:`cap_approach`'s brake-first
        rule; None: the command alone.

    Returns
    -------
    vel, hit
        (n, 2) velocities to fly, m/s; (n,) which drones' commands were changed.

    Notes
    -----
    Fast path, bit-identical to the full computation (:func:`_geofence_dense`): the
    (drone, segment) pairs beyond the drone's stopping distance are skipped
    (:func:`_fence_pairs`, :func:`_stop_bound_m`) and the rest capped in Python floats
    (:func:`_cap_pairs`); a drone outside Ω or held by two walls at once (a corner) takes
    the full computation.
    """
    inside = segments.contains(xy_m)
    a = np.asarray(brake_mps2, dtype=np.float64)
    if a.shape != inside.shape:  # broadcast_to costs ~10 µs a call even when it is a no-op
        a = np.broadcast_to(a, inside.shape)
    if not inside.all():  # an overshoot or a nav error (rare): the full computation
        return _geofence_dense(
            xy_m, vel_mps, segments, margin_m, a, reaction_s, return_s, return_max_mps, vel_now_mps
        )
    vel_l = vel_mps.tolist()
    now_l = None if vel_now_mps is None else vel_now_mps.tolist()
    drone, wx, wy, dist = _fence_pairs(
        segments, xy_m, vel_mps, vel_now_mps, vel_l, now_l, a, margin_m, reaction_s
    )
    if not drone:
        return vel_mps, np.zeros(inside.shape, dtype=bool)
    # The few pairs left, in Python floats: the full computation's operations and order.
    a_l = a.tolist()
    tr2 = reaction_s * reaction_s
    pull_floor = -return_max_mps * return_s
    ux, uy, v_allow = [], [], []
    for i, ex, ey, d in zip(drone, wx, wy, dist, strict=True):
        inv = 1.0 / max(d, 1e-9)
        ux.append(ex * inv)  # toward the wall (outward)
        uy.append(ey * inv)
        g = d - margin_m
        ai = a_l[i]
        va = ai * (math.sqrt(tr2 + 2.0 * max(g, 0.0) / ai) - reaction_s)  # braking_speed_mps
        va += min(max(g, pull_floor), 0.0) / return_s  # the pull-back inside the margin
        v_allow.append(va)
    capped = _cap_pairs(drone, ux, uy, v_allow, vel_l, now_l)
    if capped is None:  # two walls capping one drone (a corner): the full computation
        return _geofence_dense(
            xy_m, vel_mps, segments, margin_m, a, reaction_s, return_s, return_max_mps, vel_now_mps
        )
    hit = np.zeros(inside.shape, dtype=bool)
    if not capped:
        return vel_mps, hit
    out = vel_mps.copy()
    for i, vxy in capped.items():
        out[i] = vxy
        hit[i] = True
    return out, hit


def _fence_pairs(
    segments: BoundarySegments,
    xy_m: NDArray[np.float64],
    vel_mps: NDArray[np.float64],
    vel_now_mps: NDArray[np.float64] | None,
    vel_l: list[list[float]],
    now_l: list[list[float]] | None,
    a: NDArray[np.float64],
    margin_m: float,
    reaction_s: float,
) -> tuple[list[int], list[float], list[float], list[float]]:
    """The (drone, segment) pairs :func:`geofence_velocity` must evaluate, as lists.

    A pair is skipped when the full computation provably leaves it alone: its distance
    beyond the margin exceeds the stopping distance from the faster of the commanded
    and the current speed (:func:`_stop_bound_m`), or its nearest point is the segment's
    start vertex (t ≤ 0: held by the previous segment, an infinite gap there). Keeping
    an inert pair would be harmless (it only costs time). ``fmax``/``max``: a NaN current
    velocity leaves the bound to the command, as it leaves the cap (the brake-first test
    is False for NaN). Every drone is inside Ω (the caller sends the others to the full
    computation).

    Parameters
    ----------
    segments
        Ω's boundary.
    xy_m, vel_mps, vel_now_mps
        (n, 2) positions, m; commanded and current velocities, m/s (current: may be None).
    vel_l, now_l
        The velocities as nested lists (``tolist``), shared with the caller.
    a
        (n,) braking budgets, m/s².
    margin_m, reaction_s
        The fence's margin, m, and reaction time, s.

    Returns
    -------
    drone, wx, wy, dist
        (p,) drone index (non-decreasing) and the pair's
        :meth:`BoundarySegments._components` values, bit-identical to them: the vector
        to the nearest point, m, and its length, m.
    """
    n, s = xy_m.shape[0], segments.len2_m2.size
    if n * s > _SCALAR_PAIRS_MAX:  # many pairs: numpy's fixed cost is the smaller one
        fast = np.hypot(vel_mps[:, 0], vel_mps[:, 1])
        if vel_now_mps is not None:
            np.fmax(fast, np.hypot(vel_now_mps[:, 0], vel_now_mps[:, 1]), out=fast)
        bound = _stop_bound_m(fast, a, reaction_s)
        wx, wy, t, dist = segments._components(xy_m)
        near = dist - margin_m <= bound[:, None]
        near &= t > 0.0
        ii, jj = np.nonzero(near)
        return ii.tolist(), wx[ii, jj].tolist(), wy[ii, jj].tolist(), dist[ii, jj].tolist()
    # A few pairs: _components' operations in its order, on Python floats.
    drone: list[int] = []
    wxs: list[float] = []
    wys: list[float] = []
    for i, ((x, y), (vx, vy), a_i) in enumerate(zip(xy_m.tolist(), vel_l, a.tolist(), strict=True)):
        f = math.sqrt(vx * vx + vy * vy)
        if now_l is not None:
            nx, ny = now_l[i]
            f = max(f, math.sqrt(nx * nx + ny * ny))
        b = _stop_bound_m(f, a_i, reaction_s)
        for ax, ay, dx, dy, inv in segments._rows:
            rx = x - ax
            ry = y - ay
            t = (rx * dx + ry * dy) * inv
            if t <= 0.0:
                continue  # the start vertex (NaN goes on, as in the full computation)
            t = min(t, 1.0)
            wx = t * dx - rx
            wy = t * dy - ry
            # sqrt within a few ulp of hypot: the skip test's slack covers that
            if math.sqrt(wx * wx + wy * wy) - margin_m <= b:
                drone.append(i)
                wxs.append(wx)
                wys.append(wy)
    # the kept pairs' distances by numpy's hypot, which math's does not round like
    return drone, wxs, wys, np.hypot(wxs, wys).tolist() if drone else []


def _geofence_dense(
    xy_m: NDArray[np.float64],
    vel_mps: NDArray[np.float64],
    segments: BoundarySegments,
    margin_m: float,
    a: NDArray[np.float64],
    reaction_s: float,
    return_s: float,
    return_max_mps: float,
    vel_now_mps: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`geofence_velocity`'s full computation, vectorised over every (drone, segment).

    Same arguments (``a``: (n,) braking budgets, m/s²) and result. The reference the
    sparse path equals, and its fallback for drones outside Ω and for drones capped by
    two walls at once.
    """
    wx, wy, t, dist = segments._components(xy_m)
    inside = segments.contains(xy_m)
    inv = 1.0 / np.maximum(dist, 1e-9)
    ux, uy = wx * inv, wy * inv  # (n, s): inside -> toward the wall (outward)
    gap = dist - margin_m
    if not inside.all():
        out = ~inside
        near = np.argmin(dist[out], axis=1)
        ux[out], uy[out] = -ux[out], -uy[out]  # outside: away from the wall is further out
        g_out = np.full((int(out.sum()), dist.shape[1]), np.inf)
        g_out[np.arange(near.size), near] = -dist[out, near] - margin_m
        gap[out] = g_out
    vertex = t <= 0.0  # vertex held by the previous segment
    vertex &= inside[:, None]
    gap[vertex] = np.inf
    v_allow = braking_speed_mps(gap, a[:, None], reaction_s)
    pull = np.maximum(gap, -return_max_mps * return_s)  # np.clip, minus its overhead
    np.minimum(pull, 0.0, out=pull)
    pull /= return_s
    v_allow += pull  # the pull-back
    return _cap_xy(vel_mps, ux, uy, v_allow, vel_now_mps)


@dataclass(slots=True)
class _Group:
    """Drones of one airframe model: one vectorised cascade."""

    model: str
    idx: NDArray[np.intp] | slice  #: which drones (a slice when the group is the whole fleet)
    n_rotors: int
    cascade: Cascade
    state: CascadeState
    mass_kg: float
    drag_xy: float
    min_drag_n: float


class _TruthHistory:
    """Recent true states at the read instants, to get a GNSS fix's error at its epoch."""

    def __init__(self, keep_s: float) -> None:
        self.keep_s = keep_s
        self.t: deque[float] = deque()
        self.pos: deque[NDArray[np.float64]] = deque()
        self.vel: deque[NDArray[np.float64]] = deque()

    def push(self, t_s: float, pos: NDArray[np.float64], vel: NDArray[np.float64]) -> None:
        self.t.append(t_s)
        self.pos.append(pos)
        self.vel.append(vel)
        while len(self.t) > 2 and self.t[1] <= t_s - self.keep_s:
            self.t.popleft()
            self.pos.popleft()
            self.vel.popleft()

    def at(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Linear interpolation at ``t_s`` (held beyond both ends), as the receiver does."""
        times = np.fromiter(self.t, dtype=np.float64, count=len(self.t))
        i = int(np.searchsorted(times, t_s, side="right"))
        if i == 0:
            return self.pos[0], self.vel[0]
        if i == len(times):
            return self.pos[-1], self.vel[-1]
        a = (t_s - times[i - 1]) / (times[i] - times[i - 1])
        return (
            (1 - a) * self.pos[i - 1] + a * self.pos[i],
            (1 - a) * self.vel[i - 1] + a * self.vel[i],
        )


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
        Run the onboard obstacle guard (collision prevention, see :meth:`_guard`). On by
        default, as on a real survey drone; off shows what the engine alone does.
    geofence
        Run the onboard geofence (:func:`geofence_velocity` on Ω's outline and holes, see
        :meth:`_fence`). On by default; off shows how far the engine's commands carry a
        physical drone out of Ω.
    neighbour_guard
        Run the onboard neighbour guard (drone-drone collision prevention on the relayed
        telemetry, see :meth:`_neighbour_guard`). On by default, like the other guards;
        off leaves separation to the engine alone, as in the paper.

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
        sc = spec
        pc = sc.physics
        fleet = spec.fleet
        n = fleet.n
        seed = int(spec.seed)
        (self._ap_every,) = check_rates(pc.physics_hz, pc.autopilot_hz)
        self._spec = spec
        self._n = n
        self.physics_hz = int(pc.physics_hz)
        self.autopilot_hz = int(pc.autopilot_hz)
        self._dt = 1.0 / self.physics_hz
        self._dt_ap = 1.0 / self.autopilot_hz
        self._k = 0  # global physics step
        self._closed = False

        # --- world and bodies ------------------------------------------------------------
        self._world = World(
            self.physics_hz,
            obstacles=spec.area.obstacles,
            obstacle_height_m=pc.obstacle_height_m,
        )
        airframes = [load_airframe(m) for m in fleet.model]
        half_span = np.array(
            [
                float(np.linalg.norm(af.rotor_pos_m, axis=1).max()) + af.rotor_radius_m
                for af in airframes
            ]
        )
        obstacles = spec.area.obstacles
        self._obs_c = np.asarray(obstacles.center_m, dtype=np.float64).reshape(-1, 2)
        # contiguous (m,) centre coordinates for the guard's hot loop
        self._obs_cx = np.ascontiguousarray(self._obs_c[:, 0])
        self._obs_cy = np.ascontiguousarray(self._obs_c[:, 1])
        self._obs_r = np.asarray(obstacles.radius_m, dtype=np.float64).reshape(-1)
        self._segments = BoundarySegments.from_polygon(spec.area.polygon)
        start_xy = self._spawn_apart(
            np.asarray(spec.start_pos_m, dtype=np.float64),
            np.asarray(spec.start_heading_rad, dtype=np.float64).reshape(-1),
            half_span,
        )
        start_xy = self._spawn_clear(start_xy, half_span)
        start = np.column_stack([start_xy, np.full(n, float(spec.altitude_m))])
        self.obstacle_guard = bool(obstacle_guard)
        # Guard: the disc as the airframe's centre sees it, and each drone's braking budget.
        self._guard_r = self._obs_r[None, :] + half_span[:, None] + GUARD_MARGIN_M  # (n, m)
        self._guard_a = np.array(
            [GUARD_BRAKE_FRACTION * G_MPS2 * math.tan(af.max_tilt_rad) for af in airframes]
        )
        self._guard_hits = np.zeros(n, dtype=np.int64)  # autopilot steps the guard acted
        # the same operands as Python floats, for the scalar scan of a few (drone, disc) pairs
        self._guard_rows = (
            self._obs_cx.tolist(),
            self._obs_cy.tolist(),
            self._guard_r.tolist(),
            self._guard_a.tolist(),
        )
        self._guard_armed = False
        # Geofence on Ω's outline and holes (margin set below, once the GNSS σ is known).
        self.geofence = bool(geofence)
        self._fence_hits = np.zeros(n, dtype=np.int64)  # autopilot steps the fence acted
        self._fence_near = False  # some drone may reach the margin this tick
        self._max_outside_m = np.zeros(n)  # largest true excursion outside Ω per drone
        self._v_top = np.array([af.max_speed_mps for af in airframes], dtype=np.float64)
        lc = sc.link
        in_air = math.ceil((lc.latency_s + lc.jitter_s) / sc.tick_s + 1e-9) + 1
        self._recent_speed = np.zeros((in_air, n))  # speeds of the last commands sent, m/s
        self._groups: list[_Group] = []
        models = list(dict.fromkeys(fleet.model))
        k_max = max(af.n_rotors for af in airframes)
        w_hover = np.zeros((n, k_max))
        cfg_crab = bool(sc.autopilot.crab_compensation)
        for model in models:
            members = np.flatnonzero(np.array([m == model for m in fleet.model]))
            af = airframes[int(members[0])]
            vehicle = vehicle_params(af)
            config = CascadeConfig(
                crab_compensation=cfg_crab,
                max_yaw_rate_radps=float(np.min(fleet.max_turn_rate_radps[members])),
            )
            cascade = Cascade.build(vehicle, designed_gains(model, self.autopilot_hz), config)
            idx: NDArray[np.intp] | slice = slice(None) if len(models) == 1 else members
            w_hover[members, : af.n_rotors] = cascade.hover_rotor_speed_radps(members.size)
            self._groups.append(
                _Group(
                    model=model,
                    idx=idx,
                    n_rotors=af.n_rotors,
                    cascade=cascade,
                    state=None,  # type: ignore[arg-type]  # set below from the first state
                    mass_kg=af.mass_kg,
                    drag_xy=af.drag_coeff_xy_n_per_mps2,
                    min_drag_n=af.drag_coeff_xy_n_per_mps2 * WIND_MIN_AIRSPEED_MPS**2,
                )
            )
        self._swarm = MultirotorSwarm(
            self._world,
            airframes,
            start,
            start_yaw_rad=spec.start_heading_rad,
            battery_wh=fleet.battery_wh,
            initial_rotor_speed_radps=w_hover,
            ground_effect=pc.ground_effect,
            aero_every=self._ap_every,
            # A diverged drone is out with its reason (like a crash); the rest fly on.
            failure_policy=FailurePolicy.MARK,
        )
        self._rotor_cmd = w_hover.copy()
        self._thrust_world = np.zeros((n, 3))
        self._thrust_world[:, 2] = [af.mass_kg * G_MPS2 for af in airframes]

        # --- disturbances: wind, GNSS, baro ----------------------------------------------
        wc = sc.wind
        self._wind: WindField = make_wind(
            wc.model.value,
            rng=rng_for(seed, Stream.WIND),
            speed_mps=wc.speed_mps,
            from_deg=wc.from_deg,
            gust_amplitude_mps=wc.gust_amplitude_mps,
            gust_length_m=wc.gust_length_m,
            gust_start_s=wc.gust_start_s,
            altitude_m=float(spec.altitude_m),
            airspeed_mps=wc.turbulence_airspeed_mps,
            dt_s=self._dt_ap,
            shear_exponent=wc.shear_exponent if wc.shear_exponent > 0 else None,
            shear_ref_height_m=wc.shear_ref_height_m,
        )
        # A steady uniform field is sampled once (the hot loop then skips the call).
        self._wind_steady = isinstance(self._wind, ConstantWind | NoWind)
        self.gnss_params = gnss_params_from_config(sc.gnss)
        #: per-axis σ of the position the swarm sees (the mission's optional 3σ inflation)
        self.nav_sigma_m = float(self.gnss_params.total_sigma_m)
        #: the fence runs on the nav solution, so its margin covers 3σ of the nav error
        self.fence_margin_m = GEOFENCE_MARGIN_M + 3.0 * self.nav_sigma_m
        # Neighbour guard: (n, n) disc radius of drone j as drone i's centre sees it; both
        # positions are nav solutions, so 3σ of their difference (√2 σ per axis) is added.
        self.neighbour_guard = bool(neighbour_guard)
        self._nbr_r = (
            half_span[:, None]
            + half_span[None, :]
            + NEIGHBOUR_MARGIN_M
            + 3.0 * math.sqrt(2.0) * self.nav_sigma_m
        )
        self._nbr_rows = self._nbr_r.tolist()
        self._nbr_hits = np.zeros(n, dtype=np.int64)  # autopilot steps it changed a command
        self._nbr_armed = False
        self._rep_t = np.zeros(n)  # telemetry time of each drone's newest usable report
        #: per drone: the neighbour reports it last received (t, xy, v_en, live), or None
        self._peer_view: list[
            tuple[list[float], list[list[float]], list[list[float]], list[bool]] | None
        ] = [None] * n
        self._gnss = GnssReceiver(self.gnss_params, n, rng_for(seed, Stream.GNSS))
        self._baro_rng = rng_for(seed, Stream.GNSS, 1)
        # Baro noise drawn a second of autopilot steps at a time: the Generator fills a
        # (rows, n) block in the order of successive (n,) draws, so the values are the
        # same as one draw per step, for one numpy call in 48.
        self._baro_block = np.empty((0, n))
        self._baro_row = 0
        rate = self.gnss_params.rate_hz
        self._gnss_every_ap = rate is None  # 'perfect': a fix at every autopilot step
        period = self._dt_ap if rate is None else 1.0 / rate
        self._history = _TruthHistory(self.gnss_params.lag_s + period + 0.5)
        self._nav_err_pos = np.zeros((n, 3))
        self._nav_err_vel = np.zeros((n, 3))
        self._has_fix = np.zeros(n, dtype=bool)
        self._fresh_fix = np.zeros(n, dtype=bool)  # a fix since the last autopilot step
        self._any_fresh = False  # = self._fresh_fix.any(), kept without a numpy reduction
        self._fix_epoch_s = np.zeros(n)  # epoch (truth time) of each drone's last fix
        self._fix_t_s = np.zeros(n)  # when that fix reached the navigation filter
        #: telemetry whose fix is older than this reports 'no fix' (reporting False)
        self.nav_timeout_s = (
            NAV_TIMEOUT_MIN_S if rate is None else max(NAV_TIMEOUT_MIN_S, NAV_TIMEOUT_FIXES / rate)
        )
        self._n_no_fix = 0  # telemetry packets received with a fix older than the timeout
        self._estimator = WindEstimator(n, period, q=WIND_Q, r=WIND_R)

        # --- links ---------------------------------------------------------------------
        lc = sc.link
        link = Link(latency_s=lc.latency_s, jitter_s=lc.jitter_s, loss=lc.loss)
        self._uplink = [
            DelayLine(link, self._dt, rng_for(seed, Stream.LINK, _UP, i)) for i in range(n)
        ]
        self._downlink = [
            DelayLine(link, self._dt, rng_for(seed, Stream.LINK, _DOWN, i)) for i in range(n)
        ]
        self._cmd_track = np.array(spec.start_heading_rad, dtype=np.float64).copy()
        self._cmd_speed = np.zeros(n)
        self._cmd_alt = np.full(n, float(spec.altitude_m))
        self._deliveries: list[list[int]] = [[] for _ in range(n)]  # physics steps
        self._fly_track, self._fly_speed = self._cmd_track, self._cmd_speed  # after the guard

        # --- faults --------------------------------------------------------------------
        self._fault_steps: dict[int, list[int]] = {}
        self._pending_events: list[Event] = []
        for i, f in enumerate(sc.faults):
            if f.drone is not None and f.drone >= n:
                raise ScenarioError(f"faults[{i}].drone", f.drone, f"a drone index in 0..{n - 1}")
            if f.kind is FaultKind.DRONE_LOSS:
                step = self._step_at(float(f.at_s))  # type: ignore[arg-type]
                self._fault_steps.setdefault(step, []).append(int(f.drone))  # type: ignore[arg-type]
            elif f.kind is FaultKind.GNSS_DROPOUT:
                self._gnss.set_dropout(int(f.drone), float(f.from_s), float(f.to_s))  # type: ignore[arg-type]
                self._pending_events.append(
                    Event(float(f.from_s), "gnss_dropout", int(f.drone), {"to_s": float(f.to_s)})  # type: ignore[arg-type]
                )
            else:
                for line in (*self._uplink, *self._downlink):
                    line.add_blackout(float(f.from_s), float(f.to_s))  # type: ignore[arg-type]
                self._pending_events.append(
                    Event(float(f.from_s), "link_blackout", None, {"to_s": float(f.to_s)})  # type: ignore[arg-type]
                )
        self._pending_events.sort(key=lambda e: e.t_s)
        self._events: list[Event] = []
        self._n_crash_seen = 0

        # --- initial state, first fix, observation -------------------------------------
        self._read_k = -1
        self._read(0)
        self._nav_pos, self._nav_vel = self._pos.copy(), self._vel.copy()
        for g in self._groups:
            g.state = g.cascade.initial_state(self._estimated(g))
        self._prev_vel = self._vel.copy()
        self._wind_now = self._wind.velocity(0.0, self._pos)
        self._next_fix_k = 0
        self._gnss_epoch(0)
        # The pre-flight fix, taken on the ground link before the mission starts.
        self._rep_pos = self._nav_horizontal(0)[0][:, :2].copy()
        self._rep_vel = np.zeros((n, 2))
        self._rep_heading = np.array(spec.start_heading_rad, dtype=np.float64).copy()
        self._obs = self._observation(np.ones(n, dtype=bool))
        if self.neighbour_guard:  # the pre-flight reports, on the ground link before take-off
            self._peer_view = [self._relay_snapshot()] * n

        # --- per-tick log for metrics and series (see _log_tick) ------------------------
        self._wall_s = 0.0
        self._log: list[tuple[Any, ...]] = []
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

        ``obstacle_guard`` defaults to the scenario's ``autopilot.obstacle_guard``,
        ``geofence`` to ``autopilot.geofence`` if the scenario schema has it, else True,
        ``neighbour_guard`` to ``autopilot.neighbour_guard`` (else True).
        """
        ac = spec.autopilot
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
        return self._estimator.estimate_mps

    def _step_at(self, t_s: float) -> int:
        """The first physics step at or after ``t_s``."""
        return max(0, math.ceil(t_s * self.physics_hz - 1e-9))

    # -- the tick ------------------------------------------------------------------------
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
        self._uplink_send(k0, commands)  # mission tick: the engine's commands go up
        self._arm_guard(dt_s)
        if self.neighbour_guard:
            self._arm_neighbours(dt_s)
        ap_every, swarm, faults = self._ap_every, self._swarm, self._fault_steps
        k = k0
        while k < k_end:
            if k in faults:  # scenario faults, at their physics step
                self._inject(k)
            if k >= self._next_fix_k:  # GNSS epochs, at the receiver's rate -> downlink
                self._gnss_epoch(k)
            if k % ap_every == 0:  # autopilot_hz: uplink -> nav -> wind est. -> cascade
                self._autopilot(k)
            # physics_hz: hold the rotor command (and the drag on v - w) until the next event
            nxt = min(k_end, (k // ap_every + 1) * ap_every, self._next_fix_k)
            if faults:
                nxt = min(nxt, self._next_fault_k(k))
            swarm.step(self._rotor_cmd, self._wind_now, nxt - k)
            k = nxt
        self._k = k_end
        if self._gnss_every_ap or k_end >= self._next_fix_k:
            self._gnss_epoch(k_end)  # the fix at the tick boundary (perfect: always)
        self._downlink_send(k_end)  # mission tick: every drone's nav solution goes down ...
        arrived = self._downlink_receive(k_end)  # ... and what is due comes out
        self._obs = self._observation(arrived)
        self._collect_events()
        self._log_tick()
        self._wall_s += time.perf_counter() - wall0
        return self._obs

    # -- the rates' bodies ---------------------------------------------------------------
    def _read(self, k: int) -> None:
        """Read the true state at step ``k`` (once) and record it for the GNSS."""
        if self._read_k == k:
            return
        pos, vel, _quat, omega_b = self._swarm.state()
        self._pos, self._vel, self._omega_b = pos, vel, omega_b
        self._rot = self._swarm.rotation()
        t = k * self._dt
        self._gnss.push_truth(t, pos, vel)
        self._history.push(t, pos, vel)
        self._read_k = k

    def _gnss_epoch(self, k: int) -> None:
        """Ask the receivers for a fix at step ``k``; a new fix resets that drone's nav error."""
        self._read(k)
        t = k * self._dt
        fix = self._gnss.measure(t)
        rate = self.gnss_params.rate_hz
        if rate is None:
            self._next_fix_k = (k // self._ap_every + 1) * self._ap_every
        else:
            j = math.floor(t * rate + 1e-9) + 1
            self._next_fix_k = self._step_at(j / rate)
        new = fix.new
        if not new.any():
            return
        epoch = float(fix.epoch_s[np.flatnonzero(new)[0]])
        pos_e, vel_e = self._history.at(epoch)
        self._nav_err_pos[new] = fix.pos_m[new] - pos_e[new]
        self._nav_err_vel[new] = fix.vel_mps[new] - vel_e[new]
        self._has_fix |= new
        self._fresh_fix |= new
        self._any_fresh = True
        self._fix_epoch_s[new] = epoch
        self._fix_t_s[new] = t

    def _nav_horizontal(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The onboard navigation solution at step ``k`` (truth read there), z untouched.

        The last fix propagated to now by the IMU (a delayed-state EKF): the fix's
        position and velocity errors stay, its lag does not, and the velocity error
        integrates over the time since the fix's epoch (a few cm between fixes; the
        growing dead-reckoning error in a GNSS dropout). Returns (n, 3) position (true z)
        and (n, 3) velocity, m and m/s.
        """
        self._read(k)
        age = k * self._dt - self._fix_epoch_s
        pos = self._pos + self._nav_err_pos
        pos[:, :2] += self._nav_err_vel[:, :2] * age[:, None]
        pos[:, 2] = self._pos[:, 2]
        return pos, self._vel + self._nav_err_vel

    def _baro_noise(self) -> NDArray[np.float64]:
        """(n,) this autopilot step's baro altitude noise, m (see ``_baro_block``)."""
        if self._baro_row == self._baro_block.shape[0]:
            draw = self._baro_rng.standard_normal((self.autopilot_hz, self._n))
            self._baro_block = BARO_SIGMA_M * draw
            self._baro_row = 0
        row = self._baro_block[self._baro_row]
        self._baro_row += 1
        return row

    def _autopilot(self, k: int) -> None:
        """One autopilot period: take delivered commands, navigate, estimate wind, run the cascades."""
        self._read(k)
        pos, vel = self._pos, self._vel
        for i, line in enumerate(self._uplink):
            if len(line):
                got = line.pop_ready(k)
                if got:
                    if self.neighbour_guard:  # the packet also relays the others' telemetry
                        pkt = got[-1]
                        self._cmd_track[i], self._cmd_speed[i], self._cmd_alt[i] = pkt[:3]
                        self._peer_view[i] = pkt[3]
                    else:
                        self._cmd_track[i], self._cmd_speed[i], self._cmd_alt[i] = got[-1]
                    self._deliveries[i].append(k)
        # Onboard navigation: the last fix propagated by the IMU (lag-free), baro z.
        nav_pos, nav_vel = self._nav_horizontal(k)
        nav_pos[:, 2] += self._baro_noise()
        self._nav_pos, self._nav_vel = nav_pos, nav_vel
        # Wind estimate on each new fix: z = v_ground,nav - v_air (drag balance).
        if self._any_fresh:
            accel = (vel - self._prev_vel) / self._dt_ap
            v_air = np.zeros((self._n, 2))
            ok = np.zeros(self._n, dtype=bool)
            for g in self._groups:
                v_air[g.idx], ok[g.idx] = air_velocity_from_thrust(
                    self._thrust_world[g.idx],
                    accel[g.idx],
                    g.mass_kg,
                    g.drag_xy,
                    min_drag_n=g.min_drag_n,
                )
            valid = ok & self._fresh_fix & self._swarm.alive
            self._estimator.update(nav_vel[:, :2], v_air, valid)
            self._fresh_fix[:] = False
            self._any_fresh = False
        self._prev_vel = vel
        wind_est = self._estimator.estimate_mps
        track, speed = self._cmd_track, self._cmd_speed
        if self._fence_near:
            # all inside: every excursion is 0 and the (>= 0) running max stays as it is
            if not self._segments.contains(pos[:, :2]).all():
                out = np.where(self._swarm.alive, self._segments.outside_m(pos[:, :2]), 0.0)
                np.maximum(self._max_outside_m, out, out=self._max_outside_m)
            if self.geofence:
                track, speed = self._fence(nav_pos[:, :2], nav_vel[:, :2], track, speed)
        # The neighbour guard acts before the obstacle guard: its view of the others is
        # relayed telemetry (late, GNSS errors), the obstacle guard's range sensor is exact.
        if self._nbr_armed:
            track, speed = self._neighbour_guard(k, nav_pos, nav_vel, track, speed)
        # The obstacle guard acts last: where a disc comes closer to the outline than the
        # two margins together there is no command satisfying both, and a touch is a crash
        # while a breach of the fence's margin is not.
        if self._guard_armed:
            track, speed = self._guard(pos, track, speed)
        self._fly_track, self._fly_speed = track, speed
        for g in self._groups:
            s = g.idx
            cmd = CascadeCommand(track[s], speed[s], self._cmd_alt[s])
            out, g.state = g.cascade.step(
                g.state, self._estimated(g), cmd, wind_est[s], self._dt_ap
            )
            if isinstance(s, slice):
                self._rotor_cmd[:, : g.n_rotors] = out.rotor_speed_radps
            else:
                self._rotor_cmd[s, : g.n_rotors] = out.rotor_speed_radps
            self._thrust_world[s] = out.thrust_world_n
        # The wind at the drones, for the drag of the next autopilot period.
        if not self._wind_steady:
            self._wind_now = self._wind.velocity(k * self._dt, pos)

    def _guard(
        self, pos: NDArray[np.float64], track: NDArray[np.float64], speed: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Onboard collision prevention: cap the approach speed toward each obstacle disc.

        The engine steers clear of obstacles on the grid's terms (an instant turn; a
        blocked move slides along the wall); a real vehicle needs distance to turn and
        stop. Like PX4's collision prevention, the guard sees the obstacles with a range
        sensor (the true relative geometry) and limits the commanded ground velocity's
        component toward each disc to the speed it can still kill before the margin:
        d = v t_r + v² / (2 a)  ⇒  v_allow = a (√(t_r² + 2 d / a) − t_r), d the distance from
        the airframe to the disc minus :data:`GUARD_MARGIN_M`, t_r = :data:`GUARD_REACTION_S`,
        a = :data:`GUARD_BRAKE_FRACTION` · g tan(tilt_max). The tangential component is
        kept, so the drone slides around the disc (the grid plant's slide-along), unless
        the drone already closes faster than allowed: then :func:`cap_approach` brakes
        first. Returns the (track, speed) to fly; counts the steps it changed a command.
        """
        vel_now = self._vel[:, :2]
        drone, rx, ry, dist, gap = self._guard_pairs(pos, speed)
        if not drone:
            return track, speed
        v = _heading_velocity(track, speed)  # (n, 2)
        # The few pairs left, in Python floats: the full computation's operations and order.
        a_l = self._guard_rows[3]
        tr2 = GUARD_REACTION_S * GUARD_REACTION_S
        ux, uy, v_allow = [], [], []
        for i, x, y, d, g in zip(drone, rx, ry, dist, gap, strict=True):
            inv = -1.0 / max(d, 1e-9)  # toward = drone -> disc centre
            ux.append(x * inv)
            uy.append(y * inv)
            ai = a_l[i]
            v_allow.append(ai * (math.sqrt(tr2 + 2.0 * max(g, 0.0) / ai) - GUARD_REACTION_S))
        # The range sensor sees the closing speed too: brake first when already too fast.
        capped = _cap_pairs(drone, ux, uy, v_allow, v.tolist(), vel_now.tolist())
        if capped is None:  # two discs capping one drone, or a NaN: the full computation
            return self._guard_dense(pos, v, track, speed)
        if not capped:
            return track, speed
        new_track, new_speed, hit = _capped_track_speed(capped, track, speed)
        self._guard_hits += hit
        return new_track, new_speed

    def _guard_pairs(
        self, pos: NDArray[np.float64], speed: NDArray[np.float64]
    ) -> tuple[list[int], list[float], list[float], list[float], list[float]]:
        """The (drone, disc) pairs the guard must evaluate, as lists.

        A pair is skipped when its gap exceeds the stopping distance from the faster of
        the commanded and the current speed (:func:`_stop_bound_m`: its cap is provably
        an exact 0). ``abs``: a negative commanded speed flies backwards at |speed|;
        ``fmax``/``max``: a NaN current velocity leaves the bound to the command, as it
        leaves the cap (the brake-first test is False for NaN).

        Parameters
        ----------
        pos
            (n, 3) true positions, m.
        speed
            (n,) commanded speeds, m/s.

        Returns
        -------
        drone, rx, ry, dist, gap
            (p,) drone index (non-decreasing); disc centre → drone, m; its length, m;
            the length minus the guard radius, m (the full computation's values).
        """
        vel_now = self._vel
        if self._n * self._obs_r.size > _SCALAR_PAIRS_MAX:
            rx = pos[:, 0:1] - self._obs_cx  # (n, m) disc centre -> drone, x and y
            ry = pos[:, 1:2] - self._obs_cy
            dist = rx * rx
            dist += ry * ry
            np.sqrt(dist, out=dist)
            gap = dist - self._guard_r  # (n, m)
            fast = np.fmax(np.abs(speed), np.hypot(vel_now[:, 0], vel_now[:, 1]))
            near = gap <= _stop_bound_m(fast, self._guard_a, GUARD_REACTION_S)[:, None]
            ii, jj = np.nonzero(near)
            return (
                ii.tolist(),
                rx[ii, jj].tolist(),
                ry[ii, jj].tolist(),
                dist[ii, jj].tolist(),
                gap[ii, jj].tolist(),
            )
        # A few pairs: the same operations in the same order, on Python floats.
        cx, cy, guard_r, guard_a = self._guard_rows
        drone: list[int] = []
        rxs: list[float] = []
        rys: list[float] = []
        dists: list[float] = []
        gaps: list[float] = []
        for i, (p, v, s, r_i, a_i) in enumerate(
            zip(pos.tolist(), vel_now.tolist(), speed.tolist(), guard_r, guard_a, strict=True)
        ):
            f = max(abs(s), math.sqrt(v[0] * v[0] + v[1] * v[1]))
            bound = _stop_bound_m(f, a_i, GUARD_REACTION_S)
            for x0, y0, r in zip(cx, cy, r_i, strict=True):
                rx = p[0] - x0
                ry = p[1] - y0
                d = math.sqrt(rx * rx + ry * ry)
                if d - r <= bound:
                    drone.append(i)
                    rxs.append(rx)
                    rys.append(ry)
                    dists.append(d)
                    gaps.append(d - r)
        return drone, rxs, rys, dists, gaps

    def _guard_dense(
        self,
        pos: NDArray[np.float64],
        v: NDArray[np.float64],
        track: NDArray[np.float64],
        speed: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`_guard`'s full computation, vectorised over every (drone, disc) pair.

        ``pos``: (n, 3) true positions, m; ``v``: (n, 2) commanded velocities, m/s;
        ``track``, ``speed``: (n,) the command. The reference the sparse path equals,
        and its fallback.
        """
        rx = pos[:, 0:1] - self._obs_cx  # (n, m) disc centre -> drone, x and y
        ry = pos[:, 1:2] - self._obs_cy
        dist = rx * rx
        dist += ry * ry
        np.sqrt(dist, out=dist)
        gap = dist - self._guard_r  # (n, m)
        v_allow = braking_speed_mps(gap, self._guard_a[:, None], GUARD_REACTION_S)
        inv = -1.0 / np.maximum(dist, 1e-9)  # toward = drone -> disc centre
        v, hit = _cap_xy(v, rx * inv, ry * inv, v_allow, self._vel[:, :2])
        if not hit.any():
            return track, speed
        self._guard_hits += hit
        return _track_speed(v, hit, track, speed)

    def _fence(
        self,
        xy: NDArray[np.float64],
        vel_now: NDArray[np.float64],
        track: NDArray[np.float64],
        speed: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Onboard geofence (like PX4's): keep the commanded velocity from leaving Ω.

        The engine's look-ahead rejects headings whose ray leaves Ω, but it assumes the
        grid plant's instant turns; a physical drone at 12 m/s needs ~20 m to turn. The
        fence (:func:`geofence_velocity`) caps the velocity component toward each nearby
        boundary segment so the drone can stop :attr:`fence_margin_m` inside, with the
        guard's braking budget and reaction time. It runs on the *navigation* position
        ``xy`` and velocity ``vel_now`` (a geofence has no sensor of the boundary), hence
        the margin's 3σ term. Returns the (track, speed) to fly; counts the steps it
        changed a command.
        """
        v = _heading_velocity(track, speed)
        v, hit = geofence_velocity(
            xy,
            v,
            self._segments,
            self.fence_margin_m,
            self._guard_a,
            reaction_s=GUARD_REACTION_S,
            return_s=GEOFENCE_RETURN_S,
            return_max_mps=GEOFENCE_RETURN_MAX_MPS,
            vel_now_mps=vel_now,
        )
        if not hit.any():
            return track, speed
        self._fence_hits += hit
        return _track_speed(v, hit, track, speed)

    def _arm_fence(self, dt_s: float, v_mps: NDArray[np.float64]) -> None:
        """Arm the fence (and the 48 Hz excursion log) only if a drone can reach its margin.

        Same bound as :meth:`_arm_guard` (``v_mps``: the fastest command of the tick), on
        the navigation position of the last autopilot step, plus a metre of slack for its
        change since; a drone inside the margin band or outside Ω always arms it.
        """
        xy = self._nav_pos[:, :2]
        gap = self._segments.distance_m(xy) - self.fence_margin_m
        reach = v_mps * (1.25 * dt_s + GUARD_REACTION_S) + v_mps * v_mps / (2.0 * self._guard_a)
        self._fence_near = bool(((gap <= reach + 1.0) | ~self._segments.contains(xy)).any())

    def _arm_guard(self, dt_s: float) -> None:
        """Arm the guard for this tick only if some drone could reach a disc's guard zone.

        Bound: the fastest command the drone can be flying during this tick (the one it
        flies, or any still in the uplink, capped at its top speed) for the whole tick, then
        its stopping distance from that speed; drones farther than that from every disc
        need no check this tick.
        """
        self._guard_armed = False
        v = np.minimum(np.maximum(self._fly_speed, self._recent_speed.max(axis=0)), self._v_top)
        self._arm_fence(dt_s, v)
        if not (self.obstacle_guard and self._obs_r.size):
            return
        self._read(self._k)
        rel = self._pos[:, None, :2] - self._obs_c[None, :, :]
        gap = np.sqrt(np.einsum("nmj,nmj->nm", rel, rel)) - self._guard_r
        # 1.25 v over the tick: the flown speed may overshoot the command a little.
        reach = v * (1.25 * dt_s + GUARD_REACTION_S) + v * v / (2.0 * self._guard_a)
        self._guard_armed = bool((gap <= reach[:, None]).any())

    # -- neighbour guard (opt-in) --------------------------------------------------------
    def _relay_snapshot(
        self,
    ) -> tuple[list[float], list[list[float]], list[list[float]], list[bool]]:
        """The ground station's newest reports of every drone, as a command packet relays them.

        (t of each report, s; its position (x, y), m; its velocity (v_e, v_n), m/s;
        whether the drone is flying), as Python lists: the neighbour guard's plain-Python
        scan reads them, and one snapshot is shared by the packets of one tick (read only).
        """
        return (
            self._rep_t.tolist(),
            self._rep_pos.tolist(),
            self._rep_vel.tolist(),
            self._obs.active.tolist(),
        )

    def _neighbour_guard(
        self,
        k: int,
        nav_pos: NDArray[np.float64],
        nav_vel: NDArray[np.float64],
        track: NDArray[np.float64],
        speed: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Onboard drone-drone collision prevention: each other drone is a moving disc.

        Drone i sees drone j where j's newest relayed report (position q_j and velocity
        w_j at report time t_j) puts it now, q_j + w_j (t − t_j), and itself at its
        navigation solution p_i, v_i. With u the unit vector from i toward j, the gap
        g = |q_j − p_i| − R_ij (R_ij = span_i/2 + span_j/2 + :data:`NEIGHBOUR_MARGIN_M` +
        3√2 ``nav_sigma_m``) and V = :func:`braking_speed_mps` (g, a_i, t_r) (the obstacle
        guard's budget and reaction time), the *relative* approach is capped:
        (v_cmd − w_j) · u ≤ V, i.e. :func:`cap_approach` with the limit V + w_j · u on the
        drone's own velocity (brake first on v_i, which in the relative frame is the same
        rule). Each drone caps the whole relative approach, as if the other held its course
        (a moving obstacle): when both act, the pair brakes with twice the budget assumed,
        and the velocity loop's lag damps the overlap of their corrections.

        A pair is skipped when g exceeds the stopping distance from |v_i|max + |w_j|
        (:func:`_stop_bound_m`): then V + w_j · u > |v_i|max and the cap provably cannot
        bind. ``nav_pos``/``nav_vel``: (n, 3) navigation solution, m and m/s;
        ``track``/``speed``: (n,) the command so far. Returns the (track, speed) to fly;
        counts the steps it changed a command (``neighbour_guard_steps``).
        """
        t = k * self._dt
        n = self._n
        vel_cmd = _heading_velocity(track, speed)
        vc = vel_cmd.tolist()
        vn = nav_vel[:, :2].tolist()
        p = nav_pos[:, :2].tolist()
        flying = (self._swarm.status == int(DroneStatus.FLYING)).tolist()
        a_l = self._guard_rows[3]
        tr2 = GUARD_REACTION_S * GUARD_REACTION_S
        drone: list[int] = []
        ux: list[float] = []
        uy: list[float] = []
        v_allow: list[float] = []
        for i in range(n):
            view = self._peer_view[i]
            if not flying[i] or view is None:
                continue
            t_rep, q, w, live = view
            px, py = p[i]
            f = max(math.hypot(*vc[i]), math.hypot(*vn[i]))
            a_i = a_l[i]
            for j in range(n):
                if j == i or not live[j]:
                    continue
                age = t - t_rep[j]
                wx, wy = w[j]
                rx = q[j][0] + wx * age - px  # drone i -> where it believes drone j is
                ry = q[j][1] + wy * age - py
                d = math.hypot(rx, ry)
                gap = d - self._nbr_rows[i][j]
                if gap > _stop_bound_m(f + math.hypot(wx, wy), a_i, GUARD_REACTION_S):
                    continue
                inv = 1.0 / max(d, 1e-9)
                ex, ey = rx * inv, ry * inv
                va = a_i * (math.sqrt(tr2 + 2.0 * max(gap, 0.0) / a_i) - GUARD_REACTION_S)
                drone.append(i)
                ux.append(ex)
                uy.append(ey)
                v_allow.append(va + ex * wx + ey * wy)  # relative cap on the own velocity
        if not drone:
            return track, speed
        capped = _cap_pairs(drone, ux, uy, v_allow, vc, vn)
        if capped is None:  # two neighbours capping one drone (or a NaN): the dense form
            m = len(drone)
            toward = np.zeros((n, m, 2))
            allow = np.full((n, m), np.inf)
            cols = np.arange(m)
            toward[drone, cols, 0] = ux
            toward[drone, cols, 1] = uy
            allow[drone, cols] = v_allow
            v, hit = cap_approach(vel_cmd, toward, allow, nav_vel[:, :2])
            if not hit.any():
                return track, speed
            self._nbr_hits += hit
            return _track_speed(v, hit, track, speed)
        if not capped:
            return track, speed
        new_track, new_speed, hit = _capped_track_speed(capped, track, speed)
        self._nbr_hits += hit
        return new_track, new_speed

    def _arm_neighbours(self, dt_s: float) -> None:
        """Arm the neighbour guard for this tick only if some pair of drones could meet.

        Bound, per pair of flying drones: the sum of the fastest commands each can fly
        during the tick (as :meth:`_arm_guard`), for the whole tick, then its stopping
        distance with the smaller braking budget; the pair's true distance beyond its disc
        radius is compared with that plus :data:`NEIGHBOUR_ARM_SLACK_M` + 6√2 σ_nav (how far
        the onboard view, nav solutions and extrapolated reports, can be from the truth).
        While some drone's relayed report of another is older than
        :data:`NEIGHBOUR_STALE_S` (lost packets, a GNSS dropout) the guard is armed anyway.
        """
        self._nbr_armed = False
        fly = np.flatnonzero(self._swarm.status == int(DroneStatus.FLYING)).tolist()
        if len(fly) < 2:
            return
        t = self._k * self._dt
        for i in fly:
            view = self._peer_view[i]
            if view is not None and any(
                t - view[0][j] > NEIGHBOUR_STALE_S and view[3][j] for j in fly if j != i
            ):
                self._nbr_armed = True
                return
        v = np.minimum(np.maximum(self._fly_speed, self._recent_speed.max(axis=0)), self._v_top)
        v_l, a_l = v.tolist(), self._guard_rows[3]
        self._read(self._k)
        pos = self._pos[:, :2].tolist()
        slack = NEIGHBOUR_ARM_SLACK_M + 6.0 * math.sqrt(2.0) * self.nav_sigma_m
        for ii, i in enumerate(fly):
            for j in fly[ii + 1 :]:
                w = v_l[i] + v_l[j]
                reach = w * (1.25 * dt_s + GUARD_REACTION_S) + w * w / (2.0 * min(a_l[i], a_l[j]))
                d = math.hypot(pos[i][0] - pos[j][0], pos[i][1] - pos[j][1])
                if d - max(self._nbr_rows[i][j], self._nbr_rows[j][i]) <= reach + slack:
                    self._nbr_armed = True
                    return

    def _spawn_apart(
        self,
        xy: NDArray[np.float64],
        heading_rad: NDArray[np.float64],
        half_span_m: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Move spawn points closer than :data:`SPAWN_SEPARATION_M` to an earlier drone's.

        The launch slots come from the grid, where two drones may share a cell (a slot
        that is not launchable goes to the nearest launchable cell centre, possibly one
        already taken); two bodies spawned in one place collide at t = 0. A crowded
        drone moves along its lineup (across its heading), then along the heading, by
        multiples of the separation, to the first point clear of the earlier drones,
        inside Ω by half a span + :data:`SPAWN_CLEARANCE_M` and clear of every disc.
        """
        out = xy.copy()
        steps = [(k, 0) for k in (1, -1, 2, -2, 3, -3)] + [(0, k) for k in (1, -1, 2, -2)]
        for i in range(1, out.shape[0]):
            if np.min(np.hypot(*(out[:i] - out[i]).T)) >= SPAWN_SEPARATION_M - 1e-9:
                continue
            h = float(heading_rad[min(i, heading_rad.size - 1)])
            across = np.array([-math.sin(h), math.cos(h)])
            along = np.array([math.cos(h), math.sin(h)])
            for ka, kh in steps:
                p = out[i] + SPAWN_SEPARATION_M * (ka * across + kh * along)
                room = half_span_m[i] + SPAWN_CLEARANCE_M
                clear = np.min(np.hypot(*(out[:i] - p).T)) >= SPAWN_SEPARATION_M - 1e-9
                inside = bool(self._segments.contains(p[None])[0]) and bool(
                    self._segments.nearest(p[None])[2].min() >= room
                )
                off_discs = (
                    bool(np.all(np.hypot(*(self._obs_c - p).T) >= self._obs_r + room))
                    if self._obs_r.size
                    else True
                )
                if clear and inside and off_discs:
                    log.info(
                        "drone %d spawn moved %.1f m away from another drone",
                        i,
                        float(np.hypot(*(p - out[i]))),
                    )
                    out[i] = p
                    break
            else:
                log.warning("drone %d spawns within %.1f m of another drone", i, SPAWN_SEPARATION_M)
        return out

    def _spawn_clear(
        self, xy: NDArray[np.float64], half_span_m: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Move spawn points that would put the airframe into a disc radially out of it.

        The launch is chosen on the grid (cell centres outside the discs); a body has a
        size, so a centre within half a span of a disc would start in contact.
        """
        out = xy.copy()
        for j, (c, r) in enumerate(zip(self._obs_c, self._obs_r, strict=True)):
            d = out - c
            dist = np.hypot(d[:, 0], d[:, 1])
            need = r + half_span_m + SPAWN_CLEARANCE_M
            close = dist < need
            for i in np.flatnonzero(close):
                u = d[i] / dist[i] if dist[i] > 1e-9 else np.array([1.0, 0.0])
                out[i] = c + u * need[i]
                log.info("drone %d spawn moved %.2f m out of obstacle %d", i, need[i] - dist[i], j)
        return out

    def _estimated(self, g: _Group) -> EstimatedState:
        s = g.idx
        return EstimatedState(self._nav_pos[s], self._nav_vel[s], self._rot[s], self._omega_b[s])

    def _next_fault_k(self, k: int) -> int:
        """The first fault step after ``k`` (a large number when none is left)."""
        later = [s for s in self._fault_steps if s > k]
        return min(later) if later else 2**62

    def _inject(self, k: int) -> None:
        for drone in self._fault_steps.pop(k):
            if self._swarm.alive[drone]:
                self._swarm.disable(drone, OutReason.DISABLED, "injected drone loss")
            self._events.append(Event(k * self._dt, "drone_loss", drone, {}))

    # -- links -----------------------------------------------------------------------------
    def _uplink_send(self, k: int, commands: Commands) -> None:
        """One command packet per live drone; the redirect rides in them every tick."""
        hdg = np.asarray(commands.heading_rad, dtype=np.float64)
        spd = np.asarray(commands.speed_mps, dtype=np.float64)
        alt = np.asarray(commands.altitude_m, dtype=np.float64)
        if hdg.shape != (self._n,) or spd.shape != (self._n,) or alt.shape != (self._n,):
            raise ValueError(f"commands must have shape ({self._n},)")
        recent = self._recent_speed  # shift in place (np.roll costs ~25 µs a call)
        recent[1:] = recent[:-1]  # numpy buffers the overlapping copy
        recent[0] = spd
        alive = self._swarm.alive
        if self.neighbour_guard:  # every command packet relays the swarm's telemetry
            snap = self._relay_snapshot()
            for i, (h, s, a) in enumerate(
                zip(hdg.tolist(), spd.tolist(), alt.tolist(), strict=True)
            ):
                if alive[i]:
                    self._uplink[i].push(k, (h, s, a, snap))
            return
        for i, (h, s, a) in enumerate(zip(hdg.tolist(), spd.tolist(), alt.tolist(), strict=True)):
            if alive[i]:
                self._uplink[i].push(k, (h, s, a))

    def _downlink_send(self, k: int) -> None:
        """One telemetry packet per live drone: its navigation solution and the fix's age.

        Packet: (t, x, y, v_e, v_n, fix_age_s), the nav solution at step ``k`` and the
        time since its newest GNSS fix reached the filter.
        """
        pos, vel = self._nav_horizontal(k)
        t = k * self._dt
        age = (t - self._fix_t_s).tolist()
        alive = self._swarm.alive.tolist()
        for i, ((x, y, _z), (ve, vn, _vz)) in enumerate(
            zip(pos.tolist(), vel.tolist(), strict=True)
        ):
            if alive[i]:
                self._downlink[i].push(k, (t, x, y, ve, vn, age[i]))

    def _downlink_receive(self, k: int) -> NDArray[np.bool_]:
        """Pop the telemetry due at step ``k``; returns (n,) whether a usable report arrived.

        The newest packet counts. One whose fix is older than :attr:`nav_timeout_s` is
        the autopilot saying 'no fix' (a GNSS dropout): it updates nothing and the drone
        is not reporting, so the engine dead-reckons it and no coverage is claimed.
        """
        arrived = np.zeros(self._n, dtype=bool)
        for i, line in enumerate(self._downlink):
            if len(line):
                got = line.pop_ready(k)
                if got:
                    _t, x, y, ve, vn, age = got[-1]
                    if age > self.nav_timeout_s + 1e-9:
                        self._n_no_fix += 1
                        continue
                    self._rep_pos[i] = (x, y)
                    self._rep_vel[i] = (ve, vn)
                    self._rep_t[i] = _t
                    arrived[i] = True
        return arrived

    def _observation(self, arrived: NDArray[np.bool_]) -> Observation:
        speed = np.hypot(self._rep_vel[:, 0], self._rep_vel[:, 1])
        moving = arrived & (speed >= HEADING_MIN_SPEED_MPS)
        self._rep_heading[moving] = np.arctan2(self._rep_vel[moving, 1], self._rep_vel[moving, 0])
        active = self._swarm.status == int(DroneStatus.FLYING)
        return Observation(
            t_s=self._k * self._dt,
            pos_m=self._rep_pos.copy(),
            heading_rad=self._rep_heading.copy(),
            speed_mps=speed,
            active=active,
            reporting=arrived & active,
            energy_wh=self._swarm.energy_wh,
        )

    # -- events and logs -----------------------------------------------------------------
    def _collect_events(self) -> None:
        t_now = self._k * self._dt
        while self._pending_events and self._pending_events[0].t_s <= t_now + 1e-9:
            self._events.append(self._pending_events.pop(0))
        crashes = self._swarm.crash_events
        for ce in crashes[self._n_crash_seen :]:
            if ce.reason is OutReason.NON_FINITE:
                # NaN/inf is a numerical failure of a model, not a flight event: stop the run
                # with its reason. A physical divergence (inverted, runaway) takes only that
                # drone out, like a crash, and the rest fly on.
                raise SimulationFailure(
                    f"drone {ce.drone} non_finite at t = {ce.t_s:.3f} s: {ce.detail}"
                )
            if ce.reason is OutReason.DISABLED:
                continue  # reported as "drone_loss" when injected
            kind = "battery_empty" if ce.reason is OutReason.BATTERY_EMPTY else "crash"
            detail: dict[str, Any] = {"reason": ce.reason.value, "detail": ce.detail}
            if math.isfinite(ce.speed_mps):
                detail["speed_mps"] = round(float(ce.speed_mps), 6)
            self._events.append(Event(float(ce.t_s), kind, int(ce.drone), detail))
        self._n_crash_seen = len(crashes)

    def _log_tick(self) -> None:
        """Record the per-tick samples of the metrics and series (at the tick boundary)."""
        self._read(self._k)
        flying = self._swarm.status == int(DroneStatus.FLYING)
        if not self._fence_near:  # else the autopilot steps log it at 48 Hz
            out = np.where(flying, self._segments.outside_m(self._pos[:, :2]), 0.0)
            np.maximum(self._max_outside_m, out, out=self._max_outside_m)
        obs = self._obs
        d = obs.pos_m - self._pos[:, :2]
        self._log.append(
            (
                self._k * self._dt,
                flying,
                self._vel[:, :2].copy(),
                self._pos[:, 2].copy(),
                self._fly_track.copy(),
                self._fly_speed.copy(),
                self._estimator.estimate_mps,
                self._wind_now[:, :2].copy(),
                obs.reporting.copy(),
                np.hypot(d[:, 0], d[:, 1]),
            )
        )

    def _logged(self) -> dict[str, NDArray[Any]]:
        """The per-tick log as arrays, (T,) or (T, n, ...)."""
        cols = list(zip(*self._log, strict=True))
        names = (
            "t",
            "alive",
            "vel",
            "z",
            "cmd_track",
            "cmd_speed",
            "wind_est",
            "wind_true",
            "reporting",
            "report_err",
        )
        return {name: np.asarray(c) for name, c in zip(names, cols, strict=True)}

    def _track_errors(
        self, log: dict[str, NDArray[Any]]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """(T, n) track error (deg), samples counted, and the steady-flight subset.

        Counted: flying, commanded and true ground speed above TRACK_MIN_SPEED_MPS, after
        TRACK_TRANSIENT_S. Steady flight: additionally the command has stayed within a
        TRACK_HELD_DEG band for TRACK_HELD_S and the true horizontal acceleration over
        the last tick is below TRACK_STEADY_ACCEL_MPS2 (the turn is over; what is left
        is the bias the wind leaves between the commanded and the flown ground track).
        """
        t, vel, cmd = log["t"], log["vel"], log["cmd_track"]
        c, s = np.cos(cmd), np.sin(cmd)
        # signed angle from the command to the true track: atan2(ĉ × v, ĉ · v)
        err = np.degrees(
            np.arctan2(c * vel[..., 1] - s * vel[..., 0], c * vel[..., 0] + s * vel[..., 1])
        )
        v_h = np.hypot(vel[..., 0], vel[..., 1])
        sel = log["alive"] & (v_h > TRACK_MIN_SPEED_MPS) & (log["cmd_speed"] > TRACK_MIN_SPEED_MPS)
        sel &= (t >= TRACK_TRANSIENT_S - 1e-9)[:, None]
        held = np.zeros_like(sel)
        ref = cmd[0].copy()
        since = np.full(cmd.shape[1], t[0])
        half_band = 0.5 * math.radians(TRACK_HELD_DEG)
        for j in range(t.size):  # the band's reference moves when the command leaves it
            moved = np.abs(np.angle(np.exp(1j * (cmd[j] - ref)))) > half_band
            ref[moved] = cmd[j, moved]
            since[moved] = t[j]
            held[j] = t[j] - since >= TRACK_HELD_S - 1e-9
        dv = np.diff(vel, axis=0, prepend=vel[:1])
        dt = np.diff(t, prepend=t[0] - 1.0)[:, None]
        accel = np.hypot(dv[..., 0], dv[..., 1]) / np.maximum(dt, 1e-9)
        return err, sel, sel & held & (accel < TRACK_STEADY_ACCEL_MPS2)

    # -- the Plant protocol ----------------------------------------------------------------
    def observe(self) -> Observation:
        """The last observation (the ground station's view), without advancing time."""
        return self._obs

    def truth(self) -> Truth:
        """True positions and velocities (ENU) and which drones are flying."""
        self._read(self._k)
        return Truth(
            self._pos.copy(),
            self._vel.copy(),
            self._swarm.status == int(DroneStatus.FLYING),
        )

    @property
    def observes_truth(self) -> bool:
        """The swarm sees GNSS fixes through a lossy link, not the truth."""
        return False

    def drain_events(self) -> list[Event]:
        """Crashes, injected faults and empty batteries since the last call."""
        out, self._events = self._events, []
        return out

    def extra_metrics(self) -> dict[str, float]:
        """Plant figures (all finite; a figure with no sample is 0 and its count says so)."""
        t_end = self._k * self._dt
        log = self._logged()
        err, sel, steady = self._track_errors(log)
        rms = lambda a: math.sqrt(float(np.mean(a * a))) if a.size else 0.0
        # Wind estimate against the wind the physics applied at each flying drone.
        half = (log["t"] >= 0.5 * t_end - 1e-9)[:, None] & log["alive"]
        d = log["wind_est"] - log["wind_true"]
        wind_err = math.sqrt(float(np.mean(np.sum(d * d, axis=2)[half]))) if half.any() else 0.0
        crashes = sum(1 for e in self._swarm.crash_events if e.reason in _CRASH_REASONS)
        up_sent = sum(line.n_pushed for line in self._uplink)
        up_lost = sum(line.n_lost for line in self._uplink)
        dn_sent = sum(line.n_pushed for line in self._downlink)
        dn_lost = sum(line.n_lost for line in self._downlink)
        up_deliv = sum(len(d) for d in self._deliveries)
        window_s = float(self._spec.redirect_window_s)
        miss, windows, max_gap = self._window_stats(log, window_s)
        energy = self._swarm.energy_wh
        # What the swarm believes against the truth, at the ticks a drone reported.
        rep = log["reporting"] & log["alive"]
        rep_err = log["report_err"][rep]
        n_alive = int(log["alive"].sum())
        return {
            "crashes": int(crashes),
            "battery_empty": int(
                sum(1 for e in self._swarm.crash_events if e.reason is OutReason.BATTERY_EMPTY)
            ),
            "wind_estimate_error_mps": float(wind_err),
            "track_error_deg": rms(err[steady]),
            "track_error_samples": int(steady.sum()),
            "track_error_all_deg": rms(err[sel]),
            "track_error_all_samples": int(sel.sum()),
            "rtf": float(t_end / self._wall_s) if self._wall_s > 0 else 0.0,
            "energy_wh": float(np.sum(energy)),
            "uplink_sent": int(up_sent),
            "uplink_lost": int(up_lost),
            "uplink_delivered": int(up_deliv),
            "uplink_loss_measured": float(up_lost / up_sent) if up_sent else 0.0,
            "downlink_sent": int(dn_sent),
            "downlink_lost": int(dn_lost),
            "downlink_loss_measured": float(dn_lost / dn_sent) if dn_sent else 0.0,
            "redirect_window_s": window_s,
            "redirect_windows": int(windows),
            "redirect_window_miss_rate": float(miss / windows) if windows else 0.0,
            "uplink_max_gap_s": float(max_gap),
            "nav_sigma_m": self.nav_sigma_m,
            "nav_timeout_s": float(self.nav_timeout_s),
            "downlink_no_fix": int(self._n_no_fix),
            "guard_steps": int(self._guard_hits.sum()),
            "geofence_steps": int(self._fence_hits.sum()),
            "neighbour_guard_steps": int(self._nbr_hits.sum()),
            "geofence_margin_m": float(self.fence_margin_m),
            "max_outside_m": float(self._max_outside_m.max()),
            "reporting_fraction": float(rep.sum() / n_alive) if n_alive else 0.0,
            "report_error_m_mean": float(rep_err.mean()) if rep_err.size else 0.0,
            "report_error_m_p95": float(np.percentile(rep_err, 95)) if rep_err.size else 0.0,
        }

    def _window_stats(
        self, log: dict[str, NDArray[Any]], window_s: float
    ) -> tuple[int, int, float]:
        """(missed windows, windows, longest gap in s) of command delivery per live drone.

        A window starts at every tick boundary t at which the drone is flying and ends
        ``window_s`` later, inside the mission and with the drone still flying; it is
        missed when no command packet reached the drone in [t, t + window_s).
        """
        t, alive = log["t"], log["alive"]  # (T,), (T, n)
        t_end = float(t[-1]) if t.size else 0.0
        miss = windows = 0
        max_gap = 0.0
        for i in range(self._n):
            d = np.asarray(self._deliveries[i], dtype=np.float64) * self._dt
            live_t = t[alive[:, i]]
            if live_t.size == 0:
                continue
            last_live = float(live_t[-1])
            starts = live_t[live_t + window_s <= min(t_end, last_live) + 1e-9]
            if starts.size:
                lo = np.searchsorted(d, starts - 1e-9, side="left")
                hi = np.searchsorted(d, starts + window_s - 1e-9, side="left")
                miss += int(np.count_nonzero(hi == lo))
                windows += int(starts.size)
            edges = np.concatenate([[float(live_t[0])], d[d <= last_live], [last_live]])
            if edges.size > 1:
                max_gap = max(max_gap, float(np.max(np.diff(edges))))
        return miss, windows, max_gap

    def series(self) -> dict[str, NDArray[np.float64]]:
        """Per-tick series for plots, aligned with the mission's ``time_s``."""
        log = self._logged()
        err, sel, _ = self._track_errors(log)
        alive = log["alive"]
        n_alive = alive.sum(axis=1)
        live = n_alive > 0
        mean = lambda a: np.where(
            live, np.sum(np.where(alive, a, 0.0), axis=1) / np.maximum(n_alive, 1), 0.0
        )
        n_sel = sel.sum(axis=1)
        track = np.sqrt(np.sum(np.where(sel, err * err, 0.0), axis=1) / np.maximum(n_sel, 1))
        return {
            "altitude_m_mean": mean(log["z"]),
            "track_error_deg": np.where(n_sel > 0, track, 0.0),
            "wind_true_e": mean(log["wind_true"][..., 0]),
            "wind_true_n": mean(log["wind_true"][..., 1]),
            "wind_est_e": mean(log["wind_est"][..., 0]),
            "wind_est_n": mean(log["wind_est"][..., 1]),
        }

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if not self._closed:
            self._closed = True
            self._world.close()
