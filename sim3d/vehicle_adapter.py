"""The one place an airframe (chaoswarm) becomes the autopilot's view of a vehicle.

:mod:`autopilot` imports neither chaoswarm nor pybullet, so it cannot take an
:class:`chaoswarm.core.airframes.Airframe`; this adapter converts, and turns the autopilot's
:class:`~autopilot.vehicle.VehicleParamsError` into the project's
:class:`~chaoswarm.core.errors.ScenarioError` (key, value, allowed; the URDF named as the file).
"""

from __future__ import annotations

from autopilot.vehicle import VehicleParams, VehicleParamsError
from chaoswarm.core.airframes import G_MPS2, Airframe
from chaoswarm.core.errors import ScenarioError

__all__ = ["vehicle_params"]


def vehicle_params(af: Airframe) -> VehicleParams:
    """The autopilot's :class:`~autopilot.vehicle.VehicleParams` of airframe ``af``.

    Every field is copied by name (mass, inertia, rotor layout and spins, kf, km, motor
    lag, rotor speed limits, tilt and speed limits, body drag); gravity is
    :data:`chaoswarm.core.airframes.G_MPS2`, the constant the physics uses.

    Raises
    ------
    ScenarioError
        When the autopilot rejects a value (e.g. fewer than four rotors); the key is
        ``vehicle.<field>`` and the file is the airframe's URDF.
    """
    try:
        return VehicleParams(
            mass_kg=af.mass_kg,
            inertia_kgm2=af.inertia_kgm2,
            rotor_pos_m=af.rotor_pos_m,
            rotor_spin=af.rotor_spin,
            kf_n_per_radps2=af.kf_n_per_radps2,
            km_nm_per_radps2=af.km_nm_per_radps2,
            motor_tau_s=af.motor_tau_s,
            max_rotor_speed_radps=af.max_rotor_speed_radps,
            min_rotor_speed_radps=af.min_rotor_speed_radps,
            max_tilt_rad=af.max_tilt_rad,
            max_speed_mps=af.max_speed_mps,
            drag_coeff_xy_n_per_mps2=af.drag_coeff_xy_n_per_mps2,
            drag_coeff_z_n_per_mps2=af.drag_coeff_z_n_per_mps2,
            gravity_mps2=G_MPS2,
        )
    except VehicleParamsError as exc:
        raise ScenarioError(
            f"vehicle.{exc.key}", exc.value, exc.allowed, file=str(af.urdf_path)
        ) from None
