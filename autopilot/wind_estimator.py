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
from enum import StrEnum

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from autopilot.cascade import crab_compensate
from chaoswarm.core.angles import wrap_angle


class Backend(StrEnum):
    VECTORISED = "vectorised"  #: numpy, all drones at once (default)
    FILTERPY = "filterpy"  #: one filterpy KalmanFilter per drone (reference, n <= ~100)


class WindEstimator:
    """Kalman filter for the wind at each of n drones.

    Parameters
    ----------
    n
        Number of drones.
    dt_s
        Interval between :meth:`update` calls, s.
    q
        Random-walk intensity of the wind, (m/s)²/s: Q = q · dt_s · I.
    r
        Measurement noise variance of z = v_ground - v_air, (m/s)²: R = r · I.
    p0
        Initial variance of each wind component, (m/s)² (initial estimate is zero).
    backend
        :class:`Backend`.
    """

    def __init__(
        self,
        n: int,
        dt_s: float,
        q: float,
        r: float,
        p0: float = 25.0,
        backend: Backend = Backend.VECTORISED,
    ) -> None:
        for key, val in (("dt_s", dt_s), ("q", q), ("r", r), ("p0", p0)):
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"WindEstimator {key} = {val!r}: expected a number > 0")
        if n < 1:
            raise ValueError(f"WindEstimator n = {n!r}: expected >= 1")
        self.n, self.dt_s, self.q, self.r, self.p0 = n, dt_s, q, r, p0
        self.backend = Backend(backend)
        self._q_mat = q * dt_s * np.eye(2)
        self._r_mat = r * np.eye(2)
        self._x = np.zeros((n, 2))
        # P0 = p0 I, Q = q Δt I, R = r I and H = F = I: every P of the filter is then a
        # multiple of I (K = P S⁻¹ is too, and the Joseph form keeps it so), so the
        # vectorised kernel carries one variance per drone, P = p I, exactly.
        self._var = np.full(n, float(p0))
        self._q_var = q * dt_s
        self._filters: list[KalmanFilter] = []
        if self.backend is Backend.FILTERPY:
            for _ in range(n):
                kf = KalmanFilter(dim_x=2, dim_z=2)
                kf.x = np.zeros((2, 1))
                kf.F = np.eye(2)
                kf.H = np.eye(2)
                kf.Q = self._q_mat.copy()
                kf.R = self._r_mat.copy()
                kf.P = p0 * np.eye(2)
                self._filters.append(kf)

    # ------------------------------------------------------------------ estimates
    @property
    def estimate_mps(self) -> NDArray[np.float64]:
        """(n, 2) wind estimate (east, north), m/s (a copy)."""
        if self._filters:
            return np.array([kf.x[:, 0] for kf in self._filters])
        return self._x.copy()

    @property
    def covariance(self) -> NDArray[np.float64]:
        """(n, 2, 2) estimate covariance, (m/s)² (a copy)."""
        if self._filters:
            return np.array([kf.P for kf in self._filters])
        p = np.zeros((self.n, 2, 2))
        p[:, 0, 0] = self._var
        p[:, 1, 1] = self._var
        return p

    def crab_angle_rad(
        self, track_rad: NDArray[np.float64], ground_speed_mps: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """(n,) crab angle wrap(heading - track) that the current estimate calls for."""
        _, heading = crab_compensate(track_rad, ground_speed_mps, self.estimate_mps)
        return wrap_angle(heading - np.asarray(track_rad, dtype=np.float64))

    # ------------------------------------------------------------------ filter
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
            (n, 2) air-relative velocity, m/s (see the module docstring).
        valid
            (n,) bool; drones with False (no fresh fix, not airborne) only predict.
        """
        ok = np.ones(self.n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        z = (
            np.asarray(v_ground_mps, dtype=np.float64)[:, :2]
            - np.asarray(v_air_mps, dtype=np.float64)[:, :2]
        )
        if z.shape != (self.n, 2) or ok.shape != (self.n,):
            raise ValueError(f"expected (n, 2) velocities and (n,) valid with n = {self.n}")
        if self._filters:
            for kf, zi, oki in zip(self._filters, z, ok, strict=True):  # reference path
                kf.predict()
                if oki:
                    kf.update(zi.reshape(2, 1))
            return

        # The equations with P = p I (scalar p per drone, see __init__):
        # predict: x⁻ = F x = x;  P⁻ = F P Fᵀ + Q  ->  p⁻ = p + q Δt
        p = self._var + self._q_var
        if not ok.any():  # no measurement anywhere (e.g. between GNSS fixes): predict only
            self._var = p
            return
        x = self._x
        # S = H P⁻ Hᵀ + R = (p⁻ + r) I;  K = P⁻ Hᵀ S⁻¹ = κ I,  κ = p⁻ / (p⁻ + r)
        kappa = p / (p + self.r)
        # x = x⁻ + K (z - H x⁻)
        x_new = x + kappa[:, None] * (z - x)
        # Joseph form: P = (I - K H) P⁻ (I - K H)ᵀ + K R Kᵀ  ->  p = (1 - κ)² p⁻ + κ² r
        p_new = (1.0 - kappa) ** 2 * p + kappa**2 * self.r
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
