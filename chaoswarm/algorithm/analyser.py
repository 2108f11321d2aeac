"""The territory analyser: static and dynamic layers of the profile s(t).

The paper ("Territory analyzer") splits the profile into

* a **static layer**, computed once from the polygon Ω: concavity κ (eq. 1), obstacle
  density ρ_o (eq. 2), narrow-corridor factor γ, point density δ and isoperimetric
  ratio Q — see :func:`static_profile`;
* a **dynamic layer**: the fast metrics φ(t) and ρ_r(t), which the
  :class:`~chaoswarm.algorithm.territory.CoverageGrid` keeps current on every mark (O(1) to read),
  and the slow metrics C_u(t) (DBSCAN clusters of unscanned cells) and β(t) (boundary
  pressure), cached for Δt_slow = 10 s — see :class:`TerritoryAnalyser`.

Every definition the paper leaves open (γ, β, the cluster noise filter, the cache
rule) is fixed here and explained, with hand-derived values, in ``docs/analyser.md``.
"""

from __future__ import annotations

import bisect
import logging
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Point, Polygon

from chaoswarm.algorithm.clusters import Clusters, label_clusters
from chaoswarm.algorithm.terrain_profile import DynamicProfile, StaticProfile, TerritoryProfile
from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.errors import ScenarioError

log = logging.getLogger(__name__)

#: Segments per quarter circle for the erosion arcs. GEOS approximates the arc around a
#: reflex vertex by chords (deviation r·(1 − cos(π/128)) ≈ 3·10⁻⁴·r); the composed
#: erosion adds ≤ 10⁻³·r of simplification. Measured, it stays within ≈ 5·10⁻⁴·r
#: (Hausdorff) of a single buffer, which moves r_crit by as little.
EROSION_QUAD_SEGS = 32
#: Uniform radii tried before bisection. The topology predicate is not monotone in r
#: (a split-off room can vanish later and leave one component again), so plain bisection
#: on [0, r_in] can land on a later event; the sweep finds the first bracket.
EROSION_SWEEP_STEPS = 32
#: Bisection tolerance on r_crit, as a fraction of w̄ (error budget in docs/analyser.md:
#: |r_crit − r*| ≤ 1.2·rtol·w̄, so γ is within 0.6·rtol of its exact value).
GAMMA_RTOL = 1e-3
#: Segments per quarter circle for the boundary-band candidate polygon (the final test
#: is an exact distance, so this only needs to over-cover the band).
_BAND_QUAD_SEGS = 8
#: Vertices of each eroded set checked against the boundary distance (guard c).
_GUARD_VERTICES = 64


class ErosionEvent(StrEnum):
    """What ends the progressive erosion at r_crit."""

    EMPTY = "empty"  #: Ω eroded to nothing: r_crit is the inradius
    SPLIT = "split"  #: a bottleneck pinched off: more components than Ω has


@dataclass(frozen=True, slots=True)
class CorridorFactor:
    """Result of the progressive erosion behind γ.

    ``gamma = clamp(r_crit_m / (2 · half_width_m), 0, 1)`` with
    ``half_width_m = w̄ = |Ω| / |∂Ω|``.
    """

    gamma: float  #: narrow-corridor factor in [0, 1]
    r_crit_m: float  #: smallest erosion radius that empties or splits Ω, metres
    half_width_m: float  #: characteristic half-width w̄ = |Ω|/|∂Ω|, metres
    inradius_m: float  #: radius of the largest inscribed disc (GEOS), metres
    event: ErosionEvent  #: what happened at r_crit
    n_erosions: int  #: eroded sets E(r) evaluated
    n_fallbacks: int  #: evaluations where a guard rejected the composed erosion

    def to_json(self) -> dict[str, float | int | str]:
        return {
            "gamma": float(self.gamma),
            "r_crit_m": float(self.r_crit_m),
            "half_width_m": float(self.half_width_m),
            "inradius_m": float(self.inradius_m),
            "event": str(self.event),
            "n_erosions": int(self.n_erosions),
            "n_fallbacks": int(self.n_fallbacks),
        }


