"""Angles: the one wrap every layer uses (radians inside; degrees only at the config boundary)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * math.pi


def wrap_angle(a_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to [−π, π), radians; any shape in, the same shape out.

    >>> float(wrap_angle(3.5 * math.pi))
    -1.5707963267948966
    >>> float(wrap_angle(math.pi))
    -3.141592653589793
    """
    return (np.asarray(a_rad, dtype=np.float64) + math.pi) % TWO_PI - math.pi
