"""The physics stage's configuration sections, validated on construction.

``[physics]``, ``[wind]``, ``[gnss]``, ``[link]``, ``[autopilot]`` and ``[[faults]]`` of a
scenario (:mod:`chaoswarm.mission.scenario` reads the TOML) are built into these frozen
dataclasses. They live in ``core`` because both the scenario schema and the physics plant
(``sim3d``, which may import ``chaoswarm.core`` only) need them. A bad value raises
:class:`~chaoswarm.core.errors.ScenarioError` naming the key, the value and what is allowed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

from chaoswarm.core import limits as L
from chaoswarm.core.errors import ScenarioError


class WindModel(StrEnum):
    NONE = "none"
    CONSTANT = "constant"
    GUST = "gust"
    DRYDEN = "dryden"


class GnssPreset(StrEnum):
    CONSUMER = "consumer"
    RTK = "rtk"
    PERFECT = "perfect"


class FaultKind(StrEnum):
    DRONE_LOSS = "drone_loss"
    GNSS_DROPOUT = "gnss_dropout"
    LINK_BLACKOUT = "link_blackout"


# --- validation helpers -------------------------------------------------------------------------


def _finite(
    key: str, v: float, *, lo: float | None = None, hi: float | None = None, strict_lo: bool = False
) -> None:
    L.check_range(key, v, lo, hi, strict_lo=strict_lo)


def _positive(key: str, v: float, hi: float | None = None) -> None:
    _finite(key, v, lo=0.0, hi=hi, strict_lo=True)


def _nonneg(key: str, v: float, hi: float | None = None) -> None:
    _finite(key, v, lo=0.0, hi=hi)


@dataclass(frozen=True, slots=True)
class PhysicsConfig:
    physics_hz: int = 240
    autopilot_hz: int = 48
    altitude_m: float = 30.0
    ground_effect: bool = False
    obstacle_height_m: float = 60.0
    #: each drone's true mass, drag coefficients and rotor kf, km are drawn uniformly within
    #: ± this fraction of the airframe's nominal values (stream ``MISMATCH``); the autopilot,
    #: its gain design and the wind estimator know only the nominal ones (docs/sitl.md)
    model_mismatch: float = 0.1
    #: PyBullet integrator sub-steps per physics step (forces held over them); 2 keeps the
    #: attitude step error under 2 % at 240 Hz (docs/physics.md)
    substeps: int = 2

    def __post_init__(self) -> None:
        if not 1 <= self.physics_hz <= L.MAX_PHYSICS_HZ:
            raise ScenarioError(
                "physics_hz", self.physics_hz, f"an integer in [1, {L.MAX_PHYSICS_HZ}]"
            )
        if isinstance(self.substeps, bool) or not 1 <= self.substeps <= L.MAX_SUBSTEPS:
            raise ScenarioError("substeps", self.substeps, f"an integer in [1, {L.MAX_SUBSTEPS}]")
        if self.autopilot_hz < 1 or self.physics_hz % self.autopilot_hz:
            raise ScenarioError(
                "autopilot_hz",
                self.autopilot_hz,
                f"an integer divisor of physics_hz = {self.physics_hz}",
            )
        _positive("altitude_m", self.altitude_m, L.MAX_ALTITUDE_M)
        _positive("obstacle_height_m", self.obstacle_height_m, L.MAX_ALTITUDE_M)
        _nonneg("model_mismatch", self.model_mismatch, L.MAX_MODEL_MISMATCH)


@dataclass(frozen=True, slots=True)
class WindConfig:
    model: WindModel = WindModel.NONE
    speed_mps: float = 0.0  #: mean wind speed (at 6.1 m for Dryden's W20)
    from_deg: float = 0.0  #: compass bearing the wind blows FROM, degrees
    gust_amplitude_mps: float = 5.0
    gust_length_m: float = 50.0
    gust_start_s: float = 5.0
    turbulence_airspeed_mps: float = 12.0  #: Dryden's nominal airspeed V
    shear_exponent: float = 0.0  #: power-law shear α; 0 = off
    shear_ref_height_m: float = 10.0

    def __post_init__(self) -> None:
        _nonneg("speed_mps", self.speed_mps, L.MAX_WIND_MPS)
        _finite("from_deg", self.from_deg, lo=-L.MAX_ANGLE_DEG, hi=L.MAX_ANGLE_DEG)
        _nonneg("gust_amplitude_mps", self.gust_amplitude_mps, L.MAX_WIND_MPS)
        _positive("gust_length_m", self.gust_length_m, L.MAX_DISTANCE_M)
        _nonneg("gust_start_s", self.gust_start_s, L.MAX_DURATION_S)
        _positive("turbulence_airspeed_mps", self.turbulence_airspeed_mps, L.MAX_SPEED_MPS)
        _finite("shear_exponent", self.shear_exponent, lo=0.0, hi=1.0)
        _positive("shear_ref_height_m", self.shear_ref_height_m, L.MAX_ALTITUDE_M)
        if self.model is WindModel.GUST and self.speed_mps == 0.0:
            # the 1 − cos gust travels with the mean wind: without one it has no front
            raise ScenarioError("speed_mps", self.speed_mps, 'a number > 0 with model = "gust"')


@dataclass(frozen=True, slots=True)
class GnssConfig:
    preset: GnssPreset = GnssPreset.CONSUMER
    sigma_m: float | None = None
    rate_hz: float | None = None
    lag_s: float | None = None
    bias_tau_s: float | None = None

    def __post_init__(self) -> None:
        if self.sigma_m is not None:
            _nonneg("sigma_m", self.sigma_m, L.MAX_GNSS_SIGMA_M)
        if self.rate_hz is not None:
            _finite("rate_hz", self.rate_hz, lo=L.MIN_GNSS_RATE_HZ, hi=L.MAX_GNSS_RATE_HZ)
        if self.lag_s is not None:
            _nonneg("lag_s", self.lag_s, L.MAX_LATENCY_S)
        if self.bias_tau_s is not None:
            _positive("bias_tau_s", self.bias_tau_s, L.MAX_TIME_CONSTANT_S)


@dataclass(frozen=True, slots=True)
class LinkConfig:
    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def __post_init__(self) -> None:
        _nonneg("latency_s", self.latency_s, L.MAX_LATENCY_S)
        _nonneg("jitter_s", self.jitter_s, L.MAX_LATENCY_S)
        _finite("loss", self.loss, lo=0.0, hi=1.0)
        if self.loss >= 1.0:
            raise ScenarioError("loss", self.loss, "a probability in [0, 1)")


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    crab_compensation: bool = True
    #: onboard collision prevention: cap the approach speed toward each obstacle to what the
    #: drone can still stop from (like PX4's collision prevention); see docs/sitl.md
    obstacle_guard: bool = True
    #: keep the drones inside Ω (and out of holes) by capping the approach speed to the
    #: boundary, with a margin of 2 m + 3σ of the navigation error; see docs/sitl.md
    geofence: bool = True
    #: onboard drone-drone collision prevention: cap the approach speed toward each other
    #: drone (its relayed telemetry, a moving disc) to the braking speed; on by default like
    #: the other guards (false: the engine's separation alone, as in the paper); docs/sitl.md
    neighbour_guard: bool = True


def _check_window(from_s: float, to_s: float) -> None:
    _nonneg("from_s", from_s)
    _nonneg("to_s", to_s)
    if to_s <= from_s:
        raise ScenarioError("to_s", to_s, f"a time > from_s = {from_s:g}")


def _check_drone(drone: int) -> None:
    if drone < 0:
        raise ScenarioError("drone", drone, "a drone index >= 0")


@dataclass(frozen=True, slots=True)
class DroneLoss:
    """``kind = "drone_loss"``: drone ``drone`` is switched off at ``at_s``."""

    drone: int
    at_s: float
    kind: FaultKind = field(default=FaultKind.DRONE_LOSS, init=False)

    def __post_init__(self) -> None:
        _check_drone(self.drone)
        _nonneg("at_s", self.at_s)


@dataclass(frozen=True, slots=True)
class GnssDropout:
    """``kind = "gnss_dropout"``: drone ``drone``'s receiver gives no fix in [from_s, to_s)."""

    drone: int
    from_s: float
    to_s: float
    kind: FaultKind = field(default=FaultKind.GNSS_DROPOUT, init=False)

    def __post_init__(self) -> None:
        _check_drone(self.drone)
        _check_window(self.from_s, self.to_s)


