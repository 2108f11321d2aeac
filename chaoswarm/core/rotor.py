"""One rotor's aerodynamics: blade element with momentum-theory inflow, and level-flight trim.

The laws here are plain Python so that both plants use the same source: the grid plant's
power model calls them (through :func:`level_trim`, once per airframe), and the physics plant
compiles them with numba (``sim3d.multirotor`` builds its kernels' copies from this module's
functions, so there is one implementation). Formulas and references: docs/physics.md.

Thrust of a rotor at speed ω (rad/s) in the rotor-frame airspeed (u_xy, u_z), u_z > 0 when
air enters the disc from above (climb):

    T = k0 ω² (1 + 3/2 μ²) − k_λ ω (u_z + v_i),   v_i from Glauert's relation on (u_xy, u_z)

:func:`level_trim` solves steady level flight of a whole airframe from these laws and the
airframe's body drag and H-force: the rotor speed and tilt at which the forces balance, and
the electric power drawn there. A fixed-pitch rotor gains thrust in edgewise flow, so it
turns slower in cruise, and its profile power (∝ ω³) falls (docs/physics.md, "Power curve").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import fsolve

from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, Airframe
from chaoswarm.core.errors import ScenarioError

__all__ = [
    "BLADE_LIFT_SLOPE_PER_RAD",
    "VRS_FIT",
    "LevelTrim",
    "edgewise_thrust_n",
    "heave_damping_n_per_mps",
    "induced_velocity_ratio",
    "level_trim",
    "rotor_inflow_coeffs",
    "rotor_thrust",
]

#: The functions that ``sim3d.multirotor`` compiles, callees before callers, with their numba
#: options (``inline``: the kernels' hot loop).
COMPILED = (
    ("_glauert_ratio", {}),
    ("induced_velocity_ratio", {}),
    ("edgewise_thrust_n", {"inline": "always"}),
    ("_induced_mps", {}),
    ("rotor_thrust", {}),
)


#: Lift-curve slope of the blade sections, /rad, in k_λ = ρ π R³ s a / 4: Leishman's
#: value for a NACA 0012 section (Principles of Helicopter Aerodynamics, ch. 3), below thin
#: aerofoil theory's 2π.
BLADE_LIFT_SLOPE_PER_RAD = 5.73


def rotor_inflow_coeffs(af: Airframe) -> tuple[float, float, float]:
    """One rotor's (k0, k_λ, 2 ρ A) of T = k0 ω² (1 + 3/2 μ²) − k_λ ω (u_z + v_i).

    k_λ = ρ π R³ s a / 4 (blade element, uniform inflow; N·s/m per rad/s), A = π R², and
    k0 = kf + k_λ sqrt(kf / (2 ρ A)) (N/(rad/s)²), so that the static thrust (u = 0,
    v_i = v_h) is the airframe's kf ω² at every ω (docs/physics.md).
    """
    r = af.rotor_radius_m
    two_rho_a = 2.0 * AIR_DENSITY_KGPM3 * math.pi * r * r
    kl = AIR_DENSITY_KGPM3 * math.pi * r**3 * af.blade_solidity * BLADE_LIFT_SLOPE_PER_RAD / 4.0
    k0 = af.kf_n_per_radps2 + kl * math.sqrt(af.kf_n_per_radps2 / two_rho_a)
    return k0, kl, two_rho_a


def heave_damping_n_per_mps(af: Airframe) -> float:
    """Thrust lost per m/s of climb at hover and fixed rotor speed, all rotors, N/(m/s).

    −dT/dV_c = n k_λ ω_h / (2 (1 + K)), K = k_λ ω_h / (4 ρ A v_h): the climb-side
    derivative of the inflow model at hover (by hand; tests/test_rotor_aero.py checks it
    against finite differences). The autopilot's altitude design uses it.
    """
    _k0, kl, two_rho_a = rotor_inflow_coeffs(af)
    w = af.hover_rotor_speed_radps
    vh = math.sqrt(af.kf_n_per_radps2 * w * w / two_rho_a)
    big_k = kl * w / (2.0 * two_rho_a * vh)
    return af.n_rotors * kl * w / (2.0 * (1.0 + big_k))


#: Leishman's empirical fit of the measured axial-descent induced velocity in the vortex-ring
#: and turbulent-wake states, v_i / v_h = κ + k1 x + k2 x² + k3 x³ + k4 x⁴ for
#: −2 <= x = V_c / v_h <= 0 (Principles of Helicopter Aerodynamics, 2nd ed., ch. 2):
#: (κ, k1, k2, k3, k4). Divided by κ here, since κ is applied to the power separately.
VRS_FIT = (1.15, -1.125, -1.372, -1.718, -0.655)


def _glauert_ratio(a: float, c: float) -> float:
    """Root x > 0 of x² (a² + (c + x)²) = 1 for c >= 0 (Newton from the right: the left
    side is convex and increasing there, and x0 = min(1, 1/sqrt(a² + c²)) is above the root)."""
    r = math.sqrt(a * a + c * c)
    x = 1.0 if r <= 1.0 else 1.0 / r
    for _ in range(50):
        s = c + x
        g = x * x * (a * a + s * s) - 1.0
        dg = 2.0 * x * (a * a + s * s) + 2.0 * x * x * s
        dx = g / dg
        x -= dx
        if abs(dx) <= 1e-12 * x:
            break
    return x


def induced_velocity_ratio(a: float, c: float) -> float:
    """Induced velocity over its hover value, v_i / v_h, of a rotor in oblique flow.

    Parameters
    ----------
    a
        In-plane airspeed over v_h, |u_xy| / v_h, >= 0.
    c
        Axial airspeed over v_h, u_z / v_h (> 0 climb: air enters the disc from above).

    Notes
    -----
    c >= 0: Glauert's momentum relation v_i = v_h² / sqrt(u_xy² + (u_z + v_i)²), exact.
    c < 0 (descent), where momentum theory has no valid solution between c = −2 and 0: the
    axial value from Leishman's empirical fit (:data:`VRS_FIT`, /κ) for −2 <= c < 0 and
    the windmill-brake momentum branch −c/2 − sqrt(c²/4 − 1) below −2, times the level
    forward-flight reduction x(a, 0) (a separable approximation, docs/physics.md).
    """
    if c >= 0.0:
        return _glauert_ratio(a, c)
    if c >= -2.0:
        k0, k1, k2, k3, k4 = VRS_FIT
        axial = (k0 + c * (k1 + c * (k2 + c * (k3 + c * k4)))) / k0
    else:
        axial = -0.5 * c - math.sqrt(0.25 * c * c - 1.0)
    # level-flight Glauert in closed form: x² (a² + x²) = 1 → x² = 2 / (a² + sqrt(a⁴ + 4))
    a2 = a * a
    return axial * math.sqrt(2.0 / (a2 + math.sqrt(a2 * a2 + 4.0)))


def edgewise_thrust_n(k0: float, w: float, mu_w2: float) -> float:
    """The edgewise-flow part of the thrust, k0 ω² · 3/2 μ² = 3/2 k0 u_xy²/R², N, with
    ``mu_w2`` = (μ ω)² = u_xy²/R² (1/s²) and μ capped at 1/2 (the expansion's range)."""
    return 1.5 * k0 * min(mu_w2, 0.25 * w * w)


def _induced_mps(t: float, uxy: float, uz: float, two_rho_a: float) -> float:
    """Momentum-theory induced velocity (m/s) of a rotor of thrust ``t`` (N) in the airspeed
    (``uxy``, ``uz``) m/s, 2 ρ A = ``two_rho_a``: v_h x(u_xy/v_h, u_z/v_h), 0 for t <= 0."""
    if t <= 0.0:
        return 0.0
    vh = math.sqrt(t / two_rho_a)
    return vh * induced_velocity_ratio(uxy / vh, uz / vh)


def rotor_thrust(
    base: float, klw: float, uxy: float, uz: float, two_rho_a: float, v0: float
) -> tuple[float, float]:
    """Blade-element thrust with momentum-theory inflow: the root T of
    T = base − klw (u_z + v_i(T)) and its induced velocity v_i (N, m/s).

    ``base`` = k0 ω² (1 + 3/2 μ²) and ``klw`` = k_λ ω (N, N·s/m) of the rotor, (``uxy``,
    ``uz``) its airspeed (m/s, u_z > 0 climbing), ``two_rho_a`` = 2 ρ π R², ``v0`` a start
    for v_i (the last solution; <= 0: none). For u_z >= 0 (Glauert's relation, exact):
    Newton on g(v) = 2ρA v sqrt(u_xy² + (u_z + v)²) − (base − klw (u_z + v)), increasing
    and convex in v > 0, to 1e-12 in v. For u_z < 0 (the empirical vortex-ring branch of
    :func:`induced_velocity_ratio`): the secant method on T − F(T), to 1e-10 in T. A rotor
    whose blade-element thrust at v_i = 0 is not positive (a fast climb) gets that thrust
    and v_i = 0.
    """
    t_free = base - klw * uz  # the thrust at v_i = 0
    if uz >= 0.0:
        if t_free <= 0.0:
            return t_free, 0.0
        v = v0 if v0 > 0.0 else math.sqrt(t_free / two_rho_a)
        for _ in range(60):
            s = uz + v
            r = math.sqrt(uxy * uxy + s * s)
            g = two_rho_a * v * r - (t_free - klw * v)
            dv = g / (two_rho_a * (r + v * s / r) + klw)
            v_new = v - dv
            v = v_new if v_new > 0.0 else 0.5 * v
            if abs(dv) <= 1e-12 * v:
                break
        return t_free - klw * v, v
    ta = t_free - klw * v0 if v0 > 0.0 else base
    va = _induced_mps(ta, uxy, uz, two_rho_a)
    ha = ta - (t_free - klw * va)
    if abs(ha) <= 1e-10 * max(abs(ta), 1e-12):  # the warm start is the root
        return ta, va
    tb = ta - ha  # one fixed-point step
    for _ in range(40):
        vb = _induced_mps(tb, uxy, uz, two_rho_a)
        hb = tb - (t_free - klw * vb)
        if abs(hb) <= 1e-10 * max(abs(tb), 1e-12) or hb == ha:
            return tb, vb
        tc = tb - hb * (tb - ta) / (hb - ha)
        ta, ha, tb = tb, hb, tc
    return tb, _induced_mps(tb, uxy, uz, two_rho_a)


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
