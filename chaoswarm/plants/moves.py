"""Moves on the grid plant: the segment test against Ω and the obstacles, and wall slides.

The exact segment test (shapely) runs only where a conservative clearance bound cannot
decide: a :class:`ClearanceRaster` lower bound on the distance to ∂Ω and the obstacles,
then the exact distance of the start point; a move shorter than the bound is free. The
bounds never accept a move the exact test would refuse, so results are unchanged
(``tests/test_speedups.py``).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import Territory


class MoveResolver:
    """Straight moves where the segment is free, else a slide along one axis, else a stall.

    Parameters
    ----------
    territory
        Ω with its obstacles.
    n
        Number of drones (the contact and stall counters).
    """

    def __init__(self, territory: Territory, n: int) -> None:
        self.territory = territory
        # Obstacles as arrays for the vectorised segment test.
        self._obs_c = np.asarray(territory.obstacles.center_m, dtype=np.float64).reshape(-1, 2)
        self._obs_r = np.asarray(territory.obstacles.radius_m, dtype=np.float64).reshape(-1)
        self._clearance = ClearanceRaster(territory)
        #: (n,) steps whose straight move was blocked by Ω's boundary or an obstacle
        self.contacts = np.zeros(n, dtype=np.int64)
        #: (n,) blocked steps where no sliding move was possible either
        self.stalls = np.zeros(n, dtype=np.int64)

    def segments_free(
        self, start: NDArray[np.float64], end: NDArray[np.float64], *, point_stage: bool = True
    ) -> NDArray[np.bool_]:
        """(k,) True where the segment start→end lies in Ω, clear of obstacles, end free.

        A segment that starts well inside (its length below the start point's clearance
        to ∂Ω and to every obstacle) is free without the exact test; the exact test runs
        on the rest only. The shortcut never says "free" where the exact test would not.
        ``point_stage=False`` skips the exact point clearance (slides along a wall, whose
        start is closer to the wall than the slide is long, would only fail it).
        """
        k = start.shape[0]
        if k == 0:
            return np.zeros(0, dtype=bool)
        d = end - start
        length = np.hypot(d[:, 0], d[:, 1])
        ok = self._clearance.clear_m(start) > length
        if np.count_nonzero(ok) == k:
            return ok
        # Second stage: the exact clearance of the start point (shapely distance to ∂Ω,
        # analytic for the circles), then the full segment test only where even that fails.
        rest = np.flatnonzero(~ok)
        if point_stage:
            ok[rest] = self._clearance.exact_clear_m(start[rest]) > length[rest]
            if np.count_nonzero(ok) == k:
                return ok
            rest = np.flatnonzero(~ok)
        ok[rest] = self.segments_free_exact(start[rest], end[rest])
        return ok

    def segments_free_exact(
        self, start: NDArray[np.float64], end: NDArray[np.float64]
    ) -> NDArray[np.bool_]:
        """The exact segment test: shapely containment of the segment and end point, obstacles.

        The same predicates as ``free_xy(end) & contains(Ω, segment) & clear of every
        obstacle``, evaluated cheapest first and the shapely segment test only where the
        others pass (a blocked move usually ends outside Ω or in an obstacle).
        """
        x, y = end[:, 0], end[:, 1]
        ok = shapely.contains_xy(self.territory.polygon, x, y)
        if self._obs_r.size:
            # Obstacles.contains_xy's test, (x − cx)² + (y − cy)² ≤ r², for all obstacles at once.
            ox, oy = self._obs_c[:, 0], self._obs_c[:, 1]
            inside = (x[:, None] - ox) ** 2 + (y[:, None] - oy) ** 2 <= self._obs_r * self._obs_r
            ok &= ~np.logical_or.reduce(inside, axis=1)
            d = end - start  # (k, 2)
            rel = self._obs_c[None, :, :] - start[:, None, :]  # (k, m, 2)
            dd = np.maximum(np.add.reduce(d * d, axis=1), 1e-300)[:, None]
            t = np.minimum(np.maximum(np.einsum("kmi,ki->km", rel, d) / dd, 0.0), 1.0)
            closest = start[:, None, :] + t[..., None] * d[:, None, :]
            dist2 = np.add.reduce((closest - self._obs_c[None, :, :]) ** 2, axis=-1)
            ok &= np.logical_and.reduce(dist2 > self._obs_r[None, :] ** 2, axis=1)
        idx = np.flatnonzero(ok)
        if idx.size:
            seg = np.empty((idx.size, 2, 2))
            seg[:, 0] = start[idx]
            seg[:, 1] = end[idx]
            ok[idx] = shapely.contains(self.territory.polygon, shapely.linestrings(seg))
        return ok

    def resolve(
        self, pos: NDArray[np.float64], delta: NDArray[np.float64], act: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        """New (n, 2) positions after the straight move ``delta`` (n, 2) or a slide, metres.

        Counts contacts and stalls of the drones ``act`` (n,).
        """
        moving = act & (np.add.reduce(np.abs(delta), axis=1) > 0.0)
        n_moving = np.count_nonzero(moving)
        if n_moving == pos.shape[0]:  # the common tick: everyone moves
            ok = self.segments_free(pos, pos + delta)
            if np.count_nonzero(ok) == ok.size:
                return pos + delta
            idx = np.arange(pos.shape[0])
        else:
            idx = np.flatnonzero(moving)
            ok = self.segments_free(pos[idx], pos[idx] + delta[idx])
        new = pos.copy()
        new[idx[ok]] = pos[idx[ok]] + delta[idx[ok]]
        blocked = idx[~ok]
        if blocked.size == 0:
            return new
        self.contacts[blocked] += 1
        # Slide: the larger axis component first, then the other. Both slides of every
        # blocked drone are tested in one exact call (the tests are pure predicates, so
        # testing the second slide where the first succeeds changes nothing); near a wall
        # the clearance shortcuts would only fail, so they are skipped.
        d = delta[blocked]  # (b, 2)
        b = blocked.size
        big = np.argmax(np.abs(d), axis=1)  # 0 = x, 1 = y (ties: x)
        rows = np.arange(b)
        slides = np.zeros((2, b, 2))
        slides[0, rows, big] = d[rows, big]
        slides[1, rows, 1 - big] = d[rows, 1 - big]
        nonzero = np.add.reduce(np.abs(slides), axis=2) > 0.0  # (2, b)
        start = pos[blocked]
        ok_s = np.zeros((2, b), dtype=bool)
        k = np.flatnonzero(nonzero.ravel())
        if k.size:
            s2 = slides.reshape(-1, 2)[k]
            p2 = start[k % b]
            ok_s.ravel()[k] = self.segments_free_exact(p2, p2 + s2)
        unresolved = np.ones(b, dtype=bool)
        for attempt in (0, 1):
            good = np.flatnonzero(unresolved & ok_s[attempt])
            new[blocked[good]] = start[good] + slides[attempt, good]
            unresolved[good] = False
        self.stalls[blocked[unresolved]] += 1
        return new


#: Safety margin of the clearance shortcut, metres: far above float rounding at any
#: territory size, far below anything a drone can resolve.
_CLEARANCE_MARGIN_M = 1e-6
#: Raster cells along the territory's longer side for the clearance shortcut.
_CLEARANCE_CELLS = 128
#: Rings with at most this many edges are measured in numpy (cheaper than GEOS there).
_NUMPY_RING_EDGES_MAX = 64


def _distance_to_rings(
    polygon: shapely.Polygon, x: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(k,) distance of points (x, y) to the polygon's rings (outer and holes), metres."""
    rings = [np.asarray(polygon.exterior.coords)] + [
        np.asarray(r.coords) for r in polygon.interiors
    ]
    a = np.concatenate([r[:-1] for r in rings])  # (S, 2) edge starts
    if a.shape[0] > _NUMPY_RING_EDGES_MAX:
        return shapely.distance(polygon.boundary, shapely.points(x, y))
    e = np.concatenate([r[1:] for r in rings]) - a  # (S, 2) edge vectors
    ee = np.maximum(np.einsum("si,si->s", e, e), 1e-300)
    best = np.full(x.shape, np.inf)
    for (ax, ay), (ex, ey), l2 in zip(a, e, ee, strict=True):
        rx, ry = x - ax, y - ay
        t = np.clip((rx * ex + ry * ey) / l2, 0.0, 1.0)
        dx, dy = rx - t * ex, ry - t * ey
        np.minimum(best, dx * dx + dy * dy, out=best)
    return np.sqrt(best)