@dataclass(frozen=True, slots=True)
class LinkBlackout:
    """``kind = "link_blackout"``: every packet sent in [from_s, to_s) is lost."""

    from_s: float
    to_s: float
    kind: FaultKind = field(default=FaultKind.LINK_BLACKOUT, init=False)

    def __post_init__(self) -> None:
        _check_window(self.from_s, self.to_s)


#: One ``[[faults]]`` table: one type per kind.
FaultConfig = DroneLoss | GnssDropout | LinkBlackout


def check_fault_drones(faults: Sequence[FaultConfig], n: int) -> None:
    """Refuse a fault that names a drone of a fleet of ``n`` that does not exist."""
    for i, f in enumerate(faults):
        drone = getattr(f, "drone", None)  # a link blackout names no drone
        if drone is not None and drone >= n:
            raise ScenarioError(f"faults[{i}].drone", drone, f"a drone index in 0..{n - 1}")


#: The type each ``kind`` builds.
FAULT_TYPES: dict[FaultKind, type[DroneLoss] | type[GnssDropout] | type[LinkBlackout]] = {
    FaultKind.DRONE_LOSS: DroneLoss,
    FaultKind.GNSS_DROPOUT: GnssDropout,
    FaultKind.LINK_BLACKOUT: LinkBlackout,
}