# --- erosion ---------------------------------------------------------------------------
def _negative_buffer(poly: Polygon | MultiPolygon, r: float, quad_segs: int) -> shapely.Geometry:
    """GEOS's inward buffer, the erosion step (a separate function so tests can break it)."""
    return shapely.buffer(poly, -r, quad_segs=quad_segs)


def _band_difference(poly: Polygon | MultiPolygon, r: float, quad_segs: int) -> shapely.Geometry:
    """Fallback erosion: Ω minus the r-band around its boundary rings.

    Mathematically the same set as the inward buffer, computed through a different GEOS
    path (a positive buffer of line work, then an overlay), so a bug in one path is
    unlikely to repeat in the other.
    """
    return shapely.difference(poly, shapely.buffer(poly.boundary, r, quad_segs=quad_segs))


def _polygon_parts(geom: shapely.Geometry, min_area: float) -> list[Polygon]:
    """Polygonal parts of ``geom`` with area > ``min_area`` (lines and points dropped)."""
    if geom is None or geom.is_empty:
        return []
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    out: list[Polygon] = []
    stack = list(shapely.get_parts(geom))
    while stack:
        g = stack.pop()
        if isinstance(g, Polygon):
            if g.area > min_area:
                out.append(g)
        elif hasattr(g, "geoms"):  # MultiPolygon / GeometryCollection from make_valid
            stack.extend(g.geoms)
    return out


