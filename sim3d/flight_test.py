"""Closed-loop flight test of one airframe in PyBullet, against the linear design model.

One drone of the airframe flies the autopilot cascade (:mod:`autopilot.cascade`, gains
from :func:`autopilot.design.design_gains`) in a :class:`~sim3d.world.World` through a
fixed schedule, in a constant wind (:class:`sim3d.wind.ConstantWind`):

====================  ==========================  =============================================
phase                 length                      command
====================  ==========================  =============================================
settle                3 s                         hover at 20 m (not measured: integrators load)
hover                 ``duration_s`` (10 s)       hover; altitude RMS and electric power
altitude, small       12 s                        +0.5 m: the linear-model check
altitude, 10 m        15 s                        +10 m: the required step
velocity, small       12 s                        east at min(1, 0.2 v_max) m/s: linear check
velocity, back to 0   6 s                         speed 0
velocity, cruise      15 s                        east at 0.8 × cruise; cruise := 0.6 v_max
====================  ==========================  =============================================

Choices (also in docs/physics.md):

* **Cruise speed.** Airframes state only a top speed, so cruise := 0.6 × ``max_speed_mps``
  and the velocity step goes to 0.8 × cruise = 0.48 × top speed (11.0 m/s for the Matrice).
* **Metrics.** Overshoot is the peak beyond the target as a fraction of the step
  (0 if none); the rise time is 10 % → 90 % of the step; the settling time is the time
  after the step until the response stays within **2 %** of the step around the target;
  ``final_error`` is the mean |y − target| over the last second of the window.
  A metric that cannot be computed (never rose, never settled) is ``None``/null.
* **Linear check.** The linear model (:func:`autopilot.design.predicted_altitude_step`,
  ``predicted_velocity_step``) ignores the climb-rate, thrust and tilt limits, so it is
  compared on the *small* steps, which stay linear. The 10 m and cruise steps are limited
  (the Matrice climbs at most 3 m/s and tilts at most 35°) and are reported next to the
  linear prediction for the same amplitude, which they are expected to lag.
* **Navigation.** The autopilot sees the true state by default (``gnss="perfect"``): the
  flight test measures the control loops, not the estimator. ``gnss="consumer"`` or
  ``"rtk"`` feeds it :mod:`sim3d.gnss` fixes (position and velocity, attitude and rates
  stay true, as from an IMU); then ``seed`` selects the GNSS noise.
* The horizontal velocity loop runs on the ground velocity; the wind estimate
  (:class:`autopilot.wind_estimator.WindEstimator` on the drag-balance air velocity) feeds
  the cascade's crab/feed-forward terms.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import logging
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot.cascade import Cascade, CascadeCommand, CascadeConfig, EstimatedState
from autopilot.design import (
    GainSet,
    design_gains,
    predicted_altitude_step,
    predicted_velocity_step,
)
from autopilot.vehicle import VehicleParams
from autopilot.wind_estimator import WindEstimator, WindNoise, air_velocity_from_thrust
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.config import GnssPreset
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for

from .gnss import GnssReceiver
from .gnss import preset as gnss_preset
from .multirotor import MultirotorSwarm, OutReason
from .vehicle_adapter import vehicle_params
from .wind import ConstantWind
from .world import World, check_rates

__all__ = [
    "CRUISE_FRACTION_OF_MAX",
    "SETTLING_BAND",
    "FlightTestResult",
    "FlightTrace",
    "StepMetrics",
    "designed_gains",
    "flight_test",
    "plot_flight_test",
    "step_metrics",
]

log = logging.getLogger(__name__)

CRUISE_FRACTION_OF_MAX = 0.6  #: cruise speed := this × max_speed_mps (airframes state no cruise)
VELOCITY_STEP_FRACTION_OF_CRUISE = 0.8
SETTLING_BAND = 0.02  #: settling band, fraction of the step
START_ALT_M = 20.0  #: well above the ground effect (z/R > 70 for the Matrice)
ALT_STEP_M = 10.0
#: small enough that no airframe's thrust saturates (the Crazyflie's did at 1 m once the
#: altitude design knew the heave damping and chose faster gains)
ALT_SMALL_STEP_M = 0.5
SETTLE_S = 3.0
DEFAULT_HOVER_S = 10.0
SMALL_WINDOW_S = 12.0
STEP_WINDOW_S = 15.0
BACK_TO_ZERO_S = 6.0
# Wind-estimator tuning: random walk q (m/s)²/s and measurement variance r (m/s)².
_WIND_NOISE = WindNoise(q=0.05, r=1.0)
_WIND_MIN_AIRSPEED_MPS = 1.0


def _predicted(
    vehicle: VehicleParams, gains: GainSet, axis: str, step: float, t_s: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The linear model's response of the loop the flight test flies ("z" or "v").

    The flight test flies the default cascade, which feeds its wind estimate forward when
    crab compensation is on, so the horizontal loop is ``vel_xy_wind_ff`` then.
    """
    if axis == "z":
        return predicted_altitude_step(vehicle, gains, step, t_s).y
    feeds = CascadeConfig().crab_compensation
    return predicted_velocity_step(vehicle, gains, step, t_s, wind_feedforward=feeds).y


