"""The adaptable parameter vector θ of the paper (Table 1) and its safe bounds (Table 2).

Units inside are SI and radians. Two parameters are counts of grid cells, as in the
paper's discrete-grid simulation, and say so in their names:

* ``z_cells`` – anti-jamming zone size: a drone that visits fewer than ``z`` unique
  cells over the stuck window is stuck.
* ``s_max_cells`` – maximum swarm spread, measured in grid cells; the engine converts
  it to metres with the territory's ``cell_size_m``. The paper leaves the unit open;
  cells keep Table 2's 10–80 range meaningful for any cell size (docs/engine.md).

``n_d`` and ``z`` are integers in the paper. θ is interpolated continuously by the
controller, so they are stored as floats and rounded where they are used
(:meth:`Params.n_directions`, :meth:`Params.zone_cells`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.errors import ScenarioError

#: Paper symbol -> field name, in the order of θ = (b, ξ, τ, z, Δt_c, n_d, s_max, t_r, T_v, ψ_max).
SYMBOLS: dict[str, str] = {
    "b": "b",
    "xi": "xi",
    "tau": "tau",
    "z": "z_cells",
    "dt_c": "dt_c_s",
    "n_d": "n_d",
    "s_max": "s_max_cells",
    "t_r": "t_r_s",
    "T_v": "T_v_s",
    "psi_max": "psi_max_rad",
}


@dataclass(frozen=True, slots=True)
class Params:
    """θ, the ten adaptable parameters. Defaults are the paper's Table 1 baseline."""

    b: float = 2.0  #: unscanned-area bias multiplier
    xi: float = 0.9  #: swarm cohesion strength
    tau: float = 0.35  #: swarm stuck threshold (fraction of drones in scanned cells)
    z_cells: float = 3.0  #: anti-jamming zone size, unique cells
    dt_c_s: float = 3.0  #: anti-jamming check interval, s
    n_d: float = 10.0  #: direction sample count
    s_max_cells: float = 30.0  #: maximum swarm spread, cells
    t_r_s: float = 5.0  #: redirect cooldown, s
    T_v_s: float = 1.5  #: area-vector update interval, s
    psi_max_rad: float = math.radians(10.0)  #: maximum turn per tick, rad

    def n_directions(self) -> int:
        """n_d rounded to the integer count of candidate headings."""
        return max(1, round(self.n_d))

    def zone_cells(self) -> int:
        """z rounded to an integer count of cells."""
        return max(1, round(self.z_cells))

    def as_array(self) -> NDArray[np.float64]:
        """θ as a (10,) array in field order."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)

    @classmethod
    def from_array(cls, a: NDArray[np.float64]) -> Params:
        """Inverse of :meth:`as_array`."""
        return cls(*(float(v) for v in a))

    def to_json(self) -> dict[str, float]:
        """θ by paper symbol, ψ_max in degrees, times in seconds (the config boundary)."""
        out = {sym: float(getattr(self, name)) for sym, name in SYMBOLS.items()}
        out["psi_max"] = math.degrees(self.psi_max_rad)
        return out

    @classmethod
    def from_symbols(
        cls, values: dict[str, Any], *, base: Params | None = None, key: str = "params"
    ) -> Params:
        """Build θ from a mapping by paper symbol (ψ_max in degrees), over ``base``.

        Raises :class:`ScenarioError` on an unknown symbol, a non-number or a value
        outside Table 2.
        """
        base = base or BASELINE
        kwargs: dict[str, float] = {}
        for sym, raw in values.items():
            if sym not in SYMBOLS:
                raise ScenarioError(f"{key}.{sym}", raw, f"one of {', '.join(SYMBOLS)}")
            if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
                raise ScenarioError(f"{key}.{sym}", raw, "a finite number")
            lo, hi = BOUNDS_BY_SYMBOL[sym]
            if not lo <= raw <= hi:
                raise ScenarioError(f"{key}.{sym}", raw, f"a number in [{lo}, {hi}] (Table 2)")
            value = math.radians(raw) if sym == "psi_max" else float(raw)
            kwargs[SYMBOLS[sym]] = value
        return replace(base, **kwargs)

    def as_dict(self) -> dict[str, float]:
        """Field name -> value (radians inside)."""
        return asdict(self)


#: Table 1, the fixed baseline θ₀.
BASELINE = Params()

#: Table 2, safe operating bounds, by paper symbol, in config units (ψ_max in degrees).
BOUNDS_BY_SYMBOL: dict[str, tuple[float, float]] = {
    "b": (0.5, 5.0),
    "xi": (0.3, 2.0),
    "tau": (0.10, 0.60),
    "z": (1.0, 8.0),
    "dt_c": (0.5, 5.0),
    "n_d": (5.0, 20.0),
    "s_max": (10.0, 80.0),
    "t_r": (2.5, 15.0),
    "T_v": (0.5, 5.0),
    "psi_max": (5.0, 30.0),
}

#: Table 2 as (10,) arrays in field order, internal units (radians).
LOWER = np.array(
    [
        BOUNDS_BY_SYMBOL[s][0] if s != "psi_max" else math.radians(BOUNDS_BY_SYMBOL[s][0])
        for s in SYMBOLS
    ]
)
UPPER = np.array(
    [
        BOUNDS_BY_SYMBOL[s][1] if s != "psi_max" else math.radians(BOUNDS_BY_SYMBOL[s][1])
        for s in SYMBOLS
    ]
)


def clamp(theta: Params) -> Params:
    """Clamp every parameter into its Table 2 bounds."""
    return Params.from_array(np.clip(theta.as_array(), LOWER, UPPER))