class _Eroder:
    """Evaluates E(r) = {p ∈ Ω : d(p, ∂Ω) ≥ r} with guards against bad GEOS output.

    A result is accepted only if

    (a) its area is non-increasing in r against every radius already evaluated (up to
        the methods' own disagreement, 2e-3·r·|∂Ω|: this guard is for gross errors);
    (b) for r below the inradius found by GEOS's maximum-inscribed-circle (an unrelated
        algorithm), it still contains that circle's centre (catches a spurious EMPTY);
    (c) a sample of its vertices lies at least 0.98·r from ∂Ω (catches a result that is
        too large, e.g. the input returned unchanged; the 2 % slack covers GEOS's input
        simplification, which moves the offset curve by up to 1 % of r).

    The primary erosion is incremental (:meth:`_composed`): E(r) is eroded from the
    nearest accepted smaller radius. A rejected result is recomputed as one inward
    buffer of Ω by r, then as Ω minus the r-band of its rings (:func:`_band_difference`).
    """

    def __init__(self, poly: Polygon | MultiPolygon, quad_segs: int, tol_m: float) -> None:
        self.poly = poly
        self.quad_segs = quad_segs
        self.tol_m = tol_m
        self.n0 = len(_polygon_parts(poly, 0.0))
        mic = shapely.maximum_inscribed_circle(poly, tolerance=tol_m)
        self.center = Point(mic.coords[0])
        self.inradius_m = float(mic.length)
        # Pieces smaller than a tol × tol square have an inradius < tol: they vanish
        # within one tolerance step, so ignoring them (they are often GEOS debris) moves
        # r_crit by less than the bisection tolerance.
        self.min_area = tol_m * tol_m
        self._area_slack = 1e-9 * poly.area
        self._perimeter = float(poly.length)
        # Guard (b) is blind within this distance below the inradius: the disc left
        # around the centre must be bigger than the debris floor (0.564·tol) and than
        # GEOS's own arc/simplification error near the vanishing point (bound
        # 1.3e-3·r, about 5e-4·r measured; 2e-3·r keeps a margin).
        self._blind_m = max(0.6 * tol_m, 2e-3 * self.inradius_m)
        self._rings = poly.boundary
        shapely.prepare(self._rings)
        self._radii: list[float] = [0.0]
        self._areas: list[float] = [float(poly.area)]
        self._parts: list[list[Polygon]] = [_polygon_parts(poly, 0.0)]
        self.n_erosions = 0
        self.n_fallbacks = 0

    def _plausible(self, r: float, parts: list[Polygon]) -> bool:
        area = sum(p.area for p in parts)
        slack = self._area_slack + 2e-3 * r * self._perimeter
        i = bisect.bisect_left(self._radii, r)
        if i > 0 and area > self._areas[i - 1] + slack:
            return False  # grew while eroding more
        if i < len(self._radii) and area < self._areas[i] - slack:
            return False  # smaller than a stronger erosion
        if r < self.inradius_m - self._blind_m and not any(
            p.intersects(self.center) for p in parts
        ):
            return False  # the inscribed disc must survive
        if parts:
            xy = shapely.get_coordinates(parts)
            pick = np.linspace(0, xy.shape[0] - 1, min(_GUARD_VERTICES, xy.shape[0])).astype(int)
            if np.any(shapely.dwithin(self._rings, shapely.points(xy[pick]), 0.98 * r)):
                return False  # a vertex closer than r to the boundary: not an erosion
        return True

    def _composed(self, r: float) -> shapely.Geometry:
        """E(r) = E_{r − r₀}(E(r₀)) from the largest accepted radius r₀ < r.

        Exact for disc erosion (Ω ⊖ D(a + b) = (Ω ⊖ D(a)) ⊖ D(b)). It is the primary
        path for two reasons: GEOS's inward buffer costs grow steeply with the distance
        on jagged rings (a 3000-vertex noisy circle: 15–45 s per buffer at r ≈ 50–90 m,
        against ~0.1 s for the whole composed sweep), and eroding an already small piece
        by a small distance avoids the collapse that drops near-vanishing results (seen
        on the shapely #1932 polygon with GEOS 3.14.1).
        """
        i = bisect.bisect_left(self._radii, r) - 1
        base = MultiPolygon(self._parts[i]) if self._radii[i] > 0.0 else self.poly
        step = r - self._radii[i]
        # Offsetting a chord chain doubles its vertices (each vertex becomes a short
        # arc); Douglas–Peucker at 1e-3 of the step removes those without moving the
        # boundary by more than 1e-3·step, i.e. ≤ 1e-3·r over the whole chain.
        return shapely.simplify(_negative_buffer(base, step, self.quad_segs), 1e-3 * step)

    def parts(self, r: float) -> list[Polygon]:
        """Polygonal components of E(r), each with area > tol²."""
        self.n_erosions += 1
        strategies = (
            ("composed", lambda: self._composed(r)),
            ("buffer", lambda: _negative_buffer(self.poly, r, self.quad_segs)),
            ("band difference", lambda: _band_difference(self.poly, r, self.quad_segs)),
        )
        parts: list[Polygon] = []
        for k, (name, erode) in enumerate(strategies):
            parts = _polygon_parts(erode(), self.min_area)
            if self._plausible(r, parts):
                if k:
                    log.debug("erosion at r=%.6g m: composed result rejected, %s used", r, name)
                break
        else:
            log.warning("erosion at r=%.6g m failed every guard; band difference used", r)
        self.n_fallbacks += int(k > 0)
        i = bisect.bisect_left(self._radii, r)
        self._radii.insert(i, r)
        self._areas.insert(i, sum(p.area for p in parts))
        self._parts.insert(i, parts)
        return parts

    def event(self, r: float) -> ErosionEvent | None:
        """EMPTY / SPLIT if E(r) is empty or has more components than Ω, else None."""
        parts = self.parts(r)
        if not parts:
            return ErosionEvent.EMPTY
        if len(parts) > self.n0:
            return ErosionEvent.SPLIT
        return None


