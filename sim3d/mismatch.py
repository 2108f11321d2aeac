"""No inverse crime: each drone's true airframe drawn about the nominal one.

``physics.model_mismatch`` = m perturbs each drone's mass (inertia with it), body drag and
rotor kf, km by a factor 1 + U(−m, m) from ``Stream.MISMATCH``. Only the bodies fly the
drawn airframes; the guards, the cascades, their gain design and the wind estimator keep the
nominal ones (docs/sitl.md, "Model mismatch").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.airframes import Airframe
from chaoswarm.core.rng import Stream, rng_for

from .world import p

#: The parameters ``physics.model_mismatch`` perturbs, in the order of the draw's columns:
#: mass (and inertia with it), body drag (xy and z together), rotor thrust kf, rotor torque km.
MISMATCH_PARAMS = ("mass", "drag", "kf", "km")


def draw_true_airframes(
    airframes: Sequence[Airframe], mismatch: float, seed: int
) -> tuple[list[Airframe], NDArray[np.float64]]:
    """Each drone's *true* airframe: nominal mass, drag and kf, km times 1 + U(−m, m).

    The autopilot, its gain design and the wind estimator keep the nominal airframes; only
    the bodies fly these (no inverse crime). One draw of four factors per drone from
    ``Stream.MISMATCH`` (drone i's are always the i-th row, whatever m is).

    Parameters
    ----------
    airframes
        (n) nominal airframes, one per drone.
    mismatch
        The fraction m (``physics.model_mismatch``), in [0, 0.5].
    seed
        The mission seed.

    Returns
    -------
    true_airframes
        (n) airframes with the drawn mass, drag, kf and km (the inertia scaled with the mass).
    factors
        (n, 4) true / nominal for :data:`MISMATCH_PARAMS`, each in [1 − m, 1 + m].
    """
    n = len(airframes)
    u = rng_for(int(seed), Stream.MISMATCH).uniform(-1.0, 1.0, (n, len(MISMATCH_PARAMS)))
    factors = 1.0 + float(mismatch) * u
    out = []
    for af, (f_m, f_d, f_kf, f_km) in zip(airframes, factors, strict=True):
        inertia = np.asarray(af.inertia_kgm2, dtype=np.float64) * f_m
        inertia.setflags(write=False)
        out.append(
            dataclasses.replace(
                af,
                mass_kg=af.mass_kg * f_m,
                inertia_kgm2=inertia,
                drag_coeff_xy_n_per_mps2=af.drag_coeff_xy_n_per_mps2 * f_d,
                drag_coeff_z_n_per_mps2=af.drag_coeff_z_n_per_mps2 * f_d,
                kf_n_per_radps2=af.kf_n_per_radps2 * f_kf,
                km_nm_per_radps2=af.km_nm_per_radps2 * f_km,
            )
        )
    return out, factors


def _set_body_mass(cid: int, body: int, factor: float) -> None:
    """Scale a loaded body's mass and inertia (the URDF's) by ``factor``: PyBullet takes the
    mass from the URDF, not from the Airframe handed to the swarm."""
    info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
    p.changeDynamics(
        body,
        -1,
        mass=float(info[0]) * factor,
        localInertiaDiagonal=[float(v) * factor for v in info[2]],
        physicsClientId=cid,
    )


@dataclass(frozen=True)
class Mismatch:
    """The drawn true airframes of one mission and their factors."""

    fraction: float  #: m, ``physics.model_mismatch``
    true_airframes: tuple[Airframe, ...]  #: (n) what the bodies fly
    factors: NDArray[np.float64]  #: (n, 4) true / nominal, columns :data:`MISMATCH_PARAMS`

    @classmethod
    def draw(cls, airframes: Sequence[Airframe], fraction: float, seed: int) -> Mismatch:
        """The draw for ``airframes`` (n nominal, one per drone) under the mission ``seed``."""
        true, factors = draw_true_airframes(airframes, fraction, seed)
        return cls(float(fraction), tuple(true), factors)

    def apply_body_masses(self, cid: int, body_ids: Sequence[int]) -> None:
        """Give the loaded bodies their true mass (PyBullet reads the URDF's, not ours)."""
        for body, f_m in zip(body_ids, self.factors[:, 0], strict=True):
            if f_m != 1.0:
                _set_body_mass(cid, body, float(f_m))
