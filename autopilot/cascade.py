"""The cascaded multirotor autopilot for n drones of one airframe, vectorised with numpy.

One :meth:`Cascade.step` per control period::

    (track ψ, ground speed s, altitude h)           command, ENU, radians
      │ crab_compensate(ψ, s, ŵ)                     v_g* = s (cos ψ, sin ψ); v_air* = v_g* - ŵ;
      │                                              yaw setpoint = heading of v_air*
      ▼
    v* = (v_g*, clip(kz (h - z), -v_down, v_up))     desired ground velocity (n, 3)
      │ velocity PI (xy) + vertical-speed PI (z)     on the GNSS ground velocity, anti-windup
      │ + drag feed-forward c |v_air*| v_air* / m
      ▼
    a* (n, 3) ── limits: vertical first (thrust range), then |a_xy| <= a_z' tan(tilt_max)
      │ and the remaining thrust
      ▼
    f* = m (a*_xy, a*_z + g)                         thrust vector, world, N
      │ b3* = f*/|f*|; T = f*·b3 (current body z)
      ▼
    attitude P: ω*_xy = ka · (tilt error b3 × b3*, in body), ω*_z = ka_ψ · wrap(ψ* - ψ)
      ▼
    rate PID: α = kp e + ki ∫e - kd dω/dt;  τ = J α + ω × J ω
      ▼
    mixer: [T, τ] -> rotor speeds (n, k) within [ω_min, ω_max]

Crab angle and the velocity loop (choice, see docs/autopilot.md): the velocity loop runs
on the GNSS *ground* velocity against the *ground* setpoint v_g*. Writing it on air
velocities instead (setpoint v_g* - ŵ, measurement v_g - ŵ) gives the very same error, so
the wind estimate ŵ does not move the setpoint; it enters as (1) the yaw setpoint, the
heading of v_air* (the nose points into the wind by the crab angle, so the ground track
follows ψ) and (2) the drag feed-forward, computed on v_air* instead of v_g*, which gives
the wind-balancing tilt at once instead of waiting for the integrator. With
``crab_compensation=False`` the wind is taken as zero: yaw follows the track, drag is
fed forward on the ground velocity, and the integrator alone absorbs the wind.

Body frame FLU, world ENU; rotation matrices ``rot`` map body to world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from autopilot import _kernels as _kern
from autopilot.design import GainSet, PidGains
from autopilot.mixer import Mixer
from autopilot.vehicle import VehicleParams


# ------------------------------------------------------------------------ rotation maths
def quat_xyzw_to_rotmat(quat_xyzw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Body-to-world rotation matrices from quaternions in PyBullet order (x, y, z, w).

    quat_xyzw: (n, 4), normalised here. Returns (n, 3, 3).
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((q.shape[0], 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def world_to_body(rot: NDArray[np.float64], vec_world: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rᵀ v: world vectors (n, 3) into the body frame (e.g. PyBullet's world angular velocity)."""
    return np.einsum("nji,nj->ni", rot, vec_world)


_CROSS_I = np.array([1, 2, 0])  # cyclic component indices of a × b
_CROSS_J = np.array([2, 0, 1])


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise cross product of (n, 3) arrays (np.cross is slow for small n).

    (a × b)_i = a_{i+1} b_{i+2} − a_{i+2} b_{i+1}: the same products as writing the three
    components out, gathered with ``take`` so the whole product is five numpy calls.
    """
    return a.take(_CROSS_I, axis=1) * b.take(_CROSS_J, axis=1) - a.take(_CROSS_J, axis=1) * b.take(
        _CROSS_I, axis=1
    )


# ------------------------------------------------------------------------ crab angle
def crab_compensate(
    track_rad: NDArray[np.float64],
    ground_speed_mps: NDArray[np.float64],
    wind_est_mps: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Air-velocity command and heading that make the ground track follow ``track_rad``.

    v_ground* = s (cos ψ, sin ψ);  v_air* = v_ground* - w;  heading = atan2(v_air*_n, v_air*_e).
    The crab angle is wrap(heading - ψ) (positive: nose left of the track).

    Parameters
    ----------
    track_rad
        (n,) desired ground-track heading, ENU math angle (0 = east, CCW).
    ground_speed_mps
        (n,) desired ground speed, m/s.
    wind_est_mps
        (n, 2) wind velocity (east, north) the air mass moves with, m/s.

    Returns
    -------
    air_velocity_cmd
        (n, 2) air-relative velocity to fly, m/s.
    heading_rad
        (n,) its direction; 0 where the air velocity is exactly zero.
    """
    track = np.asarray(track_rad, dtype=np.float64)
    speed = np.asarray(ground_speed_mps, dtype=np.float64)
    v_ground = speed[:, None] * np.stack([np.cos(track), np.sin(track)], axis=1)
    v_air = v_ground - np.asarray(wind_est_mps, dtype=np.float64)
    return v_air, np.arctan2(v_air[:, 1], v_air[:, 0])


