"""Compiled per-drone kernels of the cascade and the mixer (numba).

Why compiled: for 3 to 30 drones a vectorised numpy step costs numpy's per-call overhead
(about 100 small calls at ~1 µs each), not arithmetic; the whole cascade of one drone is
a few hundred floating-point operations. One ``@njit`` loop over the drones does the work
in a few microseconds (docs/benchmarks.md, issue #4's throughput target).

These kernels compute the equations of the reference form in tests/oracles/cascade_reference.py
and :meth:`autopilot.mixer.Mixer.mix` (the readable numpy forms, which stay the
specification). ``tests/test_fast_paths.py`` checks that they agree to round-off on
random saturated and unsaturated states, for diagonal and full inertia and for quad and
hexa layouts.

Conventions: all arrays are float64 and C-contiguous; scalars are packed into one
``consts`` vector indexed by the ``C_*`` constants below (numba treats module-level
integers as compile-time constants). Clipping is written with comparisons so that a NaN
input propagates to the output (as ``np.clip`` does): a NaN command must reach the
multirotor's non-finite check, never become a finite rotor speed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---------------------------------------------------------------- packed scalar constants
C_DT = 0
C_MAX_SPEED = 1
C_ALT_KP = 2
C_V_DOWN = 3  # -max_descent, m/s
C_V_UP = 4
C_CXY_M = 5  # c_xy / m, 1/m (0: no drag)
C_CZ_M = 6
C_GRAV = 7
C_FZ_LO = 8  # lowest vertical specific thrust of the translational loops, m/s²
C_FZ_HI = 9
C_TAN_TILT = 10
C_MASS = 11
C_MIN_THRUST = 12
C_MAX_THRUST = 13
C_KP_ANGLE = 14
C_KP_YAW = 15
C_MAX_YAW_RATE = 16
C_YAW_MIN_SPEED = 17  # below this air speed the yaw setpoint is held, m/s
C_MIN_SPEED_SQ = 18  # ω_min², (rad/s)²
C_MAX_SPEED_SQ = 19
N_CONSTS = 20

# flags (bit set)
F_CRAB = 1  # use the wind estimate
F_DRAG_FF = 2  # drag feed-forward
F_FOLLOW_YAW = 4  # yaw follows the air-velocity command


@njit(cache=True, inline="always")
def _clip(x: float, lo: float, hi: float) -> float:
    # comparisons, not min/max: NaN falls through both tests and is returned
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, inline="always")
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0 (or NaN, as np.sign)


@njit(cache=True, inline="always")
def _freeze(old: float, cand: float, err: float, saturated: bool) -> float:
    """Conditional integration: where saturated, an integral that would grow is held."""
    if saturated and _sign(err) == _sign(cand) and abs(cand) > abs(old):
        return old
    return cand


@njit(cache=True)
def mix_one(
    w: np.ndarray,
    inverse: np.ndarray,
    allocation: np.ndarray,
    room: np.ndarray,
    lo: float,
    hi: float,
    u: np.ndarray,
) -> tuple[float, float, float, bool]:
    """The mixer for one drone: ω² into ``u`` (k,); returns (T achieved, a, s, saturated).

    ``w`` (4,) [T N, τx, τy, τz N·m]; ``inverse`` B (k, 4); ``allocation`` A (4, k);
    ``room`` (k, k) [i, j] = ω_max²/b_j − ω_min²/b_i; ``lo``, ``hi``: ω_min², ω_max².
    The stages are those of :meth:`autopilot.mixer.Mixer._staged` (read the docstring
    there): roll/pitch scale a first, then the thrust shift, then the yaw scale s.
    """
    k = inverse.shape[0]
    if not (math.isfinite(w[0]) and math.isfinite(w[1])) or not (
        math.isfinite(w[2]) and math.isfinite(w[3])
    ):
        for i in range(k):
            u[i] = math.nan
        return math.nan, math.nan, math.nan, True
    reachable = True
    for i in range(k):
        ui = inverse[i, 0] * w[0] + inverse[i, 1] * w[1] + inverse[i, 2] * w[2]
        ui += inverse[i, 3] * w[3]
        u[i] = ui
        if not (lo <= ui <= hi):
            reachable = False
    a = 1.0
    s = 1.0
    if not reachable:
        # The roll/pitch part of ω² per rotor, u_rp = B[:, 1:3] τ_xy, and ρ = u_rp / b_t
        # (b_t = B[:, 0], ω² per newton of pure thrust), once for the stages below.
        u_rp = np.empty(k)
        rho = np.empty(k)
        for i in range(k):
            u_rp[i] = w[1] * inverse[i, 1] + w[2] * inverse[i, 2]
            rho[i] = u_rp[i] / inverse[i, 0]
        # Stage 1: the largest roll/pitch scale a in [0, 1] for which some thrust fits.
        a = math.inf
        for i in range(k):
            for j in range(k):
                d = rho[j] - rho[i]
                if d > 0.0:
                    a = min(a, room[i, j] / d)
        a = min(max(a, 0.0), 1.0)
        t_lo = -math.inf
        t_hi = math.inf
        for i in range(k):
            a_rho = a * rho[i]
            t_lo = max(t_lo, lo / inverse[i, 0] - a_rho)
            t_hi = min(t_hi, hi / inverse[i, 0] - a_rho)
        t_hi = max(t_hi, t_lo)  # a = 0 and still infeasible: the lowest thrust that fits most
        thrust = _clip(w[0], t_lo, t_hi)
        # Stage 2: the largest yaw scale s in [0, 1] keeping every rotor within [lo, hi].
        s = math.inf
        for i in range(k):
            base = thrust * inverse[i, 0] + a * u_rp[i]
            u[i] = base
            u_yaw = w[3] * inverse[i, 3]
            if u_yaw > 0.0:
                s = min(s, (hi - base) / u_yaw)
            elif u_yaw < 0.0:
                s = min(s, (lo - base) / u_yaw)
        s = min(max(s, 0.0), 1.0)
        for i in range(k):
            u[i] = min(max(u[i] + s * (w[3] * inverse[i, 3]), lo), hi)  # clip: round-off only
    t_ach = 0.0
    for i in range(k):
        t_ach += allocation[0, i] * u[i]
    return t_ach, a, s, not reachable


@njit(cache=True)
def mix_kernel(
    wrench: np.ndarray,
    inverse: np.ndarray,
    allocation: np.ndarray,
    room: np.ndarray,
    lo: float,
    hi: float,
    rotor_speed: np.ndarray,
    wrench_achieved: np.ndarray,
    rp_scale: np.ndarray,
    yaw_scale: np.ndarray,
    saturated: np.ndarray,
) -> None:
    """:func:`mix_one` over n drones: wrench (n, 4) -> rotor speeds (n, k) rad/s, etc."""
    k = inverse.shape[0]
    u = np.empty(k)
    for n_i in range(wrench.shape[0]):
        _, a, s, sat = mix_one(wrench[n_i], inverse, allocation, room, lo, hi, u)
        for r in range(4):
            acc = 0.0
            for i in range(k):
                acc += allocation[r, i] * u[i]
            wrench_achieved[n_i, r] = acc
        for i in range(k):
            rotor_speed[n_i, i] = math.sqrt(u[i])
        rp_scale[n_i] = a
        yaw_scale[n_i] = s
        saturated[n_i] = sat


@njit(cache=True, inline="always")
def _command_stage(
    d: int,
    pos: np.ndarray,
    track: np.ndarray,
    speed_cmd: np.ndarray,
    alt_cmd: np.ndarray,
    wind: np.ndarray,
    yaw_sp_prev: np.ndarray,
    consts: np.ndarray,
    flags: int,
) -> tuple[float, float, float, float, float, float, float]:
    """Command → ground velocity v_g*, air velocity v_air* = v_g* − ŵ, yaw setpoint and
    climb rate: (v_gx, v_gy, v_ax, v_ay, |v_air*|, yaw_sp, v_z*) of drone ``d``."""
    speed = _clip(speed_cmd[d], 0.0, consts[C_MAX_SPEED])
    vgx = speed * math.cos(track[d])
    vgy = speed * math.sin(track[d])
    if (flags & F_CRAB) != 0:
        vax = vgx - wind[d, 0]
        vay = vgy - wind[d, 1]
    else:
        vax = vgx
        vay = vgy
    air_speed = math.hypot(vax, vay)
    yaw_sp = yaw_sp_prev[d]
    if (flags & F_FOLLOW_YAW) != 0 and air_speed >= consts[C_YAW_MIN_SPEED]:
        yaw_sp = math.atan2(vay, vax)
    vz = _clip(consts[C_ALT_KP] * (alt_cmd[d] - pos[d, 2]), consts[C_V_DOWN], consts[C_V_UP])
    return vgx, vgy, vax, vay, air_speed, yaw_sp, vz


@njit(cache=True, inline="always")
def _velocity_stage(
    d: int,
    vel: np.ndarray,
    vel_int: np.ndarray,
    gains: np.ndarray,
    consts: np.ndarray,
    flags: int,
    v_cmd: tuple[float, float, float, float, float, float, float],
    scr: np.ndarray,
    out_vec3: np.ndarray,
) -> tuple[float, bool, bool]:
    """Velocity PI + drag feed-forward, then the limits (vertical first, then the tilt and
    the thrust left over) into ``a_cmd`` (``scr`` row 2); writes the acceleration command
    and the velocity integrators (``out_vec3`` rows 1, 4); returns (vertical specific
    thrust, tilt limited, thrust limited)."""
    vgx, vgy, vax, vay, air_speed, _yaw_sp, vz = v_cmd
    e_v, cand_v, a_cmd = scr[0], scr[1], scr[2]
    out_accel, out_vel_int = out_vec3[1], out_vec3[4]
    dt = consts[C_DT]
    grav = consts[C_GRAV]
    fz_hi = consts[C_FZ_HI]
    e_v[0] = vgx - vel[d, 0]
    e_v[1] = vgy - vel[d, 1]
    e_v[2] = vz - vel[d, 2]
    for i in range(3):
        b = gains[2, i]
        cand_v[i] = _clip(vel_int[d, i] + e_v[i] * dt, -b, b)  # anti-windup 1: clamp
        a_cmd[i] = gains[0, i] * e_v[i] + gains[1, i] * cand_v[i]
    if (flags & F_DRAG_FF) != 0:
        a_cmd[0] += consts[C_CXY_M] * air_speed * vax
        a_cmd[1] += consts[C_CXY_M] * air_speed * vay
        a_cmd[2] += consts[C_CZ_M] * abs(vz) * vz
    az_g = a_cmd[2] + grav
    fz = _clip(az_g, consts[C_FZ_LO], fz_hi)
    thrust_limited = fz != az_g
    a_xy_max = min(fz * consts[C_TAN_TILT], math.sqrt(max(fz_hi * fz_hi - fz * fz, 0.0)))
    a_xy_norm = math.hypot(a_cmd[0], a_cmd[1])
    tilt_limited = a_xy_norm > a_xy_max
    if tilt_limited:
        scale = a_xy_max / max(a_xy_norm, 1e-12)
        a_cmd[0] *= scale
        a_cmd[1] *= scale
    out_accel[d, 0] = a_cmd[0]
    out_accel[d, 1] = a_cmd[1]
    out_accel[d, 2] = fz - grav
    out_vel_int[d, 0] = _freeze(vel_int[d, 0], cand_v[0], e_v[0], tilt_limited)
    out_vel_int[d, 1] = _freeze(vel_int[d, 1], cand_v[1], e_v[1], tilt_limited)
    out_vel_int[d, 2] = _freeze(vel_int[d, 2], cand_v[2], e_v[2], thrust_limited)
    return fz, tilt_limited, thrust_limited


@njit(cache=True, inline="always")
def _attitude_stage(
    d: int,
    rot: np.ndarray,
    a_cmd: np.ndarray,
    fz: float,
    yaw_sp: float,
    consts: np.ndarray,
    f_des: np.ndarray,
    f_b: np.ndarray,
) -> tuple[float, float, float, float]:
    """Thrust vector f* (world, into ``f_des``) → body frame f_b = Rᵀ f*: the thrust and the
    body-rate command of the tilt and yaw errors, (thrust, ω*_x, ω*_y, ω*_z)."""
    mass = consts[C_MASS]
    f_des[0] = mass * a_cmd[0]
    f_des[1] = mass * a_cmd[1]
    f_des[2] = mass * fz
    for j in range(3):
        f_b[j] = rot[d, 0, j] * f_des[0] + rot[d, 1, j] * f_des[1] + rot[d, 2, j] * f_des[2]
    thrust = _clip(f_b[2], consts[C_MIN_THRUST], consts[C_MAX_THRUST])  # f*·b3
    # tilt error in the body frame: e_z × d, d = Rᵀ b3*, scaled by θ / sin θ
    s_f = math.hypot(f_b[0], f_b[1])
    gain = math.atan2(s_f, f_b[2]) / max(s_f, 1e-12 * math.hypot(s_f, f_b[2]))
    gain *= consts[C_KP_ANGLE]
    rcx = -f_b[1] * gain
    rcy = f_b[0] * gain
    yaw = math.atan2(rot[d, 1, 0], rot[d, 0, 0])
    e_yaw = (yaw_sp - yaw + math.pi) % (2.0 * math.pi) - math.pi  # wrapped to [-π, π)
    m_yr = consts[C_MAX_YAW_RATE]
    rcz = _clip(consts[C_KP_YAW] * e_yaw, -m_yr, m_yr)
    return thrust, rcx, rcy, rcz


@njit(cache=True, inline="always")
def _rate_stage(
    d: int,
    omega: np.ndarray,
    rate_int: np.ndarray,
    prev_rates: np.ndarray,
    gains: np.ndarray,
    inertia: np.ndarray,
    dt: float,
    rate_cmd: tuple[float, float, float, float],
    scr: np.ndarray,
    wrench: np.ndarray,
) -> tuple[float, float, float]:
    """Rate PID with the inertia, τ = J α + ω × J ω, into ``wrench`` (thrust, τ); the rate
    error and α in ``scr`` rows 5, 6; returns the rate integrators' candidates."""
    thrust, rcx, rcy, rcz = rate_cmd
    e_w, alpha = scr[5], scr[6]
    e_w[0] = rcx - omega[d, 0]
    e_w[1] = rcy - omega[d, 1]
    e_w[2] = rcz - omega[d, 2]
    cand_r0 = _clip(rate_int[d, 0] + e_w[0] * dt, -gains[6, 0], gains[6, 0])
    cand_r1 = _clip(rate_int[d, 1] + e_w[1] * dt, -gains[6, 1], gains[6, 1])
    cand_r2 = _clip(rate_int[d, 2] + e_w[2] * dt, -gains[6, 2], gains[6, 2])
    alpha[0] = gains[3, 0] * e_w[0] + gains[4, 0] * cand_r0
    alpha[1] = gains[3, 1] * e_w[1] + gains[4, 1] * cand_r1
    alpha[2] = gains[3, 2] * e_w[2] + gains[4, 2] * cand_r2
    for i in range(3):
        alpha[i] -= gains[5, i] * (omega[d, i] - prev_rates[d, i]) / dt  # D on measurement
    w0, w1, w2 = omega[d, 0], omega[d, 1], omega[d, 2]
    jw0 = inertia[0, 0] * w0 + inertia[0, 1] * w1 + inertia[0, 2] * w2
    jw1 = inertia[1, 0] * w0 + inertia[1, 1] * w1 + inertia[1, 2] * w2
    jw2 = inertia[2, 0] * w0 + inertia[2, 1] * w1 + inertia[2, 2] * w2
    wrench[0] = thrust
    for i in range(3):
        wrench[1 + i] = (
            inertia[i, 0] * alpha[0] + inertia[i, 1] * alpha[1] + inertia[i, 2] * alpha[2]
        )
    wrench[1] += w1 * jw2 - w2 * jw1
    wrench[2] += w2 * jw0 - w0 * jw2
    wrench[3] += w0 * jw1 - w1 * jw0
    return cand_r0, cand_r1, cand_r2