class ClearanceRaster:
    """A conservative lower bound on the free clearance around any point of Ω.

    The territory's bounding box is cut into square cells of side h (``cells`` along the
    longer side). For a cell with centre c inside Ω, the stored value is

        min(d(c, ∂Ω), min_k(|c − c_k| − r_k)) − h/√2 − margin

    (∂Ω includes the holes' rings; c_k, r_k the obstacles); cells whose centre is outside
    Ω store −∞. Every point p of the cell is within h/√2 of c, so a segment from p no
    longer than the value lies strictly inside Ω and strictly outside every obstacle.
    """

    def __init__(self, territory: Territory, cells: int = _CLEARANCE_CELLS) -> None:
        x0, y0, x1, y1 = territory.bounds_m
        h = max(x1 - x0, y1 - y0) / cells
        nx = max(1, math.ceil((x1 - x0) / h))
        ny = max(1, math.ceil((y1 - y0) / h))
        cx, cy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * h, y0 + (np.arange(ny) + 0.5) * h)
        cx, cy = cx.ravel(), cy.ravel()
        inside = shapely.contains_xy(territory.polygon, cx, cy)
        clear = np.full(cx.shape, -np.inf)
        if inside.any():
            px, py = cx[inside], cy[inside]
            d = _distance_to_rings(territory.polygon, px, py)
            obs = territory.obstacles
            for (ox, oy), r in zip(obs.center_m, obs.radius_m, strict=True):
                d = np.minimum(d, np.hypot(px - ox, py - oy) - r)
            clear[inside] = d - h * math.sqrt(0.5) - _CLEARANCE_MARGIN_M
        self.territory = territory
        self._rings = territory.polygon.boundary
        obs = territory.obstacles
        self._obs_x = np.asarray(obs.center_m, dtype=np.float64).reshape(-1, 2)[:, 0].copy()
        self._obs_y = np.asarray(obs.center_m, dtype=np.float64).reshape(-1, 2)[:, 1].copy()
        self._obs_r = np.asarray(obs.radius_m, dtype=np.float64).reshape(-1)
        self.cell_m = h
        self.origin_m = np.array([x0, y0])
        self.nx, self.ny = nx, ny
        self._hi = np.array([nx - 1, ny - 1], dtype=np.intp)
        self.values_m = clear.reshape(ny, nx)
        self._flat = clear

    def clear_m(self, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k,) guaranteed clearance at each (k, 2) position, metres (−∞: unknown)."""
        ij = np.floor((pos_m - self.origin_m) / self.cell_m).astype(np.intp)
        np.maximum(ij, 0, out=ij)
        np.minimum(ij, self._hi, out=ij)
        return self._flat[ij[:, 1] * self.nx + ij[:, 0]]

    def exact_clear_m(self, pos_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k,) clearance of each (k, 2) position to ∂Ω and the obstacles minus the margin, metres.

        −∞ for a position outside Ω. Costs a shapely distance per point: the second
        stage, for the few positions whose raster bound is too coarse.
        """
        x, y = pos_m[:, 0], pos_m[:, 1]
        d = shapely.distance(self._rings, shapely.points(pos_m))
        if self._obs_r.size:
            to_obs = np.hypot(x[:, None] - self._obs_x, y[:, None] - self._obs_y) - self._obs_r
            d = np.minimum(d, np.minimum.reduce(to_obs, axis=1))
        d -= _CLEARANCE_MARGIN_M
        d[~shapely.contains_xy(self.territory.polygon, x, y)] = -np.inf
        return d