# ------------------------------------------------------------------------ value objects
class YawMode(StrEnum):
    """What the nose points at."""

    FOLLOW_AIR_VELOCITY = "follow_air_velocity"  #: heading of v_air* (crab); hold when slow
    HOLD = "hold"  #: keep the initial yaw


@dataclass(frozen=True, slots=True, kw_only=True)
class CascadeConfig:
    """Choices and limits that are not gains."""

    crab_compensation: bool = True  #: use the wind estimate for yaw and drag feed-forward
    drag_feedforward: bool = True  #: add c |v_air*| v_air* / m to the acceleration command
    yaw_mode: YawMode = YawMode.FOLLOW_AIR_VELOCITY
    yaw_follow_min_speed_mps: float = 1.0  #: below this air speed the yaw setpoint is held
    max_climb_mps: float = 3.0
    max_descent_mps: float = 2.0
    max_yaw_rate_radps: float = math.pi / 2  #: 90°/s, the grid plant's default turn rate
    thrust_reserve: float = 0.1  #: fraction of the thrust range kept free for attitude (each end)

    def __post_init__(self) -> None:
        ok = {
            "yaw_follow_min_speed_mps": self.yaw_follow_min_speed_mps >= 0,
            "max_climb_mps": self.max_climb_mps > 0,
            "max_descent_mps": self.max_descent_mps > 0,
            "max_yaw_rate_radps": self.max_yaw_rate_radps > 0,
            "thrust_reserve": 0 <= self.thrust_reserve < 0.5,
        }
        for key, good in ok.items():
            if not good:
                raise ValueError(f"CascadeConfig.{key} = {getattr(self, key)!r} is out of range")


def _kernel_inputs(
    state: CascadeState,
    est: EstimatedState,
    cmd: CascadeCommand,
    wind_est_mps: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], ...]:
    """The kernel's inputs as C-contiguous float64 arrays: pos, vel, rot, omega, track,
    speed, altitude, wind ((n, 2) zeros for None), the integrators, the previous rates and
    the previous yaw setpoint."""
    f64 = np.float64
    pos = np.ascontiguousarray(est.pos_m, dtype=f64)
    if wind_est_mps is None:
        wind = np.zeros((pos.shape[0], 2))
    else:
        wind = np.ascontiguousarray(wind_est_mps, dtype=f64)
    rest = (
        est.vel_mps, est.rot, est.rates_body_radps, cmd.track_rad, cmd.ground_speed_mps,
        cmd.altitude_m, wind, state.vel_integral_m, state.rate_integral_rad,
        state.prev_rates_radps, state.yaw_sp_rad,
    )  # fmt: skip
    return (pos, *(np.ascontiguousarray(a, dtype=f64) for a in rest))


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class EstimatedState:
    """The navigation solution the autopilot acts on (n drones)."""

    pos_m: NDArray[np.float64]  #: (n, 3) position, world ENU, m
    vel_mps: NDArray[np.float64]  #: (n, 3) ground velocity, world ENU, m/s
    rot: NDArray[np.float64]  #: (n, 3, 3) body-to-world rotation
    rates_body_radps: NDArray[np.float64]  #: (n, 3) angular velocity in the body frame, rad/s

    @property
    def n(self) -> int:
        return int(self.pos_m.shape[0])


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class CascadeCommand:
    """One tick of swarm commands (the fields of chaoswarm.core.plant.Commands, renamed)."""

    track_rad: NDArray[np.float64]  #: (n,) desired ground-track heading, ENU math angle
    ground_speed_mps: NDArray[np.float64]  #: (n,) desired ground speed
    altitude_m: NDArray[np.float64]  #: (n,) desired z (world ENU up), m


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class CascadeState:
    """Integrators and memories of the cascade, (n, ·) arrays."""

    vel_integral_m: NDArray[np.float64]  #: (n, 3) ∫ velocity error dt
    rate_integral_rad: NDArray[np.float64]  #: (n, 3) ∫ body-rate error dt
    prev_rates_radps: NDArray[np.float64]  #: (n, 3) last body rates (D on the measurement)
    yaw_sp_rad: NDArray[np.float64]  #: (n,) yaw setpoint (held when slow)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class CascadeOutput:
    """Rotor commands and diagnostics of one step."""

    rotor_speed_radps: NDArray[np.float64]  #: (n, k) rotor speed commands
    thrust_n: NDArray[np.float64]  #: (n,) commanded collective thrust (before the mixer)
    torque_nm: NDArray[np.float64]  #: (n, 3) commanded body torque (before the mixer)
    accel_cmd_mps2: NDArray[np.float64]  #: (n, 3) acceleration command after the limits
    thrust_world_n: NDArray[np.float64]  #: (n, 3) T · current body z: the force being applied
    tilt_cmd_rad: NDArray[np.float64]  #: (n,) angle of b3* from vertical
    yaw_sp_rad: NDArray[np.float64]  #: (n,) yaw setpoint
    air_velocity_cmd_mps: NDArray[np.float64]  #: (n, 2) v_air*
    rate_cmd_radps: NDArray[np.float64]  #: (n, 3) body-rate command
    tilt_limited: NDArray[np.bool_]  #: (n,) horizontal acceleration was clipped
    thrust_limited: NDArray[np.bool_]  #: (n,) vertical acceleration was clipped
    mixer_saturated: NDArray[np.bool_]  #: (n,) the mixer modified the wrench


