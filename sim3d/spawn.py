"""Where the drones start: the launch slots, moved apart and out of the obstacle discs.

Drones start airborne at the mission altitude over the launch slots, at rest, rotors at
hover speed (the mission is the survey leg, not the take-off). Slots closer than
:data:`SPAWN_SEPARATION_M` to another drone's (the grid can give two drones one cell) are
moved apart (:func:`spawn_apart`); slots too close to a disc move out of it
(:func:`spawn_clear`).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.geometry import Obstacles

from .guards import BoundarySegments

__all__ = ["SPAWN_CLEARANCE_M", "SPAWN_SEPARATION_M", "spawn_apart", "spawn_clear"]

log = logging.getLogger(__name__)

SPAWN_CLEARANCE_M = 1.0  #: spawn points closer than span/2 + this to a disc are moved out
SPAWN_SEPARATION_M = 5.0  #: spawn points closer than this to another drone's are moved apart


def _free(
    p: NDArray[np.float64],
    placed: NDArray[np.float64],
    room_m: float,
    segments: BoundarySegments,
    obstacles: Obstacles,
) -> bool:
    """Whether point ``p`` (2,) is clear of the ``placed`` (k, 2) points, inside Ω by
    ``room_m`` and clear of every disc by ``room_m``."""
    clear = np.min(np.hypot(*(placed - p).T)) >= SPAWN_SEPARATION_M - 1e-9
    inside = bool(segments.contains(p[None])[0]) and bool(
        segments.nearest(p[None])[2].min() >= room_m
    )
    c, r = obstacles.center_m, obstacles.radius_m
    off_discs = bool(np.all(np.hypot(*(c - p).T) >= r + room_m)) if r.size else True
    return bool(clear and inside and off_discs)


def spawn_apart(
    xy: NDArray[np.float64],
    heading_rad: NDArray[np.float64],
    half_span_m: NDArray[np.float64],
    segments: BoundarySegments,
    obstacles: Obstacles,
) -> NDArray[np.float64]:
    """Move spawn points closer than :data:`SPAWN_SEPARATION_M` to an earlier drone's.

    The launch slots come from the grid, where two drones may share a cell (a slot that is
    not launchable goes to the nearest launchable cell centre, possibly one already taken);
    two bodies spawned in one place collide at t = 0. A crowded drone moves along its
    lineup (across its heading), then along the heading, by multiples of the separation,
    to the first point clear of the earlier drones, inside Ω by half a span +
    :data:`SPAWN_CLEARANCE_M` and clear of every disc.

    Parameters
    ----------
    xy, heading_rad, half_span_m
        (n, 2) launch slots, m; (n,) or (1,) headings, rad; (n,) half spans, m.
    segments, obstacles
        Ω's boundary; the discs.

    Returns
    -------
    NDArray
        (n, 2) spawn points, m.
    """
    out = xy.copy()
    steps = [(k, 0) for k in (1, -1, 2, -2, 3, -3)] + [(0, k) for k in (1, -1, 2, -2)]
    for i in range(1, out.shape[0]):
        if np.min(np.hypot(*(out[:i] - out[i]).T)) >= SPAWN_SEPARATION_M - 1e-9:
            continue
        h = float(heading_rad[min(i, heading_rad.size - 1)])
        across = np.array([-math.sin(h), math.cos(h)])
        along = np.array([math.cos(h), math.sin(h)])
        room = float(half_span_m[i] + SPAWN_CLEARANCE_M)
        for ka, kh in steps:
            p = out[i] + SPAWN_SEPARATION_M * (ka * across + kh * along)
            if _free(p, out[:i], room, segments, obstacles):
                log.info(
                    "drone %d spawn moved %.1f m away from another drone",
                    i,
                    float(np.hypot(*(p - out[i]))),
                )
                out[i] = p
                break
        else:
            log.warning("drone %d spawns within %.1f m of another drone", i, SPAWN_SEPARATION_M)
    return out


def spawn_clear(
    xy: NDArray[np.float64], half_span_m: NDArray[np.float64], obstacles: Obstacles
) -> NDArray[np.float64]:
    """Move spawn points that would put the airframe into a disc radially out of it.

    The launch is chosen on the grid (cell centres outside the discs); a body has a size,
    so a centre within half a span of a disc would start in contact. ``xy``: (n, 2) spawn
    points, m; ``half_span_m``: (n,) m; ``obstacles``: the discs.
    Returns the (n, 2) moved points, m.
    """
    out = xy.copy()
    for j, (c, r) in enumerate(zip(obstacles.center_m, obstacles.radius_m, strict=True)):
        d = out - c
        dist = np.hypot(d[:, 0], d[:, 1])
        need = r + half_span_m + SPAWN_CLEARANCE_M
        close = dist < need
        for i in np.flatnonzero(close):
            u = d[i] / dist[i] if dist[i] > 1e-9 else np.array([1.0, 0.0])
            out[i] = c + u * need[i]
            log.info("drone %d spawn moved %.2f m out of obstacle %d", i, need[i] - dist[i], j)
    return out
