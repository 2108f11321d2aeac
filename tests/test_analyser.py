"""TerritoryAnalyser: static metrics on hand-derived shapes, γ, the slow cache, β.

Tolerances: γ's bisection stops at tol = rtol · w̄ (rtol = 1e-3). The error budget
(docs/analyser.md) is |r_crit − r*| ≤ 1.2 · tol, i.e. γ within 6e-4 of its exact value,
plus ≤ 3e-4 · r_crit from the arc chords (quad_segs = 32). The γ tests use 2e-3.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Point, Polygon, box

import chaoswarm.algorithm.analyser as an_mod
from chaoswarm.algorithm.analyser import (
    ErosionEvent,
    TerritoryAnalyser,
    boundary_band_mask,
    corridor_factor,
    static_profile,
)
from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles

G_TOL = 2e-3

SQUARE = [(0, 0), (10, 0), (10, 10), (0, 10)]
L_SHAPE = [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]
U_SHAPE = [(0, 0), (4, 0), (4, 3), (3, 3), (3, 1), (1, 1), (1, 3), (0, 3)]
DUMBBELL = [
    (0, 0), (100, 0), (100, 45), (150, 45), (150, 0), (250, 0),
    (250, 100), (150, 100), (150, 55), (100, 55), (100, 100), (0, 100),
]  # fmt: skip
#: 100×100 room, 10 m × 50 m corridor, 40×40 room
UNEQUAL_DUMBBELL = [
    (0, 0), (100, 0), (100, 45), (150, 45), (150, 30), (190, 30),
    (190, 70), (150, 70), (150, 55), (100, 55), (100, 100), (0, 100),
]  # fmt: skip
RECT_10x6 = [(0, 0), (10, 0), (10, 6), (0, 6)]


def _disc(r: float, quad_segs: int = 64) -> list[tuple[float, float]]:
    return list(Point(0, 0).buffer(r, quad_segs=quad_segs).exterior.coords)[:-1]


# --- static metrics on hand-derived shapes ---------------------------------------------
def test_square() -> None:
    """Square of side a = 10: hull = bbox = Ω, so κ = 0, δ = 1; Q = 4π a²/(4a)² = π/4.

    γ: Ω erodes to a shrinking square and empties at r = a/2 = 5 with no split;
    w̄ = a²/(4a) = a/4 = 2.5, so γ = 5 / (2 · 2.5) = 1.
    """
    s = static_profile(Territory(SQUARE))
    assert s.kappa == pytest.approx(0.0, abs=1e-12)
    assert s.delta == pytest.approx(1.0)
    assert pytest.approx(math.pi / 4) == s.Q
    assert s.rho_o == 0.0
    assert s.gamma == pytest.approx(1.0, abs=G_TOL)
    c = corridor_factor(Territory(SQUARE).polygon)
    assert c.event is ErosionEvent.EMPTY
    assert c.r_crit_m == pytest.approx(5.0, abs=2.5e-3)
    assert c.half_width_m == pytest.approx(2.5)


def test_l_shape() -> None:
    """L = [0,2]² minus [1,2]² (unit arms). |Ω| = 3, |∂Ω| = 8.

    κ: the hull cuts the corner triangle (1,2),(2,1),(2,2): |H| = 4 − 1/2 = 3.5,
    κ = 1 − 3/3.5 = 1/7. δ = 3/4. Q = 4π·3/64 = 3π/16.
    γ: the largest inscribed disc sits in the corner square touching x = 0, y = 0 and
    the reflex vertex (1,1): centre (c,c), c = √2(1 − c) → c = 2 − √2 ≈ 0.586. The arms
    (width 1) vanish at r = 1/2 but that leaves one piece, so no split: r_crit = 2 − √2,
    w̄ = 3/8, γ = (2 − √2)/(3/4) = 4(2 − √2)/3 ≈ 0.781.
    """
    s = static_profile(Territory(L_SHAPE))
    assert s.kappa == pytest.approx(1 / 7)
    assert s.delta == pytest.approx(0.75)
    assert pytest.approx(3 * math.pi / 16) == s.Q
    assert s.gamma == pytest.approx(4 * (2 - math.sqrt(2)) / 3, abs=G_TOL)
    assert corridor_factor(Polygon(L_SHAPE)).event is ErosionEvent.EMPTY


def test_u_shape_is_concave() -> None:
    """U = [0,4]×[0,3] minus the notch [1,3]×[1,3]: |Ω| = 8, |H| = 12, κ = 1/3 > 0.3.

    δ = 8/12 = 2/3; |∂Ω| = 4+3+1+2+2+2+1+3 = 18, Q = 32π/324 = 8π/81.
    γ: every limb is 1 wide. At r = 1/2 the base strip [1,3]×[0,1] disappears while the
    two corner discs (inradius 2 − √2 > 1/2, as for the L) survive: a split at r = 1/2.
    w̄ = 8/18 = 4/9, γ = (1/2)/(8/9) = 9/16.
    """
    s = static_profile(Territory(U_SHAPE))
    assert s.kappa == pytest.approx(1 / 3)
    assert s.kappa > 0.3
    assert s.delta == pytest.approx(2 / 3)
    assert pytest.approx(8 * math.pi / 81) == s.Q
    assert s.gamma == pytest.approx(9 / 16, abs=G_TOL)
    c = corridor_factor(Polygon(U_SHAPE))
    assert c.event is ErosionEvent.SPLIT
    assert c.r_crit_m == pytest.approx(0.5, abs=1e-3)


def test_rectangle_with_hole() -> None:
    """[0,10]×[0,6] with the hole [4,6]×[2,4]: |Ω| = 60 − 4 = 56.

    The hull ignores holes: |H| = 60, κ = 1/15; bbox = 60, δ = 14/15.
    |∂Ω| = 32 + 8 = 40 (hole ring included), Q = 4π·56/1600 = 0.14π.
    γ: the strips above and below the hole are 2 wide; at r = 1 both vanish and the
    left and right blocks (inradius 2) separate: split at r = 1. w̄ = 56/40 = 1.4,
    γ = 1/2.8 = 5/14.
    """
    t = Territory(RECT_10x6, holes=[[(4, 2), (6, 2), (6, 4), (4, 4)]])
    s = static_profile(t)
    assert s.kappa == pytest.approx(1 / 15)
    assert s.delta == pytest.approx(14 / 15)
    assert pytest.approx(0.14 * math.pi) == s.Q
    assert s.gamma == pytest.approx(5 / 14, abs=G_TOL)
    assert corridor_factor(t.polygon).event is ErosionEvent.SPLIT


def test_off_centre_hole_counts_components_not_holes() -> None:
    """Hole [4,6]×[1,3] in [0,10]×[0,6]: gaps 1 below, 3 above, 4 left and right.

    At r = 1/2 the lower gap closes: the hole opens to the outside and the ring becomes
    a C, but there is still one component, so by our rule it is not a bottleneck (there
    is a way round). At r = 3/2 the upper gap closes and the left and right blocks
    (inradius ≈ 2) separate: r_crit = 3/2.
    |Ω| and |∂Ω| as for the centred hole: γ = 1.5/2.8 = 15/28.
    """
    t = Territory(RECT_10x6, holes=[[(4, 1), (6, 1), (6, 3), (4, 3)]])
    c = corridor_factor(t.polygon)
    assert c.event is ErosionEvent.SPLIT
    assert c.r_crit_m == pytest.approx(1.5, abs=2e-3)
    assert c.gamma == pytest.approx(15 / 28, abs=G_TOL)


def test_obstacle_density_and_what_obstacles_do_not_change() -> None:
    """100×50 rectangle, discs r = 5 and r = 10: ρ_o = π(25 + 100)/5000 = π/40.

    Obstacles are not subtracted from Ω: κ, δ, Q, γ are those of the bare rectangle.
    """
    rect = [(0, 0), (100, 0), (100, 50), (0, 50)]
    obs = Obstacles(np.array([[25.0, 25.0], [70.0, 25.0]]), np.array([5.0, 10.0]))
    bare, with_obs = static_profile(Territory(rect)), static_profile(Territory(rect, obstacles=obs))
    assert with_obs.rho_o == pytest.approx(math.pi / 40)
    for k in ("kappa", "delta", "Q", "gamma"):
        assert getattr(with_obs, k) == getattr(bare, k)


def test_obstacle_density_is_clamped() -> None:
    """A 10×10 square with a disc of radius 10: 100π/100 = π > 1 → ρ_o = 1."""
    obs = Obstacles(np.array([[5.0, 5.0]]), np.array([10.0]))
    assert static_profile(Territory(SQUARE, obstacles=obs)).rho_o == 1.0


# --- γ ----------------------------------------------------------------------------------
def test_gamma_dumbbell_is_narrow() -> None:
    """Two 100×100 rooms joined by a 10 × 50 m corridor.

    |Ω| = 2·10⁴ + 500 = 20500; |∂Ω| = 2(400 − 10) + 2·50 = 880; w̄ = 20500/880 ≈ 23.30.
    The corridor (half-width 5) pinches off at r = 5 while each room (inradius 50)
    survives: r_crit = 5, γ = 5/(2·23.30) = 0.1073 < 0.5. The literal "empty" radius
    would be 50 (γ = 1): the split rule is what sees the bottleneck.
    """
    c = corridor_factor(Polygon(DUMBBELL))
    assert c.event is ErosionEvent.SPLIT
    assert c.half_width_m == pytest.approx(20500 / 880)
    assert c.r_crit_m == pytest.approx(5.0, abs=0.03)
    assert c.gamma == pytest.approx(5 / (2 * 20500 / 880), abs=G_TOL)
    assert c.gamma < 0.5
    assert static_profile(Territory(SQUARE)).gamma > 0.99


def test_gamma_sweep_finds_the_first_event() -> None:
    """Unequal dumbbell (100 m room, 10 m corridor, 40 m room).

    The predicate "empty or split" is true on [5, 20) (two rooms), false on [20, 50)
    (the small room is gone, one piece left) and true from 50. Pure bisection on
    [0, 50] tests r = 25 first, sees one piece and converges to 50; the sweep brackets
    the first event. |Ω| = 10⁴ + 500 + 1600 = 12100, |∂Ω| = 390 + 100 + 150 = 640.
    """
    c = corridor_factor(Polygon(UNEQUAL_DUMBBELL))
    assert c.event is ErosionEvent.SPLIT
    assert c.r_crit_m == pytest.approx(5.0, abs=0.03)
    assert c.gamma == pytest.approx(5 / (2 * 12100 / 640), abs=G_TOL)
    naive = corridor_factor(Polygon(UNEQUAL_DUMBBELL), sweep_steps=1)
    assert naive.event is ErosionEvent.EMPTY
    assert naive.r_crit_m == pytest.approx(50.0, abs=0.05)


def test_gamma_disc_is_one() -> None:
    """A regular 256-gon of circumradius R is tangential: |Ω| = r_in·|∂Ω|/2, so
    w̄ = r_in/2 and, with r_crit = r_in, γ = 1 exactly (a true disc: R/(2·R/2) = 1)."""
    assert static_profile(Territory(_disc(50.0))).gamma == pytest.approx(1.0, abs=G_TOL)


@settings(max_examples=15, deadline=None)
@given(a=st.floats(0.01, 100.0), aspect=st.floats(1.0, 200.0))
def test_gamma_rectangle(a: float, aspect: float) -> None:
    """a × L rectangle, L ≥ a: empties at r = a/2 (no split), w̄ = aL/(2(a + L)),
    γ = (a/2)/(aL/(a + L)) = 1/2 + a/(2L): 1 for a square, → 1/2 from above as L grows."""
    length = a * aspect
    c = corridor_factor(box(0, 0, length, a))
    assert c.gamma == pytest.approx(0.5 + a / (2 * length), abs=G_TOL)
    assert c.gamma >= 0.5 - G_TOL


def test_gamma_paper_rectangle_and_speed() -> None:
    """530 × 400 m: γ = 1/2 + 400/1060 = 0.8774 (timing is in the report, not here)."""
    assert static_profile(Territory([(0, 0), (530, 0), (530, 400), (0, 400)])).gamma == (
        pytest.approx(0.5 + 400 / 1060, abs=G_TOL)
    )


@pytest.mark.parametrize(
    ("geom", "expected"),
    [
        # thin slivers: γ = 1/2 + a/(2L)
        (box(0, 0, 100, 0.01), 0.5 + 0.01 / 200),
        (affinity.rotate(box(0, 0, 500, 1), 33.3, origin=(0, 0)), 0.5 + 1 / 1000),
        # a needle triangle is tangential: γ = 1 (see docs/analyser.md, known limits)
        (Polygon([(0, 0), (1, 0), (0.5, 100)]), 1.0),
    ],
)
def test_gamma_thin_shapes(geom: Polygon, expected: float) -> None:
    c = corridor_factor(geom)
    assert c.gamma == pytest.approx(expected, abs=G_TOL)
    assert c.n_fallbacks == 0


@settings(max_examples=10, deadline=None)
@given(
    scale=st.floats(1e-2, 1e3),
    dx=st.floats(-1e4, 1e4),
    dy=st.floats(-1e4, 1e4),
    shape=st.sampled_from([L_SHAPE, U_SHAPE, DUMBBELL]),
)
def test_static_profile_is_scale_and_translation_invariant(
    scale: float, dx: float, dy: float, shape: list
) -> None:
    base = static_profile(Territory(shape))
    moved = static_profile(Territory([(x * scale + dx, y * scale + dy) for x, y in shape]))
    for k in ("kappa", "delta", "Q"):
        assert getattr(moved, k) == pytest.approx(getattr(base, k), rel=1e-6)
    assert moved.gamma == pytest.approx(base.gamma, abs=G_TOL)


# --- robustness of the erosion -----------------------------------------------------------
def test_guard_recovers_from_spurious_empty_buffer(monkeypatch: pytest.MonkeyPatch) -> None:
    """GEOS bug class of shapely #1932: a valid inward buffer comes back EMPTY once the
    result gets small. Simulated on a 10 m square for every result under 50 m² (r > 1.46)
    in both buffer paths; the inscribed-disc guard rejects those and the band
    difference restores r_crit = 5."""
    real = an_mod._negative_buffer

    def broken(poly, r, quad_segs):  # type: ignore[no-untyped-def]
        out = real(poly, r, quad_segs)
        return Polygon() if out.area < 50.0 else out

    monkeypatch.setattr(an_mod, "_negative_buffer", broken)
    c = corridor_factor(box(0, 0, 10, 10))
    assert c.n_fallbacks > 0
    # budget with a blind guard: (0.6 + 1 + 0.5)·tol + 2e-3·r_in, tol = 2.5e-3
    assert c.r_crit_m == pytest.approx(5.0, abs=2.1 * 2.5e-3 + 2e-3 * 5)


def test_guard_rejects_unchanged_input(monkeypatch: pytest.MonkeyPatch) -> None:
    """A buffer that hands back its input uneroded (for results of 10⁴–1.7·10⁴ m², i.e.
    r ≈ 1.5–13 m on the dumbbell) would hide the corridor split at r = 5; the area and
    vertex-distance guards reject it and the band difference finds the split."""
    real = an_mod._negative_buffer

    def garbage(poly, r, quad_segs):  # type: ignore[no-untyped-def]
        out = real(poly, r, quad_segs)
        return poly if 1e4 < out.area < 1.7e4 else out

    monkeypatch.setattr(an_mod, "_negative_buffer", garbage)
    c = corridor_factor(Polygon(DUMBBELL))
    assert c.n_fallbacks > 0
    assert c.event is ErosionEvent.SPLIT
    assert c.r_crit_m == pytest.approx(5.0, abs=0.03)


def test_invalid_buffer_output_is_repaired() -> None:
    """An invalid (self-intersecting) result is repaired with make_valid before the
    components are counted: a bow-tie is two triangles, not one polygon."""
    bowtie = Polygon([(0, 0), (2, 2), (2, 0), (0, 2)])
    assert not bowtie.is_valid
    parts = an_mod._polygon_parts(bowtie, 0.0)
    assert len(parts) == 2
    assert sum(p.area for p in parts) == pytest.approx(2.0)


def test_geos_issue_1932_polygon() -> None:
    """The polygon of shapely #1932. On GEOS 3.14.1 buffer(−3.8) is fine again, but every
    inward buffer beyond ≈ 9.63 m returns EMPTY (so does the band difference) although
    the inscribed disc has radius 10.23 m. The disc guard rejects those, the composed
    erosion E(r) = E_{r−r₀}(E(r₀)) gets them right, and r_crit reaches the inradius."""
    wkt = (
        "POLYGON ((833454.7163917861 6312507.405413097, 833455.3726665961 6312510.208920742, "
        "833456.301153878 6312514.207390314, 833492.2432584754 6312537.770332065, "
        "833493.0901320165 6312536.098774815, 833502.6580673696 6312517.561360772, "
        "833503.9404352929 6312515.0542803425, 833454.7163917861 6312507.405413097))"
    )
    c = corridor_factor(shapely.from_wkt(wkt))
    assert c.event is ErosionEvent.EMPTY
    assert c.r_crit_m == pytest.approx(c.inradius_m, abs=1.2e-3 * c.half_width_m)
    assert c.inradius_m == pytest.approx(10.2297, abs=1e-3 * c.half_width_m)


def test_corridor_factor_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="rtol"):
        corridor_factor(box(0, 0, 1, 1), rtol=0.0)
    with pytest.raises(ValueError, match="positive area"):
        corridor_factor(Polygon())


# --- dynamic layer ----------------------------------------------------------------------
def _grid_20x10() -> tuple[Territory, CoverageGrid]:
    t = Territory([(0, 0), (20, 0), (20, 10), (0, 10)])
    return t, CoverageGrid(t, 1.0, n_drones=1)


def _scan(grid: CoverageGrid, iy: np.ndarray, ix: np.ndarray) -> None:
    """Mark exactly the cells (iy, ix): one pseudo-drone per cell, radius 0.4 cell."""
    pos = grid.cell_center(np.asarray(iy), np.asarray(ix))
    n = pos.shape[0]
    grid.mark(pos, np.full(n, 0.4 * grid.cell_size_m), np.ones(n, bool))


def test_slow_metrics_are_cached_for_the_period() -> None:
    """C_u is 1 at t = 0; a scanned column x ∈ [9, 10] then splits U in two. C_u must
    read 1 until t − 0 ≥ 10 s, then 2; φ follows the grid at once."""
    t, g = _grid_20x10()
    an = TerritoryAnalyser(t, g)
    p0 = an.profile(0.0)
    assert (p0.C_u, p0.phi, an.slow_refreshes) == (1, 0.0, 1)
    _scan(g, np.arange(10), np.full(10, 9))
    p5 = an.profile(5.0)
    assert p5.C_u == 1
    assert p5.phi == pytest.approx(10 / 200)  # fast metric: current
    assert an.profile(9.999).C_u == 1
    assert an.slow_refreshes == 1
    p10 = an.profile(10.0)  # t − last ≥ Δt_slow: refresh
    assert p10.C_u == 2
    assert an.slow_refreshes == 2
    assert an.last_refresh_s == 10.0
    assert an.clusters is not None and sorted(an.clusters.sizes.tolist()) == [90, 100]


def test_refresh_is_not_lost_to_rounding() -> None:
    """t accumulated as 100 × 0.1 s is 9.99999999999998 s, not 10: still a refresh."""
    t, g = _grid_20x10()
    an = TerritoryAnalyser(t, g)
    an.profile(0.0)
    t_s = sum([0.1] * 100)
    assert t_s < 10.0
    an.profile(t_s)
    assert an.slow_refreshes == 2


def test_custom_period_and_forced_refresh() -> None:
    t, g = _grid_20x10()
    an = TerritoryAnalyser(t, g, slow_period_s=2.0)
    an.profile(0.0)
    _scan(g, np.arange(10), np.full(10, 9))
    assert an.profile(1.5).C_u == 1
    assert an.profile(2.0).C_u == 2
    _scan(g, np.full(20, 4), np.arange(20))  # a row through both halves: 4 clusters
    an.refresh(2.1)
    assert an.profile(2.2).C_u == 4


def test_beta_start_interior_and_done() -> None:
    """20×10 m, 1 m cells, grid-aligned: free-cell centres lie 0.5, 1.5, ... m from the
    edge. Default band √2 m keeps only the outer ring: |B| = 200 − 18·8 = 56, so
    β(0) = 56/200 = 0.28. Scanning the 18×8 interior leaves U = B: β = 1. Scanning all
    leaves U = ∅: β = 0 and C_u = 0."""
    t, g = _grid_20x10()
    an = TerritoryAnalyser(t, g)
    assert an.boundary_mask.sum() == 56
    assert an.profile(0.0).beta == pytest.approx(0.28)
    iy, ix = np.mgrid[1:9, 1:19]
    _scan(g, iy.ravel(), ix.ravel())
    assert an.profile(5.0).beta == pytest.approx(0.28)  # cached
    p = an.profile(10.0)
    assert p.beta == pytest.approx(1.0)
    assert p.C_u == 1  # the ring is one 8-connected cluster
    iy, ix = np.mgrid[0:10, 0:20]
    _scan(g, iy.ravel(), ix.ravel())
    p = an.profile(20.0)
    assert (p.beta, p.C_u, p.phi) == (0.0, 0, 1.0)


def test_beta_band_from_scan_radius() -> None:
    """Band 2 m keeps the rings at 0.5 and 1.5 m: |B| = 200 − 16·6 = 104, β(0) = 0.52."""
    t, g = _grid_20x10()
    assert TerritoryAnalyser(t, g, boundary_band_m=2.0).profile(0.0).beta == pytest.approx(0.52)


@pytest.mark.parametrize("band_m", [0.7, 1.0 * math.sqrt(2), 2.3])
def test_boundary_mask_matches_brute_force(band_m: float) -> None:
    """B against an independent oracle: exact point distance to every ring and circle."""
    obs = Obstacles(np.array([[6.0, 6.2], [14.3, 3.1]]), np.array([1.7, 0.4]))
    hole = [(10.2, 5.0), (12.6, 5.4), (11.1, 8.3)]
    t = Territory([(0, 0), (20, 0), (17, 10), (0, 12)], holes=[hole], obstacles=obs)
    g = CoverageGrid(t, 0.5, n_drones=1)
    got = boundary_band_mask(t, g, band_m)
    want = np.zeros_like(g.free)
    rings = [t.polygon.exterior, *t.polygon.interiors]
    for iy, ix in zip(*np.nonzero(g.free), strict=True):
        p = Point(g.centers_x[iy, ix], g.centers_y[iy, ix])
        d = min(r.distance(p) for r in rings)
        d = min(
            d, *(p.distance(Point(c)) - r for c, r in zip(obs.center_m, obs.radius_m, strict=True))
        )
        want[iy, ix] = d <= band_m
    assert np.array_equal(got, want)
    assert not got[~g.free].any()


def test_fast_metrics_follow_the_grid_between_refreshes() -> None:
    t, g = _grid_20x10()
    an = TerritoryAnalyser(t, g)
    an.profile(0.0)
    one = np.array([[0.5, 0.5]])
    for x in (0.5, 1.5, 0.5, 1.5):  # one drone going back and forth: redundant events
        g.mark(np.array([[x, 0.5]]), np.array([0.4]), np.array([True]))
    g.mark(one, np.array([0.4]), np.array([True]))
    p = an.profile(1.0)
    assert g.rho_r > 0
    assert (p.phi, p.rho_r) == (g.phi, g.rho_r)
    assert p.to_json()["C_u"] == 1 and p.kappa == an.static.kappa


def test_min_cluster_cells_filters_noise() -> None:
    """Leave one isolated unscanned cell (0, 0) and a 3×3 block: 2 clusters, or 1 with
    min_cluster_cells = 2 (the single cell is noise)."""
    t, g = _grid_20x10()
    keep = np.zeros((10, 20), bool)
    keep[0, 0] = True
    keep[5:8, 10:13] = True
    iy, ix = np.nonzero(~keep)
    _scan(g, iy, ix)
    assert TerritoryAnalyser(t, g).profile(0.0).C_u == 2
    assert TerritoryAnalyser(t, g, min_cluster_cells=2).profile(0.0).C_u == 1


def test_bad_input() -> None:
    t, g = _grid_20x10()
    for kw, key in [
        ({"slow_period_s": 0.0}, "analyser.slow_period_s"),
        ({"slow_period_s": math.inf}, "analyser.slow_period_s"),
        ({"boundary_band_m": -1.0}, "analyser.boundary_band_m"),
        ({"boundary_band_m": "wide"}, "analyser.boundary_band_m"),
        ({"min_cluster_cells": 0}, "analyser.min_cluster_cells"),
    ]:
        with pytest.raises(ScenarioError) as e:
            TerritoryAnalyser(t, g, **kw)
        assert e.value.key == key
    other = Territory(SQUARE)
    with pytest.raises(ValueError, match="another territory"):
        TerritoryAnalyser(other, g)
    an = TerritoryAnalyser(t, g)
    an.profile(5.0)
    with pytest.raises(ValueError, match="backwards"):
        an.profile(4.0)
    with pytest.raises(ValueError, match="finite"):
        an.profile(math.nan)


def test_same_input_same_profile() -> None:
    t = Territory(DUMBBELL)
    a, b = static_profile(t), static_profile(Territory(DUMBBELL))
    assert a.to_json() == b.to_json()