@functools.cache
def designed_gains(model: str, autopilot_hz: float) -> GainSet:
    """:func:`autopilot.design.design_gains` for a shipped airframe, cached (GainSet is immutable)."""
    return design_gains(vehicle_params(load_airframe(model)), autopilot_hz)


# -- metrics ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class StepMetrics:
    """Step-response figures of one response (units of the response: m or m/s)."""

    step: float  #: step amplitude
    overshoot: float | None  #: peak beyond the target / |step|, >= 0
    rise_time_s: float | None  #: 10 % -> 90 % of the step
    settling_time_s: float | None  #: last exit from the ±2 % band, after the step
    final_error: float | None  #: mean |y − target| over the last second

    def to_json(self) -> dict[str, float | None]:
        fin = lambda x: None if x is None or not math.isfinite(x) else float(x)
        return {
            "step": fin(self.step),
            "overshoot": fin(self.overshoot),
            "rise_time_s": fin(self.rise_time_s),
            "settling_time_s": fin(self.settling_time_s),
            "final_error": fin(self.final_error),
        }


def _crossing(t: NDArray[np.float64], y: NDArray[np.float64], level: float) -> float | None:
    """First time y reaches ``level`` (y rising), linearly interpolated; None if never."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0])
    f = (level - y[i - 1]) / (y[i] - y[i - 1])
    return float(t[i - 1] + f * (t[i] - t[i - 1]))


def step_metrics(
    t_s: NDArray[np.float64], y: NDArray[np.float64], step: float, *, band: float = SETTLING_BAND
) -> StepMetrics:
    """Overshoot, 10–90 % rise time, settling time and final error of a step response.

    Parameters
    ----------
    t_s
        (m,) times since the step, s, increasing, starting at 0.
    y
        (m,) response minus its value before the step (so the target is ``step``).
    step
        Step amplitude (≠ 0), units of ``y``.
    band
        Settling band as a fraction of |step|.

    Examples
    --------
    >>> t = np.linspace(0.0, 10.0, 1001)
    >>> m = step_metrics(t, 1.0 - np.exp(-t), 1.0)
    >>> round(m.rise_time_s, 2), round(m.settling_time_s, 2), m.overshoot  # ln 9; ln 50 = 3.912
    (2.2, 3.92, 0.0)

    The rise time is interpolated between samples; the settling time is the first sample
    after the last one outside the band.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if step == 0 or t.size < 2:
        raise ValueError("step_metrics needs a non-zero step and at least two samples")
    x = np.asarray(y, dtype=np.float64) / step  # normalised: target 1, rising
    t10, t90 = _crossing(t, x, 0.1), _crossing(t, x, 0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    overshoot = max(0.0, float(np.max(x)) - 1.0)
    outside = np.flatnonzero(np.abs(x - 1.0) > band)
    if outside.size == 0:
        settling: float | None = 0.0
    elif outside[-1] == t.size - 1:
        settling = None  # still outside at the end of the window
    else:
        settling = float(t[outside[-1] + 1])
    last = t >= t[-1] - 1.0
    final = float(np.mean(np.abs(x[last] - 1.0))) * abs(step)
    return StepMetrics(float(step), overshoot, rise, settling, final)


# -- results -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class FlightTrace:
    """The logged response at the autopilot rate, for plots (not part of the JSON)."""

    t_s: NDArray[np.float64]  #: (m,) time, s
    pos_m: NDArray[np.float64]  #: (m, 3) true position
    vel_mps: NDArray[np.float64]  #: (m, 3) true ground velocity
    alt_cmd_m: NDArray[np.float64]  #: (m,) altitude command
    speed_cmd_mps: NDArray[np.float64]  #: (m,) ground-speed command (track east)
    power_w: NDArray[np.float64]  #: (m,) electric power
    phases: dict[str, float]  #: phase name -> start time, s

    @classmethod
    def zeros(cls, m: int, phases: dict[str, float]) -> FlightTrace:
        """A log of ``m`` rows of zeros, to be filled row by row."""
        z = lambda *shape: np.zeros((m, *shape))
        return cls(z(), z(3), z(3), z(), z(), z(), phases)

    def head(self, m: int) -> FlightTrace:
        """The first ``m`` rows (views), the phases unchanged."""
        arrays = [f.name for f in dataclasses.fields(self) if f.name != "phases"]
        return dataclasses.replace(self, **{k: getattr(self, k)[:m] for k in arrays})


@dataclass(frozen=True, slots=True)
class FlightTestResult:
    """Outcome of :func:`flight_test`; :meth:`to_json` gives the CLI's JSON."""

    model: str
    wind_mps: float
    wind_from_deg: float
    physics_hz: int
    autopilot_hz: int
    seed: int
    gnss: str
    hover_s: float
    hover_alt_rms_m: float | None
    hover_horizontal_drift_m: float | None  #: horizontal distance moved over the hover phase
    hover_power_w: float | None  #: mean electric power over the hover phase
    hover_power_model_w: float  #: k km ω_h³ / η, the still-air model value
    crashed: bool
    crash_reason: str | None
    cruise_speed_mps: float
    altitude_step: StepMetrics | None
    velocity_step: StepMetrics | None
    velocity_ground_speed_error_mps: float | None  #: |v_g − v_cmd| (vector), last 2 s
    wind_estimate_error_mps: float | None  #: |ŵ − w| at the end
    predicted: dict[str, StepMetrics]  #: linear model, same amplitudes as the flown steps
    linear_check: dict[str, dict[str, StepMetrics]]  #: small steps: "flown" and "predicted"
    margins: dict[str, dict[str, float | None]] = field(default_factory=dict)
    trace: FlightTrace | None = field(default=None, compare=False, repr=False)

    def to_json(self) -> dict[str, Any]:
        fin = lambda x: None if x is None or not math.isfinite(x) else float(x)
        sm = lambda m: None if m is None else m.to_json()
        return {
            "model": self.model,
            "wind_mps": self.wind_mps,
            "wind_from_deg": self.wind_from_deg,
            "physics_hz": self.physics_hz,
            "autopilot_hz": self.autopilot_hz,
            "seed": self.seed,
            "gnss": self.gnss,
            "hover_s": self.hover_s,
            "hover_alt_rms_m": fin(self.hover_alt_rms_m),
            "hover_horizontal_drift_m": fin(self.hover_horizontal_drift_m),
            "hover_power_w": fin(self.hover_power_w),
            "hover_power_model_w": fin(self.hover_power_model_w),
            "crashed": self.crashed,
            "crash_reason": self.crash_reason,
            "cruise_speed_mps": self.cruise_speed_mps,
            "cruise_speed_rule": f"{CRUISE_FRACTION_OF_MAX} x max_speed_mps",
            "settling_band": SETTLING_BAND,
            "altitude_step": sm(self.altitude_step),
            "velocity_step": sm(self.velocity_step),
            "velocity_ground_speed_error_mps": fin(self.velocity_ground_speed_error_mps),
            "wind_estimate_error_mps": fin(self.wind_estimate_error_mps),
            "predicted": {k: v.to_json() for k, v in self.predicted.items()},
            "linear_check": {
                k: {kk: vv.to_json() for kk, vv in v.items()} for k, v in self.linear_check.items()
            },
            "margins": self.margins,
        }


# -- the test ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Schedule:
    """Phase start times (s) and command levels."""

    hover: float
    alt_small: float
    alt_big: float
    vel_small: float
    vel_zero: float
    vel_big: float
    end: float
    z0: float
    v_small: float
    v_big: float

    def command(self, t: float) -> tuple[float, float]:
        """(altitude_m, ground speed east m/s) at time t."""
        z = self.z0
        if t >= self.alt_small:
            z += ALT_SMALL_STEP_M
        if t >= self.alt_big:
            z += ALT_STEP_M
        if self.vel_small <= t < self.vel_zero:
            v = self.v_small
        elif t >= self.vel_big:
            v = self.v_big
        else:
            v = 0.0
        return z, v

    def phases(self) -> dict[str, float]:
        """Phase name -> start time, s, in flight order (``end``: the end of the last)."""
        return {name: getattr(self, name) for name in _PHASES}


#: The phases in flight order: their start times are the first seven fields of _Schedule.
_PHASES = ("hover", "alt_small", "alt_big", "vel_small", "vel_zero", "vel_big", "end")


def _schedule(hover_s: float, v_max: float) -> _Schedule:
    # Each phase starts where the one before ends: the start times are the running sum
    # of the phase lengths (the settling, the measured hover, the small and big altitude
    # steps, the small velocity step, back to zero, the big velocity step).
    lengths = (SETTLE_S, hover_s, SMALL_WINDOW_S, STEP_WINDOW_S, SMALL_WINDOW_S,
               BACK_TO_ZERO_S, STEP_WINDOW_S)  # fmt: skip
    cruise = CRUISE_FRACTION_OF_MAX * v_max
    return _Schedule(
        *itertools.accumulate(lengths),
        z0=START_ALT_M,
        v_small=min(1.0, 0.2 * v_max),
        v_big=VELOCITY_STEP_FRACTION_OF_CRUISE * cruise,
    )


def _is_real(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def _validate(wind_mps: float, wind_from_deg: float, duration_s: float) -> None:
    if not (_is_real(wind_mps) and wind_mps >= 0):
        raise ScenarioError("--wind-mps", wind_mps, "a number >= 0")
    if not _is_real(wind_from_deg):
        raise ScenarioError("--wind-from-deg", wind_from_deg, "a finite angle in degrees")
    if not (_is_real(duration_s) and duration_s >= 1):
        raise ScenarioError("--duration-s", duration_s, "a number of seconds >= 1")


def _fly(
    af: Any,
    cascade: Cascade,
    sched: _Schedule,
    wind: ConstantWind,
    receiver: GnssReceiver,
    physics_hz: int,
    autopilot_hz: int,
    end_s: float,
) -> tuple[FlightTrace, OutReason | None, float | None]:
    """Fly ``sched`` until ``end_s`` (or a crash): the trace, why the drone is out (None:
    it flew to the end) and the final wind-estimate error, m/s (None after a crash)."""
    vehicle = cascade.vehicle
    ap_every = physics_hz // autopilot_hz
    dt_ap = 1.0 / autopilot_hz
    n_ticks = round(end_s * autopilot_hz)
    log = FlightTrace.zeros(n_ticks, sched.phases())
    ticks = 0
    with World(physics_hz) as world:
        swarm = MultirotorSwarm(
            world,
            [af],
            [[0.0, 0.0, sched.z0]],
            initial_rotor_speed_radps=cascade.hover_rotor_speed_radps(1),
            aero_every=ap_every,
        )
        estimator = WindEstimator(1, dt_ap, _WIND_NOISE)
        # Below ~1 m/s of airspeed the drag is too small to invert: skip those updates.
        min_drag = af.drag_coeff_xy_n_per_mps2 * _WIND_MIN_AIRSPEED_MPS**2
        pos, vel, _quat, omega_b = swarm.state()
        est = EstimatedState(pos, vel, swarm.rotation(), omega_b)
        cstate = cascade.initial_state(est)
        prev_vel = vel.copy()
        thrust_world = np.array([[0.0, 0.0, vehicle.weight_n]])
        # The multi-rate loop: the autopilot every ap_every physics steps; the swarm holds
        # its command (zero-order hold) over the ap_every physics steps in between.
        for tick in range(n_ticks):
            t = tick * ap_every * world.dt_s
            pos, vel, _quat, omega_b = swarm.state()
            if not swarm.alive[0]:
                break
            receiver.push_truth(t, pos, vel)
            fix = receiver.measure(t)
            nav_pos = np.where(fix.valid[:, None], fix.pos_m, pos)
            nav_vel = np.where(fix.valid[:, None], fix.vel_mps, vel)
            # Wind estimate: z = v_ground − v_air, v_air from the drag balance.
            accel = (vel - prev_vel) / dt_ap
            v_air, ok = air_velocity_from_thrust(
                thrust_world, accel, af.mass_kg, af.drag_coeff_xy_n_per_mps2, min_drag_n=min_drag
            )
            estimator.update(nav_vel, v_air, ok)
            prev_vel = vel
            z_cmd, v_cmd = sched.command(t)
            est = EstimatedState(nav_pos, nav_vel, swarm.rotation(), omega_b)
            out, cstate = cascade.step(
                cstate,
                est,
                CascadeCommand(np.zeros(1), np.array([v_cmd]), np.array([z_cmd])),
                estimator.estimate_mps,
                dt_ap,
            )
            thrust_world = out.thrust_world_n
            log.t_s[ticks], log.pos_m[ticks], log.vel_mps[ticks] = t, pos[0], vel[0]
            log.alt_cmd_m[ticks], log.speed_cmd_mps[ticks] = z_cmd, v_cmd
            log.power_w[ticks] = swarm.power_w[0]
            ticks += 1
            swarm.step(out.rotor_speed_radps, wind.velocity(t, pos), ap_every)
        reason = swarm.out_reason[0]
        wind_err = float(np.linalg.norm(estimator.estimate_mps[0] - wind.mean_mps[:2]))

    return log.head(ticks), reason, None if reason is not None else wind_err


def flight_test(
    model: str,
    *,
    wind_mps: float = 0.0,
    wind_from_deg: float = 0.0,
    duration_s: float = DEFAULT_HOVER_S,
    physics_hz: int = 240,
    autopilot_hz: int = 48,
    seed: int = 0,
    gnss: str = "perfect",
    gains: GainSet | None = None,
    steps: bool = True,
    out_dir: Path | None = None,
    overwrite: bool = False,
) -> FlightTestResult:
    """Fly the schedule of the module docstring with one drone of ``model`` in PyBullet.

    Parameters
    ----------
    model
        Airframe name (``chaoswarm.core.airframes.available_airframes()``).
    wind_mps, wind_from_deg
        Constant wind speed (m/s, >= 0) and the compass bearing it blows FROM (degrees).
    duration_s
        Length of the measured hover phase, s (>= 1). The step phases have fixed lengths.
    physics_hz, autopilot_hz
        Physics and autopilot rates, Hz; the autopilot rate must divide the physics rate.
    seed, gnss
        GNSS noise stream seed; preset ``"perfect"`` (true state), ``"rtk"``, ``"consumer"``.
    gains
        Gains to fly (default: :func:`autopilot.design.design_gains` at ``autopilot_hz``).
    steps
        Fly the step phases after the hover (False: hover only, step metrics None).
    out_dir, overwrite
        Save ``flight_test_<model>.png`` there (vs the linear model); replace an old one?

    Returns
    -------
    FlightTestResult
        ``crashed``: the drone left the flight (the other metrics are then None).

    Raises
    ------
    ScenarioError
        Unknown model, a bad wind or duration, or rates that do not divide.
    """
    _validate(wind_mps, wind_from_deg, duration_s)
    check_rates(physics_hz, autopilot_hz)
    af = load_airframe(model)
    gains = gains if gains is not None else designed_gains(model, autopilot_hz)
    cascade = Cascade.build(vehicle_params(af), gains)
    sched = _schedule(float(duration_s), af.max_speed_mps)
    wind = ConstantWind(float(wind_mps), math.radians(float(wind_from_deg)))
    rx = GnssReceiver(gnss_preset(GnssPreset(gnss)), 1, rng_for(seed, Stream.GNSS))
    end_s = sched.end if steps else sched.alt_small
    trace, why, w_err = _fly(af, cascade, sched, wind, rx, physics_hz, autopilot_hz, end_s)
    result = _evaluate(
        trace=trace,
        sched=sched,
        af_model=model,
        vehicle=cascade.vehicle,
        gains=gains,
        hover_power_model_w=af.hover_shaft_power_w / af.powertrain_efficiency,
        crashed=why is not None,
        crash_reason=None if why is None else str(why.value),
        wind_err=w_err,
        meta={
            "wind_mps": float(wind_mps),
            "wind_from_deg": float(wind_from_deg),
            "physics_hz": int(physics_hz),
            "autopilot_hz": int(autopilot_hz),
            "seed": int(seed),
            "gnss": str(gnss),
            "hover_s": float(duration_s),
            "cruise_speed_mps": CRUISE_FRACTION_OF_MAX * af.max_speed_mps,
        },
    )
    if out_dir is not None:
        plot_flight_test(result, Path(out_dir) / f"flight_test_{model}.png", overwrite=overwrite)
    return result


def _window(
    trace: FlightTrace, start: float, end: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    sel = (trace.t_s >= start - 1e-9) & (trace.t_s < end - 1e-9)
    return trace.t_s[sel] - start, sel


def _hover_metrics(trace: FlightTrace, sched: _Schedule, flown: bool) -> dict[str, float | None]:
    """The hover phase's altitude RMS about the set point, m, horizontal drift, m, and
    mean electric power, W (all None when the hover was not ``flown`` to its end)."""
    if not flown:
        return dict.fromkeys(("hover_alt_rms_m", "hover_horizontal_drift_m", "hover_power_w"))
    _, sel = _window(trace, sched.hover, sched.alt_small)
    xy = trace.pos_m[sel, :2]
    return {
        "hover_alt_rms_m": float(np.sqrt(np.mean((trace.pos_m[sel, 2] - sched.z0) ** 2))),
        "hover_horizontal_drift_m": float(np.linalg.norm(xy[-1] - xy[0])),
        "hover_power_w": float(np.mean(trace.power_w[sel])),
    }


def _evaluate(
    *,
    trace: FlightTrace,
    sched: _Schedule,
    af_model: str,
    vehicle: Any,
    gains: GainSet,
    hover_power_model_w: float,
    crashed: bool,
    crash_reason: str | None,
    wind_err: float | None,
    meta: dict[str, Any],
) -> FlightTestResult:
    done = lambda end: trace.t_s.size > 0 and trace.t_s[-1] >= end - 2.0 / meta["autopilot_hz"]

    def flown(start: float, end: float, axis: str, step: float) -> StepMetrics | None:
        if not done(end):
            return None
        t, sel = _window(trace, start, end)
        y = trace.pos_m[sel, 2] if axis == "z" else trace.vel_mps[sel, 0]
        return step_metrics(t, y - y[0], step)

    def predicted(start: float, end: float, axis: str, step: float) -> StepMetrics:
        t = np.arange(0.0, end - start, 1.0 / meta["autopilot_hz"])
        return step_metrics(t, _predicted(vehicle, gains, axis, step, t), step)

    ground_err = None
    if done(sched.end):
        _, sel = _window(trace, sched.end - 2.0, sched.end)
        err = trace.vel_mps[sel, :2] - np.array([sched.v_big, 0.0])
        ground_err = float(np.mean(np.linalg.norm(err, axis=1)))
    g_json = gains.to_json()["margins"]
    return FlightTestResult(
        model=af_model,
        **_hover_metrics(trace, sched, done(sched.alt_small)),
        hover_power_model_w=hover_power_model_w,
        crashed=crashed,
        crash_reason=crash_reason,
        altitude_step=flown(sched.alt_big, sched.vel_small, "z", ALT_STEP_M),
        velocity_step=flown(sched.vel_big, sched.end, "v", sched.v_big),
        velocity_ground_speed_error_mps=ground_err,
        wind_estimate_error_mps=wind_err,
        predicted={
            "altitude_step": predicted(sched.alt_big, sched.vel_small, "z", ALT_STEP_M),
            "velocity_step": predicted(sched.vel_big, sched.end, "v", sched.v_big),
        },
        linear_check={
            "altitude_step": _pair(
                flown(sched.alt_small, sched.alt_big, "z", ALT_SMALL_STEP_M),
                predicted(sched.alt_small, sched.alt_big, "z", ALT_SMALL_STEP_M),
            ),
            "velocity_step": _pair(
                flown(sched.vel_small, sched.vel_zero, "v", sched.v_small),
                predicted(sched.vel_small, sched.vel_zero, "v", sched.v_small),
            ),
        },
        margins={k: dict(v) for k, v in g_json.items()},
        trace=trace,
        **meta,
    )


def _pair(flown: StepMetrics | None, predicted: StepMetrics) -> dict[str, StepMetrics]:
    return {"predicted": predicted} if flown is None else {"flown": flown, "predicted": predicted}


# -- plot -------------------------------------------------------------------------------
def plot_flight_test(result: FlightTestResult, path: Path, *, overwrite: bool = False) -> Path:
    """Save the responses against the linear model's prediction as a PNG (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chaoswarm.core.files import save_figure_atomic

    tr = result.trace
    if tr is None:
        raise ValueError("the result carries no trace to plot")
    vehicle = vehicle_params(load_airframe(result.model))
    gains = designed_gains(result.model, result.autopilot_hz)
    ph = tr.phases
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    panels = [
        (axes[0, 0], "hover", "alt_small", "z", None, "hover: altitude error (m)"),
        (
            axes[0, 1],
            "alt_small",
            "alt_big",
            "z",
            ALT_SMALL_STEP_M,
            f"altitude +{ALT_SMALL_STEP_M:g} m (linear check)",
        ),
        (axes[1, 0], "alt_big", "vel_small", "z", ALT_STEP_M, "altitude +10 m"),
        (axes[1, 1], "vel_big", "end", "v", None, "velocity step east (m/s)"),
    ]
    for ax, a, b, axis, step, title in panels:
        t, sel = _window(tr, ph[a], ph[b])
        if t.size == 0:
            ax.set_title(title + " (not flown)")
            continue
        if step is None and axis == "z":
            ax.plot(t, tr.pos_m[sel, 2] - tr.alt_cmd_m[sel], label="PyBullet")
            ax.axhline(0.0, color="k", lw=0.5)
        else:
            y = tr.pos_m[sel, 2] if axis == "z" else tr.vel_mps[sel, 0]
            amp = step if step is not None else float(tr.speed_cmd_mps[sel][-1])
            ax.plot(t, y - y[0], label="PyBullet")
            ax.plot(t, _predicted(vehicle, gains, axis, amp, t), "--", label="linear model")
            ax.axhline(amp, color="k", lw=0.5)
            if axis == "v":
                tv, selv = _window(tr, ph["vel_small"], ph["vel_zero"])
                yv = tr.vel_mps[selv, 0]
                ax.plot(tv, yv - yv[0], label="PyBullet, small step")
                ax.plot(
                    tv,
                    _predicted(vehicle, gains, "v", float(tr.speed_cmd_mps[selv][-1]), tv),
                    ":",
                    label="linear, small step",
                )
        ax.set_title(title)
        ax.set_xlabel("time since phase start (s)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        f"flight test {result.model}: wind {result.wind_mps:g} m/s from {result.wind_from_deg:g} deg"
        + (f" - CRASHED ({result.crash_reason})" if result.crashed else "")
    )
    fig.tight_layout()
    try:
        return save_figure_atomic(path, fig, overwrite=overwrite)
    finally:
        plt.close(fig)
