"""What the autopilot needs to know about an airframe, and nothing more.

:class:`VehicleParams` is the autopilot's own view of a multirotor. It is deliberately
independent of :mod:`chaoswarm.core.airframes` (the autopilot package must not import
chaoswarm); :mod:`sim3d` builds it from an ``Airframe`` with
:meth:`VehicleParams.from_airframe`, which reads attributes *by name* (duck typing), so
no import is needed in either direction.

Frames: body FLU (x forward, y left, z up), world ENU. Rotor ``spin`` is +1 for a rotor
turning counter-clockwise seen from above; its reaction torque on the body about +z is
``-spin * km * omega**2`` and its thrust ``kf * omega**2`` acts along body +z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

G_MPS2 = 9.80665  #: standard gravity, the same value as chaoswarm.core.airframes.G_MPS2


class VehicleParamsError(ValueError):
    """A :class:`VehicleParams` field is invalid; the message names the field.

    The autopilot cannot import ``chaoswarm.core.errors.ScenarioError``; callers that load
    airframes from user files may re-raise this as a ScenarioError using ``key``,
    ``value`` and ``allowed``.
    """

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        super().__init__(f"vehicle.{key} = {shown}: expected {allowed}")

    def __reduce__(self):  # picklable across process pools
        return (VehicleParamsError, (self.key, self.value, self.allowed))


def _positive(key: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise VehicleParamsError(key, value, "a finite number > 0")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)  # holds arrays: == would be ambiguous
class VehicleParams:
    """Rigid-body, rotor and limit parameters of one multirotor airframe.

    Parameters
    ----------
    mass_kg
        Take-off mass, kg.
    inertia_kgm2
        Inertia tensor about the centre of mass in the body FLU frame, kg·m², shape (3, 3)
        (a length-3 diagonal is accepted and expanded).
    rotor_pos_m
        Rotor hub positions in the body FLU frame, m, shape (k, 3).
    rotor_spin
        +1 (CCW seen from above) or -1 per rotor, shape (k,).
    kf_n_per_radps2
        Thrust coefficient, T = kf ω², N/(rad/s)².
    km_nm_per_radps2
        Drag-torque coefficient, Q = km ω², N·m/(rad/s)².
    motor_tau_s
        First-order motor (rotor speed) time constant, s.
    max_rotor_speed_radps, min_rotor_speed_radps
        Rotor speed limits (idle speed as the minimum), rad/s.
    max_tilt_rad
        Largest tilt of the thrust axis from vertical the autopilot may command, rad.
    max_speed_mps
        Top horizontal speed, m/s (ground-speed commands are clipped to it).
    drag_coeff_xy_n_per_mps2, drag_coeff_z_n_per_mps2
        Quadratic body drag F = -c |v_air| v_air, N/(m/s)²; used only as feed-forward and
        by the wind estimator's air-velocity model. 0 disables both.
    gravity_mps2
        Gravitational acceleration, m/s².
    heave_damping_n_per_mps
        Thrust lost per m/s of climb at hover and fixed rotor speed (the rotors' inflow
        damping), N/(m/s): the altitude loop's design model. 0 = none.
    """

    mass_kg: float
    inertia_kgm2: NDArray[np.float64]
    rotor_pos_m: NDArray[np.float64]
    rotor_spin: NDArray[np.float64]
    kf_n_per_radps2: float
    km_nm_per_radps2: float
    motor_tau_s: float
    max_rotor_speed_radps: float
    min_rotor_speed_radps: float
    max_tilt_rad: float
    max_speed_mps: float
    drag_coeff_xy_n_per_mps2: float = 0.0
    drag_coeff_z_n_per_mps2: float = 0.0
    gravity_mps2: float = G_MPS2
    heave_damping_n_per_mps: float = 0.0

    def __post_init__(self) -> None:
        for key in (
            "mass_kg",
            "kf_n_per_radps2",
            "km_nm_per_radps2",
            "motor_tau_s",
            "max_rotor_speed_radps",
            "max_speed_mps",
            "gravity_mps2",
        ):
            _positive(key, float(getattr(self, key)))
        if not (
            math.isfinite(self.min_rotor_speed_radps)
            and 0.0 <= self.min_rotor_speed_radps < self.max_rotor_speed_radps
        ):
            raise VehicleParamsError(
                "min_rotor_speed_radps", self.min_rotor_speed_radps, "in [0, max_rotor_speed_radps)"
            )
        if not 0.0 < self.max_tilt_rad < math.pi / 2:
            raise VehicleParamsError("max_tilt_rad", self.max_tilt_rad, "in (0, pi/2)")
        for key in (
            "drag_coeff_xy_n_per_mps2",
            "drag_coeff_z_n_per_mps2",
            "heave_damping_n_per_mps",
        ):
            value = float(getattr(self, key))
            if not (math.isfinite(value) and value >= 0.0):
                raise VehicleParamsError(key, value, "a finite number >= 0")

        inertia = np.array(self.inertia_kgm2, dtype=np.float64)
        if inertia.shape == (3,):
            inertia = np.diag(inertia)
        if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T, rtol=1e-9, atol=0.0):
            raise VehicleParamsError("inertia_kgm2", self.inertia_kgm2, "a symmetric (3, 3) tensor")
        if not np.all(np.linalg.eigvalsh(inertia) > 0.0):
            raise VehicleParamsError(
                "inertia_kgm2", self.inertia_kgm2, "a positive-definite tensor"
            )
        pos = np.array(self.rotor_pos_m, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 4 or not np.isfinite(pos).all():
            raise VehicleParamsError(
                "rotor_pos_m", self.rotor_pos_m, "a finite (k, 3) array, k >= 4"
            )
        spin = np.array(self.rotor_spin, dtype=np.float64)
        if spin.shape != (pos.shape[0],) or not np.all(np.abs(spin) == 1.0):
            raise VehicleParamsError(
                "rotor_spin", self.rotor_spin, f"{pos.shape[0]} values of +1/-1"
            )
        for arr in (inertia, pos, spin):
            arr.setflags(write=False)
        # frozen dataclass: assign the normalised, read-only copies through object.__setattr__
        object.__setattr__(self, "inertia_kgm2", inertia)
        object.__setattr__(self, "rotor_pos_m", pos)
        object.__setattr__(self, "rotor_spin", spin)

    # ----------------------------------------------------------------- derived figures
    @property
    def n_rotors(self) -> int:
        """Number of rotors k."""
        return int(self.rotor_pos_m.shape[0])

    @property
    def weight_n(self) -> float:
        """m g, N."""
        return self.mass_kg * self.gravity_mps2

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust with every rotor at its top speed, N."""
        return self.n_rotors * self.kf_n_per_radps2 * self.max_rotor_speed_radps**2

    @property
    def min_thrust_n(self) -> float:
        """Collective thrust with every rotor at idle, N."""
        return self.n_rotors * self.kf_n_per_radps2 * self.min_rotor_speed_radps**2

    @property
    def thrust_to_weight(self) -> float:
        """max_thrust / weight."""
        return self.max_thrust_n / self.weight_n

    @property
    def hover_rotor_speed_radps(self) -> float:
        """Equal rotor speed that carries the weight, sqrt(m g / (k kf)), rad/s."""
        return math.sqrt(self.weight_n / (self.n_rotors * self.kf_n_per_radps2))

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_airframe(cls, airframe: Any) -> VehicleParams:
        """Build from any object exposing the airframe-contract attribute names.

        ``chaoswarm.core.airframes.Airframe`` qualifies; attributes are read by name, so this
        module does not import chaoswarm. Missing drag coefficients default to 0.

        Raises
        ------
        VehicleParamsError
            When a required attribute is missing or invalid.
        """
        required = (
            "mass_kg",
            "inertia_kgm2",
            "rotor_pos_m",
            "rotor_spin",
            "kf_n_per_radps2",
            "km_nm_per_radps2",
            "motor_tau_s",
            "max_rotor_speed_radps",
            "min_rotor_speed_radps",
            "max_tilt_rad",
            "max_speed_mps",
        )
        values: dict[str, Any] = {}
        for key in required:
            if not hasattr(airframe, key):
                raise VehicleParamsError(key, None, f"an attribute of {type(airframe).__name__}")
            values[key] = getattr(airframe, key)
        for key in ("drag_coeff_xy_n_per_mps2", "drag_coeff_z_n_per_mps2"):
            values[key] = float(getattr(airframe, key, 0.0))
        return cls(**values)