# ------------------------------------------------------------------------ the cascade
def _pi_step(
    kp: NDArray | float,
    ki: NDArray | float,
    i_limit: NDArray | float,
    integral: NDArray,
    err: NDArray,
    dt_s: float,
) -> tuple[NDArray, NDArray]:
    """PI output with the integral already advanced by this step's error; (out, candidate)."""
    bound = _i_bound(ki, i_limit)
    cand = np.clip(integral + err * dt_s, -bound, bound)  # anti-windup 1: clamp
    return kp * err + ki * cand, cand


def _freeze(old: NDArray, cand: NDArray, err: NDArray, saturated: NDArray) -> NDArray:
    """Anti-windup 2 (conditional integration): where saturated, do not grow the integral."""
    growing = saturated & (np.sign(err) == np.sign(cand)) & (np.abs(cand) > np.abs(old))
    return np.where(growing, old, cand)


def _i_bound(ki: NDArray | float, i_limit: NDArray | float) -> NDArray:
    """Integrator clamp ±i_limit / ki (0 where ki = 0: no integral)."""
    ki_arr = np.asarray(ki, dtype=np.float64)
    return np.where(ki_arr > 0, np.asarray(i_limit) / np.where(ki_arr > 0, ki_arr, 1.0), 0.0)


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class _StepConstants:
    """What the compiled step needs from the airframe, gains, mixer and config, packed once.

    ``consts`` is indexed by ``autopilot._kernels.C_*``; ``gains`` (7, 3) holds, per axis,
    kp_v, ki_v, the velocity integrator clamp i_limit / ki, kp_r, ki_r, kd_r and the rate
    integrator clamp (0 where ki = 0: no integral); ``gains_wind_ff`` the same with the
    horizontal velocity loop designed for a fed-forward wind estimate.
    """

    consts: NDArray[np.float64]  #: (N_CONSTS,)
    gains: NDArray[np.float64]  #: (7, 3), with ``vel_xy``
    gains_wind_ff: NDArray[np.float64]  #: (7, 3), with ``vel_xy_wind_ff``
    inertia: NDArray[np.float64]  #: (3, 3) J, kg m²
    inverse: NDArray[np.float64]  #: (k, 4) mixer B = pinv(A)
    allocation: NDArray[np.float64]  #: (4, k) mixer A
    room: NDArray[np.float64]  #: (k, k) mixer stage-1 room ω_max²/b_j − ω_min²/b_i
    flags: int  #: F_CRAB | F_DRAG_FF | F_FOLLOW_YAW

    @classmethod
    def of(cls, v: VehicleParams, g: GainSet, cfg: CascadeConfig, mixer: Mixer) -> _StepConstants:
        m = v.mass_kg
        t_range = v.max_thrust_n - v.min_thrust_n
        t_lo = v.min_thrust_n + cfg.thrust_reserve * t_range
        t_hi = v.max_thrust_n - cfg.thrust_reserve * t_range
        c = np.zeros(_kern.N_CONSTS)
        c[_kern.C_DT] = g.dt_s
        c[_kern.C_MAX_SPEED] = v.max_speed_mps
        c[_kern.C_ALT_KP] = g.alt.kp
        c[_kern.C_V_DOWN] = -cfg.max_descent_mps
        c[_kern.C_V_UP] = cfg.max_climb_mps
        c[_kern.C_CXY_M] = v.drag_coeff_xy_n_per_mps2 / m
        c[_kern.C_CZ_M] = v.drag_coeff_z_n_per_mps2 / m
        c[_kern.C_GRAV] = v.gravity_mps2
        c[_kern.C_FZ_LO] = t_lo / m
        c[_kern.C_FZ_HI] = t_hi / m
        c[_kern.C_TAN_TILT] = math.tan(v.max_tilt_rad)
        c[_kern.C_MASS] = m
        c[_kern.C_MIN_THRUST] = v.min_thrust_n
        c[_kern.C_MAX_THRUST] = v.max_thrust_n
        c[_kern.C_KP_ANGLE] = g.angle_rp.kp
        c[_kern.C_KP_YAW] = g.angle_yaw.kp
        c[_kern.C_MAX_YAW_RATE] = cfg.max_yaw_rate_radps
        c[_kern.C_YAW_MIN_SPEED] = cfg.yaw_follow_min_speed_mps
        c[_kern.C_MIN_SPEED_SQ] = mixer.min_speed_sq
        c[_kern.C_MAX_SPEED_SQ] = mixer.max_speed_sq
        ki_r = np.array([g.rate_rp.ki, g.rate_rp.ki, g.rate_yaw.ki])
        rate_rows = [
            [g.rate_rp.kp, g.rate_rp.kp, g.rate_yaw.kp],
            ki_r,
            [g.rate_rp.kd, g.rate_rp.kd, g.rate_yaw.kd],
            _i_bound(ki_r, np.array([g.rate_rp.i_limit, g.rate_rp.i_limit, g.rate_yaw.i_limit])),
        ]

        def rows(vel_xy: PidGains) -> NDArray[np.float64]:
            ki_v = np.array([vel_xy.ki, vel_xy.ki, g.vz.ki])
            bound_v = _i_bound(ki_v, np.array([vel_xy.i_limit, vel_xy.i_limit, g.vz.i_limit]))
            return np.array([[vel_xy.kp, vel_xy.kp, g.vz.kp], ki_v, bound_v, *rate_rows])

        flags = (
            (_kern.F_CRAB if cfg.crab_compensation else 0)
            | (_kern.F_DRAG_FF if cfg.drag_feedforward else 0)
            | (_kern.F_FOLLOW_YAW if cfg.yaw_mode is YawMode.FOLLOW_AIR_VELOCITY else 0)
        )
        f64 = np.float64
        return cls(
            consts=c,
            gains=rows(g.vel_xy),
            gains_wind_ff=rows(g.vel_xy_wind_ff),
            inertia=np.ascontiguousarray(v.inertia_kgm2, dtype=f64),
            inverse=np.ascontiguousarray(mixer.inverse, dtype=f64),
            allocation=np.ascontiguousarray(mixer.allocation, dtype=f64),
            room=np.ascontiguousarray(mixer._stage.room[0], dtype=f64),
            flags=flags,
        )


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: == would be ambiguous
class Cascade:
    """Autopilot for n drones of one airframe: pure :meth:`step`, explicit state.

    Build with :meth:`build` (or pass a mixer). Different airframes need different
    cascades (rotor counts differ); drones of one airframe are vectorised.
    """

    vehicle: VehicleParams
    gains: GainSet
    mixer: Mixer
    config: CascadeConfig
    _k: _StepConstants = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "_k", _StepConstants.of(self.vehicle, self.gains, self.config, self.mixer)
        )

    @classmethod
    def build(
        cls, vehicle: VehicleParams, gains: GainSet, config: CascadeConfig | None = None
    ) -> Cascade:
        return cls(vehicle, gains, Mixer.from_vehicle(vehicle), config or CascadeConfig())

    def initial_state(self, est: EstimatedState) -> CascadeState:
        """Zero integrators; yaw setpoint = current yaw; rate memory = current rates."""
        n = est.n
        yaw = np.arctan2(est.rot[:, 1, 0], est.rot[:, 0, 0])
        return CascadeState(np.zeros((n, 3)), np.zeros((n, 3)), est.rates_body_radps.copy(), yaw)

    def hover_rotor_speed_radps(self, n: int) -> NDArray[np.float64]:
        """Rotor speeds carrying the weight with no torque, (n, k) (for spawning drones)."""
        w = np.zeros((n, 4))
        w[:, 0] = self.vehicle.weight_n
        return self.mixer.mix(w).rotor_speed_radps

    def _check_period(self, dt_s: float) -> None:
        """The gains hold for the period they were designed for only."""
        if abs(dt_s * self.gains.autopilot_hz - 1.0) > 1e-6:
            raise ValueError(
                f"dt_s = {dt_s!r}: the gains were designed for {self.gains.autopilot_hz:g} Hz"
            )

    def _feeds_wind(self, wind_est_mps: NDArray[np.float64] | None) -> bool:
        """Whether this step feeds a wind estimate forward, and so flies ``vel_xy_wind_ff``.

        With crab compensation on and an estimate given, the drag feed-forward carries the
        wind and the horizontal integrator only trims the estimator's residual, so its PI
        zero is the design's lower one; otherwise the integrator alone absorbs the wind and
        ``vel_xy`` applies (docs/autopilot.md, "Two velocity integrators").
        """
        return wind_est_mps is not None and self.config.crab_compensation

    def step(
        self,
        state: CascadeState,
        est: EstimatedState,
        cmd: CascadeCommand,
        wind_est_mps: NDArray[np.float64] | None,
        dt_s: float,
    ) -> tuple[CascadeOutput, CascadeState]:
        """One control period for n drones.

        Parameters
        ----------
        state
            Integrators from the previous step (:meth:`initial_state` at start).
        est
            Estimated state (n drones).
        cmd
            Ground-track heading, ground speed, altitude (n,).
        wind_est_mps
            (n, 2) wind estimate (east, north), m/s, or None (taken as zero).
        dt_s
            Control period, s; must equal 1 / gains.autopilot_hz (the gains are designed
            for that period).

        Returns
        -------
        (CascadeOutput, CascadeState)
            Rotor speed commands with diagnostics, and the next state.

        Notes
        -----
        The arithmetic is ``tests/oracles/cascade_reference.py`` (the equations of docs/autopilot.md, one
        per line), compiled per drone in :func:`autopilot._kernels.cascade_kernel`: for
        tens of drones numpy's per-call overhead, not the arithmetic, was the cost (about
        100 calls of ~1 µs). Identities the kernel uses (exact in real arithmetic; it agrees
        with the reference to round-off, tested in tests/test_fast_paths.py):

        * the tilt error in the body frame, Rᵀ(b3 × b3*) = e_z × d with d = Rᵀ b3*, so
          with f_b = Rᵀ f* (one product): ω*_xy = k_a θ (−f_b,y, f_b,x) / |f_b,xy|,
          θ = atan2(|f_b,xy|, f_b,z), and the thrust f*·b3 = f_b,z;
        * the commanded tilt acos(b3*_z) = atan2(|f*_xy|, f*_z) (accurate near 0, where
          acos is flat);
        * the mixer's saturation stages run only for a drone whose wrench is unreachable.
        """
        self._check_period(dt_s)
        ins = _kernel_inputs(state, est, cmd, wind_est_mps)
        buf = _StepBuffers(ins[0].shape[0], self._k.inverse.shape[0])
        self._run(ins, wind_est_mps, buf)
        return buf.output(), CascadeState(buf.vel_int, buf.rate_int, ins[3].copy(), buf.yaw_sp)

    def _run(
        self,
        ins: tuple[NDArray[np.float64], ...],
        wind_est_mps: NDArray[np.float64] | None,
        buf: _StepBuffers,
    ) -> None:
        """The compiled period on :func:`_kernel_inputs`-shaped ``ins``, into ``buf``."""
        k = self._k
        gains = k.gains_wind_ff if self._feeds_wind(wind_est_mps) else k.gains
        _kern.cascade_kernel(
            *ins, k.consts, gains, k.inertia, k.inverse, k.allocation, k.room, k.flags,
            buf.rotor, buf.vec1, buf.vec3, buf.v_air, buf.flags,
        )  # fmt: skip


