"""Cascaded multirotor autopilot: PID cascade, mixer, python-control gain design, filterpy wind estimator.

Named ``autopilot`` and not ``control`` because python-control imports as ``control``;
a top-level folder of that name would shadow it. Imports neither pybullet nor chaoswarm.

Typical use (one cascade per airframe type; drones of that type are vectorised)::

    vehicle = VehicleParams.from_airframe(airframe)          # duck-typed, by attribute name
    gains = design_gains(vehicle, autopilot_hz=48.0)         # verified margins or DesignError
    cascade = Cascade.build(vehicle, gains, CascadeConfig())
    state = cascade.initial_state(est)
    out, state = cascade.step(state, est, cmd, wind.estimate_mps, 1 / 48)   # out.rotor_speed_radps (n, k)

See docs/autopilot.md for the cascade, the design procedure and the estimator.
"""

from autopilot.cascade import (
    Cascade,
    CascadeCommand,
    CascadeConfig,
    CascadeOutput,
    CascadeRunner,
    CascadeState,
    EstimatedState,
    YawMode,
    crab_compensate,
    quat_xyzw_to_rotmat,
    world_to_body,
)
from autopilot.design import (
    DesignError,
    DesignSpec,
    GainSet,
    LoopMargins,
    PidGains,
    PredictedResponse,
    design_gains,
    predicted_altitude_step,
    predicted_velocity_step,
)
from autopilot.mixer import Mixer, MixerOutput
from autopilot.vehicle import G_MPS2, VehicleParams, VehicleParamsError
from autopilot.wind_estimator import Backend, WindEstimator, air_velocity_from_thrust

__all__ = [
    "G_MPS2",
    "Backend",
    "Cascade",
    "CascadeCommand",
    "CascadeConfig",
    "CascadeOutput",
    "CascadeRunner",
    "CascadeState",
    "DesignError",
    "DesignSpec",
    "EstimatedState",
    "GainSet",
    "LoopMargins",
    "Mixer",
    "MixerOutput",
    "PidGains",
    "PredictedResponse",
    "VehicleParams",
    "VehicleParamsError",
    "WindEstimator",
    "YawMode",
    "air_velocity_from_thrust",
    "crab_compensate",
    "design_gains",
    "predicted_altitude_step",
    "predicted_velocity_step",
    "quat_xyzw_to_rotmat",
    "world_to_body",
]
