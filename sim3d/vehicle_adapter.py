"""The one place an airframe (chaoswarm) becomes the autopilot's view of a vehicle.

:mod:`autopilot` imports neither chaoswarm nor pybullet, so it cannot take an
:class:`chaoswarm.core.airframes.Airframe`; this adapter converts, and turns the autopilot's
:class:`~autopilot.vehicle.VehicleParamsError` into the project's
:class:`~chaoswarm.core.errors.ScenarioError` (key, value, allowed; the URDF named as the file).
"""

from __future__ import annotations

import dataclasses

from autopilot.vehicle import VehicleParams, VehicleParamsError
from chaoswarm.core.airframes import G_MPS2, Airframe
from chaoswarm.core.errors import ScenarioError

from .multirotor import heave_damping_n_per_mps

__all__ = ["vehicle_params"]

#: the VehicleParams fields an Airframe carries under the same name (all but gravity and
#: the heave damping, which the rotor model derives)
_DERIVED = ("gravity_mps2", "heave_damping_n_per_mps")
_COPIED = tuple(f.name for f in dataclasses.fields(VehicleParams) if f.name not in _DERIVED)


def vehicle_params(af: Airframe) -> VehicleParams:
    """The autopilot's :class:`~autopilot.vehicle.VehicleParams` of airframe ``af``.

    Every field is copied by name (mass, inertia, rotor layout and spins, kf, km, motor
    lag, rotor speed limits, tilt and speed limits, body drag); gravity is
    :data:`chaoswarm.core.airframes.G_MPS2`, the constant the physics uses, and the heave
    damping the rotor model's (:func:`sim3d.multirotor.heave_damping_n_per_mps`).

    Raises
    ------
    ScenarioError
        When the autopilot rejects a value (e.g. fewer than four rotors); the key is
        ``vehicle.<field>`` and the file is the airframe's URDF.
    """
    try:
        return VehicleParams(
            **{k: getattr(af, k) for k in _COPIED},
            gravity_mps2=G_MPS2,
            heave_damping_n_per_mps=heave_damping_n_per_mps(af),
        )
    except VehicleParamsError as exc:
        raise ScenarioError(
            f"vehicle.{exc.key}", exc.value, exc.allowed, file=str(af.urdf_path)
        ) from None
