"""Unit vectors and the heading smoother (EMA on the unit vector, turn clamped to ±ψ_max)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.angles import wrap_angle


def unit(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """(…, 2) unit vectors (cos, sin) of angles (…,)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    out = np.empty((*a.shape, 2))  # cheaper than np.stack on the tiny arrays of a tick
    out[..., 0] = np.cos(a)
    out[..., 1] = np.sin(a)
    return out


def smooth_heading(
    u_ema: NDArray[np.float64],
    desired_rad: NDArray[np.float64],
    prev_rad: NDArray[np.float64],
    alpha_s: float,
    psi_max_rad: float | NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """EMA on the desired unit vector, then a turn clamped to ±ψ_max.

    u ← (1 − α_s)·u + α_s·(cos ψ̂, sin ψ̂); ψ = ψ_prev + clip(wrap(atan2 u − ψ_prev), ±ψ_max).
    The EMA runs on the unit vector so that ±π is no discontinuity.

    Parameters
    ----------
    u_ema
        (n, 2) EMA state.
    desired_rad
        (n,) ψ̂, radians.
    prev_rad
        (n,) previous commanded heading, radians.
    psi_max_rad
        Turn limit per call, radians: a scalar or (n,) per drone.

    Returns
    -------
    u_new, heading_rad
        (n, 2) new EMA state and (n,) new command in [−π, π).
    """
    u_new = (1.0 - alpha_s) * u_ema + alpha_s * unit(desired_rad)
    norm = np.hypot(u_new[:, 0], u_new[:, 1])
    # Exactly opposite inputs can cancel; then follow ψ̂ itself.
    target = np.where(norm > 1e-12, np.arctan2(u_new[:, 1], u_new[:, 0]), desired_rad)
    # maximum/minimum: np.clip's values without its per-call overhead.
    turn = np.minimum(np.maximum(wrap_angle(target - prev_rad), -psi_max_rad), psi_max_rad)
    return u_new, wrap_angle(prev_rad + turn)
