"""Geometry value objects shared by the algorithm and both plants.

:class:`Obstacles` and the :class:`Area` protocol live in ``core`` so that the physics plant
(``sim3d``, which may import ``chaoswarm.core`` only) can fly a territory that
:class:`chaoswarm.algorithm.territory.Territory` describes, without importing the algorithm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import shapely
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class Obstacles:
    """Circular obstacles: centres (m, 2) in metres and radii (m,) in metres."""

    center_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)))
    radius_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.radius_m.shape[0])

    def area_m2(self) -> float:
        """Σ π r², the numerator of eq. (2)."""
        return float(np.sum(math.pi * self.radius_m**2))

    def contains_xy(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True where (x, y) is inside any obstacle; x, y of any equal shape."""
        inside = np.zeros(np.shape(x), dtype=bool)
        for (cx, cy), r in zip(self.center_m, self.radius_m, strict=True):
            inside |= (x - cx) ** 2 + (y - cy) ** 2 <= r * r
        return inside


class Area(Protocol):
    """Ω as a plant sees it: the polygon (outer ring and holes), the obstacles, the bounds."""

    @property
    def polygon(self) -> shapely.Polygon: ...

    @property
    def obstacles(self) -> Obstacles: ...

    @property
    def bounds_m(self) -> tuple[float, float, float, float]: ...

    def free_xy(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True where (x, y) lies in Ω and outside every obstacle."""
        ...
