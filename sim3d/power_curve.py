"""Power against airspeed in calm, steady, level flight on the physics plant.

One drone of the airframe flies the autopilot cascade in PyBullet (still air, perfect
navigation) at each airspeed in turn: it starts in hover trim at 20 m, is commanded to fly
east at the speed while holding the altitude, and the electric power is averaged over a
window after it has settled. ``chaoswarm power-curve`` (chaoswarm/app/commands/physics.py)
sets the analytic curve the grid plant uses beside it (sim3d may not import the plants).

Choices (docs/physics.md, "Power curve"):

* settling time ``settle_s + V / accel_mps2`` (the cascade's acceleration is limited, so a
  fast speed takes longer to reach), then an averaging window of ``window_s``;
* the physics power is the mean of the per-tick electric power over the window, the speed
  the mean ground speed there (still air: airspeed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.cascade import Cascade
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.config import GnssPreset
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for

from .flight_test import _PHASES, START_ALT_M, _fly, designed_gains
from .gnss import GnssReceiver
from .gnss import preset as gnss_preset
from .vehicle_adapter import vehicle_params
from .wind import ConstantWind
from .world import check_rates

__all__ = [
    "PowerCurve",
    "default_speeds",
    "power_curve",
    "power_curve_command",
]

SETTLE_S = 4.0  #: settling time at every speed, s
ACCEL_MPS2 = 1.5  #: extra settling time per m/s of target speed is 1 / this, s
WINDOW_S = 4.0  #: averaging window after settling, s


@dataclass(frozen=True, slots=True)
class PowerCurve:
    """Electric power against airspeed, flown on the physics plant."""

    model: str
    speeds_mps: tuple[float, ...]  #: commanded airspeeds, m/s
    flown_mps: tuple[float, ...]  #: mean flown ground speed in the window, m/s
    physics_w: tuple[float, ...]  #: mean electric power of the physics plant, W

    def to_json(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "speeds_mps": list(self.speeds_mps),
            "flown_mps": list(self.flown_mps),
            "physics_w": list(self.physics_w),
        }


def default_speeds(model: str, n: int = 9) -> tuple[float, ...]:
    """``n`` speeds from hover to 0.8 × the airframe's top speed, m/s (rounded to 0.1)."""
    top = 0.8 * load_airframe(model).max_speed_mps
    return tuple(round(float(v), 1) for v in np.linspace(0.0, top, n))


class _Constant:
    """A flight-test schedule that holds one altitude and one east speed."""

    def __init__(self, v_mps: float) -> None:
        self.z0 = START_ALT_M
        self._v = v_mps

    def command(self, t: float) -> tuple[float, float]:
        return self.z0, self._v

    def phases(self) -> dict[str, float]:
        """The phase names a flight-test trace records, all from 0 s (one phase)."""
        return dict.fromkeys(_PHASES, 0.0)


def power_curve(
    model: str,
    speeds_mps: tuple[float, ...] | list[float] | None = None,
    *,
    physics_hz: int = 240,
    autopilot_hz: int = 48,
    settle_s: float = SETTLE_S,
    window_s: float = WINDOW_S,
) -> PowerCurve:
    """Fly ``model`` level at each speed in still air and measure the electric power.

    Parameters
    ----------
    model
        Airframe name.
    speeds_mps
        Airspeeds to fly, m/s, each in [0, max_speed_mps]; default :func:`default_speeds`.
    physics_hz, autopilot_hz
        Rates, Hz (the autopilot rate divides the physics rate).
    settle_s, window_s
        Settling time before (plus V / 1.5 m/s²) and length of the averaging window, s.

    Raises
    ------
    ScenarioError
        Unknown model, a speed outside [0, top speed], a crash.
    """
    check_rates(physics_hz, autopilot_hz)
    af = load_airframe(model)
    speeds = default_speeds(model) if speeds_mps is None else tuple(float(v) for v in speeds_mps)
    if not speeds or not all(math.isfinite(v) and 0.0 <= v <= af.max_speed_mps for v in speeds):
        raise ScenarioError("--speeds-mps", list(speeds), f"speeds in [0, {af.max_speed_mps:g}]")
    if not (settle_s >= 0.0 and window_s > 0.0):
        raise ScenarioError("window_s", window_s, "a settle time >= 0 and a window > 0 s")
    cascade = Cascade.build(vehicle_params(af), designed_gains(model, autopilot_hz))
    flown, physics = [], []
    for v in speeds:
        start = settle_s + v / ACCEL_MPS2
        rx = GnssReceiver(gnss_preset(GnssPreset("perfect")), 1, rng_for(0, Stream.GNSS))
        trace, why, _ = _fly(
            af, cascade, _Constant(v), ConstantWind(0.0, 0.0), rx, physics_hz, autopilot_hz,
            start + window_s,
        )  # fmt: skip
        if why is not None:
            raise ScenarioError("power-curve", v, f"a speed {model} can fly (out: {why.value})")
        sel = trace.t_s >= start
        flown.append(float(np.mean(np.hypot(trace.vel_mps[sel, 0], trace.vel_mps[sel, 1]))))
        physics.append(float(np.mean(trace.power_w[sel])))
    return PowerCurve(
        model=model,
        speeds_mps=speeds,
        flown_mps=tuple(flown),
        physics_w=tuple(physics),
    )


def power_curve_command(
    model: str, speeds_mps: list[float] | None = None, out_dir: Path | None = None
) -> dict[str, Any]:
    """The ``chaoswarm power-curve`` entry point: :func:`power_curve` as a JSON-able dict
    (``out_dir`` is the CLI's; the CLI adds the model curve and writes the figure)."""
    load_airframe(model)  # the loader's ScenarioError for an unknown model, before any work
    return power_curve(model, speeds_mps).to_json()