class _StepBuffers:
    """The kernel's outputs for n drones of k rotors, allocated once: rotor speeds (n, k),
    ``vec1`` (3, n), ``vec3`` (6, n, 3), ``v_air`` (n, 2), ``flags`` (3, n) (the layout of
    :func:`autopilot._kernels.cascade_kernel`), and views of the next state in them."""

    __slots__ = ("flags", "rate_int", "rotor", "v_air", "vec1", "vec3", "vel_int", "yaw_sp")

    def __init__(self, n: int, k: int) -> None:
        self.vec3 = np.empty((6, n, 3))  # one allocation for the six (n, 3) outputs
        self.vec1 = np.empty((3, n))
        self.flags = np.empty((3, n), dtype=np.bool_)
        self.rotor = np.empty((n, k))
        self.v_air = np.empty((n, 2))
        self.vel_int, self.rate_int, self.yaw_sp = self.vec3[4], self.vec3[5], self.vec1[2]

    def output(self) -> CascadeOutput:
        """The step's :class:`CascadeOutput` (views of the buffers)."""
        vec1, vec3, flags = self.vec1, self.vec3, self.flags
        return CascadeOutput(
            rotor_speed_radps=self.rotor,
            thrust_n=vec1[0],
            torque_nm=vec3[0],
            accel_cmd_mps2=vec3[1],
            thrust_world_n=vec3[2],
            tilt_cmd_rad=vec1[1],
            yaw_sp_rad=vec1[2],
            air_velocity_cmd_mps=self.v_air,
            rate_cmd_radps=vec3[3],
            tilt_limited=flags[0],
            thrust_limited=flags[1],
            mixer_saturated=flags[2],
        )