def corridor_factor(
    polygon: Polygon | MultiPolygon,
    *,
    rtol: float = GAMMA_RTOL,
    sweep_steps: int = EROSION_SWEEP_STEPS,
    quad_segs: int = EROSION_QUAD_SEGS,
) -> CorridorFactor:
    """Narrow-corridor factor γ by progressive erosion.

    r_crit is the smallest r at which the eroded set E(r) = {p ∈ Ω : d(p, ∂Ω) ≥ r}
    (∂Ω includes hole rings) is empty or has more connected components than Ω, i.e.
    the smaller of the inradius and the half-width of the narrowest bottleneck.
    γ = clamp(r_crit / (2 w̄), 0, 1), w̄ = |Ω|/|∂Ω|: a square, a disc (any tangential
    polygon) gives 1, a long a × L strip 1/2 + a/(2L), a dumbbell much less than 1/2.

    The radii k·r_top/sweep_steps are tried in order (r_top just above the inradius)
    and the first bracket containing an event is bisected to ``rtol · w̄``.

    Parameters
    ----------
    polygon
        Ω in metres (holes included, circular obstacles not).
    rtol
        Bisection tolerance on r_crit relative to w̄.
    sweep_steps
        Uniform radii tried before the bisection.
    quad_segs
        Arc segments per quarter circle for the erosion.
    """
    area = float(polygon.area)
    perimeter = float(polygon.length)  # exterior + interior rings
    if not (area > 0.0 and perimeter > 0.0):
        raise ValueError("corridor_factor needs a polygon with positive area")
    if not (0.0 < rtol < 1.0) or sweep_steps < 1 or quad_segs < 1:
        raise ValueError("rtol must be in (0, 1), sweep_steps and quad_segs >= 1")
    w_bar = area / perimeter
    tol = rtol * w_bar
    ero = _Eroder(polygon, quad_segs, tol)
    x0, y0, x1, y1 = polygon.bounds
    r_cap = 0.5 * min(x1 - x0, y1 - y0) + tol  # no disc wider than the bbox fits in Ω
    # E(r) outlives the true inradius by the MIC tolerance (≤ tol) and the arc chords
    # (≤ 1.3e-3·r): r_top must clear both so that E(r_top) is empty.
    r_top = min(ero.inradius_m * (1.0 + 2e-3) + 2.0 * tol, r_cap)
    lo, hi = 0.0, r_top
    hi_event: ErosionEvent | None = None
    for k in range(1, sweep_steps + 1):
        r = r_top * k / sweep_steps
        hi_event = ero.event(r)
        if hi_event is not None:
            hi = r
            break
        lo = r
    else:  # never happens unless the inscribed circle was badly under-estimated
        log.warning("E(%.6g m) still non-empty above the inradius; using r_cap", r_top)
        lo, hi = r_top, r_cap
        hi_event = ero.event(r_cap)
        if hi_event is None:
            log.warning("E(r_cap) non-empty: geometry engine inconsistent; r_crit = r_cap")
            hi_event = ErosionEvent.EMPTY
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        ev = ero.event(mid)
        if ev is None:
            lo = mid
        else:
            hi, hi_event = mid, ev
    r_crit = 0.5 * (lo + hi)
    gamma = min(max(r_crit / (2.0 * w_bar), 0.0), 1.0)
    return CorridorFactor(
        gamma=gamma,
        r_crit_m=r_crit,
        half_width_m=w_bar,
        inradius_m=ero.inradius_m,
        event=hi_event,
        n_erosions=ero.n_erosions,
        n_fallbacks=ero.n_fallbacks,
    )


# --- static layer ----------------------------------------------------------------------
def _clamp01(v: float) -> float:
    return min(max(float(v), 0.0), 1.0)


