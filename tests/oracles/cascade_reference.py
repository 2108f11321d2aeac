"""Test oracle: the cascade's equations in numpy, one per line (docs/autopilot.md).

``Cascade.step`` runs them in a compiled per-drone kernel (autopilot/_kernels.py); this
reference form is kept only to test the kernel against (tests/test_fast_paths.py).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autopilot.cascade import (
    Cascade,
    CascadeCommand,
    CascadeOutput,
    CascadeState,
    EstimatedState,
    YawMode,
    _cross,
    _freeze,
    _pi_step,
    crab_compensate,
    world_to_body,
)
from chaoswarm.core.angles import wrap_angle


def reference_step(
    self: Cascade,
    state: CascadeState,
    est: EstimatedState,
    cmd: CascadeCommand,
    wind_est_mps: NDArray[np.float64] | None,
    dt_s: float,
) -> tuple[CascadeOutput, CascadeState]:
    """The reference form of ``Cascade.step`` (``self``): the equations as written in
    docs/autopilot.md, one numpy expression per line; parameters and returns as
    :meth:`autopilot.cascade.Cascade.step`, which computes the same numbers in a compiled
    per-drone kernel; tests/test_fast_paths.py checks that the two agree on random states
    and commands (including saturated ones).
    """
    self._check_period(dt_s)
    v, g_set, cfg = self.vehicle, self.gains, self.config
    n = est.n
    m, grav = v.mass_kg, v.gravity_mps2

    # --- command -> desired ground velocity, air velocity, yaw setpoint
    speed = np.clip(cmd.ground_speed_mps, 0.0, v.max_speed_mps)
    wind = (
        np.asarray(wind_est_mps, dtype=np.float64)
        if (wind_est_mps is not None and cfg.crab_compensation)
        else np.zeros((n, 2))
    )
    v_air_cmd, heading = crab_compensate(cmd.track_rad, speed, wind)
    v_ground_cmd = v_air_cmd + wind
    if cfg.yaw_mode is YawMode.FOLLOW_AIR_VELOCITY:
        fast = np.hypot(v_air_cmd[:, 0], v_air_cmd[:, 1]) >= cfg.yaw_follow_min_speed_mps
        yaw_sp = np.where(fast, heading, state.yaw_sp_rad)
    else:
        yaw_sp = state.yaw_sp_rad

    vz_cmd = np.clip(
        g_set.alt.kp * (cmd.altitude_m - est.pos_m[:, 2]),
        -cfg.max_descent_mps,
        cfg.max_climb_mps,
    )
    v_cmd = np.column_stack([v_ground_cmd, vz_cmd])

    # --- velocity PI (xy and z gains differ)
    e_v = v_cmd - est.vel_mps
    g_xy = g_set.vel_xy_wind_ff if self._feeds_wind(wind_est_mps) else g_set.vel_xy
    kp_v = np.array([g_xy.kp, g_xy.kp, g_set.vz.kp])
    ki_v = np.array([g_xy.ki, g_xy.ki, g_set.vz.ki])
    il_v = np.array([g_xy.i_limit, g_xy.i_limit, g_set.vz.i_limit])
    a_cmd, vel_i_cand = _pi_step(kp_v, ki_v, il_v, state.vel_integral_m, e_v, dt_s)
    if cfg.drag_feedforward:
        air_speed = np.hypot(v_air_cmd[:, 0], v_air_cmd[:, 1])
        a_cmd[:, :2] += (v.drag_coeff_xy_n_per_mps2 / m) * air_speed[:, None] * v_air_cmd
        a_cmd[:, 2] += (v.drag_coeff_z_n_per_mps2 / m) * np.abs(vz_cmd) * vz_cmd

    # --- limits: vertical first, then tilt and the thrust left over
    t_range = v.max_thrust_n - v.min_thrust_n
    t_lo = v.min_thrust_n + cfg.thrust_reserve * t_range
    t_hi = v.max_thrust_n - cfg.thrust_reserve * t_range
    fz_per_m = np.clip(a_cmd[:, 2] + grav, t_lo / m, t_hi / m)  # vertical specific thrust
    thrust_limited = fz_per_m != a_cmd[:, 2] + grav
    a_xy_max = np.minimum(
        fz_per_m * math.tan(v.max_tilt_rad),
        np.sqrt(np.maximum((t_hi / m) ** 2 - fz_per_m**2, 0.0)),
    )
    a_xy_norm = np.hypot(a_cmd[:, 0], a_cmd[:, 1])
    tilt_limited = a_xy_norm > a_xy_max
    scale = np.where(tilt_limited, a_xy_max / np.maximum(a_xy_norm, 1e-12), 1.0)
    a_lim = np.column_stack([a_cmd[:, 0] * scale, a_cmd[:, 1] * scale, fz_per_m - grav])
    sat_v = np.column_stack([tilt_limited, tilt_limited, thrust_limited])
    vel_integral = _freeze(state.vel_integral_m, vel_i_cand, e_v, sat_v)

    # --- thrust vector -> desired body z and thrust magnitude
    f_des = m * np.column_stack([a_lim[:, 0], a_lim[:, 1], fz_per_m])  # (n, 3) N, world
    f_norm = np.linalg.norm(f_des, axis=1)
    b3_des = f_des / f_norm[:, None]
    b3 = est.rot[:, :, 2]  # current body z in the world
    thrust = np.clip(np.einsum("ni,ni->n", f_des, b3), v.min_thrust_n, v.max_thrust_n)

    # --- attitude P: tilt error (reduced attitude) and yaw error, as body rates
    e_tilt_w = _cross(b3, b3_des)  # axis · sin(angle), world
    s_ang = np.linalg.norm(e_tilt_w, axis=1)
    angle = np.arctan2(s_ang, np.einsum("ni,ni->n", b3, b3_des))
    e_tilt_b = world_to_body(est.rot, e_tilt_w) * (angle / np.maximum(s_ang, 1e-12))[:, None]
    yaw = np.arctan2(est.rot[:, 1, 0], est.rot[:, 0, 0])
    e_yaw = wrap_angle(yaw_sp - yaw)
    rate_cmd = np.column_stack(
        [
            g_set.angle_rp.kp * e_tilt_b[:, 0],
            g_set.angle_rp.kp * e_tilt_b[:, 1],
            np.clip(g_set.angle_yaw.kp * e_yaw, -cfg.max_yaw_rate_radps, cfg.max_yaw_rate_radps),
        ]
    )

    # --- rate PID with the inertia: τ = J α + ω × J ω
    omega = est.rates_body_radps
    e_w = rate_cmd - omega
    kp_r = np.array([g_set.rate_rp.kp, g_set.rate_rp.kp, g_set.rate_yaw.kp])
    ki_r = np.array([g_set.rate_rp.ki, g_set.rate_rp.ki, g_set.rate_yaw.ki])
    kd_r = np.array([g_set.rate_rp.kd, g_set.rate_rp.kd, g_set.rate_yaw.kd])
    il_r = np.array([g_set.rate_rp.i_limit, g_set.rate_rp.i_limit, g_set.rate_yaw.i_limit])
    alpha, rate_i_cand = _pi_step(kp_r, ki_r, il_r, state.rate_integral_rad, e_w, dt_s)
    alpha -= kd_r * (omega - state.prev_rates_radps) / dt_s  # D on the measurement
    j = v.inertia_kgm2
    j_omega = omega @ j.T
    torque = alpha @ j.T + _cross(omega, j_omega)

    # --- mixer
    mixed = self.mixer.mix(np.column_stack([thrust, torque]))
    sat_r = np.column_stack([mixed.rp_scale < 1.0, mixed.rp_scale < 1.0, mixed.yaw_scale < 1.0])
    rate_integral = _freeze(state.rate_integral_rad, rate_i_cand, e_w, sat_r)

    out = CascadeOutput(
        rotor_speed_radps=mixed.rotor_speed_radps,
        thrust_n=thrust,
        torque_nm=torque,
        accel_cmd_mps2=a_lim,
        thrust_world_n=mixed.wrench_achieved[:, :1] * b3,
        tilt_cmd_rad=np.arccos(np.clip(b3_des[:, 2], -1.0, 1.0)),
        yaw_sp_rad=yaw_sp,
        air_velocity_cmd_mps=v_air_cmd,
        rate_cmd_radps=rate_cmd,
        tilt_limited=tilt_limited,
        thrust_limited=thrust_limited,
        mixer_saturated=mixed.saturated,
    )
    return out, CascadeState(vel_integral, rate_integral, omega.copy(), yaw_sp)
