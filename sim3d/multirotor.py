"""A swarm of multirotor rigid bodies in one :class:`sim3d.world.World`.

Each drone is one PyBullet body loaded from its airframe's URDF. PyBullet integrates the
rigid-body motion, gravity and contacts; this module supplies, every physics step, the
rotor and aerodynamic wrench as ONE ``applyExternalForce`` and ONE ``applyExternalTorque``
per body (both in the body frame, at the centre of mass). All maths runs over ``(n, ...)``
arrays, in three small compiled (numba) loops per autopilot tick, the state read, the drag
refresh and the held block (numpy's per-call overhead, not arithmetic, was the cost at
3-30 drones); the only per-body Python work is the PyBullet calls themselves.

Frames and conventions (see docs/physics.md):

- world: local ENU, metres, z up; the ground is z = 0;
- body: FLU (x forward, y left, z up), origin at the centre of mass;
- quaternions are PyBullet's ``(x, y, z, w)``;
- velocities are world-frame; ``omega_body_radps`` is the body-frame angular rate.

Model, per drone and rotor i (k rotors, ω_i rotor speed in rad/s):

- motor lag  ω_{k+1} = ω_c + (ω_k − ω_c) e^{−dt/τ}      (exact for a first-order lag under a
  zero-order-held command ω_c, clipped to [ω_min, ω_max]);
- thrust     T_i = (k0 ω_i² (1 + 3/2 μ_i²) − k_λ ω_i (u_z + v_i)) · g_e,i along body +z,
  blade element with the rotor's momentum-theory inflow (:func:`rotor_thrust`; k0 so that
  the static thrust is k_f ω_i², :func:`rotor_inflow_coeffs`); g_e,i the ground effect (or 1);
- torque     τ = Σ r_i × (0, 0, T_i) + Σ (0, 0, −s_i k_m ω_i²)   (s_i = +1 CCW from above);
- drag       F_w = −c_xy |v_a,h| v_a,h − c_z |v_a,z| v_a,z,  v_a = v − w (airspeed, world);
- rotor drag F_b,xy = −k_h (Σ ω_i) u_xy  (H-force, u = Rᵀ v_a the body-frame airspeed);
- power      P = Σ max(0, κ T_i v_i + T_i u_z + P0_i (1 + μ_i²)) / η, E += P dt, with
  v_i the momentum-theory induced velocity of rotor i from Glauert's relation on (u_xy, u_z)
  (:func:`induced_velocity_ratio`), P0_i = (δ/8) ρ s π R² (ω_i R)³ the blade-profile power
  and μ_i = |u_xy| / (ω_i R); the H-force work supplies the other 2 μ² of the profile
  power's (1 + 3 μ²) (docs/physics.md).

The state-dependent terms (drag, ground effect) and the divergence checks use a state read
every ``aero_every`` physics steps (1 = every step, exact) and are held in the body frame in
between, and so is each rotor's inflow u_z + v_i (solved at the refresh); the rotor speeds,
thrust, power and contacts are updated on every step. Reading state is
the dominant per-drone cost in PyBullet (two calls per body), hence the option.

A drone leaves the flight ("out") on a crash, a divergence, an empty battery or
:meth:`MultirotorSwarm.disable`; the rest fly on. Every exit is a :class:`CrashEvent`.
"""

from __future__ import annotations

import logging
import math
import struct
import types
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from chaoswarm.core import rotor as _rotor
from chaoswarm.core.airframes import AIR_DENSITY_KGPM3
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rotor import (
    BLADE_LIFT_SLOPE_PER_RAD,
    heave_damping_n_per_mps,
    rotor_inflow_coeffs,
)

from .world import World, p

if TYPE_CHECKING:
    from chaoswarm.core.airframes import Airframe

__all__ = [
    "BLADE_LIFT_SLOPE_PER_RAD",
    "CrashEvent",
    "CrashLimits",
    "DroneStatus",
    "MultirotorSwarm",
    "OutReason",
    "SwarmState",
    "edgewise_thrust_n",
    "ground_effect_factor",
    "heave_damping_n_per_mps",
    "induced_velocity_ratio",
    "load_body",
    "rotor_inflow_coeffs",
    "rotor_thrust",
    "yaw_from_quat",
]

log = logging.getLogger(__name__)

_ZERO3 = (0.0, 0.0, 0.0)
_CONTACT_TOL_M = 1.0e-3  #: contact points farther apart than this are not touching
_MAX_BODY_VELOCITY = 1.0e4  #: PyBullet's velocity clamp, lifted far above any real flight
#: The divergence screen flags |v|² above (1 − this) · limit², so that a sum-order round-off
#: difference from the exact check (numpy's einsum) can never let a diverged drone through.
_SPEED_SCREEN_MARGIN = 1.0e-9
#: Three doubles (one force or torque) per item: the held-block wrench rows as tuples.
_UNPACK_VEC3 = struct.Struct("3d").iter_unpack


# -- value objects and choices -----------------------------------------------------------
class DroneStatus(IntEnum):
    """Where a drone is in its life. FLYING and LANDED are *alive*."""

    FLYING = 0
    LANDED = 1  #: touching the ground gently (at rest on it, or a soft touchdown)
    OUT = 2  #: crashed, failed, battery empty or disabled; no more thrust


class OutReason(StrEnum):
    """Why a drone left the flight."""

    GROUND_IMPACT = "ground_impact"  #: touched the ground too fast or too tilted
    OBSTACLE = "obstacle"  #: any contact with an obstacle cylinder
    COLLISION = "collision"  #: any contact with another drone (both are out)
    BATTERY_EMPTY = "battery_empty"  #: used energy reached the battery capacity
    NON_FINITE = "non_finite"  #: NaN/inf in the state or the rotor command
    DIVERGED = "diverged"  #: |pos| or |v| beyond the plausibility limits
    INVERTED = "inverted"  #: body z axis points below the horizon (tilt > 90°)
    DISABLED = "disabled"  #: switched off from outside (e.g. an injected drone loss)


_FAILURES = frozenset({OutReason.NON_FINITE, OutReason.DIVERGED, OutReason.INVERTED})
# Plain ints for the hot loop (an IntEnum attribute lookup costs a microsecond).
_FLYING, _LANDED, _OUT = int(DroneStatus.FLYING), int(DroneStatus.LANDED), int(DroneStatus.OUT)


@dataclass(frozen=True, slots=True)
class CrashEvent:
    """One drone leaving the flight."""

    t_s: float  #: simulated time of the event, s
    drone: int  #: drone index
    reason: OutReason
    detail: str  #: human-readable specifics (other body, speeds, values)
    speed_mps: float  #: |v| at the last state read before the event, m/s (NaN if unknown)

    def to_json(self) -> dict[str, object]:
        return {
            "t_s": self.t_s,
            "drone": self.drone,
            "reason": self.reason.value,
            "detail": self.detail,
            "speed_mps": self.speed_mps if math.isfinite(self.speed_mps) else None,
        }


class SwarmState(NamedTuple):
    """True state of every drone (out drones keep their last state). Unpacks as a tuple."""

    pos_m: NDArray[np.float64]  #: (n, 3) centre-of-mass position, ENU, m
    vel_mps: NDArray[np.float64]  #: (n, 3) velocity, world frame, m/s
    quat_xyzw: NDArray[np.float64]  #: (n, 4) body-to-world rotation, PyBullet order
    omega_body_radps: NDArray[np.float64]  #: (n, 3) angular rate, body frame, rad/s


