"""Rotary-wing propulsion power: Zeng, Xu & Zhang (IEEE TWC 2019), eq. (12), for multirotors.

Shaft power in straight level flight at airspeed V (m/s)::

    P(V) = P0 r³ (1 + 3 V² / (r U_tip)²)                            blade profile
         + Pi (sqrt(1 + V⁴ / (4 v0⁴)) − V² / (2 v0²))^½              induced
         + ½ d0 ρ s A V³                                            parasite

    P0 = (δ / 8) ρ s A Ω³ R³     Pi = (1 + k) W^{3/2} / sqrt(2 ρ A)
    v0 = sqrt(W / (2 ρ A))       U_tip = Ω R

Multirotor adaptation (chosen here, see docs/energy.md):

- A is the **total** disc area of all n rotors, n π R². With equal thrust W/n per rotor the
  summed momentum-theory induced power n (W/n)^{3/2} / sqrt(2 ρ π R²) equals
  W^{3/2} / sqrt(2 ρ A), and the summed profile power n (δ/8) ρ s π R² Ω³ R³ is P0 with
  the total A, so the single-rotor formula applies unchanged.
- Ω and U_tip are the hover values, Ω_h = sqrt(W / (n kf)). Zeng et al. hold the rotor
  speed constant (a helicopter's governed rotor); a fixed-pitch multirotor changes its rotor
  speed with airspeed instead, so the profile term is evaluated at the rotor speed of steady
  level flight, r(V) = Ω(V) / Ω_h (P0 ∝ Ω³, U_tip ∝ Ω). r(V) is the trim of the same rotor
  law that the physics plant flies (:func:`chaoswarm.core.rotor.level_trim`), tabulated
  every :data:`SCHEDULE_STEP_MPS` up to the airframe's top speed and held beyond it.
  r = 1 gives Zeng's eq. (12) exactly (docs/energy.md).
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
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rotor import level_trim

#: Airspeed step of the rotor-speed schedule r(V), m/s (linear interpolation in between; the
#: schedule's curvature keeps that within 1e-3 of the trim, tests/test_energy.py).
SCHEDULE_STEP_MPS = 0.5


def shaft_power_w(
    speed_mps: ArrayLike,
    p0_w: ArrayLike,
    pi_w: ArrayLike,
    u_tip_mps: ArrayLike,
    v0_mps: ArrayLike,
    parasite_coeff_w_per_mps3: ArrayLike,
    rotor_speed_ratio: ArrayLike = 1.0,
) -> NDArray[np.float64]:
    """Zeng et al. eq. (12) at rotor speed r Ω_h, broadcasting over all arguments.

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
    rotor_speed_ratio
        r = Ω / Ω_h (1: Zeng's constant rotor speed); P0 and U_tip are the hover values.

    Returns
    -------
    Shaft power, W, of the broadcast shape.
    """
    v = np.abs(np.asarray(speed_mps, dtype=np.float64))
    v0 = np.asarray(v0_mps, dtype=np.float64)
    x = v**2 / (2.0 * v0**2)
    # sqrt(1 + x²) − x written as 1 / (sqrt(1 + x²) + x): same value, no cancellation at high V.
    induced_ratio = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
    r = np.asarray(rotor_speed_ratio, dtype=np.float64)
    # P0 r³ (1 + 3 V² / (r U_tip)²) = P0 r (r² + 3 V² / U_tip²): no division by r
    profile = np.asarray(p0_w) * r * (r * r + 3.0 * v**2 / np.asarray(u_tip_mps) ** 2)
    return profile + np.asarray(pi_w) * induced_ratio + np.asarray(parasite_coeff_w_per_mps3) * v**3


class Schedules:
    """Rotor-speed schedules r(V), one per drone, for a vectorised lookup.

    Each schedule is sampled every :data:`SCHEDULE_STEP_MPS` from V = 0 and padded with its
    last entry; :meth:`ratio` interpolates linearly and holds the last entry beyond the table
    (as ``np.interp``).

    Parameters
    ----------
    table
        (n, L) r at V = 0, step, ..., (L − 1) step, one row per drone.
    """

    def __init__(self, table: NDArray[np.float64]) -> None:
        table = np.ascontiguousarray(table, dtype=np.float64)
        n, width = table.shape
        self._last = width - 1
        self._lo = table.ravel()
        # hi − lo per node (the last node's is 0: past the table r is held)
        self._delta = np.diff(table, axis=1, append=table[:, -1:]).ravel()
        self._row = np.arange(n, dtype=np.intp) * width

    def ratio(self, speed_abs_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """r at ``speed_abs_mps`` (..., n) |V|, m/s (the drones along the last axis)."""
        if self._last == 0:
            return np.broadcast_to(self._lo, speed_abs_mps.shape)
        f = speed_abs_mps / SCHEDULE_STEP_MPS
        i0 = np.minimum(f, self._last - 1).astype(np.intp)  # floor: f >= 0
        t = np.minimum(f - i0, 1.0)
        i0 += self._row
        return self._lo[i0] + self._delta[i0] * t


_SCHEDULES: dict[tuple[object, ...], tuple[float, ...]] = {}


def _schedule(af: Airframe) -> tuple[float, ...]:
    """r(V) = Ω(V) / Ω_h of steady level flight at V = 0, step, ... up to the top speed
    (standard air density), solved once per airframe and process (~0.5 ms per speed). The
    table ends at the first speed without a trim (none for the shipped airframes)."""
    key = _trim_key(af)
    if key not in _SCHEDULES:
        top = math.ceil(af.max_speed_mps / SCHEDULE_STEP_MPS)
        w_h = af.hover_rotor_speed_radps
        ratios = [1.0]  # hover, by the definition of ω_h
        for i in range(1, top + 1):
            try:
                ratios.append(level_trim(af, i * SCHEDULE_STEP_MPS).rotor_speed_radps / w_h)
            except ScenarioError:
                break  # no trim from here on (an odd user airframe): hold the last one
        _SCHEDULES[key] = tuple(ratios)
    return _SCHEDULES[key]


def _trim_key(af: Airframe) -> tuple[object, ...]:
    """Everything :func:`level_trim`'s rotor speed depends on (an Airframe holds arrays, so it
    is not itself hashable)."""
    return (
        af.name,
        af.mass_kg,
        af.n_rotors,
        af.kf_n_per_radps2,
        af.rotor_radius_m,
        af.blade_solidity,
        af.drag_coeff_xy_n_per_mps2,
        af.rotor_drag_coeff_kg_per_rad,
        af.max_speed_mps,
    )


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
    #: r(V) = Ω(V) / Ω_h every :data:`SCHEDULE_STEP_MPS` from V = 0; (1.0,): Zeng's constant Ω
    rotor_speed_ratio: tuple[float, ...] = (1.0,)

    @classmethod
    def from_airframe(
        cls,
        af: Airframe,
        *,
        air_density_kgpm3: float = AIR_DENSITY_KGPM3,
        rotor_speed: str = "trimmed",
    ) -> PowerModel:
        """Parameters from an airframe: A = n π R² (all rotors), Ω_h = hover rotor speed, W = m g.

        ``rotor_speed``: "trimmed" (the default) evaluates the profile term at the rotor speed
        of steady level flight; "hover" holds Ω_h, Zeng et al.'s own constant-speed model.
        """
        if rotor_speed not in ("trimmed", "hover"):
            raise ValueError(f"rotor_speed {rotor_speed!r}: use 'trimmed' or 'hover'")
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
            rotor_speed_ratio=_schedule(af) if rotor_speed == "trimmed" else (1.0,),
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
            self.rotor_speed_ratio_at(speed_mps),
        )

    def rotor_speed_ratio_at(self, speed_mps: ArrayLike) -> NDArray[np.float64]:
        """r(V) = Ω(V) / Ω_h at ``speed_mps`` (any shape), from the schedule."""
        v = np.abs(np.asarray(speed_mps, dtype=np.float64))
        return Schedules(np.asarray([self.rotor_speed_ratio])).ratio(v[..., None])[..., 0]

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
            "schedule_step_mps": SCHEDULE_STEP_MPS,
            "rotor_speed_ratio": list(self.rotor_speed_ratio),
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
        # (n, L) rotor-speed schedules, each padded with its last entry (= held) to the longest
        width = max(len(m.rotor_speed_ratio) for m in models) if models else 1
        self._ratio = Schedules(
            np.array(
                [m.rotor_speed_ratio + m.rotor_speed_ratio[-1:] * (width - len(m.rotor_speed_ratio))
                 for m in models],
                dtype=np.float64,
            ).reshape(len(models), width)
        )  # fmt: skip
        # An upper bound on the electrical power at any speed the plant can fly, W: while
        # every drone has the energy for a whole step at this power, no drone can run out
        # within the step, and the per-drone flight-time computation can be skipped.
        grid_v = np.linspace(0.0, 1.0, 257)[:, None] * max_speed_mps[None, :]
        #: (n,) upper bound on the electrical power at any speed in [0, max_speed], W
        self.bound_w = 2.0 * np.max(self._power(grid_v), axis=0) + 1.0
        self._last_speed = np.full(len(models), np.nan)  # NaN == NaN is False: no hit
        self._last_power = self._last_speed

    def electric_power_w(self, speed_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        """Electrical power at ``speed_mps`` (n,) or (k, n), W: shaft power / efficiency.

        An (n,) call with the same speeds as the last one returns the last (read-only) result:
        drones at cruise fly the same speed tick after tick.
        """
        last = self._last_speed
        if speed_mps.ndim == 1 and last.shape == speed_mps.shape and (last == speed_mps).all():
            return self._last_power
        p = self._power(speed_mps)
        if speed_mps.ndim == 1:
            self._last_speed = speed_mps.copy()
            p.flags.writeable = False
            self._last_power = p
        return p

    def _power(self, speed_mps: NDArray[np.float64]) -> NDArray[np.float64]:
        v = np.abs(speed_mps)
        v2 = v**2
        x = v2 / self._two_v0_sq
        induced_ratio = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
        r = self._ratio.ratio(v)
        profile = self._p0_w * r * (r * r + 3.0 * v2 / self._u_tip_sq)
        p = profile + self._pi_w * induced_ratio + self._parasite * v**3
        return p / self._efficiency