@njit(cache=True, inline="always")
def _diagnostics(
    d: int,
    rot: np.ndarray,
    t_ach: float,
    f_des: np.ndarray,
    v_cmd: tuple[float, float, float, float, float, float, float],
    rate_cmd: tuple[float, float, float, float],
    wrench: np.ndarray,
    out_vec1: np.ndarray,
    out_vec3: np.ndarray,
    out_v_air: np.ndarray,
) -> None:
    """Thrust, tilt and yaw setpoint (``out_vec1`` rows 0-2); torque, achieved thrust
    (world) and rate command (``out_vec3`` rows 0, 2, 3); the air velocity command."""
    _vgx, _vgy, vax, vay, _air, yaw_sp, _vz = v_cmd
    thrust, rcx, rcy, rcz = rate_cmd
    out_vec1[0, d] = thrust
    out_vec3[0, d, 0] = wrench[1]
    out_vec3[0, d, 1] = wrench[2]
    out_vec3[0, d, 2] = wrench[3]
    for i in range(3):
        out_vec3[2, d, i] = t_ach * rot[d, i, 2]
    out_vec1[1, d] = math.atan2(math.hypot(f_des[0], f_des[1]), f_des[2])
    out_vec1[2, d] = yaw_sp
    out_v_air[d, 0] = vax
    out_v_air[d, 1] = vay
    out_vec3[3, d, 0] = rcx
    out_vec3[3, d, 1] = rcy
    out_vec3[3, d, 2] = rcz