# -- small vectorised helpers ----------------------------------------------------------
def yaw_from_quat(q_xyzw: ArrayLike) -> NDArray[np.float64]:
    """Yaw (heading of body +x in the ENU plane, 0 = east, CCW positive), rad, shape (...)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def load_body(cid: int, airframe: Airframe, pos_m: ArrayLike, yaw_rad: float = 0.0) -> int:
    """Load one multirotor body from its URDF into client ``cid``; returns the body id.

    ``pos_m`` (3,) world position, m; ``yaw_rad`` heading (ENU, 0 = east). The body
    settings every drone (and the throughput bench's bare loop) must share are made here.
    """
    b = p.loadURDF(
        str(airframe.urdf_path),
        basePosition=np.asarray(pos_m, dtype=np.float64).tolist(),
        baseOrientation=p.getQuaternionFromEuler([0.0, 0.0, float(yaw_rad)]),
        flags=p.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=cid,
    )
    # PyBullet damps every body by default (0.04) and clamps multibody velocities at
    # 100 (m/s, rad/s): the drag model is ours alone, and the divergence check, not a
    # silent clamp, must see a runaway state. A drone in trim is at rest for Bullet,
    # which would put it to sleep; a drone must always respond to its rotors.
    p.changeDynamics(
        b,
        -1,
        linearDamping=0.0,
        angularDamping=0.0,
        maxJointVelocity=_MAX_BODY_VELOCITY,
        activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
        physicsClientId=cid,
    )
    return b


def ground_effect_factor(
    height_m: ArrayLike, rotor_radius_m: ArrayLike, *, min_height_ratio: float = 0.5
) -> NDArray[np.float64]:
    """Cheeseman–Bennett in-ground-effect thrust ratio T_IGE / T_OGE = 1 / (1 − (R / 4z)²).

    The formula diverges at z = R/4 and is only trusted above about z = R/2, so the height
    is clipped below at ``min_height_ratio · R`` (ratio ≤ 4/3 with the default 0.5).

    Parameters
    ----------
    height_m
        Rotor height above the ground, m, any shape.
    rotor_radius_m
        Rotor radius R, m, broadcastable to ``height_m``.
    """
    r = np.asarray(rotor_radius_m, dtype=np.float64)
    z = np.maximum(np.asarray(height_m, dtype=np.float64), min_height_ratio * r)
    return 1.0 / (1.0 - (r / (4.0 * z)) ** 2)


def _compile_rotor_laws() -> dict[str, object]:
    """numba copies of :mod:`chaoswarm.core.rotor`'s laws, compiled from that module's source.

    Each function is rebuilt on one shared namespace in which its callees are already the
    compiled versions (numba resolves a global name at compile time), so the kernels below
    and the grid plant's power model run the same source.
    """
    ns = dict(vars(_rotor))
    for name, options in _rotor.COMPILED:
        f = getattr(_rotor, name)
        g = types.FunctionType(f.__code__, ns, name, f.__defaults__, f.__closure__)
        g.__module__, g.__qualname__, g.__doc__ = f.__module__, f.__qualname__, f.__doc__
        ns[name] = njit(cache=True, **options)(g)
    return ns


_LAWS = _compile_rotor_laws()
induced_velocity_ratio = _LAWS["induced_velocity_ratio"]
edgewise_thrust_n = _LAWS["edgewise_thrust_n"]
rotor_thrust = _LAWS["rotor_thrust"]


@njit(cache=True, inline="always")
def _air_body(
    x: NDArray[np.float64], wind: NDArray[np.float64], rot9: NDArray[np.float64], i: int
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - compiled
    """Drone i's air velocity v − w in the world frame (a0, a1, a2) and in the body frame
    u = Rᵀ (v − w) (state row ``x[i]``, ``wind[i]``, ``rot9[i]``)."""
    a0 = x[i, 7] - wind[i, 0]
    a1 = x[i, 8] - wind[i, 1]
    a2 = x[i, 9] - wind[i, 2]
    u0, u1, u2 = _rt_times(rot9, i, a0, a1, a2)
    return a0, a1, a2, u0, u1, u2


@njit(cache=True, inline="always")
def _rt_times(
    rot9: NDArray[np.float64], i: int, v0: float, v1: float, v2: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Rᵀ v for drone i's row-major R ``rot9[i]``, each component summed over j = 0, 1, 2."""
    b0 = v0 * rot9[i, 0] + v1 * rot9[i, 3] + v2 * rot9[i, 6]
    b1 = v0 * rot9[i, 1] + v1 * rot9[i, 4] + v2 * rot9[i, 7]
    b2 = v0 * rot9[i, 2] + v1 * rot9[i, 5] + v2 * rot9[i, 8]
    return b0, b1, b2


@njit(cache=True)
def _inflow_kernel(
    x: NDArray[np.float64],
    wind: NDArray[np.float64],
    rot9: NDArray[np.float64],
    w: NDArray[np.float64],
    k0: NDArray[np.float64],
    kl: NDArray[np.float64],
    two_rho_a: NDArray[np.float64],
    v_prev: NDArray[np.float64],
    dir_ge: NDArray[np.float64],
    p0_per_w3: NDArray[np.float64],
    radius_m: NDArray[np.float64],
    kappa: NDArray[np.float64],
    inv_eta: NDArray[np.float64],
    neg_kh: NDArray[np.float64],
    aero6: NDArray[np.float64],
    held6: NDArray[np.float64],
    w1: NDArray[np.float64],
    pabcd: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """Rotor inflow at an aerodynamic refresh: thrust terms, H-force, power coefficients.

    With u = Rᵀ (v − wind) the body-frame airspeed of drone i (``x`` (n, 13), ``wind``
    (n, 3), ``rot9`` (n, 9)) and ω the rotor speeds ``w`` (n, k), per rotor: solve
    :func:`rotor_thrust` at the current ω (``k0``, ``kl`` (n, k) k0 and k_λ, ``two_rho_a``
    (n,), warm start ``v_prev`` (n, k) the last v_i, updated), then hold the inflow
    v_in = u_z + v_i over the block: T(ω) = k0 ω² + t_l ω + t_c with t_l = −k_λ v_in
    (``w1`` (n, k, 6) = t_l × ``dir_ge``, the rotor's thrust direction and lever arms times
    its ground-effect factor) and t_c = 3/2 k0 min(u_xy²/R², ω²/4) (μ capped at 1/2, summed
    into ``held6`` = ``aero6`` + Σ t_c dir_ge). ``aero6`` gains the H-force −k_h (Σ ω)
    u_xy. ``pabcd`` (4, n, k): the electric power P = ((a ω + b) ω + c) ω + d of
    P = (κ v_i + u_z) T(ω) + P0/ω³ (ω³ + ω u_xy²/R²), divided by η.
    """
    n, k = w.shape
    for i in range(n):
        _a0, _a1, _a2, u0, u1, uz = _air_body(x, wind, rot9, i)
        uxy2 = u0 * u0 + u1 * u1
        uxy = math.sqrt(uxy2)
        inv_r2 = 1.0 / (radius_m[i] * radius_m[i])
        wsum = 0.0
        for c in range(6):
            held6[i, c] = 0.0
        for r in range(k):
            wr = w[i, r]
            wsum += wr
            kw2 = k0[i, r] * wr * wr
            tc = edgewise_thrust_n(k0[i, r], wr, uxy2 * inv_r2)
            vi = 0.0
            if kw2 > 0.0:
                _t, vi = rotor_thrust(kw2 + tc, kl[i, r] * wr, uxy, uz, two_rho_a[i], v_prev[i, r])
                v_prev[i, r] = vi
            tl = -kl[i, r] * (uz + vi)
            for c in range(6):
                w1[i, r, c] = tl * dir_ge[i, r, c]
                held6[i, c] += tc * dir_ge[i, r, c]
            s = (kappa[i] * vi + uz) * inv_eta[i]
            p0 = p0_per_w3[i, r] * inv_eta[i]
            pabcd[0, i, r] = p0
            pabcd[1, i, r] = s * k0[i, r]
            pabcd[2, i, r] = s * tl + p0 * uxy2 * inv_r2
            pabcd[3, i, r] = s * tc
        aero6[i, 0] += neg_kh[i] * wsum * u0
        aero6[i, 1] += neg_kh[i] * wsum * u1
        for c in range(6):
            held6[i, c] += aero6[i, c]


# -- compiled kernels --------------------------------------------------------------------
# Why compiled: for 3 to 30 drones the per-tick numpy work of the swarm is some 40 small
# calls at about a microsecond each (numpy's per-call overhead, not arithmetic). Each of
# these loops over the drones does the same arithmetic in one call of about a microsecond.
# They evaluate the formulas of the module docstring in a fixed, documented order; numpy's
# matmul/einsum/sum forms (kept in tests/test_multirotor_kernel.py as the specification)
# sum in an order that depends on the BLAS build and the array size, so the two agree to
# round-off (a few ulp), not bit for bit. All arrays are float64 (``alive`` bool) and
# C-contiguous, so that each kernel compiles once (cached on disk).
@njit(cache=True)
def _rotation_kernel(
    x: NDArray[np.float64], rot9: NDArray[np.float64], omega_body: NDArray[np.float64]
) -> None:  # pragma: no cover - compiled
    """R and the body rate from the state rows ``x`` = [pos, quat, vel, omega_world], (n, 13).

    Writes ``rot9`` (n, 9), R row-major with ``v_world = R v_body``, R = (q qᵀ) · C summed
    in ascending qq index (xx, yy, zz, ww for the diagonal), and ``omega_body`` (n, 3),
    ω_b = Rᵀ ω_w summed over j = 0, 1, 2.
    """
    for i in range(x.shape[0]):
        qx, qy, qz, qw = x[i, 3], x[i, 4], x[i, 5], x[i, 6]
        xx, yy, zz, ww = qx * qx, qy * qy, qz * qz, qw * qw
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx, wy, wz = qw * qx, qw * qy, qw * qz
        r00 = ((xx - yy) - zz) + ww
        r01 = 2.0 * xy - 2.0 * wz
        r02 = 2.0 * xz + 2.0 * wy
        r10 = 2.0 * xy + 2.0 * wz
        r11 = ((yy - xx) - zz) + ww
        r12 = 2.0 * yz - 2.0 * wx
        r20 = 2.0 * xz - 2.0 * wy
        r21 = 2.0 * yz + 2.0 * wx
        r22 = ((zz - xx) - yy) + ww
        rot9[i, 0], rot9[i, 1], rot9[i, 2] = r00, r01, r02
        rot9[i, 3], rot9[i, 4], rot9[i, 5] = r10, r11, r12
        rot9[i, 6], rot9[i, 7], rot9[i, 8] = r20, r21, r22
        b0, b1, b2 = _rt_times(rot9, i, x[i, 10], x[i, 11], x[i, 12])
        omega_body[i, 0], omega_body[i, 1], omega_body[i, 2] = b0, b1, b2


@njit(cache=True)
def _aero_kernel(
    x: NDArray[np.float64],
    wind: NDArray[np.float64],
    neg_drag_c: NDArray[np.float64],
    rot9: NDArray[np.float64],
    alive: NDArray[np.bool_],
    max_abs_pos_m: float,
    speed_sq_screen: float,
    screen: bool,
    aero6: NDArray[np.float64],
) -> int:  # pragma: no cover - compiled
    """Divergence screen, then the held drag force in the body frame.

    With ``screen``: if any alive drone's state row of ``x`` (n, 13) is non-finite, has a
    |position component| above ``max_abs_pos_m``, |v|² above ``speed_sq_screen`` (m²/s²)
    or R₂₂ < 0, return 1 at once (nothing written): the caller runs the exact checks and
    calls again without the screen. Otherwise write into ``aero6[:, :3]`` (n, 6) the drag
    F_b = Rᵀ F_w, F_w = −c_xy |v_a,h| v_a,h − c_z |v_a,z| v_a,z, v_a = v − ``wind`` (n, 3),
    ``neg_drag_c`` (n, 3) = −[c_xy, c_xy, c_z], and return 2 if any of it is non-finite,
    else 0.
    """
    n = x.shape[0]
    if screen:
        for i in range(n):
            if not alive[i]:
                continue
            for c in range(13):
                if not math.isfinite(x[i, c]):
                    return 1
            if abs(x[i, 0]) > max_abs_pos_m or abs(x[i, 1]) > max_abs_pos_m:
                return 1
            if abs(x[i, 2]) > max_abs_pos_m or rot9[i, 8] < 0.0:
                return 1
            if x[i, 7] * x[i, 7] + x[i, 8] * x[i, 8] + x[i, 9] * x[i, 9] > speed_sq_screen:
                return 1
    finite = True
    for i in range(n):
        a0, a1, a2, _u0, _u1, _u2 = _air_body(x, wind, rot9, i)
        h = math.hypot(a0, a1)
        f0 = h * neg_drag_c[i, 0] * a0
        f1 = h * neg_drag_c[i, 1] * a1
        f2 = abs(a2) * neg_drag_c[i, 2] * a2
        b0, b1, b2 = _rt_times(rot9, i, f0, f1, f2)
        aero6[i, 0], aero6[i, 1], aero6[i, 2] = b0, b1, b2
        if not (math.isfinite(b0) and math.isfinite(b1) and math.isfinite(b2)):
            finite = False
    return 0 if finite else 2


@njit(cache=True)
def _block_kernel(
    cmd: NDArray[np.float64],
    w0: NDArray[np.float64],
    wmin: NDArray[np.float64],
    wmax: NDArray[np.float64],
    lag_pow: NDArray[np.float64],
    wrench_per_w2: NDArray[np.float64],
    wrench_per_w: NDArray[np.float64],
    held6: NDArray[np.float64],
    pabcd: NDArray[np.float64],
    wh_per_w_step: float,
    energy_wh: NDArray[np.float64],
    battery_wh: NDArray[np.float64],
    wrench: NDArray[np.float64],
    power_w: NDArray[np.float64],
    e_wh: NDArray[np.float64],
    w_end: NDArray[np.float64],
) -> bool:  # pragma: no cover - compiled
    """Motor lag, wrench, power and energy of an m-step held block, step-major.

    Inputs: ``cmd``, ``w0`` (n, k) command and current rotor speeds (rad/s, finite),
    ``wmin``/``wmax`` (n, k) clip range, ``lag_pow`` (m, n) e^{−j dt/τ} for j = 1..m,
    ``wrench_per_w2``, ``wrench_per_w`` (n, k, 6), ``held6`` (n, 6) the held
    [F_aero + thrust constants, torques], ``pabcd`` (4, n, k) the held power coefficients
    of :func:`_inflow_kernel`, ``energy_wh`` and ``battery_wh`` (n,). Per step j and
    drone i, rotor r: ω_c = min(max(cmd, ω_min), ω_max), ω = (ω_0 − ω_c) λ^j + ω_c, and,
    summed over r in order from 0.0: ``wrench[j, i]`` (m, n, 6) = Σ (ω² W2_r + ω W1_r) +
    held6, ``power_w[j, i]`` (m, n) = Σ max(((a ω + b) ω + c) ω + d, 0) (no regeneration);
    ``e_wh[j, i]`` (m, n) = E + Σ_{l<=j} P_l dt (step order); ``w_end`` (n, k) = ω at the
    last step. Returns whether any ``e_wh[-1] >= battery_wh``.
    """
    m = lag_pow.shape[0]
    n, k = cmd.shape
    empty = False
    wc = np.empty(k)
    dw = np.empty(k)
    for i in range(n):
        for r in range(k):
            c = max(cmd[i, r], wmin[i, r])
            c = min(c, wmax[i, r])
            wc[r] = c
            dw[r] = w0[i, r] - c
        e = energy_wh[i]
        for j in range(m):
            lp = lag_pow[j, i]
            f0 = f1 = f2 = f3 = f4 = f5 = 0.0
            pw = 0.0
            for r in range(k):
                w = dw[r] * lp + wc[r]
                w2 = w * w
                f0 += w2 * wrench_per_w2[i, r, 0] + w * wrench_per_w[i, r, 0]
                f1 += w2 * wrench_per_w2[i, r, 1] + w * wrench_per_w[i, r, 1]
                f2 += w2 * wrench_per_w2[i, r, 2] + w * wrench_per_w[i, r, 2]
                f3 += w2 * wrench_per_w2[i, r, 3] + w * wrench_per_w[i, r, 3]
                f4 += w2 * wrench_per_w2[i, r, 4] + w * wrench_per_w[i, r, 4]
                f5 += w2 * wrench_per_w2[i, r, 5] + w * wrench_per_w[i, r, 5]
                pa, pb, pc, pd = pabcd[0, i, r], pabcd[1, i, r], pabcd[2, i, r], pabcd[3, i, r]
                pw += max(((pa * w + pb) * w + pc) * w + pd, 0.0)
                if j == m - 1:
                    w_end[i, r] = w
            wrench[j, i, 0] = f0 + held6[i, 0]
            wrench[j, i, 1] = f1 + held6[i, 1]
            wrench[j, i, 2] = f2 + held6[i, 2]
            wrench[j, i, 3] = f3 + held6[i, 3]
            wrench[j, i, 4] = f4 + held6[i, 4]
            wrench[j, i, 5] = f5 + held6[i, 5]
            power_w[j, i] = pw
            e += pw * wh_per_w_step  # E + P_1 dt + P_2 dt + ..., in step order
            e_wh[j, i] = e
        if e >= battery_wh[i]:
            empty = True
    return empty


# -- the swarm ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class CrashLimits:
    """When a touch is a crash and a state a divergence."""

    vertical_speed_mps: float = 2.0  #: ground touch faster than this (down) is an impact, m/s
    horizontal_speed_mps: float = 2.0  #: ground touch faster than this sideways: impact, m/s
    tilt_rad: float = math.radians(30.0)  #: ground touch tilted more than this: a tip-over, rad
    max_abs_pos_m: float = 1.0e5  #: plausibility limit of |pos| (any axis), m
    max_speed_mps: float = 100.0  #: plausibility limit of |v|, m/s

    def impact(self, v: NDArray[np.float64], up: float) -> str | None:
        """Why a ground touch at velocity ``v`` (3,) m/s with body z·up ``up`` is an
        impact (None: a landing)."""
        vh = math.hypot(v[0], v[1])
        if (
            -v[2] > self.vertical_speed_mps
            or vh > self.horizontal_speed_mps
            or up < math.cos(self.tilt_rad)
        ):
            return (
                f"touched ground at v_z = {v[2]:.2f} m/s, v_h = {vh:.2f} m/s, "
                f"tilt = {math.degrees(math.acos(max(-1.0, min(1.0, up)))):.0f} deg"
            )
        return None


class _Rotors:
    """Per-drone, per-rotor constants padded to k rotors (padded rotors have kf = km = 0
    and a zero speed range, so they produce nothing), and the wrench per ω²."""

    def __init__(self, afs: Sequence[Airframe], k: int, dt: float) -> None:
        n = len(afs)
        self.mask = np.zeros((n, k), dtype=bool)
        km, spin = np.zeros((n, k)), np.zeros((n, k))
        self.rpos = np.zeros((n, k, 3))
        self.wmin, self.wmax = np.zeros((n, k)), np.zeros((n, k))
        self.lag = np.zeros((n, 1))  # e^{−dt/τ}
        eta = np.zeros((n, 1))
        radius_m = np.zeros(n)
        c_xy, c_z = np.zeros(n), np.zeros(n)
        kappa, kh, p0w3 = np.zeros(n), np.zeros(n), np.zeros((n, k))
        k0, kl, two_rho_a = np.zeros((n, k)), np.zeros((n, k)), np.zeros(n)
        rho = AIR_DENSITY_KGPM3
        for i, af in enumerate(afs):
            m = af.n_rotors
            self.mask[i, :m] = True
            km[i, :m] = af.km_nm_per_radps2
            spin[i, :m] = np.asarray(af.rotor_spin, dtype=np.float64)
            self.rpos[i, :m] = np.asarray(af.rotor_pos_m, dtype=np.float64)
            self.wmin[i, :m] = af.min_rotor_speed_radps
            self.wmax[i, :m] = af.max_rotor_speed_radps
            self.lag[i, 0] = math.exp(-dt / af.motor_tau_s)
            eta[i, 0] = af.powertrain_efficiency
            radius_m[i] = af.rotor_radius_m
            c_xy[i] = af.drag_coeff_xy_n_per_mps2
            c_z[i] = af.drag_coeff_z_n_per_mps2
            kappa[i] = 1.0 + af.induced_power_factor
            kh[i] = af.rotor_drag_coeff_kg_per_rad
            k0[i, :m], kl[i, :m], two_rho_a[i] = rotor_inflow_coeffs(af)
            # P0 / ω³ = (δ/8) ρ s π R² R³ (Zeng et al. 2019, per rotor)
            r5 = af.rotor_radius_m**5
            p0w3[i, :m] = af.profile_drag_coeff / 8.0 * rho * af.blade_solidity * math.pi * r5
        # Rotor aerodynamics (see _inflow_kernel, rotor_inflow_coeffs and docs/physics.md):
        # T = k0 ω² (1 + 3/2 μ²) − k_λ ω (u_z + v_i), static thrust kf ω².
        self.radius = radius_m
        self.k0, self.kl, self.two_rho_a = k0, kl, two_rho_a
        self.v_prev = np.zeros((n, k))  # the last induced velocity (warm start; 0: none)
        self.p0_per_w3 = p0w3
        self.inv_eta = 1.0 / eta[:, 0]
        self.kappa = kappa
        self.neg_kh = -kh  # (n,); zeroed when out
        self.pabcd = np.zeros((4, n, k))  # held power coefficients (set at each refresh)
        self.wh_per_w_step = dt / 3600.0  # energy of one step at 1 W, Wh
        self.neg_drag_c = -np.stack([c_xy, c_xy, c_z], axis=1)  # (n, 3); rows zeroed when out
        # Thrust direction and lever arms per unit thrust: columns Fx Fy Fz τx τy τz,
        # r × (0, 0, T) = (y T, −x T, 0); the reaction torque −s k_m ω² about body z.
        self.thrust_dir = np.zeros((n, k, 6))
        self.thrust_dir[:, :, 2] = self.mask
        self.thrust_dir[:, :, 3] = self.rpos[:, :, 1]
        self.thrust_dir[:, :, 4] = -self.rpos[:, :, 0]
        self.dir_ge = self.thrust_dir.copy()  # times the ground-effect factor
        self.wrench_react = np.zeros((n, k, 6))
        self.wrench_react[:, :, 5] = -spin * km
        self.wrench_per_w2 = self.k0[:, :, None] * self.thrust_dir + self.wrench_react
        self.wrench_per_w = np.zeros((n, k, 6))  # the inflow term t_l dir (each refresh)
        self.held6 = np.zeros((n, 6))  # held aerodynamic force + thrust constants
        self._lag_pow_cache: dict[int, NDArray[np.float64]] = {}

    def lag_powers(self, m: int) -> NDArray[np.float64]:
        """(m, n): e^{−j dt/τ} for j = 1..m (numpy's power; cached per block length)."""
        cached = self._lag_pow_cache.get(m)
        if cached is None:
            powers = self.lag[None, :, 0] ** np.arange(1, m + 1, dtype=np.float64)[:, None]
            cached = np.ascontiguousarray(powers)
            self._lag_pow_cache[m] = cached
        return cached

    def ground_effect(self, z_m: NDArray[np.float64], rot: NDArray[np.float64]) -> None:
        """Scale each rotor's thrust by its ground-effect factor at heights ``z_m`` (n, 1)
        of the centres and attitudes ``rot`` (n, 3, 3)."""
        # Rotor height above ground: z + (R r_i)_z = z + R[2, :] · r_i
        h = z_m + np.einsum("nj,nkj->nk", rot[:, 2, :], self.rpos)
        ge = ground_effect_factor(h, self.radius[:, None])
        self.dir_ge = self.thrust_dir * ge[:, :, None]
        self.wrench_per_w2 = self.k0[:, :, None] * self.dir_ge + self.wrench_react

    def inflow(self, s: _StateCache, wind: NDArray[np.float64], w: NDArray[np.float64]) -> None:
        """The held rotor terms of the next block from state ``s``, ``wind`` (n, 3) m/s and
        the rotor speeds ``w`` (n, k) rad/s (:func:`_inflow_kernel`; adds the H-force)."""
        _inflow_kernel(
            s.x, wind, s.rot9, w, self.k0, self.kl, self.two_rho_a, self.v_prev, self.dir_ge,
            self.p0_per_w3, self.radius, self.kappa, self.inv_eta, self.neg_kh, s.aero6,
            self.held6, self.wrench_per_w, self.pabcd,
        )  # fmt: skip

    def switch_off(self, i: int) -> None:
        """No more thrust or drag for drone ``i``: a zero speed range makes the motor
        command 0 (the rotors spin down through the lag, but no force is applied)."""
        self.wmin[i] = 0.0
        self.wmax[i] = 0.0
        self.neg_drag_c[i] = 0.0
        self.neg_kh[i] = 0.0
        self.k0[i] = 0.0  # no thrust terms, no thrust power while spinning down
        self.kl[i] = 0.0
        self.held6[i] = 0.0
        self.wrench_per_w[i] = 0.0
        self.pabcd[:, i] = 0.0  # no power from the held constant either


class _StateCache:
    """The true state as last read (world frame): one (n, 13) array [pos, quat, vel,
    omega_world] and views into it, the rotation and body-rate caches (rewritten in place
    by every read; the swarm hands out copies), and the held drag force."""

    def __init__(self, pos0: NDArray[np.float64], yaw0: NDArray[np.float64]) -> None:
        n = pos0.shape[0]
        self.x = np.zeros((n, 13))
        self.pos, self.quat = self.x[:, 0:3], self.x[:, 3:7]
        self.vel, self.omega_w = self.x[:, 7:10], self.x[:, 10:13]
        self.pos[:] = pos0
        self.quat[:] = [p.getQuaternionFromEuler([0.0, 0.0, float(y)]) for y in yaw0]
        self.rot9 = np.empty((n, 9))
        self.rot = self.rot9.reshape(n, 3, 3)
        self.omega_b = np.empty((n, 3))
        # Held drag force, body frame, N: a view of [F_aero, 0, 0, 0] per drone (n, 6), the
        # form the block adds to the wrench.
        self.aero6 = np.zeros((n, 6))
        self.aero_body = self.aero6[:, :3]
        self.step = -1  #: world step of the cached state
        self._read_idx = np.arange(n)  # drones whose bodies are read
        self._read_ids: list[int] = []
        self._read_pack = struct.Struct("0d").pack_into
        self._read_buf = self.x

    def set_bodies(self, idx: NDArray[np.intp], body_ids: Sequence[int]) -> None:
        """Read the drones ``idx`` (their bodies ``body_ids[idx]``) from now on."""
        self._read_idx = idx
        self._read_ids = [body_ids[j] for j in idx]
        c = idx.size
        self._read_pack = struct.Struct(f"{13 * c}d").pack_into
        self._read_buf = self.x if c == self.x.shape[0] else np.empty((c, 13))

    def remove(self, i: int, body_ids: Sequence[int]) -> None:
        """Stop reading drone ``i`` (its body left the world)."""
        self.set_bodies(self._read_idx[self._read_idx != i], body_ids)

    def read(self, cid: int, step: int) -> None:
        """Read every body that is still in the world (two PyBullet calls per body).

        The floats go straight into the state cache (all bodies read) or a scratch row
        block (some removed) through one ``struct.pack_into``: cheaper than building an
        array from the list. R and the body rate then come from one compiled call.
        """
        get_pq, get_v = p.getBasePositionAndOrientation, p.getBaseVelocity
        flat: list[float] = []
        for b in self._read_ids:
            pos, q = get_pq(b, cid)
            v, om = get_v(b, cid)
            flat += pos
            flat += q
            flat += v
            flat += om
        if flat:
            self._read_pack(self._read_buf, 0, *flat)
            if self._read_buf is not self.x:
                self.x[self._read_idx] = self._read_buf
        _rotation_kernel(self.x, self.rot9, self.omega_b)
        self.step = step

    def divergence(
        self, alive: NDArray[np.bool_], limits: CrashLimits
    ) -> list[tuple[int, OutReason, str]]:
        """The exact divergence / non-finite checks: (drone, reason, detail) per failure."""
        out: list[tuple[int, OutReason, str]] = []
        pos, vel = self.pos, self.vel
        finite = np.isfinite(pos).all(1) & np.isfinite(vel).all(1)
        finite &= np.isfinite(self.quat).all(1) & np.isfinite(self.omega_w).all(1)
        if not finite[alive].all():
            for i in np.flatnonzero(alive & ~finite):
                out.append((int(i), OutReason.NON_FINITE, "non-finite state from the physics"))
        with np.errstate(invalid="ignore"):
            far = np.abs(pos).max(axis=1) > limits.max_abs_pos_m
            fast = np.einsum("ni,ni->n", vel, vel) > limits.max_speed_mps**2
            inverted = self.rot[:, 2, 2] < 0.0
        for i in np.flatnonzero(alive & finite & (far | fast | inverted)):
            if far[i] or fast[i]:
                detail = (
                    f"|pos| = {np.abs(pos[i]).max():.3g} m, |v| = "
                    f"{np.linalg.norm(vel[i]):.3g} m/s beyond "
                    f"({limits.max_abs_pos_m:g} m, {limits.max_speed_mps:g} m/s)"
                )
                out.append((int(i), OutReason.DIVERGED, detail))
            else:
                out.append((int(i), OutReason.INVERTED, f"body z·up = {self.rot[i, 2, 2]:.3f}"))
        return out


class _Status:
    """Where each drone is in its life, and which bodies still get forces."""

    def __init__(self, n: int, landed: NDArray[np.bool_], ids: Sequence[int]) -> None:
        self.status = np.full(n, _FLYING, dtype=np.int8)
        self.status[landed] = _LANDED
        self.alive = np.ones(n, dtype=bool)
        self.n_out = 0  #: drones that are out (a Python int: no array scan per block)
        self.any_landed = bool(landed.any())
        self.out_reason: list[OutReason | None] = [None] * n
        self.events: list[CrashEvent] = []
        self.powered_idx = np.arange(n)  #: drones that get forces
        self.powered_ids = list(ids)
        self.powered_changed = False  #: a drone went out during the current block

    def take_out(self, i: int, reason: OutReason, ids: Sequence[int]) -> None:
        self.status[i] = _OUT
        self.alive[i] = False
        self.n_out += 1
        self.out_reason[i] = reason
        self.powered_changed = True
        self.powered_idx = np.flatnonzero(self.alive)
        self.powered_ids = [ids[j] for j in self.powered_idx]


#: The contact screen's bounds: an acceleration no airframe reaches (20 g), m/s², and the
#: air kept beyond the bounding spheres, m (PyBullet reports contact points only within its
#: contact breaking threshold, 0.02 m, of touching).
_SCREEN_ACCEL_MPS2 = 200.0
_SCREEN_SLACK_M = 1.0


@njit(cache=True)
def _screen_kernel(
    x: NDArray[np.float64],
    alive: NDArray[np.bool_],
    radius: NDArray[np.float64],
    cyls: NDArray[np.float64],
    boxes: NDArray[np.float64],
    ground: bool,
    t_s: float,
) -> bool:  # pragma: no cover - compiled
    """True if no drone can touch the ground, an obstacle or another drone within ``t_s``
    seconds of the state ``x`` ((n, 13) as :class:`_StateCache`): each live drone's sphere
    of ``radius`` (n,) m about its centre, grown by its travel bound |v| t + a t² / 2 and
    :data:`_SCREEN_SLACK_M`, stays above z = 0 (``ground``), clear of every vertical
    cylinder ``cyls`` (k, 5: centre x, y, radius, z bottom, z top) and box ``boxes`` (m, 6:
    min xyz, max xyz), and of the other drones' grown spheres. False for a non-finite
    state."""
    n = x.shape[0]
    reach = np.zeros(n)
    for i in range(n):
        if not alive[i]:
            continue
        px, py, pz, vx, vy, vz = x[i, 0], x[i, 1], x[i, 2], x[i, 7], x[i, 8], x[i, 9]
        r = radius[i] + math.sqrt(vx * vx + vy * vy + vz * vz) * t_s
        r += 0.5 * _SCREEN_ACCEL_MPS2 * t_s * t_s + _SCREEN_SLACK_M
        if not (math.isfinite(r) and math.isfinite(px + py + pz)):
            return False
        if ground and pz - r <= 0.0:
            return False
        for c in range(cyls.shape[0]):
            ex, ey = px - cyls[c, 0], py - cyls[c, 1]
            dh = max(math.sqrt(ex * ex + ey * ey) - cyls[c, 2], 0.0)
            dz = max(cyls[c, 3] - pz, 0.0, pz - cyls[c, 4])
            if dh * dh + dz * dz <= r * r:
                return False
        for b in range(boxes.shape[0]):
            dx = max(boxes[b, 0] - px, 0.0, px - boxes[b, 3])
            dy = max(boxes[b, 1] - py, 0.0, py - boxes[b, 4])
            dz = max(boxes[b, 2] - pz, 0.0, pz - boxes[b, 5])
            if dx * dx + dy * dy + dz * dz <= r * r:
                return False
        reach[i] = r
        for j in range(i):
            if alive[j]:
                ex, ey, ez = px - x[j, 0], py - x[j, 1], pz - x[j, 2]
                if ex * ex + ey * ey + ez * ez <= (r + reach[j]) ** 2:
                    return False
    return True


def _obstacle_bounds(cid: int, body: int) -> tuple[list[float], list[float]]:
    """A static obstacle body as a vertical cylinder (x, y, radius, z bottom, z top) if it
    is one unrotated cylinder (the world's obstacles), else its bounding box (min xyz, max
    xyz): one of the two lists is empty."""
    shapes = p.getCollisionShapeData(body, -1, cid)
    pos, orn = p.getBasePositionAndOrientation(body, cid)
    if len(shapes) == 1 and shapes[0][2] == p.GEOM_CYLINDER:
        _, _, _, (height, r, _), _, local, local_orn = shapes[0]
        if tuple(orn) == (0.0, 0.0, 0.0, 1.0) and tuple(local_orn) == (0.0, 0.0, 0.0, 1.0):
            cx, cy, cz = (pos[a] + local[a] for a in range(3))
            return [cx, cy, r, cz - height / 2.0, cz + height / 2.0], []
    lo, hi = p.getAABB(body, -1, cid)
    return [], [*lo, *hi]


class _ContactScreen:
    """Whether a block of physics steps can skip PyBullet's contact query.

    The query (all pairs, once a step) only ever matters for a drone touching the ground,
    an obstacle of the world or another drone (:func:`_classify_contacts` ignores the
    rest): when :func:`_screen_kernel` proves that none can touch within the block, from
    the state at its start, the query would return nothing that matters, and is skipped.
    Each drone is bounded by the sphere about its centre through the farthest corner of
    its collision box at spawn (a rigid body keeps its distances when it turns).
    """

    def __init__(self, cid: int, body_ids: Sequence[int], pos0: NDArray[np.float64],
                 obstacle_ids: Sequence[int], ground: bool) -> None:  # fmt: skip
        radius = []
        for i, b in enumerate(body_ids):
            lo, hi = (np.asarray(c, dtype=np.float64) for c in p.getAABB(b, -1, cid))
            far = np.maximum(np.abs(lo - pos0[i]), np.abs(hi - pos0[i]))
            radius.append(float(np.sqrt(far @ far)))
        self.radius = np.array(radius)
        bounds = [_obstacle_bounds(cid, o) for o in obstacle_ids]
        self.cyls = np.array([c for c, _ in bounds if c], dtype=np.float64).reshape(-1, 5)
        self.boxes = np.array([b for _, b in bounds if b], dtype=np.float64).reshape(-1, 6)
        self.ground = bool(ground)

    def quiet(self, s: _StateCache, step: int, alive: NDArray[np.bool_], t_s: float) -> bool:
        """True if the ``t_s`` seconds from ``step`` need no contact query (``s`` must hold
        the state at ``step``; a stale cache gives False)."""
        if s.step != step:
            return False
        args = (self.radius, self.cyls, self.boxes, self.ground, t_s)
        return bool(_screen_kernel(s.x, alive, *args))


def _block_rows(
    wrench: NDArray[np.float64], start: int, st: _Status
) -> tuple[list[int], Iterator[tuple[float, float, float]]]:
    """Body ids of the powered drones and an iterator over their forces and torques.

    ``wrench`` is step-major (m, n, 6); the iterator yields, for steps ``start``..m−1 in
    order, ``F_0, τ_0, F_1, τ_1, ...`` over the powered drones (3-tuples, body frame, N
    and N m). Unpacked lazily from the buffer: a float tuple is cheaper to build than the
    nested lists of ``tolist()``, and PyBullet reads either as a sequence.
    """
    idx = st.powered_idx
    # (Mixed slice + index gives a strided result: the buffer must be C-ordered.)
    whole = idx.size == wrench.shape[1]
    sel = wrench[start:] if whole else np.ascontiguousarray(wrench[start:, idx])
    return st.powered_ids, _UNPACK_VEC3(sel)


def _classify_contacts(
    contacts: Sequence[Sequence[object]],
    status: NDArray[np.int8],
    drone_of: dict[int, int],
    ground: int,
    obstacles: frozenset[int],
) -> tuple[set[int], dict[int, tuple[OutReason, str]]]:
    """The drones touching the ground, and the first obstacle or drone each other drone hit."""
    on_ground: set[int] = set()
    hits: dict[int, tuple[OutReason, str]] = {}
    for c in contacts:
        a, b, dist = c[1], c[2], c[8]
        if dist > _CONTACT_TOL_M:  # type: ignore[operator]  # a manifold point not touching
            continue
        for me, other in ((a, b), (b, a)):
            i = drone_of.get(me)  # type: ignore[call-overload]
            if i is None or status[i] == _OUT:
                continue
            if other == ground:
                on_ground.add(i)
            elif other in obstacles:
                hits.setdefault(i, (OutReason.OBSTACLE, f"hit obstacle body {other}"))
            elif other in drone_of:
                hits.setdefault(i, (OutReason.COLLISION, f"hit drone {drone_of[other]}"))  # type: ignore[index]
    return on_ground, hits


class MultirotorSwarm:
    """n multirotor bodies (possibly of different airframes) in one world.

    Parameters
    ----------
    world
        The world whose client the bodies live in. :meth:`step` advances it.
    airframes
        One :class:`chaoswarm.core.airframes.Airframe` per drone, length n.
    start_pos_m
        (n, 3) initial centre-of-mass positions, ENU, m.
    start_yaw_rad
        (n,) initial yaw, rad (0 = body x east); default 0.
    battery_wh
        (n,) usable battery energy, Wh; default each airframe's ``battery_wh``.
    initial_rotor_speed_radps
        (n, k) initial rotor speeds, rad/s; default each airframe's hover speed (so a drone
        released in the air starts in trim rather than falling while its motors spin up).
    ground_effect
        Apply the Cheeseman–Bennett ground-effect factor to each rotor's thrust.
    aero_every
        Read the state and refresh drag / ground effect / divergence checks every this many
        physics steps (1 = every step). The autopilot period is the natural choice.
    limits
        When a ground touch is an impact and a state diverged (:class:`CrashLimits`).

    Notes
    -----
    A drone that is out is removed from the world (it can hit nothing any more); a
    divergence or a non-finite value takes that drone out with its reason and the others
    fly on. The constructor draws no random numbers; the swarm is deterministic.
    """

    def __init__(
        self,
        world: World,
        airframes: Sequence[Airframe],
        start_pos_m: ArrayLike,
        *,
        start_yaw_rad: ArrayLike | None = None,
        battery_wh: ArrayLike | None = None,
        initial_rotor_speed_radps: ArrayLike | None = None,
        ground_effect: bool = False,
        aero_every: int = 1,
        limits: CrashLimits = CrashLimits(),
    ) -> None:
        afs = tuple(airframes)
        n = len(afs)
        if n == 0:
            raise ScenarioError("fleet", [], "at least one drone")
        pos0 = np.asarray(start_pos_m, dtype=np.float64)
        if pos0.shape != (n, 3) or not np.all(np.isfinite(pos0)):
            raise ScenarioError("start_pos_m", pos0.tolist(), f"finite positions of shape ({n}, 3)")
        yaw0 = (
            np.zeros(n)
            if start_yaw_rad is None
            else np.broadcast_to(np.asarray(start_yaw_rad, np.float64), (n,)).copy()
        )
        if isinstance(aero_every, bool) or int(aero_every) != aero_every or aero_every < 1:
            raise ScenarioError("physics.aero_every", aero_every, "an integer >= 1")
        self._world = world
        self._cid = world.cid
        self.airframes = afs
        self.n = n
        self.k = k = max(af.n_rotors for af in afs)
        self.ground_effect = bool(ground_effect)
        self.aero_every = int(aero_every)
        self.limits = limits
        self.dt_s = world.dt_s
        self._rotors = _Rotors(afs, k, self.dt_s)
        self.battery_wh = (
            np.array([af.battery_wh for af in afs], dtype=np.float64)
            if battery_wh is None
            else np.broadcast_to(np.asarray(battery_wh, np.float64), (n,)).copy()
        )
        if not np.all(np.isfinite(self.battery_wh) & (self.battery_wh > 0)):
            raise ScenarioError("fleet.battery_wh", self.battery_wh.tolist(), "numbers > 0")
        self._energy_wh = np.zeros(n)
        self._power_w = np.zeros(n)
        if initial_rotor_speed_radps is None:
            w0 = np.zeros((n, k))
            for i, af in enumerate(afs):
                w0[i, : af.n_rotors] = af.hover_rotor_speed_radps
        else:
            w0 = np.broadcast_to(np.asarray(initial_rotor_speed_radps, np.float64), (n, k)).copy()
        self._w = np.where(self._rotors.mask, w0, 0.0)
        cid = self._cid
        ids = [load_body(cid, af, pos0[i], float(yaw0[i])) for i, af in enumerate(afs)]
        self.body_ids: tuple[int, ...] = tuple(ids)
        self._drone_of_body = {b: i for i, b in enumerate(ids)}
        # Height of each body's centre above the bottom of its collision shape.
        bottom = np.array(
            [pos0[i, 2] - p.getAABB(b, -1, physicsClientId=cid)[0][2] for i, b in enumerate(ids)]
        )
        self._st = _Status(n, pos0[:, 2] - bottom <= 1e-3, ids)
        self._obstacle_set = frozenset(world.obstacle_ids)
        self._s = _StateCache(pos0, yaw0)
        self._s.set_bodies(np.arange(n), ids)
        self._zero_wind = np.zeros((n, 3))  # wind None: v − 0 is v exactly
        # |v|² screen of the divergence check (conservative, see _SPEED_SCREEN_MARGIN).
        self._speed_sq_screen = limits.max_speed_mps**2 * (1.0 - _SPEED_SCREEN_MARGIN)
        self._wrench = np.zeros((n, 6))
        self._start_step = world.step_count
        self._s.read(cid, world.step_count)
        self._screen = _ContactScreen(
            cid, ids, pos0, world.obstacle_ids, world.ground_id is not None
        )

    # -- public read-only views --------------------------------------------------------
    @property
    def world(self) -> World:
        return self._world

    @property
    def energy_wh(self) -> NDArray[np.float64]:
        """(n,) electrical energy used so far, Wh."""
        return self._energy_wh.copy()

    @property
    def power_w(self) -> NDArray[np.float64]:
        """(n,) electrical power drawn during the last step, W."""
        return self._power_w.copy()

    @property
    def thrust_n(self) -> NDArray[np.float64]:
        """(n,) total rotor thrust during the last step, N."""
        return self._wrench[:, 2] - self._s.aero_body[:, 2]

    @property
    def rotor_speed_radps(self) -> NDArray[np.float64]:
        """(n, k) actual rotor speeds (after the motor lag), rad/s."""
        return self._w.copy()

    @property
    def status(self) -> NDArray[np.int8]:
        """(n,) :class:`DroneStatus` values."""
        return self._st.status.copy()

    @property
    def alive(self) -> NDArray[np.bool_]:
        """(n,) True while a drone is FLYING or LANDED."""
        return self._st.alive.copy()

    @property
    def landed(self) -> NDArray[np.bool_]:
        """(n,) True while a drone rests on the ground."""
        return self._st.status == _LANDED

    @property
    def out_reason(self) -> tuple[OutReason | None, ...]:
        """Per drone, why it is out (None while alive)."""
        return tuple(self._st.out_reason)

    @property
    def crash_events(self) -> tuple[CrashEvent, ...]:
        """Every exit so far, in order."""
        return tuple(self._st.events)

    @property
    def t_s(self) -> float:
        """Simulated time since the swarm was created, s."""
        return (self._world.step_count - self._start_step) * self.dt_s

    def _fresh(self) -> _StateCache:
        s = self._s
        if s.step != self._world.step_count:
            s.read(self._cid, self._world.step_count)
        return s

    def state(self) -> SwarmState:
        """The current true state (read from PyBullet if stale), as copies. Reading never
        changes the physics: reading more or less often gives the same trajectory."""
        s = self._fresh()
        # omega_b: Rᵀ ω_world, computed by the read
        return SwarmState(s.pos.copy(), s.vel.copy(), s.quat.copy(), s.omega_b.copy())

    def rotation(self) -> NDArray[np.float64]:
        """(n, 3, 3) body-to-world rotations of the current state (a copy): the matrices of
        :meth:`state`'s quaternions, already computed for the drag term."""
        return self._fresh().rot.copy()

    def true_state(self) -> tuple[NDArray[np.float64], ...]:
        """:meth:`state`'s position, velocity and body rates and :meth:`rotation`, copies."""
        s = self._fresh()
        return s.pos.copy(), s.vel.copy(), s.omega_b.copy(), s.rot.copy()

    # -- control -----------------------------------------------------------------------
    def disable(self, drone: int, reason: OutReason = OutReason.DISABLED, detail: str = "") -> None:
        """Take drone ``drone`` out of the flight (e.g. an injected drone loss)."""
        if not 0 <= drone < self.n:
            raise ScenarioError("drone", drone, f"a drone index in [0, {self.n})")
        self._take_out(drone, OutReason(reason), detail or "disabled")

    def step(
        self, rotor_speed_cmd: ArrayLike, wind_mps: ArrayLike | None = None, n_steps: int = 1
    ) -> None:
        """Hold one rotor command (and wind) for ``n_steps`` physics steps, advancing the world.

        ``step(cmd, wind, 5)`` is the zero-order hold of an autopilot running at a fifth of
        the physics rate; it gives the same physics as five ``step(cmd, wind)`` calls (to
        round-off: the lag is evaluated as ω_c + (ω_0 − ω_c) e^{−j dt/τ} over the block) but
        does the numpy work once per block instead of once per step. Forces are still
        applied, and contacts and the battery still checked, on every physics step.

        Parameters
        ----------
        rotor_speed_cmd
            (n, k) commanded rotor speeds, rad/s (clipped to each airframe's
            [min, max]; ignored for drones that are out and for padded rotors). A
            non-finite row takes that drone out (``non_finite``).
        wind_mps
            (n, 3) wind velocity at each drone, world frame, m/s; None = still air. Used at
            the aerodynamic refresh steps (every ``aero_every`` steps) inside the block.
        n_steps
            Physics steps to hold the command for, >= 1.
        """
        n, k = self.n, self.k
        cmd = np.asarray(rotor_speed_cmd, dtype=np.float64)
        if not cmd.flags.c_contiguous:  # the block kernel takes C-ordered arrays
            cmd = np.ascontiguousarray(cmd)
        if cmd.shape != (n, k):  # a programming error of the caller, named like a bad input
            raise ScenarioError("rotor_speed_cmd", cmd.shape, f"an array of shape ({n}, {k})")
        if not math.isfinite(cmd.sum()):  # NaN/inf anywhere (a finite overflow: no-op below)
            bad = np.flatnonzero(~np.isfinite(cmd).all(axis=1) & self._st.alive)
            for i in bad:
                self._take_out(int(i), OutReason.NON_FINITE, f"rotor command {cmd[i].tolist()}")
            cmd = np.nan_to_num(cmd, nan=0.0, posinf=0.0, neginf=0.0)
        remaining = int(n_steps)
        if remaining < 1:
            raise ScenarioError("n_steps", n_steps, "an integer >= 1")
        while remaining > 0:
            since = (self._world.step_count - self._start_step) % self.aero_every
            if since == 0:
                self._refresh_aero(wind_mps)
            m = min(remaining, self.aero_every - since)
            self._run_block(cmd, m)
            remaining -= m

    def _run_block(self, cmd: NDArray[np.float64], m: int) -> None:
        """m physics steps under one command, with the aerodynamic terms held.

        One compiled call (:func:`_block_kernel`) gives the whole block on step-major
        ``(m, n, ...)`` arrays; per physics step only the PyBullet calls remain (one force
        + one torque per powered body, the step, one contact query unless the block is
        :class:`_ContactScreen`-quiet), fed by one iterator over the block's wrench rows,
        and, only when a battery may run out inside the block, the energy update.
        """
        n, r, st = self.n, self._rotors, self._st
        wrench = np.empty((m, n, 6))
        power = np.empty((m, n))
        e = np.empty((m, n))
        w_end = np.empty((n, self.k))
        # The battery can only run out inside this block if it has run out at its end;
        # then (rarely) the energy is updated and checked on every step.
        check_battery = _block_kernel(
            cmd, self._w, r.wmin, r.wmax, r.lag_powers(m), r.wrench_per_w2, r.wrench_per_w,
            r.held6, r.pabcd, r.wh_per_w_step, self._energy_wh, self.battery_wh,
            wrench, power, e, w_end,
        )  # fmt: skip
        cid = self._cid
        apply_f, apply_t, frame, zero = (
            p.applyExternalForce,
            p.applyExternalTorque,
            p.LINK_FRAME,
            _ZERO3,
        )
        world_step, contact_points = self._world.step, p.getContactPoints
        # No drone can touch anything that matters in this block: no contact query.
        step0 = self._world.step_count
        quiet = not st.any_landed and self._screen.quiet(self._s, step0, st.alive, m * self.dt_s)
        st.powered_changed = False
        ids, ft = _block_rows(wrench, 0, st)
        for j in range(m):
            # ft yields F_0, τ_0, F_1, τ_1, ... over the whole block (3-tuples, from the
            # wrench buffer): zip(ids, ft, ft) pairs them and takes exactly one step's
            # worth, as zip stops at the end of ids before drawing from ft.
            for b, f, t in zip(ids, ft, ft):  # noqa: B905 - ft is longer by design
                apply_f(b, -1, f, zero, frame, cid)  # positional: keyword parsing costs
                apply_t(b, -1, t, frame, cid)
            world_step()
            if check_battery:
                self._energy_wh = e[j].copy()
                self._check_battery()
            # All pairs (bodyA = bodyB = -1, any link = -2), positionally.
            contacts = () if quiet else contact_points(-1, -1, -2, -2, cid)
            if contacts or st.any_landed:
                self._check_contacts(contacts)
            if st.powered_changed:  # a drone went out: it gets no more force or energy
                st.powered_changed = False
                out = ~st.alive
                e[j + 1 :, out] = e[j, out]  # no energy after this step
                power[:, out] = 0.0
                wrench[:, out] = 0.0
                ids, ft = _block_rows(wrench, j + 1, st)
        self._energy_wh = e[-1].copy()
        if st.n_out:
            w_end[~st.alive] = 0.0
        self._w = w_end
        self._wrench = wrench[-1]
        self._power_w = power[-1]

    def _check_battery(self) -> None:
        e, cap = self._energy_wh, self.battery_wh
        if (e >= cap).any():
            for i in np.flatnonzero((e >= cap) & self._st.alive):
                self._take_out(
                    int(i), OutReason.BATTERY_EMPTY, f"used {e[i]:.1f} Wh of {cap[i]:.1f} Wh"
                )

    # -- internals ---------------------------------------------------------------------
    def _refresh_aero(self, wind_mps: ArrayLike | None) -> None:
        """Read the state, check it, and recompute the held drag and ground-effect terms."""
        s = self._fresh()
        if wind_mps is None:
            wind = self._zero_wind
        else:
            wind = np.asarray(wind_mps, dtype=np.float64)
            if wind.shape != (self.n, 3) or not wind.flags.c_contiguous:
                wind = np.ascontiguousarray(np.broadcast_to(wind, (self.n, 3)))
        # F_w = −c_xy |v_a,h| v_a,h ;  −c_z |v_a,z| v_a,z (world frame), held in the body
        # frame F_b = Rᵀ F_w for aero_every steps (it rotates with the body), written into
        # the held [F_aero, 0, 0, 0] rows; −[c_xy, c_xy, c_z] is zero for drones that are
        # out. The kernel first screens the state (a conservative superset of the exact
        # divergence checks); only if that flags a drone do the exact checks run, before
        # the drag as always (they may take drones out).
        alive = self._st.alive
        args = (s.x, wind, self._rotors.neg_drag_c, s.rot9, alive, self.limits.max_abs_pos_m)
        flags = _aero_kernel(*args, self._speed_sq_screen, True, s.aero6)
        if flags == 1:
            for i, reason, detail in s.divergence(alive, self.limits):
                self._take_out(i, reason, detail)
            flags = _aero_kernel(*args, self._speed_sq_screen, False, s.aero6)
        r = self._rotors
        if self.ground_effect:
            r.ground_effect(s.pos[:, 2:3], s.rot)
        r.inflow(s, wind, self._w)
        # A NaN wind must not reach PyBullet: the held force is cleaned first.
        if flags == 2:  # (held6 is the drag plus finite rotor terms: finite with it)
            np.nan_to_num(r.pabcd, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            np.nan_to_num(r.wrench_per_w, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            bad = np.flatnonzero(~np.isfinite(r.held6).all(axis=1) & alive)
            details = [(int(i), f"aerodynamic force {s.aero_body[i]}") for i in bad]
            np.nan_to_num(r.held6, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            np.nan_to_num(s.aero_body, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            for i, detail in details:
                self._take_out(i, OutReason.NON_FINITE, detail)

    def _check_contacts(self, contacts: Sequence[Sequence[object]] | None = None) -> None:
        """Classify the contacts of the last step: landing, impact, obstacle, collision.

        ``contacts``: the step's ``getContactPoints()`` if the caller already has them.
        """
        if contacts is None:
            contacts = p.getContactPoints(physicsClientId=self._cid)
        st = self._st
        status = st.status
        if not contacts:  # the common case: everyone in the air
            if st.any_landed:
                status[status == _LANDED] = _FLYING
                st.any_landed = False
            return
        on_ground, hits = _classify_contacts(
            contacts, status, self._drone_of_body, self._world.ground_id, self._obstacle_set
        )
        for i, (reason, detail) in sorted(hits.items()):
            self._take_out(i, reason, detail)
            on_ground.discard(i)
        # Leaving the ground: LANDED -> FLYING.
        for i in np.flatnonzero(status == _LANDED):
            if int(i) not in on_ground:
                status[i] = _FLYING
        for i in sorted(on_ground):
            if status[i] != _FLYING:
                continue
            # The touch is judged on the velocity of the last state read (pre-contact).
            why = self.limits.impact(self._s.vel[i], self._s.rot[i, 2, 2])
            if why is not None:
                self._take_out(i, OutReason.GROUND_IMPACT, why)
            else:
                status[i] = _LANDED
        st.any_landed = bool((status == _LANDED).any())

    def _take_out(self, i: int, reason: OutReason, detail: str) -> None:
        """Drone ``i`` leaves the flight (once): an event, no more thrust, body removed."""
        if self._st.status[i] == _OUT:
            return
        v = self._s.vel[i]
        speed = float(np.sqrt(v @ v)) if np.isfinite(v).all() else math.nan
        self._st.events.append(CrashEvent(self.t_s, i, reason, detail, speed))
        level = logging.WARNING if reason in _FAILURES else logging.INFO
        log.log(level, "drone %d (%s) out: %s (%s)", i, self.airframes[i].name, reason, detail)
        self._st.take_out(i, reason, self.body_ids)
        self._rotors.switch_off(i)
        self._w[i] = 0.0
        self._s.aero_body[i] = 0.0
        p.removeBody(self.body_ids[i], physicsClientId=self._cid)
        self._drone_of_body.pop(self.body_ids[i], None)
        self._s.remove(i, self.body_ids)