class CascadeRunner:
    """One :class:`Cascade` flown in place on a fixed set of n drones (the plant's loop).

    :meth:`step` is :meth:`Cascade.step` (the same compiled period, the same values) with
    the state and the outputs kept in buffers allocated once instead of a new
    :class:`CascadeOutput` and :class:`CascadeState` per period: two output buffers, used
    in turn, so a period reads the integrators the last one wrote into the other.

    Parameters
    ----------
    cascade
        The cascade (its gains must be designed for ``dt_s``).
    state
        The initial state (:meth:`Cascade.initial_state`).
    dt_s
        The control period, s.
    """

    def __init__(self, cascade: Cascade, state: CascadeState, dt_s: float) -> None:
        cascade._check_period(dt_s)
        n, k = state.yaw_sp_rad.shape[0], cascade._k.inverse.shape[0]
        self._cascade = cascade
        self._bufs = (_StepBuffers(n, k), _StepBuffers(n, k))
        self._cur = 0
        last = self._bufs[0]
        last.vel_int[:] = state.vel_integral_m
        last.rate_int[:] = state.rate_integral_rad
        last.yaw_sp[:] = state.yaw_sp_rad
        self._prev_rates = np.array(state.prev_rates_radps, dtype=np.float64)

    @property
    def rotor_speed_radps(self) -> NDArray[np.float64]:
        """(n, k) the last period's rotor speed commands, rad/s (rewritten by the next
        :meth:`step`)."""
        return self._bufs[self._cur].rotor

    @property
    def thrust_world_n(self) -> NDArray[np.float64]:
        """(n, 3) the last period's T · body z, N (rewritten by the next :meth:`step`)."""
        return self._bufs[self._cur].vec3[2]

    @property
    def output(self) -> CascadeOutput:
        """The last period's :class:`CascadeOutput` (views, rewritten by the next step)."""
        return self._bufs[self._cur].output()

    @property
    def state(self) -> CascadeState:
        """The state the next period starts from (copies)."""
        b = self._bufs[self._cur]
        return CascadeState(
            b.vel_int.copy(), b.rate_int.copy(), self._prev_rates.copy(), b.yaw_sp.copy()
        )

    def step(
        self,
        est: EstimatedState,
        cmd: CascadeCommand,
        wind_est_mps: NDArray[np.float64] | None,
    ) -> None:
        """One control period (the arguments of :meth:`Cascade.step`, the period fixed)."""
        last = self._bufs[self._cur]
        self._cur ^= 1
        f64, c = np.float64, np.ascontiguousarray
        n = last.yaw_sp.shape[0]
        wind = np.zeros((n, 2)) if wind_est_mps is None else c(wind_est_mps, dtype=f64)
        omega = c(est.rates_body_radps, dtype=f64)
        ins = (
            c(est.pos_m, dtype=f64), c(est.vel_mps, dtype=f64), c(est.rot, dtype=f64), omega,
            c(cmd.track_rad, dtype=f64), c(cmd.ground_speed_mps, dtype=f64),
            c(cmd.altitude_m, dtype=f64), wind, last.vel_int, last.rate_int, self._prev_rates,
            last.yaw_sp,
        )  # fmt: skip
        self._cascade._run(ins, wind_est_mps, self._bufs[self._cur])
        self._prev_rates[:] = omega  # after the kernel, which reads the previous rates