@njit(cache=True)
def cascade_kernel(
    pos: np.ndarray,
    vel: np.ndarray,
    rot: np.ndarray,
    omega: np.ndarray,
    track: np.ndarray,
    speed_cmd: np.ndarray,
    alt_cmd: np.ndarray,
    wind: np.ndarray,
    vel_int: np.ndarray,
    rate_int: np.ndarray,
    prev_rates: np.ndarray,
    yaw_sp_prev: np.ndarray,
    consts: np.ndarray,
    gains: np.ndarray,
    inertia: np.ndarray,
    inverse: np.ndarray,
    allocation: np.ndarray,
    room: np.ndarray,
    flags: int,
    out_rotor: np.ndarray,
    out_vec1: np.ndarray,
    out_vec3: np.ndarray,
    out_v_air: np.ndarray,
    out_flags: np.ndarray,
) -> None:
    """One cascade period for n drones of one airframe, written into the ``out_*`` arrays.

    Inputs: ``pos``, ``vel`` (n, 3) m, m/s (world ENU); ``rot`` (n, 3, 3) body to world;
    ``omega`` (n, 3) body rates rad/s; ``track``, ``speed_cmd``, ``alt_cmd`` (n,);
    ``wind`` (n, 2) m/s (ignored without ``F_CRAB``); integrators (n, 3) and the previous
    yaw setpoint (n,). ``gains`` (7, 3): rows kp_v, ki_v, bound_v, kp_r, ki_r, kd_r,
    bound_r (columns x, y, z / roll, pitch, yaw); ``inertia`` J (3, 3); mixer matrices as
    in :func:`mix_one`. Outputs: ``out_rotor`` (n, k) rad/s; ``out_vec1`` (3, n) thrust,
    commanded tilt, yaw setpoint; ``out_vec3`` (6, n, 3) torque, acceleration command,
    achieved thrust (world), rate command, velocity and rate integrators; ``out_v_air``
    (n, 2); ``out_flags`` (3, n) tilt limited, thrust limited, mixer saturated. The
    equations, line by line, are in tests/oracles/cascade_reference.py.
    """
    k = inverse.shape[0]
    scr = np.empty((7, 3))  # e_v, cand_v, a_cmd, f_des, f_b, e_w, alpha
    a_cmd, f_des, f_b, e_w = scr[2], scr[3], scr[4], scr[5]
    wrench = np.empty(4)
    u = np.empty(k)
    out_rate_int = out_vec3[5]
    for d in range(pos.shape[0]):
        v_cmd = _command_stage(d, pos, track, speed_cmd, alt_cmd, wind, yaw_sp_prev, consts, flags)
        fz, tilt_limited, thrust_limited = _velocity_stage(
            d, vel, vel_int, gains, consts, flags, v_cmd, scr, out_vec3
        )
        rate_cmd = _attitude_stage(d, rot, a_cmd, fz, v_cmd[5], consts, f_des, f_b)
        cand_r0, cand_r1, cand_r2 = _rate_stage(
            d, omega, rate_int, prev_rates, gains, inertia, consts[C_DT], rate_cmd, scr, wrench
        )
        # --- mixer, then the rate integrators frozen where it saturated
        t_ach, a, s, sat = mix_one(
            wrench, inverse, allocation, room, consts[C_MIN_SPEED_SQ], consts[C_MAX_SPEED_SQ], u
        )
        for i in range(k):
            out_rotor[d, i] = math.sqrt(u[i])
        out_rate_int[d, 0] = _freeze(rate_int[d, 0], cand_r0, e_w[0], a < 1.0)
        out_rate_int[d, 1] = _freeze(rate_int[d, 1], cand_r1, e_w[1], a < 1.0)
        out_rate_int[d, 2] = _freeze(rate_int[d, 2], cand_r2, e_w[2], s < 1.0)
        _diagnostics(d, rot, t_ach, f_des, v_cmd, rate_cmd, wrench, out_vec1, out_vec3, out_v_air)
        out_flags[0, d] = tilt_limited
        out_flags[1, d] = thrust_limited
        out_flags[2, d] = sat
