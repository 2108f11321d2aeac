"""The heterogeneous fleet: groups of drones flattened into per-drone arrays."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class FleetGroup:
    """One ``[[fleet]]`` entry: ``count`` drones of one airframe and one recipe."""

    model: str
    count: int
    cruise_speed_mps: float
    scan_width_m: float
    battery_wh: float
    max_speed_mps: float | None = None  #: None: the airframe's own top speed
    max_turn_rate_deg_s: float = 90.0  #: the airframe's yaw-rate limit in the grid plant


@dataclass(frozen=True, slots=True)
class Fleet:
    """Per-drone arrays, all of shape (n,)."""

    model: tuple[str, ...]
    group: NDArray[np.int64]
    cruise_speed_mps: NDArray[np.float64]
    max_speed_mps: NDArray[np.float64]
    scan_width_m: NDArray[np.float64]
    battery_wh: NDArray[np.float64]
    max_turn_rate_radps: NDArray[np.float64]

    @property
    def n(self) -> int:
        return len(self.model)

    @property
    def scan_radius_m(self) -> NDArray[np.float64]:
        """Footprint radius, scan_width / 2, metres."""
        return self.scan_width_m / 2.0

    @classmethod
    def from_groups(cls, groups: Sequence[FleetGroup], top_speed_mps: dict[str, float]) -> Fleet:
        """Flatten groups; ``top_speed_mps`` gives each airframe's own top speed."""
        rep = lambda f: np.concatenate([np.full(g.count, f(g), dtype=np.float64) for g in groups])
        return cls(
            model=tuple(g.model for g in groups for _ in range(g.count)),
            group=np.concatenate(
                [np.full(g.count, i, dtype=np.int64) for i, g in enumerate(groups)]
            ),
            cruise_speed_mps=rep(lambda g: g.cruise_speed_mps),
            max_speed_mps=rep(
                lambda g: g.max_speed_mps if g.max_speed_mps is not None else top_speed_mps[g.model]
            ),
            scan_width_m=rep(lambda g: g.scan_width_m),
            battery_wh=rep(lambda g: g.battery_wh),
            max_turn_rate_radps=rep(lambda g: np.radians(g.max_turn_rate_deg_s)),
        )
