"""The territory Ω and its coverage grid.

Ω is a polygon in metres in a local ENU frame: an outer ring plus optional holes
(no-fly zones), with circular obstacles inside it. It is rasterised into square cells of
``cell_size_m``; a cell is *free* when its centre is inside Ω and outside every obstacle.
Coverage is always counted over free cells.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Point, Polygon
from shapely.validation import explain_validity

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles


class Territory:
    """Ω: an outer ring, optional holes and circular obstacles, in metres.

    Parameters
    ----------
    outer
        (k, 2) vertices of the outer ring, metres, k ≥ 3.
    holes
        Rings of no-fly zones, each (k, 2).
    obstacles
        Circular obstacles; each centre must lie inside Ω.

    Raises
    ------
    ScenarioError
        On a degenerate or self-intersecting polygon, or an obstacle outside Ω.
    """

    def __init__(
        self,
        outer: Sequence[Sequence[float]] | NDArray[np.float64],
        holes: Sequence[Sequence[Sequence[float]]] = (),
        obstacles: Obstacles | None = None,
    ) -> None:
        outer_a = np.asarray(outer, dtype=np.float64)
        if outer_a.ndim != 2 or outer_a.shape[1] != 2 or outer_a.shape[0] < 3:
            raise ScenarioError(
                "territory.outer", outer, "a list of at least 3 [x, y] points in metres"
            )
        if not np.all(np.isfinite(outer_a)):
            raise ScenarioError("territory.outer", outer, "finite coordinates")
        hole_rings = []
        for i, h in enumerate(holes):
            ha = np.asarray(h, dtype=np.float64)
            if ha.ndim != 2 or ha.shape[1] != 2 or ha.shape[0] < 3 or not np.all(np.isfinite(ha)):
                raise ScenarioError(
                    f"territory.holes[{i}]", h, "a ring of at least 3 finite [x, y] points"
                )
            hole_rings.append(ha)
        shell = Polygon(outer_a)
        if not shell.is_valid:
            raise ScenarioError(
                "territory.outer", outer, f"a simple, valid polygon ({explain_validity(shell)})"
            )
        if shell.area <= 0.0:
            raise ScenarioError("territory.outer", outer, "a polygon with positive area")
        _check_holes(shell, hole_rings, holes)
        poly = Polygon(outer_a, hole_rings)
        if not poly.is_valid:  # e.g. a hole touching the outer ring along an edge
            raise ScenarioError(
                "territory.holes",
                holes,
                f"rings that leave a valid polygon ({explain_validity(poly)})",
            )
        self.polygon: Polygon = (
            shapely.orient_polygons(poly) if hasattr(shapely, "orient_polygons") else poly
        )
        shapely.prepare(self.polygon)
        self.obstacles = obstacles if obstacles is not None else Obstacles()
        for i, (c, r) in enumerate(
            zip(self.obstacles.center_m, self.obstacles.radius_m, strict=True)
        ):
            if not (np.all(np.isfinite(c)) and math.isfinite(r) and r > 0):
                raise ScenarioError(
                    f"territory.obstacles[{i}]",
                    {"center_m": c.tolist(), "radius_m": r},
                    "a finite centre and a radius > 0",
                )
            if not self.polygon.contains(Point(c)):
                raise ScenarioError(
                    f"territory.obstacles[{i}].center_m", c.tolist(), "a point inside the territory"
                )

    @property
    def area_m2(self) -> float:
        """|Ω|, obstacles not subtracted."""
        return float(self.polygon.area)

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """(min_x, min_y, max_x, max_y)."""
        return tuple(float(v) for v in self.polygon.bounds)  # type: ignore[return-value]

    def free_xy(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True where (x, y) is inside Ω and outside every obstacle."""
        return shapely.contains_xy(self.polygon, x, y) & ~self.obstacles.contains_xy(x, y)

    def with_obstacles(self, obstacles: Obstacles) -> Territory:
        """The same Ω with other obstacles."""
        return Territory(
            np.asarray(self.polygon.exterior.coords)[:-1],
            [np.asarray(r.coords)[:-1] for r in self.polygon.interiors],
            obstacles,
        )


