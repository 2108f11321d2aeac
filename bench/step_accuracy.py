"""Step accuracy of the physics plant against the rigid-body analytic solution (issue #12 item 4).

Two open-loop manoeuvres of one Matrice 300 at 30 m, rotors started at their commanded speeds
(no motor-lag transient), at each physics rate:

* **roll**: rotors on the left (+y) at 1.02 ω_h, on the right at 0.98 ω_h for 0.2 s. Constant
  body torque τ_x = Σ y_i kf ω_i², so p(t) = τ_x t / I_xx and φ(t) = τ_x t² / (2 I_xx)
  (rotation about one principal axis: no gyroscopic coupling);
* **climb**: all rotors at sqrt(1.05) ω_h (static thrust 1.05 W) for 1 s. The thrust falls
  with the climb rate (blade element with momentum inflow, the closed-form axial root T(ω, v)
  of docs/physics.md), so m dv/dt = n T(ω, v) − W − c_z v², integrated by scipy's DOP853 to
  1e-12 (an independent integrator of the same equations).

Prints JSON rows {physics_hz, substeps, roll_rate_err, roll_angle_err, climb_err} (relative
errors), for physics_hz 240, 480, 960 with 1 and 2 integrator sub-steps.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
from scipy.integrate import solve_ivp

from chaoswarm.core.airframes import load_airframe
from sim3d.multirotor import MultirotorSwarm, rotor_inflow_coeffs
from sim3d.world import World


def roll_step(
    physics_hz: int, model: str = "matrice300", substeps: int = 1
) -> tuple[float, float, float, float]:
    """(flown p, analytic p, flown φ, analytic φ) after 0.2 s of the +2 % differential."""
    af = load_airframe(model)
    w_h = af.hover_rotor_speed_radps
    left = np.asarray(af.rotor_pos_m)[:, 1] > 0
    cmd = np.where(left, 1.02 * w_h, 0.98 * w_h)[None, :]
    with World(physics_hz, substeps=substeps) as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]], initial_rotor_speed_radps=cmd)
        steps = round(0.2 * physics_hz)
        s.step(cmd, None, steps)
        st = s.state()
        q = st.quat_xyzw[0]
        phi = math.atan2(2 * (q[3] * q[0] + q[1] * q[2]), 1 - 2 * (q[0] ** 2 + q[1] ** 2))
        rate = st.omega_body_radps[0, 0]
    tau = float(np.sum(np.asarray(af.rotor_pos_m)[:, 1] * af.kf_n_per_radps2 * cmd[0] ** 2))
    alpha = tau / af.inertia_kgm2[0, 0]
    t = 0.2
    return rate, alpha * t, phi, 0.5 * alpha * t * t


def axial_thrust_n(model: str, w_radps: float, vc_mps: float) -> float:
    """One rotor's thrust at speed ω in axial climb V_c >= 0: with s = V_c + v_i,
    2ρA (s − V_c) s = k0 ω² − k_λ ω s (docs/physics.md), solved for s by hand."""
    k0, kl, a2 = rotor_inflow_coeffs(load_airframe(model))
    b = kl * w_radps - a2 * vc_mps
    s = (-b + math.sqrt(b * b + 4.0 * a2 * k0 * w_radps**2)) / (2.0 * a2)
    return k0 * w_radps**2 - kl * w_radps * s


def climb_step(
    physics_hz: int, model: str = "matrice300", substeps: int = 1
) -> tuple[float, float]:
    """(flown Δz, analytic Δz) after 1 s at 1.05 W thrust."""
    af = load_airframe(model)
    cmd = np.full((1, af.n_rotors), math.sqrt(1.05) * af.hover_rotor_speed_radps)
    with World(physics_hz, substeps=substeps) as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]], initial_rotor_speed_radps=cmd)
        s.step(cmd, None, physics_hz)
        dz = s.state().pos_m[0, 2] - 30.0
    w_r, n, m, cz = float(cmd[0, 0]), af.n_rotors, af.mass_kg, af.drag_coeff_z_n_per_mps2

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        v = y[1]
        return [v, (n * axial_thrust_n(model, w_r, v) - af.weight_n - cz * v * abs(v)) / m]

    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12)
    return dz, float(sol.y[0, -1])


def main() -> int:
    rows = []
    for hz, sub in ((240, 1), (240, 2), (480, 1), (480, 2), (960, 1), (960, 2)):
        p, p_ref, phi, phi_ref = roll_step(hz, substeps=sub)
        dz, dz_ref = climb_step(hz, substeps=sub)
        rows.append(
            {
                "physics_hz": hz, "substeps": sub,
                "roll_rate_radps": p, "roll_rate_ref": p_ref, "roll_rate_err": p / p_ref - 1,
                "roll_angle_rad": phi, "roll_angle_ref": phi_ref,
                "roll_angle_err": phi / phi_ref - 1,
                "climb_m": dz, "climb_ref_m": dz_ref, "climb_err": dz / dz_ref - 1,
            }
        )  # fmt: skip
    json.dump(rows, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
