"""Per-drone θ for mode ``adaptive_local``: one parameter vector per drone, vectorised.

The engine accepts either a :class:`~chaoswarm.algorithm.params.Params` (every drone flies
the same θ: modes ``adaptive`` and ``fixed``, whose code path is unchanged) or a
:class:`DroneParams`. Of the ten parameters,

* six act on one drone and are applied per drone: b (its candidates' scores), ξ (its
  cohesion), z (its own stuck test), n_d (its candidate count), s_max (its leash) and
  ψ_max (its turn clamp);
* four tune mechanisms the swarm shares and are reduced to one value, the **mean over
  the drones**: T_v (the one area vector), Δt_c (the one anti-jamming clock), τ (the
  swarm stuck test) and t_r (the broadcast redirect's cooldown). The mean keeps the
  reduction inside Table 2 and eq. (4) (both are convex) and weighs every drone's
  neighbourhood the same.

The attributes have the names of :class:`Params`, so the engine reads both the same way:
a per-drone field is an (n,) array here, a swarm field a float.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.params import Params

_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Params))
_I: dict[str, int] = {name: i for i, name in enumerate(_FIELDS)}

#: Fields applied per drone; the others are swarm-level (their mean over the drones).
PER_DRONE_FIELDS: tuple[str, ...] = ("b", "xi", "z_cells", "n_d", "s_max_cells", "psi_max_rad")
SWARM_FIELDS: tuple[str, ...] = tuple(f for f in _FIELDS if f not in PER_DRONE_FIELDS)


class DroneParams:
    """θ per drone: an (n, 10) array in :class:`Params` field order, internal units.

    Read-only: the array is copied in and write-protected.
    """

    __slots__ = ("_swarm", "values")

    def __init__(self, values: NDArray[np.float64]) -> None:
        v = np.array(values, dtype=np.float64)  # a copy
        if v.ndim != 2 or v.shape[1] != len(_FIELDS) or v.shape[0] < 1:
            raise ValueError(f"per-drone θ must be (n, {len(_FIELDS)}), got {v.shape}")
        v.setflags(write=False)
        self.values = v
        self._swarm = Params.from_array(v.mean(axis=0))

    @classmethod
    def from_params(cls, thetas: Sequence[Params]) -> DroneParams:
        """Stack one :class:`Params` per drone."""
        return cls(np.stack([p.as_array() for p in thetas]))

    @property
    def n(self) -> int:
        """Number of drones."""
        return self.values.shape[0]

    def drone(self, i: int) -> Params:
        """θ of drone ``i``."""
        return Params.from_array(self.values[i])

    def swarm(self) -> Params:
        """The mean θ over the drones (the value of the swarm-level fields)."""
        return self._swarm

    # --- per-drone fields: (n,) arrays ----------------------------------------------------
    @property
    def b(self) -> NDArray[np.float64]:
        return self.values[:, _I["b"]]

    @property
    def xi(self) -> NDArray[np.float64]:
        return self.values[:, _I["xi"]]

    @property
    def z_cells(self) -> NDArray[np.float64]:
        return self.values[:, _I["z_cells"]]

    @property
    def n_d(self) -> NDArray[np.float64]:
        return self.values[:, _I["n_d"]]

    @property
    def s_max_cells(self) -> NDArray[np.float64]:
        return self.values[:, _I["s_max_cells"]]

    @property
    def psi_max_rad(self) -> NDArray[np.float64]:
        return self.values[:, _I["psi_max_rad"]]

    def n_directions(self) -> NDArray[np.int64]:
        """(n,) n_d rounded (as :meth:`Params.n_directions`, half to even), at least 1."""
        return np.maximum(1, np.round(self.n_d)).astype(np.int64)

    def zone_cells(self) -> NDArray[np.int64]:
        """(n,) z rounded (as :meth:`Params.zone_cells`), at least 1."""
        return np.maximum(1, np.round(self.z_cells)).astype(np.int64)

    # --- swarm-level fields: floats (mean over drones) -----------------------------------
    @property
    def tau(self) -> float:
        return self._swarm.tau

    @property
    def dt_c_s(self) -> float:
        return self._swarm.dt_c_s

    @property
    def t_r_s(self) -> float:
        return self._swarm.t_r_s

    @property
    def T_v_s(self) -> float:
        return self._swarm.T_v_s

    def __eq__(self, other: object) -> bool:
        return isinstance(other, DroneParams) and np.array_equal(self.values, other.values)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"DroneParams(n={self.n}, mean={self._swarm!r})"
