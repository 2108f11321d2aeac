"""Per-drone horizontal wind estimation with a linear Kalman filter.

Model (per drone, textbook symbols)::

    x = [w_e, w_n]                  wind the air mass moves with, m/s (ENU)
    x_k = F x_{k-1} + q_k           F = I, Q = q Δt I      (random-walk wind)
    z_k = H x_k + r_k               H = I, R = r I,  z = v_ground - v_air

``v_ground`` is the GNSS ground velocity; ``v_air`` an air-relative velocity that does not
already contain the estimate: in the grid / kinematic plant the commanded air velocity
(the plant adds the wind to it), in the physics plant the air velocity inverted from the
drag balance (:func:`air_velocity_from_thrust`). Feeding the *crab-compensated command*
of a ground-velocity loop would be circular (z = ŵ + tracking error): don't.

Implementation (choice, see docs/autopilot.md): the equations are written out vectorised
over drones, with the Joseph-form covariance update; the default ``Backend.VECTORISED``
runs them, ``Backend.FILTERPY`` runs one ``filterpy.kalman.KalmanFilter`` per drone with
the same matrices. With F = H = I and isotropic P0, Q and R every covariance is a multiple
of I, so the vectorised kernel carries one variance per drone (exact, not an
approximation; :attr:`WindEstimator.covariance` still returns (n, 2, 2)) and a call
where no drone has a measurement only predicts. The test suite checks that both backends
give the same numbers, so filterpy is the reference for the vectorised kernel.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass, fields
from enum import StrEnum

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from autopilot.cascade import crab_compensate
from chaoswarm.core.angles import wrap_angle


class Backend(StrEnum):
    VECTORISED = "vectorised"  #: numpy, all drones at once (default)
    FILTERPY = "filterpy"  #: one filterpy KalmanFilter per drone (reference, n <= ~100)


@dataclass(frozen=True, slots=True)
class WindNoise:
    """The noise model of a wind filter (the symbols of the module docstring).

    Attributes
    ----------
    q
        Random-walk intensity of the wind, (m/s)²/s: Q = q · dt_s · I.
    r
        Measurement noise variance of z, (m/s)²: R = r · I.
    p0
        Initial variance of each wind component, (m/s)² (the estimate starts at zero).
    q_scale, p0_scale
        :class:`ScaledWindEstimator` only: random-walk intensity of the air-speed scale θ,
        1/s (a constant parameter: small), and its initial variance (θ₀ = 1).
    """

    q: float
    r: float
    p0: float = 25.0
    q_scale: float = 1e-5
    p0_scale: float = 0.04

    def __post_init__(self) -> None:
        for f, val in zip(fields(self), astuple(self), strict=True):
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"WindNoise {f.name} = {val!r}: expected a number > 0")


class _WindFilter:
    """What both estimators share: the construction and its checks, the checks of the
    inputs, the filterpy reference bank, and the crab angle their wind estimate calls for.

    Parameters
    ----------
    n
        Number of drones (>= 1).
    dt_s
        Interval between :meth:`update` calls, s.
    noise
        :class:`WindNoise`.
    backend
        :class:`Backend`.
    """

    _x: NDArray[np.float64]  #: (n, d) the vectorised kernel's state

    def __init__(
        self, n: int, dt_s: float, noise: WindNoise, backend: Backend = Backend.VECTORISED
    ) -> None:
        name = type(self).__name__
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"{name} dt_s = {dt_s!r}: expected a number > 0")
        if n < 1:
            raise ValueError(f"{name} n = {n!r}: expected >= 1")
        self.n, self.dt_s, self.noise = n, dt_s, noise
        self.backend = Backend(backend)
        q_mat, p0_mat = self._start()
        self._filters: list[KalmanFilter] = []
        if self.backend is Backend.FILTERPY:
            self._filters = self._bank(self._x, q_mat, noise.r * np.eye(2), p0_mat)

    def _start(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Set the vectorised kernel's initial state; return the filter's Q (d, d) and
        P0 (n, d, d) for the reference bank."""
        raise NotImplementedError

    @property
    def state(self) -> NDArray[np.float64]:
        """(n, d) the filter state, [w_e, w_n] or [w_e, w_n, θ] (a copy)."""
        if self._filters:
            return np.array([kf.x[:, 0] for kf in self._filters])
        return self._x.copy()

    @property
    def estimate_mps(self) -> NDArray[np.float64]:
        """(n, 2) wind estimate (east, north), m/s (a copy)."""
        return self.state[:, :2]

    @property
    def covariance(self) -> NDArray[np.float64]:
        """(n, d, d) covariance of :attr:`state` (a copy)."""
        if self._filters:
            return np.array([kf.P for kf in self._filters])
        return self._covariance()

    def _covariance(self) -> NDArray[np.float64]:
        """The vectorised kernel's (n, d, d) covariance."""
        raise NotImplementedError

    @staticmethod
    def _bank(
        x0: NDArray[np.float64],
        q: NDArray[np.float64],
        r: NDArray[np.float64],
        p0: NDArray[np.float64],
    ) -> list[KalmanFilter]:
        """One filterpy KalmanFilter per drone (the reference backend): state ``x0`` (n, d),
        F = I, Q = ``q`` (d, d), R = ``r`` (2, 2), P = ``p0`` (n, d, d)."""
        bank = []
        for xi, pi in zip(x0, p0, strict=True):
            kf = KalmanFilter(dim_x=xi.size, dim_z=2)
            kf.x = xi.reshape(-1, 1).copy()
            kf.F = np.eye(xi.size)
            kf.H = np.eye(2, xi.size)
            kf.Q = q.copy()
            kf.R = r.copy()
            kf.P = pi.copy()
            bank.append(kf)
        return bank

    def update(
        self,
        v_ground_mps: NDArray[np.float64],
        v_air_mps: NDArray[np.float64],
        valid: NDArray[np.bool_] | None = None,
    ) -> None:
        """One predict + (where valid) update step.

        Parameters
        ----------
        v_ground_mps
            (n, 2) measured ground velocity (east, north), m/s.
        v_air_mps
            (n, 2) air-relative velocity, m/s: for :class:`WindEstimator` the air velocity
            (see the module docstring), for :class:`ScaledWindEstimator` the one inverted
            with the *nominal* drag per mass (u).
        valid
            (n,) bool; drones with False (no fresh fix, not airborne) only predict.
        """
        ok = np.ones(self.n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        z = np.asarray(v_ground_mps, dtype=np.float64)[:, :2]
        u = np.asarray(v_air_mps, dtype=np.float64)[:, :2]
        if z.shape != (self.n, 2) or u.shape != (self.n, 2) or ok.shape != (self.n,):
            raise ValueError(f"expected (n, 2) velocities and (n,) valid with n = {self.n}")
        self._step(z, u, ok)

    def _step(
        self, v_ground: NDArray[np.float64], v_air: NDArray[np.float64], ok: NDArray[np.bool_]
    ) -> None:
        """The filter's predict + update on checked (n, 2) inputs and (n,) ``ok``."""
        raise NotImplementedError

    def _reference_update(
        self, z: NDArray[np.float64], ok: NDArray[np.bool_], h: NDArray[np.float64] | None
    ) -> None:
        """The filterpy bank's predict + (where ``ok``) update on ``z`` (n, 2), with the
        per-drone ``h`` (n, 2, d) or each filter's own H."""
        for i, (kf, oki) in enumerate(zip(self._filters, ok, strict=True)):
            kf.predict()
            if oki:
                kf.update(z[i].reshape(2, 1), H=None if h is None else h[i])

    def crab_angle_rad(
        self, track_rad: NDArray[np.float64], ground_speed_mps: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(n,) crab angle wrap(heading - track) that the current estimate calls for."""
        _, heading = crab_compensate(track_rad, ground_speed_mps, self.estimate_mps)
        return wrap_angle(heading - np.asarray(track_rad, dtype=np.float64))


class WindEstimator(_WindFilter):
    """Kalman filter for the wind at each of n drones (parameters: :class:`_WindFilter`;
    of the :class:`WindNoise` it uses q, r and p0)."""

    def _start(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q, p0, n = self.noise.q, self.noise.p0, self.n
        self._x = np.zeros((n, 2))
        # P0 = p0 I, Q = q Δt I, R = r I and H = F = I: every P of the filter is then a
        # multiple of I (K = P S⁻¹ is too, and the Joseph form keeps it so), so the
        # vectorised kernel carries one variance per drone, P = p I, exactly.
        self._var = np.full(n, float(p0))
        self._q_var = q * self.dt_s
        return q * self.dt_s * np.eye(2), np.broadcast_to(p0 * np.eye(2), (n, 2, 2))

    # ------------------------------------------------------------------ estimates
    def _covariance(self) -> NDArray[np.float64]:
        """(n, 2, 2) estimate covariance, (m/s)²: p I per drone."""
        p = np.zeros((self.n, 2, 2))
        p[:, 0, 0] = self._var
        p[:, 1, 1] = self._var
        return p

    # ------------------------------------------------------------------ filter
    def _step(
        self, v_ground: NDArray[np.float64], v_air: NDArray[np.float64], ok: NDArray[np.bool_]
    ) -> None:
        z = v_ground - v_air
        if self._filters:  # the reference path
            self._reference_update(z, ok, None)
            return

        # The equations with P = p I (scalar p per drone, see __init__):
        # predict: x⁻ = F x = x;  P⁻ = F P Fᵀ + Q  ->  p⁻ = p + q Δt
        p = self._var + self._q_var
        if not ok.any():  # no measurement anywhere (e.g. between GNSS fixes): predict only
            self._var = p
            return
        x = self._x
        # S = H P⁻ Hᵀ + R = (p⁻ + r) I;  K = P⁻ Hᵀ S⁻¹ = κ I,  κ = p⁻ / (p⁻ + r)
        r = self.noise.r
        kappa = p / (p + r)
        # x = x⁻ + K (z - H x⁻)
        x_new = x + kappa[:, None] * (z - x)
        # Joseph form: P = (I - K H) P⁻ (I - K H)ᵀ + K R Kᵀ  ->  p = (1 - κ)² p⁻ + κ² r
        p_new = (1.0 - kappa) ** 2 * p + kappa**2 * r
        if ok.all():
            self._x, self._var = x_new, p_new
        else:
            self._x = np.where(ok[:, None], x_new, x)
            self._var = np.where(ok, p_new, p)


def air_velocity_from_thrust(
    thrust_world_n: NDArray[np.float64],
    accel_mps2: NDArray[np.float64],
    mass_kg: float,
    drag_coeff_xy_n_per_mps2: float,
    min_drag_n: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Air velocity inverted from the horizontal force balance (the thrust/drag model).

    m a = F_thrust,xy + F_drag,  F_drag = -c |v_air| v_air  ⇒  D := F_thrust,xy - m a
    = c |v_air| v_air  ⇒  v_air = D / sqrt(c |D|).

    Parameters
    ----------
    thrust_world_n
        (n, 2) or (n, 3) thrust force in the world frame, N (e.g.
        ``CascadeOutput.thrust_world_n``).
    accel_mps2
        (n, 2) or (n, 3) measured horizontal acceleration, m/s² (≈ 0 in steady flight).
    mass_kg, drag_coeff_xy_n_per_mps2
        The airframe's mass and horizontal drag coefficient (> 0).
    min_drag_n
        Forces |D| below this are flagged invalid (air speed too low to resolve).

    Returns
    -------
    v_air
        (n, 2) air-relative velocity, m/s.
    valid
        (n,) True where |D| >= min_drag_n.
    """
    if not drag_coeff_xy_n_per_mps2 > 0:
        raise ValueError("air_velocity_from_thrust needs a drag coefficient > 0")
    d = (
        np.asarray(thrust_world_n, dtype=np.float64)[:, :2]
        - mass_kg * np.asarray(accel_mps2, dtype=np.float64)[:, :2]
    )
    d_norm = np.hypot(d[:, 0], d[:, 1])
    v_air = d / np.sqrt(drag_coeff_xy_n_per_mps2 * np.maximum(d_norm, 1e-300))[:, None]
    return v_air, d_norm >= min_drag_n


class ScaledWindEstimator(_WindFilter):
    """Kalman filter for the wind *and* an air-speed scale at each of n drones.

    The drag law the autopilot inverts has the nominal drag per mass β₀ = c₀ / m₀; the
    true drone has β = c / m (``physics.model_mismatch``). Inverting D = β |v| v with β₀
    gives u = v_air √(β / β₀): the air velocity scaled by an unknown θ⁻¹ = √(β / β₀). So
    (per drone, textbook symbols)::

        x = [w_e, w_n, θ]               wind, m/s, and the air-speed scale (1 = nominal)
        x_k = x_{k-1} + q_k             Q = Δt diag(q, q, q_θ)
        z_k = H_k x_k + r_k             z = v_ground,   H_k = [I | u_k],   R = r I

    linear in x, with a time-varying H (the nominal-drag air velocity u_k of the fix): a
    plain Kalman filter, no linearisation. θ is observable whenever u turns (the swarm
    turns all the time); flown straight, the wind along u and θ trade off and the prior
    θ ~ N(1, p0_scale) holds them. With θ fixed at 1 (p0_scale → 0) it is
    :class:`WindEstimator`.

    The default ``Backend.VECTORISED`` runs the equations over drones with the Joseph
    update; ``Backend.FILTERPY`` one ``filterpy.kalman.KalmanFilter`` per drone (reference).

    Parameters are those of :class:`_WindFilter`; of the :class:`WindNoise` it uses all
    five (q_scale and p0_scale are θ's).
    """

    def _start(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        nz = self.noise
        self._q = self.dt_s * np.diag([nz.q, nz.q, nz.q_scale])
        self._r = nz.r * np.eye(2)
        self._x = np.zeros((self.n, 3))
        self._x[:, 2] = 1.0
        self._p = np.broadcast_to(np.diag([nz.p0, nz.p0, nz.p0_scale]), (self.n, 3, 3)).copy()
        return self._q, self._p

    @property
    def airspeed_scale(self) -> NDArray[np.float64]:
        """(n,) θ: true air speed / nominal-drag air speed (1 = the nominal drag per mass)."""
        return self.state[:, 2]

    def _covariance(self) -> NDArray[np.float64]:
        """(n, 3, 3) covariance of [w_e, w_n, θ]."""
        return self._p.copy()

    def _step(self, z: NDArray[np.float64], u: NDArray[np.float64], ok: NDArray[np.bool_]) -> None:
        h = np.zeros((self.n, 2, 3))
        h[:, 0, 0] = h[:, 1, 1] = 1.0
        h[:, :, 2] = u
        if self._filters:  # the reference path
            self._reference_update(z, ok, h)
            return
        p = self._p + self._q  # predict: x⁻ = x, P⁻ = P + Q
        if not ok.any():
            self._p = p
            return
        x = self._x
        ph = np.einsum("nij,nkj->nik", p, h)  # P⁻ Hᵀ, (n, 3, 2)
        s = np.einsum("nij,njk->nik", h, ph) + self._r  # H P⁻ Hᵀ + R, (n, 2, 2)
        k = np.einsum("nij,njk->nik", ph, np.linalg.inv(s))  # (n, 3, 2)
        innov = z - np.einsum("nij,nj->ni", h, x)
        x_new = x + np.einsum("nij,nj->ni", k, innov)
        a = np.eye(3) - np.einsum("nij,njk->nik", k, h)  # I − K H
        p_new = np.einsum("nij,njk,nlk->nil", a, p, a) + self.noise.r * np.einsum(
            "nij,nkj->nik", k, k
        )
        self._x = np.where(ok[:, None], x_new, x)
        self._p = np.where(ok[:, None, None], p_new, p)


def air_velocity_from_specific_force(
    thrust_world_n: NDArray[np.float64],
    accel_mps2: NDArray[np.float64],
    drag_per_mass_per_m: float,
    gravity_mps2: float,
    min_airspeed_mps: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Air velocity from the horizontal balance per unit mass, free of thrust and mass scale.

    The true thrust is s T_cmd (s: the unknown kf and mass ratio); the vertical balance in
    level flight gives s / m = (a_z + g) / T_z, so the drag per mass is
    d := T_xy (a_z + g) / T_z − a_xy = β |v_air| v_air ⇒ v_air = d / √(β |d|), with β the
    *nominal* c / m (its error is the air-speed scale of :class:`ScaledWindEstimator`).
    Vertical drag is neglected (level flight). The scale is read at every fix: it moves
    with the airspeed (the rotors' thrust depends on their inflow), so an average of the
    vertical thrust over seconds lags it (docs/sitl.md).

    Parameters
    ----------
    thrust_world_n
        (n, 3) commanded thrust in the world frame, N.
    accel_mps2
        (n, 3) measured acceleration, m/s².
    drag_per_mass_per_m
        β = c_xy / m of the nominal airframe, 1/m (> 0).
    gravity_mps2
        g, m/s².
    min_airspeed_mps
        Air speeds below this are flagged invalid (drag too small to resolve).

    Returns
    -------
    v_air
        (n, 2) air-relative velocity at the nominal β, m/s.
    valid
        (n,) True where the air speed is at least ``min_airspeed_mps`` and T_z > 0.
    """
    if not drag_per_mass_per_m > 0:
        raise ValueError("air_velocity_from_specific_force needs a drag per mass > 0")
    t = np.asarray(thrust_world_n, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    tz, num = t[:, 2], a[:, 2] + gravity_mps2
    up = tz > 0
    scale = np.where(up, num / np.where(up, tz, 1.0), 0.0)
    d = t[:, :2] * scale[:, None] - a[:, :2]
    d_norm = np.hypot(d[:, 0], d[:, 1])
    v_air = d / np.sqrt(drag_per_mass_per_m * np.maximum(d_norm, 1e-300))[:, None]
    speed = np.hypot(v_air[:, 0], v_air[:, 1])
    return v_air, up & (speed >= min_airspeed_mps)


def thrust_over_period(
    thrust_world_n: NDArray[np.float64], body_z_end: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The commanded thrust with its direction averaged over the autopilot period.

    A cascade's ``thrust_world_n`` is T · body z at the *start* of the period it is held
    for, while the acceleration the drag inversion subtracts, (v_end − v_start) / Δt, is
    the period's mean. The body rolls on during the period (up to ~1 rad/s in the swarm's
    weaves), so the start direction is off by ω Δt / 2 on average: with Δt = 1/48 s and
    a drag of ~10 N against a ~60 N thrust that is a cross-track error in the inverted air
    velocity of ~1 m/s per rad/s. The mid-period direction (z_start + z_end) / |·| is the
    mean to second order in ω Δt.

    Parameters
    ----------
    thrust_world_n
        (n, 3) thrust applied over the period, N (T · body z at its start).
    body_z_end
        (n, 3) body z axis in the world frame at the end of the period (the third column
        of the body → world rotation).

    Returns
    -------
    NDArray
        (n, 3) thrust, N: magnitude T, direction the mean of the two body z axes (the
        input row where T = 0).
    """
    t = np.asarray(thrust_world_n, dtype=np.float64)
    z1 = np.asarray(body_z_end, dtype=np.float64)
    mag = np.linalg.norm(t, axis=1)
    on = mag > 0
    mid = t / np.where(on, mag, 1.0)[:, None] + z1
    mid_norm = np.linalg.norm(mid, axis=1)
    ok = on & (mid_norm > 0)
    return np.where(ok[:, None], mid * (mag / np.where(ok, mid_norm, 1.0))[:, None], t)


def steady_flight(
    accel_mps2: NDArray[np.float64],
    omega_body_radps: NDArray[np.float64],
    max_accel_mps2: float,
    max_tilt_rate_radps: float,
) -> NDArray[np.bool_]:
    """(n,) True where the drag balance can be read: the horizontal acceleration and the
    roll/pitch rate are both small.

    The acceleration bound keeps the motor lag out (in a turn the commanded thrust leads
    the rotors'). The tilt-rate bound is the one that matters in the swarm's weaves: the
    acceleration passes through zero where the turn reverses, exactly when the body rolls
    fastest and the thrust direction and magnitude lag the command most (docs/sitl.md,
    "The calm-air wind error").

    Parameters
    ----------
    accel_mps2
        (n, 2) or (n, 3) acceleration, m/s² (its horizontal part is used).
    omega_body_radps
        (n, 3) body rates (roll, pitch, yaw), rad/s.
    max_accel_mps2, max_tilt_rate_radps
        The bounds (strict), m/s² and rad/s.
    """
    a = np.asarray(accel_mps2, dtype=np.float64)
    w = np.asarray(omega_body_radps, dtype=np.float64)
    return (np.hypot(a[:, 0], a[:, 1]) < max_accel_mps2) & (
        np.hypot(w[:, 0], w[:, 1]) < max_tilt_rate_radps
    )
