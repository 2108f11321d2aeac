"""Step accuracy of the physics plant against the rigid-body analytic solution (issue #12 item 4).

Two open-loop manoeuvres of one Matrice 300 at 30 m, rotors started at their commanded speeds
(no motor-lag transient), at each physics rate:

* **roll**: rotors on the left (+y) at 1.02 ω_h, on the right at 0.98 ω_h for 0.2 s. Constant
  body torque τ_x = Σ y_i kf ω_i², so p(t) = τ_x t / I_xx and φ(t) = τ_x t² / (2 I_xx)
  (rotation about one principal axis: no gyroscopic coupling);
* **climb**: all rotors at sqrt(1.05) ω_h (thrust 1.05 W) for 1 s. With the vertical drag
  m dv/dt = 0.05 W − c_z v², v(t) = v_t tanh(a t / v_t), z(t) = (v_t² / a) ln cosh(a t / v_t),
  a = 0.05 g, v_t = sqrt(0.05 W / c_z).

Prints JSON rows {physics_hz, roll_rate_err, roll_angle_err, climb_err} (relative errors).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from chaoswarm.core.airframes import G_MPS2, load_airframe
from sim3d.multirotor import MultirotorSwarm
from sim3d.world import World


def roll_step(physics_hz: int, model: str = "matrice300") -> tuple[float, float, float, float]:
    """(flown p, analytic p, flown φ, analytic φ) after 0.2 s of the +2 % differential."""
    af = load_airframe(model)
    w_h = af.hover_rotor_speed_radps
    left = np.asarray(af.rotor_pos_m)[:, 1] > 0
    cmd = np.where(left, 1.02 * w_h, 0.98 * w_h)[None, :]
    with World(physics_hz) as w:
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


def climb_step(physics_hz: int, model: str = "matrice300") -> tuple[float, float]:
    """(flown Δz, analytic Δz) after 1 s at 1.05 W thrust."""
    af = load_airframe(model)
    cmd = np.full((1, af.n_rotors), math.sqrt(1.05) * af.hover_rotor_speed_radps)
    with World(physics_hz) as w:
        s = MultirotorSwarm(w, [af], [[0.0, 0.0, 30.0]], initial_rotor_speed_radps=cmd)
        s.step(cmd, None, physics_hz)
        dz = s.state().pos_m[0, 2] - 30.0
    a = 0.05 * G_MPS2
    vt = math.sqrt(0.05 * af.weight_n / af.drag_coeff_z_n_per_mps2)
    return dz, vt * vt / a * math.log(math.cosh(a * 1.0 / vt))


def main() -> int:
    rows = []
    for hz in (240, 480, 960):
        p, p_ref, phi, phi_ref = roll_step(hz)
        dz, dz_ref = climb_step(hz)
        rows.append(
            {
                "physics_hz": hz,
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