def _static(territory: Territory) -> tuple[StaticProfile, CorridorFactor]:
    poly = territory.polygon
    area = float(poly.area)
    x0, y0, x1, y1 = poly.bounds
    corridor = corridor_factor(poly)
    prof = StaticProfile(
        kappa=_clamp01(1.0 - area / float(poly.convex_hull.area)),  # eq. (1)
        rho_o=_clamp01(territory.obstacles.area_m2() / area),  # eq. (2)
        gamma=corridor.gamma,
        delta=_clamp01(area / ((x1 - x0) * (y1 - y0))),
        Q=_clamp01(4.0 * math.pi * area / float(poly.length) ** 2),
    )
    return prof, corridor


def static_profile(territory: Territory) -> StaticProfile:
    """The static layer {κ, ρ_o, γ, δ, Q} of Ω, from the polygon geometry.

    * κ = 1 − |Ω|/|hull(Ω)|, eq. (1);
    * ρ_o = Σ π r_k² / |Ω|, eq. (2) (overlaps and parts outside Ω count in full);
    * γ, see :func:`corridor_factor`;
    * δ = |Ω| / |bbox(Ω)|;
    * Q = 4π|Ω| / |∂Ω|², ∂Ω including the hole rings.

    |Ω| is the polygon area with holes removed and obstacles *not* subtracted (they
    enter only through ρ_o). Each value is clamped to [0, 1]. Cost: a few ms for a
    simple polygon (about 40 inward buffers for γ).
    """
    return _static(territory)[0]


# --- boundary band ---------------------------------------------------------------------
def boundary_band_mask(
    territory: Territory, grid: CoverageGrid, band_m: float
) -> NDArray[np.bool_]:
    """(ny, nx) mask B: free cells whose centre is within ``band_m`` of the boundary.

    "Boundary" is the outer ring, the hole rings and the obstacle circles. Distances
    are exact (shapely distance to the rings on candidate cells, analytic for circles);
    a cell at exactly ``band_m`` is inside B.
    """
    free = grid.free
    iy, ix = np.nonzero(free)
    x = grid.centers_x[iy, ix]
    y = grid.centers_y[iy, ix]
    rings = territory.polygon.boundary
    # Candidates through a slightly fat band polygon (cheap, vectorised, prepared),
    # then the exact distance on candidates only.
    fat = shapely.buffer(rings, band_m * 1.05 + 1e-9, quad_segs=_BAND_QUAD_SEGS)
    shapely.prepare(fat)
    cand = np.flatnonzero(shapely.intersects_xy(fat, x, y))
    near = np.zeros(x.shape, dtype=bool)
    if cand.size:
        d = shapely.distance(rings, shapely.points(x[cand], y[cand]))
        near[cand] = d <= band_m
    obs = territory.obstacles
    for (cx, cy), r in zip(obs.center_m, obs.radius_m, strict=True):
        near |= np.hypot(x - cx, y - cy) - r <= band_m
    out = np.zeros(free.shape, dtype=bool)
    out[iy, ix] = near
    return out