def _check_holes(shell: Polygon, rings: list[NDArray[np.float64]], raw: Sequence[object]) -> None:
    """Each hole is a simple ring inside the outer ring, apart from the other holes."""
    polys = []
    for i, ring in enumerate(rings):
        h = Polygon(ring)
        if not h.is_valid or h.area <= 0.0:
            why = explain_validity(h) if not h.is_valid else "zero area"
            raise ScenarioError(f"territory.holes[{i}]", raw[i], f"a simple ring ({why})")
        if not shell.contains(h):
            raise ScenarioError(f"territory.holes[{i}]", raw[i], "a ring inside territory.outer")
        polys.append(h)
    if len(polys) > 1:  # pairwise through a tree: up to 1000 holes stay fast
        a, b = shapely.STRtree(polys).query(polys, predicate="intersects")
        a, b = a[a < b], b[a < b]
        if a.size:
            i, j = int(b[np.argmin(b)]), int(a[np.argmin(b)])
            raise ScenarioError(
                f"territory.holes[{i}]", raw[i], f"a ring apart from territory.holes[{j}]"
            )


class CoverageGrid:
    """The shared coverage grid over Ω, indexed ``[iy, ix]`` (rows are y).

    Keeps φ(t) and ρ_r(t) up to date on every :meth:`mark` without rescanning the grid.

    A *scan event* is a free cell entering one drone's footprint (it was not in that
    drone's footprint at the previous mark). An event on a cell that was already
    scanned is *redundant*; ρ_r = redundant events / all events.

    Parameters
    ----------
    territory
        Ω.
    cell_size_m
        Cell edge, metres; must not exceed the territory's extent.
    n_drones
        Number of drones whose footprints are tracked.
    """

    def __init__(self, territory: Territory, cell_size_m: float, n_drones: int) -> None:
        x0, y0, x1, y1 = territory.bounds_m
        if not (math.isfinite(cell_size_m) and cell_size_m > 0):
            raise ScenarioError("territory.cell_size_m", cell_size_m, "a number > 0")
        if cell_size_m > min(x1 - x0, y1 - y0):
            raise ScenarioError(
                "territory.cell_size_m",
                cell_size_m,
                f"at most the territory's smaller extent ({min(x1 - x0, y1 - y0):g} m)",
            )
        self.territory = territory
        self.cell_size_m = float(cell_size_m)
        self.origin_m = np.array([x0, y0])
        self.nx = math.ceil((x1 - x0) / cell_size_m - 1e-9)
        self.ny = math.ceil((y1 - y0) / cell_size_m - 1e-9)
        cx = x0 + (np.arange(self.nx) + 0.5) * cell_size_m
        cy = y0 + (np.arange(self.ny) + 0.5) * cell_size_m
        self.centers_x, self.centers_y = np.meshgrid(cx, cy)  # (ny, nx)
        self.free: NDArray[np.bool_] = territory.free_xy(self.centers_x, self.centers_y)
        self.n_free = int(self.free.sum())
        if self.n_free == 0:
            ob = territory.obstacles
            for i, (c, r) in enumerate(zip(ob.center_m, ob.radius_m, strict=True)):
                if Point(c).buffer(r).contains(territory.polygon):
                    raise ScenarioError(
                        f"territory.obstacles[{i}].radius_m",
                        float(r),
                        "a radius that leaves part of the territory free (this disc covers it all)",
                    )
            inside = shapely.contains_xy(territory.polygon, self.centers_x, self.centers_y)
            if inside.any():  # the cell centres in Ω all fall in obstacles
                raise ScenarioError(
                    "territory.obstacles",
                    f"{len(territory.obstacles)} obstacles",
                    f"obstacles that leave at least one free cell of {cell_size_m:g} m",
                )
            raise ScenarioError(
                "territory.cell_size_m",
                cell_size_m,
                "a cell size that leaves at least one free cell",
            )
        self.visits = np.zeros((self.ny, self.nx), dtype=np.int32)
        self.n_scanned = 0
        self.events = 0
        self.redundant_events = 0
        self._free_flat = self.free.ravel()
        self._visits_flat = self.visits.reshape(-1)
        self._prev_keys = np.zeros(0, dtype=np.int64)
        self._n_drones = int(n_drones)
        #: (2,) largest (ix, iy), for clamping cell indices without np.clip's overhead.
        self._ij_hi = np.array([self.nx - 1, self.ny - 1], dtype=np.intp)
        # Footprint stencils by half-width w (cells): padded free mask and cell-centre
        # coordinates, so that a footprint needs neither bounds masks nor np.where.
        self._stencils: dict[int, _Stencil] = {}

    # --- geometry helpers -------------------------------------------------------------
    def cell_of(self, pos_m: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(iy, ix) of the cell containing each position, clipped to the grid; pos (n, 2)."""
        ij = np.floor((np.asarray(pos_m) - self.origin_m) / self.cell_size_m).astype(np.intp)
        # maximum/minimum instead of np.clip: the same values, a third of the call cost.
        np.maximum(ij, 0, out=ij)
        np.minimum(ij, self._ij_hi, out=ij)
        return ij[:, 1], ij[:, 0]

    def flat_cell_of(self, pos_m: NDArray[np.float64]) -> NDArray[np.intp]:
        """(n,) flat index ``iy * nx + ix`` of the cell of each position, clipped as :meth:`cell_of`."""
        ij = np.floor((np.asarray(pos_m) - self.origin_m) / self.cell_size_m).astype(np.intp)
        np.maximum(ij, 0, out=ij)
        np.minimum(ij, self._ij_hi, out=ij)
        return ij[:, 1] * self.nx + ij[:, 0]

    def cell_center(self, iy: NDArray[np.intp], ix: NDArray[np.intp]) -> NDArray[np.float64]:
        """(k, 2) centre of cells (iy, ix) in metres."""
        return np.stack(
            [
                self.origin_m[0] + (ix + 0.5) * self.cell_size_m,
                self.origin_m[1] + (iy + 0.5) * self.cell_size_m,
            ],
            axis=-1,
        )

    @property
    def scanned(self) -> NDArray[np.bool_]:
        """(ny, nx) True where a free cell has been scanned at least once."""
        return (self.visits > 0) & self.free

    @property
    def unscanned(self) -> NDArray[np.bool_]:
        """(ny, nx) free cells not yet scanned."""
        return (self.visits == 0) & self.free

    @property
    def phi(self) -> float:
        """Coverage progress φ: scanned free cells / free cells."""
        return self.n_scanned / self.n_free

    @property
    def rho_r(self) -> float:
        """Redundancy ratio ρ_r: redundant scan events / scan events (0 before any event)."""
        return self.redundant_events / self.events if self.events else 0.0

    def _stencil(self, w: int) -> _Stencil:
        st = self._stencils.get(w)
        if st is None:
            st = self._stencils[w] = _Stencil(self, w)
        return st

    def footprint_cells(
        self, pos_m: NDArray[np.float64], radius_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Free cells whose centre is within ``radius_m`` of each position.

        Returns (drone index, flat cell index) pairs as two equal-length arrays, sorted by
        drone, then by flat cell index (so ``drone * cells + cell`` is strictly increasing).
        pos (n, 2) metres, radius (n,) metres.
        """
        pos_m = np.asarray(pos_m, dtype=np.float64)
        radius_m = np.asarray(radius_m, dtype=np.float64)
        n = pos_m.shape[0]
        if n == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        w = math.ceil(float(np.maximum.reduce(radius_m)) / self.cell_size_m) + 1
        st = self._stencil(w)
        ij = np.floor((pos_m - self.origin_m) / self.cell_size_m).astype(np.intp)  # (n, 2) ix, iy
        # A window of a drone far off the grid is clamped to lie wholly in the padding
        # (all False), so no index ever leaves the padded arrays.
        np.maximum(ij, st.ij_lo, out=ij)
        np.minimum(ij, st.ij_hi, out=ij)
        ij += st.shift  # → indices into st.centers: [x block after the y block, y block]
        win = ij[:, :, None] + st.off  # (n, 2, W): window columns (x) and rows (y)
        # Same arithmetic as origin + (i + 0.5)·cell − p, squared, per axis; summed dx² + dy².
        sq = (st.centers[win] - pos_m[:, :, None]) ** 2
        ok = (sq[:, 0, None, :] + sq[:, 1, :, None]) <= (radius_m * radius_m)[:, None, None]
        # The flat cell index of every window cell, −1 where not free (padding never is).
        cm = st.cellmap[(win[:, 1] * st.nxp)[:, :, None] + win[:, 0, None, :]]  # (n, W, W)
        ok &= cm >= 0
        return ok.nonzero()[0], cm[ok]  # C order: by drone, then row, then column

    def mark(
        self, pos_m: NDArray[np.float64], radius_m: NDArray[np.float64], mask: NDArray[np.bool_]
    ) -> int:
        """Mark the footprints of the drones in ``mask``; return how many cells became scanned.

        pos (n, 2) metres; radius (n,) metres (scan_width / 2); mask (n,) bool.
        Cost is O(n · footprint), independent of the grid size.
        """
        mask = np.asarray(mask, dtype=bool)
        pos_m = np.asarray(pos_m)
        radius_m = np.asarray(radius_m)
        full = np.count_nonzero(mask) == mask.size
        if full:
            drone, cell = self.footprint_cells(pos_m, radius_m)
        else:
            idx = np.flatnonzero(mask)
            drone, cell = self.footprint_cells(pos_m[idx], radius_m[idx])
            drone = idx[drone]
        size = self._visits_flat.size
        keys = drone.astype(np.int64, copy=False) * size + cell
        # Both key lists are strictly increasing (footprint_cells' order), so "entering"
        # (not in the previous footprint) is a sorted-membership test.
        prev = self._prev_keys
        if prev.size and not full:
            # A drone left out of this mark (no fresh report this tick) keeps its last
            # footprint: when it reports again from nearby, only the cells it has newly
            # reached count as entered, so a 5 Hz report at a 10 Hz tick is no re-scan.
            kept = prev[~mask[prev // size]]
            self._prev_keys = np.sort(np.concatenate([keys, kept])) if kept.size else keys
        else:
            self._prev_keys = keys
        if prev.size:
            at = np.searchsorted(prev, keys)
            np.minimum(at, prev.size - 1, out=at)
            new_cells = cell[prev[at] != keys]
        else:
            new_cells = cell
        if new_cells.size == 0:
            return 0
        before = self._visits_flat[new_cells]
        np.add.at(self._visits_flat, new_cells, 1)  # a cell entered by k drones gains k
        fresh = new_cells[before == 0]
        if fresh.size > 1:  # distinct cells among them (two drones can enter one cell)
            fresh.sort()
            n_new = 1 + int(np.count_nonzero(fresh[1:] != fresh[:-1]))
        else:
            n_new = int(fresh.size)
        self.n_scanned += n_new
        self.events += int(new_cells.size)
        self.redundant_events += int(new_cells.size) - n_new
        return n_new

    def region_coverage(self, region_cells: int = 5, threshold: float = 0.5) -> float:
        """Fraction of regions whose free cells are at least ``threshold`` scanned.

        Regions are ``region_cells`` × ``region_cells`` blocks of the grid; blocks with no
        free cell do not count. See docs/metrics.md for why.
        """
        r = int(region_cells)
        ny, nx = math.ceil(self.ny / r) * r, math.ceil(self.nx / r) * r
        free = np.zeros((ny, nx), bool)
        free[: self.ny, : self.nx] = self.free
        scanned = np.zeros((ny, nx), bool)
        scanned[: self.ny, : self.nx] = self.scanned
        f = free.reshape(ny // r, r, nx // r, r).sum(axis=(1, 3))
        s = scanned.reshape(ny // r, r, nx // r, r).sum(axis=(1, 3))
        has = f > 0
        return float(np.count_nonzero(s[has] >= threshold * f[has]) / np.count_nonzero(has))


class _Stencil:
    """Padded lookup tables for footprints of half-width ``w`` cells on one grid.

    The cell-centre coordinates and a map from padded cell to flat cell index (−1 where
    not free) are padded by ``2w + 2`` cells on every side (padding: not free), and drone
    cells are clamped to ``[-(w + 1), n + w]``, so a (2w + 1)² window always lies inside
    the padded arrays. Centres are computed with the same expression as the unpadded grid
    (``origin + (i + 0.5) · cell``), so distances are bit-identical.

    ``centers`` holds the padded row centres (y, ``ly`` of them) followed by the padded
    column centres (x): one gather serves both axes. ``cellmap`` is prefixed by ``ly``
    dummy entries so that it is indexed by ``row · nxp + (ly + column)`` directly.
    """

    __slots__ = ("cellmap", "centers", "ij_hi", "ij_lo", "nxp", "off", "shift")

    def __init__(self, grid: CoverageGrid, w: int) -> None:
        pad = 2 * w + 2
        self.off = np.arange(-w, w + 1, dtype=np.intp)
        self.nxp = grid.nx + 2 * pad
        ly = grid.ny + 2 * pad
        cellmap = np.full((ly, self.nxp), -1, dtype=np.intp)
        cellmap[pad : pad + grid.ny, pad : pad + grid.nx] = np.where(
            grid.free, np.arange(grid.nx * grid.ny, dtype=np.intp).reshape(grid.ny, grid.nx), -1
        )
        self.cellmap = np.concatenate([np.full(ly, -1, dtype=np.intp), cellmap.ravel()])
        cx = grid.origin_m[0] + (np.arange(-pad, grid.nx + pad) + 0.5) * grid.cell_size_m
        cy = grid.origin_m[1] + (np.arange(-pad, grid.ny + pad) + 0.5) * grid.cell_size_m
        self.centers = np.concatenate([cy, cx])
        self.shift = np.array([pad + ly, pad], dtype=np.intp)
        self.ij_lo = np.array([-(w + 1), -(w + 1)], dtype=np.intp)
        self.ij_hi = np.array([grid.nx + w, grid.ny + w], dtype=np.intp)
