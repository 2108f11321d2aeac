"""Rotary-wing propulsion power: Zeng, Xu & Zhang (IEEE TWC 2019), eq. (12), for multirotors.

Shaft power in straight level flight at airspeed V (m/s)::

    P(V) = P0 (1 + 3 V² / U_tip²)                                   blade profile
         + Pi (sqrt(1 + V⁴ / (4 v0⁴)) − V² / (2 v0²))^½              induced
         + ½ d0 ρ s A V³                                            parasite

    P0 = (δ / 8) ρ s A Ω³ R³     Pi = (1 + k) W^{3/2} / sqrt(2 ρ A)
    v0 = sqrt(W / (2 ρ A))       U_tip = Ω R

Multirotor adaptation (chosen here, see docs/energy.md):

- A is the **total** disc area of all n rotors, n π R². With equal thrust W/n per rotor the
  summed momentum-theory induced power n (W/n)^{3/2} / sqrt(2 ρ π R²) equals
  W^{3/2} / sqrt(2 ρ A), and the summed profile power n (δ/8) ρ s π R² Ω³ R³ is P0 with
  the total A, so the single-rotor formula applies unchanged.
- Ω is the hover rotor speed from the thrust coefficient, sqrt(W / (n kf)); like Zeng et
  al. we keep it constant over V.
- W = m g, the take-off weight.

Electrical power is P / powertrain_efficiency; :meth:`PowerModel.power_w` returns that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, Airframe


def shaft_power_w(
    speed_mps: ArrayLike,
    p0_w: ArrayLike,
    pi_w: ArrayLike,
    u_tip_mps: ArrayLike,
    v0_mps: ArrayLike,
    parasite_coeff_w_per_mps3: ArrayLike,
) -> NDArray[np.float64]:
    """Zeng et al. eq. (12), broadcasting over all arguments (e.g. one value per drone).

    Parameters
    ----------
    speed_mps
        Airspeed V, m/s, any shape (negative values are treated as |V|).
    p0_w, pi_w
        Blade-profile and induced power in hover, W.
    u_tip_mps
        Rotor tip speed Ω R, m/s.
    v0_mps
        Mean rotor induced velocity in hover, m/s.
    parasite_coeff_w_per_mps3
        ½ d0 ρ s A, W/(m/s)³.

    Returns
    -------
    Shaft power, W, of the broadcast shape.
    """
    v = np.abs(np.asarray(speed_mps, dtype=np.float64))
    v0 = np.asarray(v0_mps, dtype=np.float64)
    x = v**2 / (2.0 * v0**2)
    # sqrt(1 + x²) − x written as 1 / (sqrt(1 + x²) + x): same value, no cancellation at high V.
    induced_ratio = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
    profile = np.asarray(p0_w) * (1.0 + 3.0 * v**2 / np.asarray(u_tip_mps) ** 2)
    return profile + np.asarray(pi_w) * induced_ratio + np.asarray(parasite_coeff_w_per_mps3) * v**3


@dataclass(frozen=True, slots=True)
class PowerModel:
    """Zeng et al. 2019 power model of one airframe (all powers in watts).

    Build it with :meth:`from_airframe`. :meth:`power_w` is **electrical** power, the shaft
    power divided by ``efficiency``.
    """

    name: str  #: airframe name
    p0_w: float  #: blade-profile power in hover, P0
    pi_w: float  #: induced power in hover, Pi
    u_tip_mps: float  #: rotor tip speed Ω R
    v0_mps: float  #: mean rotor induced velocity in hover
    parasite_coeff_w_per_mps3: float  #: ½ d0 ρ s A
    efficiency: float  #: shaft / electrical, (0, 1]

    @classmethod
    def from_airframe(
        cls, af: Airframe, *, air_density_kgpm3: float = AIR_DENSITY_KGPM3
    ) -> PowerModel:
        """Parameters from an airframe: A = n π R² (all rotors), Ω = hover rotor speed, W = m g."""
        rho = air_density_kgpm3
        area = af.disc_area_m2
        omega = af.hover_rotor_speed_radps
        r = af.rotor_radius_m
        s = af.blade_solidity
        w = af.weight_n
        return cls(
            name=af.name,
            p0_w=af.profile_drag_coeff / 8.0 * rho * s * area * omega**3 * r**3,
            pi_w=(1.0 + af.induced_power_factor) * w**1.5 / math.sqrt(2.0 * rho * area),
            u_tip_mps=omega * r,
            v0_mps=math.sqrt(w / (2.0 * rho * area)),
            parasite_coeff_w_per_mps3=0.5 * af.fuselage_drag_ratio * rho * s * area,
            efficiency=af.powertrain_efficiency,
        )

    def shaft_power_w(self, speed_mps: ArrayLike) -> NDArray[np.float64]:
        """Mechanical power P(V), W; ``speed_mps`` of any shape, result the same shape."""
        return shaft_power_w(
            speed_mps,
            self.p0_w,
            self.pi_w,
            self.u_tip_mps,
            self.v0_mps,
            self.parasite_coeff_w_per_mps3,
        )

    def power_w(self, speed_mps: ArrayLike) -> NDArray[np.float64]:
        """Electrical power P(V) / efficiency, W; vectorised over ``speed_mps``."""
        return self.shaft_power_w(speed_mps) / self.efficiency

    @property
    def hover_power_w(self) -> float:
        """Electrical hover power (P0 + Pi) / efficiency, W."""
        return (self.p0_w + self.pi_w) / self.efficiency

    def min_power_speed_mps(self, upper_mps: float | None = None) -> float:
        """Speed of least power (maximum endurance), m/s, searched on [0, upper_mps].

        ``upper_mps`` defaults to 4 v0 + U_tip / 2, well past the minimum for any rotorcraft.
        """
        hi = upper_mps if upper_mps is not None else 4.0 * self.v0_mps + 0.5 * self.u_tip_mps
        res = minimize_scalar(
            lambda v: float(self.power_w(v)),
            bounds=(0.0, hi),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return float(res.x)

    def max_range_speed_mps(self, upper_mps: float | None = None) -> float:
        """Speed of least energy per metre, P(V)/V (maximum range), m/s."""
        hi = upper_mps if upper_mps is not None else 4.0 * self.v0_mps + 0.5 * self.u_tip_mps
        res = minimize_scalar(
            lambda v: float(self.power_w(v)) / v,
            bounds=(1e-3, hi),
            method="bounded",
            options={"xatol": 1e-6},
        )
        return float(res.x)

    def to_json(self) -> dict[str, float | str]:
        """The parameters as a JSON-ready dict."""
        return {
            "name": self.name,
            "p0_w": self.p0_w,
            "pi_w": self.pi_w,
            "u_tip_mps": self.u_tip_mps,
            "v0_mps": self.v0_mps,
            "parasite_coeff_w_per_mps3": self.parasite_coeff_w_per_mps3,
            "efficiency": self.efficiency,
            "hover_power_w": self.hover_power_w,
        }


class FleetPower:
    """The power models of a fleet as per-drone arrays, for a per-tick vectorised evaluation.

    :meth:`electric_power_w` performs the operations of :func:`shaft_power_w` in the same
    order (so bit-identical), with the per-airframe constants 2·v0² and U_tip² precomputed.

    Parameters
    ----------
    models
        One :class:`PowerModel` per drone (n).
    max_speed_mps
        (n,) fastest speed each drone can fly, m/s (for :attr:`bound_w`).
    """

    def __init__(self, models: Sequence[PowerModel], max_speed_mps: NDArray[np.float64]) -> None:
        col = lambda f: np.array([getattr(m, f) for m in models], dtype=np.float64)
        self._p0_w = col("p0_w")
        self._pi_w = col("pi_w")
        self._parasite = col("parasite_coeff_w_per_mps3")
        self._efficiency = col("efficiency")
        self._two_v0_sq = 2.0 * col("v0_mps") ** 2
        self._u_tip_sq = col("u_tip_mps") ** 2
        # An upper bound on the electrical power at any speed the plant can fly, W: while
        # every drone has the energy for a whole step at this power, no drone can run out
        # within the step, and the per-drone flight-time computation can be skipped.
        grid_v = np.linspace(0.0, 1.0, 257)[:, None] * max_speed_mps[None, :]
        #: (n,) upper bound on the electrical power at any speed in [0, max_speed], W
        self.bound_w = 2.0 * np.max(self.electric_power_w(grid_v), axis=0) + 1.0

    def electric_power_w(self, speed_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Electrical power at ``speed_mps`` (n,) or (k, n), W: shaft power / efficiency."""
        v = np.abs(speed_mps)
        v2 = v**2
        x = v2 / self._two_v0_sq
        induced_ratio = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
        profile = self._p0_w * (1.0 + 3.0 * v2 / self._u_tip_sq)
        p = profile + self._pi_w * induced_ratio + self._parasite * v**3
        return p / self._efficiency