# --- analyser --------------------------------------------------------------------------
class TerritoryAnalyser:
    """The paper's TerritoryAnalyzer: s(t) for the adaptive controller.

    Parameters
    ----------
    territory
        Ω; must be the grid's territory.
    grid
        The shared coverage grid (read only).
    slow_period_s
        Δt_slow, seconds: C_u and β are recomputed when ``t_s − last ≥ slow_period_s``
        (and on the first call).
    boundary_band_m
        Width of the boundary band B for β, metres. None: one cell diagonal
        (√2 · cell_size_m), so every free cell that touches a non-free cell by side or
        corner is in B. Pass the fleet's mean scan radius to make B the strip a drone
        must fly close to the edge to cover.
    min_cluster_cells
        Clusters of unscanned cells smaller than this are noise for C_u (1 keeps all,
        as DBSCAN with min_samples = 1 does).

    Raises
    ------
    ScenarioError
        On a non-positive period, band or cluster size.
    ValueError
        If ``grid`` was built on another territory.

    Notes
    -----
    :meth:`profile` costs O(1) between slow refreshes (two attribute reads and two small
    objects). A slow refresh costs O(cells): the 8-connected labelling of the unscanned
    mask and one masked count for β.
    """

    def __init__(
        self,
        territory: Territory,
        grid: CoverageGrid,
        *,
        slow_period_s: float = 10.0,
        boundary_band_m: float | None = None,
        min_cluster_cells: int = 1,
    ) -> None:
        try:
            period = float(slow_period_s)
        except (TypeError, ValueError):
            period = math.nan
        if not (math.isfinite(period) and period > 0):
            raise ScenarioError("analyser.slow_period_s", slow_period_s, "a number > 0 (s)")
        try:
            band = (
                math.sqrt(2.0) * grid.cell_size_m
                if boundary_band_m is None
                else float(boundary_band_m)
            )
        except (TypeError, ValueError):
            band = math.nan
        if not (math.isfinite(band) and band > 0):
            raise ScenarioError("analyser.boundary_band_m", boundary_band_m, "a number > 0 (m)")
        if isinstance(min_cluster_cells, bool) or not (
            isinstance(min_cluster_cells, int | np.integer) and min_cluster_cells >= 1
        ):
            raise ScenarioError("analyser.min_cluster_cells", min_cluster_cells, "an integer >= 1")
        if grid.territory is not territory and not grid.territory.polygon.equals(territory.polygon):
            raise ValueError("the coverage grid was built on another territory")
        self.territory = territory
        self.grid = grid
        self.slow_period_s = period
        self.boundary_band_m = float(band)
        self.min_cluster_cells = int(min_cluster_cells)
        self.static, self.corridor = _static(territory)
        #: (ny, nx) the boundary band B used by β.
        self.boundary_mask: NDArray[np.bool_] = boundary_band_mask(
            territory, grid, self.boundary_band_m
        )
        #: Clusters of unscanned free cells at the last slow refresh (None before it).
        self.clusters: Clusters | None = None
        #: Number of slow refreshes so far.
        self.slow_refreshes = 0
        self._last_slow_s: float | None = None
        self._last_t_s: float | None = None
        self._C_u = 0
        self._beta = 0.0

    @property
    def last_refresh_s(self) -> float | None:
        """Mission time of the last slow refresh, s (None before the first)."""
        return self._last_slow_s

    def refresh(self, t_s: float) -> None:
        """Recompute the slow metrics C_u and β now, whatever the cache says."""
        unscanned = self.grid.unscanned
        self.clusters = label_clusters(
            unscanned, self.grid.origin_m, self.grid.cell_size_m, self.min_cluster_cells
        )
        self._C_u = self.clusters.count
        n_u = int(np.count_nonzero(unscanned))
        # β = |U ∩ B| / |U|: the share of the remaining work pressed against the boundary.
        self._beta = float(np.count_nonzero(unscanned & self.boundary_mask)) / n_u if n_u else 0.0
        self._last_slow_s = float(t_s)
        self.slow_refreshes += 1

    def profile(self, t_s: float) -> TerritoryProfile:
        """s(t) at mission time ``t_s`` (seconds, non-decreasing across calls).

        φ and ρ_r are read from the grid (always current); C_u and β are those of the
        last slow refresh, which is redone when ``t_s − last ≥ slow_period_s``.
        """
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        if self._last_t_s is not None and t_s < self._last_t_s:
            raise ValueError(f"t_s went backwards: {t_s} s after {self._last_t_s} s")
        self._last_t_s = float(t_s)
        # The 1e-9 s slack keeps t = k·tick (e.g. 100 × 0.1 s summed = 9.99999999999998)
        # from missing its refresh and waiting a whole adaptation period more.
        due = self._last_slow_s is None or t_s - self._last_slow_s >= self.slow_period_s - 1e-9
        if due:
            self.refresh(t_s)
        dyn = DynamicProfile(
            phi=self.grid.phi, rho_r=self.grid.rho_r, C_u=self._C_u, beta=self._beta
        )
        return TerritoryProfile(static=self.static, dynamic=dyn)


