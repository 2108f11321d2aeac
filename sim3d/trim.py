"""Steady level flight of one airframe, solved from the plant's own force and power laws.

The physics plant flies the autopilot to reach a trim; this module *solves* it: the rotor
speed ω (all rotors equal) and the nose-down tilt θ at which the thrust of
:func:`sim3d.multirotor.rotor_thrust`, the body drag and the H-forces balance the weight in
still air at airspeed V, and the electric power the plant draws there. It checks the flown
power curve (the cascade, PyBullet and the held block against an algebraic solution of the
same laws), and it says *why* the physics power departs from the grid plant's model: a
fixed-pitch rotor gains thrust in edgewise flow, so it turns slower in cruise, and its
profile power (∝ ω³) falls, which a constant-rotor-speed model (Zeng et al. 2019) cannot
show (docs/physics.md, "Power curve").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import fsolve

from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, Airframe
from chaoswarm.core.errors import ScenarioError

from .multirotor import edgewise_thrust_n, rotor_inflow_coeffs, rotor_thrust

__all__ = ["LevelTrim", "level_trim"]


@dataclass(frozen=True, slots=True)
class LevelTrim:
    """The steady level-flight state of one airframe at one airspeed."""

    speed_mps: float  #: airspeed V, m/s
    rotor_speed_radps: float  #: ω of every rotor, rad/s
    tilt_rad: float  #: nose-down tilt of the thrust axis, rad
    thrust_n: float  #: total rotor thrust, N
    power_w: float  #: electric power, W


def level_trim(af: Airframe, speed_mps: float) -> LevelTrim:
    """Solve steady level flight at ``speed_mps`` (m/s) in still air.

    Body-frame airspeed u = (V cos θ, 0, V sin θ); forces along world x and z:
    T sin θ − c_xy V² − H cos θ = 0 and T cos θ + H sin θ − W = 0, with T = n T_r(ω, u)
    and H = n k_h ω V cos θ. Power: n ((κ v_i + u_z) T_r + P0(ω) (1 + μ²)) / η, the plant's
    formula (sim3d.multirotor). Raises ScenarioError when no trim is found.
    """
    k0, kl, two_rho_a = rotor_inflow_coeffs(af)
    n, r, v = af.n_rotors, af.rotor_radius_m, float(speed_mps)
    kh = af.rotor_drag_coeff_kg_per_rad

    def rotor(w: float, th: float) -> tuple[float, float, float, float]:
        ux, uz = v * math.cos(th), v * math.sin(th)
        base = k0 * w * w + edgewise_thrust_n(k0, w, (ux / r) ** 2)
        t, vi = rotor_thrust(base, kl * w, ux, uz, two_rho_a, 0.0)
        return t, vi, ux, uz

    def residual(x: list[float]) -> list[float]:
        w, th = x
        t = n * rotor(w, th)[0]
        h = n * kh * w * v * math.cos(th)
        drag = af.drag_coeff_xy_n_per_mps2 * v * v
        return [
            (t * math.sin(th) - drag - h * math.cos(th)) / af.weight_n,
            (t * math.cos(th) + h * math.sin(th) - af.weight_n) / af.weight_n,
        ]

    # judged by the residual, not fsolve's flag (near the root the secant's 1e-12 stop
    # leaves fsolve no progress to report)
    w, th = fsolve(residual, [af.hover_rotor_speed_radps, 0.05], xtol=1e-12)
    if not (w > 0 and max(abs(e) for e in residual([w, th])) <= 1e-9):
        raise ScenarioError("speed_mps", speed_mps, f"an airspeed {af.name} can trim at")
    t, vi, ux, uz = rotor(w, th)
    p0 = af.profile_drag_coeff / 8.0 * AIR_DENSITY_KGPM3 * af.blade_solidity * math.pi
    p0 *= r**5 * w**3
    kappa = 1.0 + af.induced_power_factor
    power = n * ((kappa * vi + uz) * t + p0 * (1.0 + (ux / (w * r)) ** 2))
    return LevelTrim(v, float(w), float(th), n * t, float(power / af.powertrain_efficiency))
