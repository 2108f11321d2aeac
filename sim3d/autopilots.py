"""The fleet's onboard flight control: one vectorised cascade per airframe model, and the
wind estimators.

Everything here knows only the *nominal* airframes (the bodies fly the drawn ones of
``physics.model_mismatch``, :func:`sim3d.mismatch.draw_true_airframes`).
:class:`autopilot.wind_estimator.ScaledWindEstimator` is fed the GNSS ground velocity and
u, the air velocity inverted from the horizontal balance per unit mass with the nominal
drag per mass (:func:`~autopilot.wind_estimator.air_velocity_from_specific_force`: the
thrust and mass scale cancel); it estimates the wind and an air-speed scale θ that absorbs
the drag-per-mass error. It updates once per new GNSS fix (the only new
information about v_ground; at the autopilot rate for a ``perfect`` receiver) in steady
flight only (small horizontal acceleration *and* roll/pitch rate,
:func:`~autopilot.wind_estimator.steady_flight`), with the thrust direction averaged over
the autopilot period (:func:`~autopilot.wind_estimator.thrust_over_period`). The
cascade turns the ground track to fly into a yaw setpoint with the crab angle and feeds
drag forward on the air velocity; with ``autopilot.crab_compensation = false`` it takes
the wind as zero (its ground-velocity integrator then absorbs the wind alone).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from autopilot._wind_kernel import wind_measurement_kernel
from autopilot.cascade import (
    Cascade,
    CascadeCommand,
    CascadeConfig,
    CascadeRunner,
    EstimatedState,
)
from autopilot.wind_estimator import ScaledWindEstimator, WindNoise
from chaoswarm.core.airframes import G_MPS2, Airframe
from chaoswarm.core.fleet import Fleet

from .flight_test import designed_gains
from .navigation import Navigation, TrueState
from .vehicle_adapter import vehicle_params

__all__ = [
    "WIND_MAX_ACCEL_MPS2",
    "WIND_MAX_TILT_RATE_RADPS",
    "WIND_MIN_AIRSPEED_MPS",
    "WIND_NOISE",
    "Autopilots",
]

#: The estimator's noise: the wind's random walk q, (m/s)²/s; the variance r of
#: z = v_ground − v_air, (m/s)²; the prior variance of the air-speed scale θ, σ 0.2, which
#: covers θ = √(β₀/β) for ±30 % in c and m; θ's random walk, 1/s (a constant of the airframe)
WIND_NOISE = WindNoise(q=0.05, r=1.0, p0_scale=0.04, q_scale=1e-5)
WIND_MIN_AIRSPEED_MPS = 1.0  #: below this airspeed the drag is too small to invert
#: the drag balance is read only in near-steady flight: above this horizontal acceleration
#: the commanded thrust leads the rotors' (motor lag) and θ would learn the lag, m/s²
WIND_MAX_ACCEL_MPS2 = 1.0
#: ... and only while the body's roll/pitch rate is below this: where a weave reverses the
#: acceleration is zero but the body rolls fastest, the thrust direction and magnitude
#: lag, and the inverted air velocity was off by ~1 m/s across track (docs/sitl.md,
#: "The calm-air wind error"), rad/s
WIND_MAX_TILT_RATE_RADPS = 0.45


@dataclass(slots=True)
class _Group:
    """Drones of one airframe model: one vectorised cascade."""

    model: str
    idx: NDArray[np.intp] | slice  #: which drones (a slice when the group is the whole fleet)
    n_rotors: int
    cascade: Cascade
    runner: CascadeRunner | None  #: the cascade flown in place (set by Autopilots.start)
    drag_per_mass: float  #: nominal β = c_xy / m, 1/m


class Autopilots:
    """The cascades of every drone (grouped by model), their outputs and the wind estimate.

    Parameters
    ----------
    fleet, airframes
        The fleet and each drone's airframe.
    autopilot_hz
        The autopilot rate (gains are designed for it), Hz.
    crab_compensation
        The scenario's ``autopilot.crab_compensation``.
    fix_period_s
        GNSS fix period (the estimator's update period), s.
    """

    def __init__(
        self,
        fleet: Fleet,
        airframes: Sequence[Airframe],
        autopilot_hz: int,
        crab_compensation: bool,
        fix_period_s: float,
    ) -> None:
        n = fleet.n
        self._dt_ap = 1.0 / autopilot_hz
        self.groups: list[_Group] = []
        models = list(dict.fromkeys(fleet.model))
        k_max = max(af.n_rotors for af in airframes)
        #: (n, k) rotor speed command, rad/s (hover at the start)
        self.rotor_cmd = np.zeros((n, k_max))
        for model in models:
            members = np.flatnonzero(np.array([m == model for m in fleet.model]))
            af = airframes[int(members[0])]
            config = CascadeConfig(
                crab_compensation=bool(crab_compensation),
                max_yaw_rate_radps=float(np.min(fleet.max_turn_rate_radps[members])),
            )
            cascade = Cascade.build(vehicle_params(af), designed_gains(model, autopilot_hz), config)
            idx: NDArray[np.intp] | slice = slice(None) if len(models) == 1 else members
            self.rotor_cmd[members, : af.n_rotors] = cascade.hover_rotor_speed_radps(members.size)
            beta = af.drag_coeff_xy_n_per_mps2 / af.mass_kg
            self.groups.append(_Group(model, idx, af.n_rotors, cascade, None, beta))
        self.thrust_world = np.zeros((n, 3))  #: (n, 3) commanded thrust (world frame), N
        self.thrust_world[:, 2] = [af.mass_kg * G_MPS2 for af in airframes]
        self.v_top = np.array([af.max_speed_mps for af in airframes], dtype=np.float64)
        self._drag_per_mass = np.zeros(n)  # (n,) each drone's nominal β, 1/m
        for g in self.groups:
            self._drag_per_mass[g.idx] = g.drag_per_mass
        self.estimator = ScaledWindEstimator(n, fix_period_s, WIND_NOISE)
        #: (n, 2) the estimator's wind estimate, m/s (C-ordered; replaced, never written in
        #: place, at each update: read it, do not change it)
        self.wind_estimate_mps = np.ascontiguousarray(self.estimator.estimate_mps)
        self._prev_vel = np.zeros((n, 3))
        #: the (track, speed) flown after the guards, (n,) rad and m/s
        self.fly_track, self.fly_speed = np.zeros(n), np.zeros(n)

    def start(self, nav: Navigation, truth: TrueState) -> None:
        """The cascades' initial states from the first navigation solution."""
        for g in self.groups:
            state = g.cascade.initial_state(self._estimated(g, nav, truth))
            g.runner = CascadeRunner(g.cascade, state, self._dt_ap)
        self._prev_vel = truth.vel.copy()

    @staticmethod
    def _estimated(g: _Group, nav: Navigation, truth: TrueState) -> EstimatedState:
        s = g.idx
        if isinstance(s, slice):  # the whole fleet: the arrays themselves (a view is the same)
            return EstimatedState(nav.pos, nav.vel, truth.rot, truth.omega_b)
        return EstimatedState(nav.pos[s], nav.vel[s], truth.rot[s], truth.omega_b[s])

    def estimate_wind(self, truth: TrueState, nav: Navigation, alive: NDArray[np.bool_]) -> None:
        """Update the wind estimate of the drones with a new fix (z = v_ground,nav − v_air).

        ``truth``: the state now (its velocity gives the IMU's acceleration over the
        autopilot period; its attitude and body rates are the autopilot's, as the
        cascade's); ``alive``: (n,) drones that still fly. The measurement is
        :func:`~autopilot.wind_estimator.thrust_over_period`, then
        :func:`~autopilot.wind_estimator.air_velocity_from_specific_force` with each
        drone's nominal drag per mass, and
        :func:`~autopilot.wind_estimator.steady_flight`, in one compiled call
        (:func:`autopilot._wind_kernel.wind_measurement_kernel`, bit for bit).
        """
        vel = truth.vel
        if nav.any_fresh:
            n = vel.shape[0]
            v_air, ok = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
            wind_measurement_kernel(
                self.thrust_world, truth.rot, vel, self._prev_vel, truth.omega_b,
                self._drag_per_mass, self._dt_ap, G_MPS2, WIND_MIN_AIRSPEED_MPS,
                WIND_MAX_ACCEL_MPS2, WIND_MAX_TILT_RATE_RADPS, v_air, ok,
            )  # fmt: skip
            valid = ok & nav.fresh & alive
            self.estimator.update(nav.vel[:, :2], v_air, valid)
            self.wind_estimate_mps = np.ascontiguousarray(self.estimator.estimate_mps)
            nav.fresh[:] = False
            nav.any_fresh = False
        self._prev_vel = vel

    def fly(self, cmd: CascadeCommand, nav: Navigation, truth: TrueState) -> None:
        """One autopilot step of every cascade on ``cmd``, the (n,) track (rad), speed (m/s)
        and altitude (m) to fly: sets :attr:`rotor_cmd` and :attr:`thrust_world`."""
        self.fly_track, self.fly_speed = cmd.track_rad, cmd.ground_speed_mps
        wind_est = self.wind_estimate_mps
        for g in self.groups:
            s, run = g.idx, g.runner
            assert run is not None, "Autopilots.start() first"
            if isinstance(s, slice):  # one model: cmd, the estimate and the arrays as they are
                run.step(self._estimated(g, nav, truth), cmd, wind_est)
                self.rotor_cmd[:, : g.n_rotors] = run.rotor_speed_radps
            else:
                sub = CascadeCommand(cmd.track_rad[s], cmd.ground_speed_mps[s], cmd.altitude_m[s])
                run.step(self._estimated(g, nav, truth), sub, wind_est[s])
                self.rotor_cmd[s, : g.n_rotors] = run.rotor_speed_radps
            self.thrust_world[s] = run.thrust_world_n