# --- local profiles (mode adaptive_local) ----------------------------------------------
#: Default side W of a drone's neighbourhood window, metres (``[controller] local_window_m``).
DEFAULT_LOCAL_WINDOW_M = 200.0


def window_static(territory: Territory, box: Polygon) -> StaticProfile | None:
    """The static layer of Ω ∩ ``box`` (None when the window holds no area of Ω).

    The definitions of :func:`static_profile` on the clipped polygon P = Ω ∩ box, with one
    change: ρ_o counts the part of each obstacle disc inside the box (a disc on the window
    edge counts in part), over |P|. The window's cut edges are no boundary of Ω, but they
    are of P: an open window clips to a rectangle (κ = 0, γ = δ = 1), a window across a
    bottleneck between two rooms splits under erosion (γ < 1/2), as on a whole map.
    """
    parts = _polygon_parts(shapely.intersection(territory.polygon, box), 0.0)
    if not parts:
        return None
    poly: Polygon | MultiPolygon = parts[0] if len(parts) == 1 else MultiPolygon(parts)
    area = float(poly.area)
    if area <= 0.0:
        return None
    x0, y0, x1, y1 = poly.bounds
    obst = 0.0
    obs = territory.obstacles
    for (cx, cy), r in zip(obs.center_m, obs.radius_m, strict=True):
        disc = Point(float(cx), float(cy)).buffer(float(r), quad_segs=EROSION_QUAD_SEGS)
        obst += float(shapely.intersection(disc, box).area)
    return StaticProfile(
        kappa=_clamp01(1.0 - area / float(poly.convex_hull.area)),
        rho_o=_clamp01(obst / area),
        gamma=corridor_factor(poly).gamma,
        delta=_clamp01(area / ((x1 - x0) * (y1 - y0))),
        Q=_clamp01(4.0 * math.pi * area / float(poly.length) ** 2),
    )


class LocalAnalyser:
    """s(t) of each drone's neighbourhood: a square window of side W around it.

    Windows sit on a lattice of spacing W/2 from the grid's lower-left corner; a drone
    uses the window of its nearest lattice point, so it is at most W/4 from the window's
    centre along x and y (and the window always holds the W/2 square centred on it).
    The lattice keeps the expensive static metrics (κ, ρ_o, γ, δ: ~40 GEOS erosions for γ)
    to one computation per window, cached by lattice index the first time a drone enters
    it, so the cost grows with the windows flown, not with time or drones.

    The dynamic metrics are those of the coverage grid restricted to the free cells whose
    centres lie in the window, recomputed at every call (a window has ~(W/cell)² cells):

    * φ_w = scanned / free cells of the window;
    * ρ_r,w = Σ max(v − 1, 0) / Σ v over the window's visit counts v (a scan event on an
      already-scanned cell is redundant, as for ρ_r);
    * C_u,w = clusters of the window's unscanned free cells (8-connected, as C_u);
    * β_w = |U_w ∩ B| / |U_w|, with B the whole map's boundary band (the window's cut
      edges are not a boundary of Ω).

    Parameters
    ----------
    analyser
        The whole-map analyser (its grid, boundary band, cluster noise filter, and its
        static layer for a window that holds no area of Ω).
    window_m
        W, metres (> 0).
    """

    def __init__(self, analyser: TerritoryAnalyser, window_m: float = DEFAULT_LOCAL_WINDOW_M):
        if not (isinstance(window_m, int | float) and math.isfinite(window_m) and window_m > 0):
            raise ScenarioError("controller.local_window_m", window_m, "a number > 0 (m)")
        self.analyser = analyser
        self.grid = grid = analyser.grid
        self.window_m = float(window_m)
        self.spacing_m = 0.5 * self.window_m
        self._static: dict[tuple[int, int], StaticProfile] = {}
        self._cx = grid.centers_x[0, :]  # (nx,) cell-centre x
        self._cy = grid.centers_y[:, 0]  # (ny,) cell-centre y

    def window_index(self, pos_m: NDArray[np.float64]) -> NDArray[np.int64]:
        """(n, 2) lattice index (i, j) of the window of each position (n, 2), metres."""
        rel = (np.asarray(pos_m, dtype=np.float64) - self.grid.origin_m) / self.spacing_m
        return np.round(rel).astype(np.int64)

    def window_center_m(self, index: tuple[int, int]) -> tuple[float, float]:
        """Centre of lattice window ``index``, metres."""
        ox, oy = self.grid.origin_m
        return float(ox + index[0] * self.spacing_m), float(oy + index[1] * self.spacing_m)

    def _box(self, index: tuple[int, int]) -> Polygon:
        cx, cy = self.window_center_m(index)
        h = 0.5 * self.window_m
        return shapely.box(cx - h, cy - h, cx + h, cy + h)

    def static_of(self, index: tuple[int, int]) -> StaticProfile:
        """The static layer of window ``index`` (cached)."""
        st = self._static.get(index)
        if st is None:
            st = window_static(self.analyser.territory, self._box(index))
            if st is None:  # no area of Ω in the window (a drone far outside): whole map
                st = self.analyser.static
            self._static[index] = st
        return st

    @property
    def windows_computed(self) -> int:
        """Lattice windows whose static layer has been computed so far."""
        return len(self._static)

    def _slices(self, index: tuple[int, int]) -> tuple[slice, slice]:
        cx, cy = self.window_center_m(index)
        h = 0.5 * self.window_m
        xs = np.flatnonzero(np.abs(self._cx - cx) <= h)
        ys = np.flatnonzero(np.abs(self._cy - cy) <= h)
        if not xs.size or not ys.size:
            return slice(0, 0), slice(0, 0)
        return slice(int(ys[0]), int(ys[-1]) + 1), slice(int(xs[0]), int(xs[-1]) + 1)

    def dynamic_of(self, index: tuple[int, int]) -> DynamicProfile:
        """The dynamic layer of window ``index`` now."""
        sy, sx = self._slices(index)
        g = self.grid
        free = g.free[sy, sx]
        visits = g.visits[sy, sx]
        n_free = int(np.count_nonzero(free))
        if n_free == 0:
            return DynamicProfile(phi=0.0, rho_r=0.0, C_u=0, beta=0.0)
        v = np.where(free, visits, 0).astype(np.int64)
        scanned = v > 0
        events = int(v.sum())
        redundant = int(np.maximum(v - 1, 0).sum())
        unscanned = free & ~scanned
        n_u = int(np.count_nonzero(unscanned))
        origin = g.origin_m + g.cell_size_m * np.array([sx.start, sy.start], dtype=np.float64)
        clusters = label_clusters(unscanned, origin, g.cell_size_m, self.analyser.min_cluster_cells)
        band = self.analyser.boundary_mask[sy, sx]
        return DynamicProfile(
            phi=float(np.count_nonzero(scanned)) / n_free,
            rho_r=redundant / events if events else 0.0,
            C_u=clusters.count,
            beta=float(np.count_nonzero(unscanned & band)) / n_u if n_u else 0.0,
        )

    def profiles(self, pos_m: NDArray[np.float64]) -> list[TerritoryProfile]:
        """s(t) of every drone's window; ``pos_m`` (n, 2) the drones' positions, metres.

        Drones that share a window share one computation.
        """
        idx = self.window_index(pos_m)
        done: dict[tuple[int, int], TerritoryProfile] = {}
        out: list[TerritoryProfile] = []
        for i, j in idx:
            key = (int(i), int(j))
            prof = done.get(key)
            if prof is None:
                prof = done[key] = TerritoryProfile(self.static_of(key), self.dynamic_of(key))
            out.append(prof)
        return out
