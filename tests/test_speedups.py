"""The speed-ups of engine, grid plant, coverage grid and clusters change no result.

Each fast path is checked against a plain reference implementation of the same definition
(the vectorised or exact code it short-cuts), and where the fast path claims bit-identity
(the same IEEE operations in the same order) the comparison is exact, not approximate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

import chaoswarm.algorithm.engine.chaos as chaos
import chaoswarm.algorithm.engine.chemistry as chem
from chaoswarm.algorithm.clusters import label_clusters
from chaoswarm.algorithm.engine import (
    ChaoticEngine,
    EngineConstants,
    logistic_orbit,
    neighbour_pairs,
    sample_rays,
    swarm_forces,
)
from chaoswarm.algorithm.params import BASELINE
from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.plant import Observation
from chaoswarm.plants.grid import GridPlant
from chaoswarm.plants.moves import ClearanceRaster


def _fleet(n: int, scan_width: float = 10.0) -> Fleet:
    return Fleet(
        model=("t",) * n,
        group=np.zeros(n, np.int64),
        cruise_speed_mps=np.full(n, 10.0),
        max_speed_mps=np.full(n, 15.0),
        scan_width_m=np.full(n, scan_width),
        battery_wh=np.full(n, 100.0),
        max_turn_rate_radps=np.full(n, math.radians(90.0)),
    )


def _square(side_m=200.0, cell_m=5.0, n=3, obstacles=None) -> CoverageGrid:
    t = Territory([[0, 0], [side_m, 0], [side_m, side_m], [0, side_m]], obstacles=obstacles)
    return CoverageGrid(t, cell_m, n)


# --- logistic map ---------------------------------------------------------------------------


def _orbit_reference(x, steps, rng):
    """The guard loop, one numpy step at a time (the definition)."""
    x = np.array(x, dtype=np.float64)
    u = np.empty((steps, x.shape[0]))
    for k in range(steps):
        x_next = 4.0 * x * (1.0 - x)
        bad = (x_next < 1e-12) | (x_next > 1.0 - 1e-12) | (np.abs(x_next - x) < 1e-12)
        if bad.any():
            x_next[bad] = rng.uniform(0.01, 0.99, int(bad.sum()))
        x = x_next
        u[k] = (2.0 / math.pi) * np.arcsin(np.sqrt(x))
    return u, x


@pytest.mark.parametrize("n", [1, 3, 40])  # Python-float path and numpy path
@pytest.mark.parametrize("seed", [0, 1])
def test_logistic_fast_path_is_bit_identical(n, seed):
    x0 = np.random.default_rng(seed).uniform(0.01, 0.99, n)
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    u, x = logistic_orbit(x0, 12, r1)
    ur, xr = _orbit_reference(x0, 12, r2)
    np.testing.assert_array_equal(u, ur)
    np.testing.assert_array_equal(x, xr)
    assert r1.random() == r2.random()  # the same rng draws (none)


@pytest.mark.parametrize("n", [2, 40])
def test_logistic_degenerate_states_fall_back_with_the_same_draws(n):
    x0 = np.full(n, 0.3)
    x0[0], x0[-1] = 0.5, 0.75  # 0.5 → 1 → 0 and the fixed point 3/4
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    u, x = logistic_orbit(x0, 5, r1)
    ur, xr = _orbit_reference(x0, 5, r2)
    np.testing.assert_array_equal(u, ur)
    np.testing.assert_array_equal(x, xr)
    assert r1.random() == r2.random()


# --- neighbour pairs and forces -------------------------------------------------------------

_KW = dict(safe_distance_m=15.0, neighbour_radius_m=60.0, sep_gain_max=10.0)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 8), spread=st.sampled_from([10.0, 40.0, 150.0]), seed=st.integers(0, 999))
def test_small_swarm_forces_are_bit_identical_to_the_vectorised_kernel(n, spread, seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, spread, (n, 2))
    hdg = rng.uniform(-math.pi, math.pi, n)
    small = chem._swarm_forces_small(pos, hdg, 60.0, **_KW)
    assert small is not None
    i, j, d = neighbour_pairs(pos, 60.0)
    for a, b in zip(small, swarm_forces(pos, hdg, i, j, d, **_KW), strict=True):
        np.testing.assert_array_equal(a, b)


def test_small_swarm_forces_defer_coincident_drones():
    pos = np.array([[5.0, 5.0], [5.0, 5.0], [30.0, 5.0]])
    assert chem._swarm_forces_small(pos, np.zeros(3), 60.0, **_KW) is None


# --- ray sampling ---------------------------------------------------------------------------


def _rays_reference(grid, pos, cand, footprint, lookahead, m):
    """Ray sampling written out sample by sample from its definition (floor, bounds)."""
    n, k = cand.shape
    w = np.zeros((n, k))
    entry = np.zeros((n, k), bool)
    blocked = np.zeros((n, k))
    hi = grid.origin_m + grid.cell_size_m * np.array([grid.nx, grid.ny])
    for a in range(n):
        own_in = bool(np.all(pos[a] >= grid.origin_m) and np.all(pos[a] < hi))
        iy0, ix0 = (int(v[0]) for v in grid.cell_of(pos[a][None]))
        own_free = own_in and bool(grid.free[iy0, ix0])
        dist = (footprint[a] + lookahead) * (np.arange(m) + 1.0) / m
        beyond = dist > footprint[a]
        first = int(np.argmax(beyond))
        for b in range(k):
            free, unsc = [], []
            for s in range(m):
                x = pos[a, 0] + math.cos(cand[a, b]) * dist[s]
                y = pos[a, 1] + math.sin(cand[a, b]) * dist[s]
                ix = math.floor((x - grid.origin_m[0]) / grid.cell_size_m)
                iy = math.floor((y - grid.origin_m[1]) / grid.cell_size_m)
                inb = 0 <= ix < grid.nx and 0 <= iy < grid.ny
                f = inb and bool(grid.free[iy, ix])
                free.append(f)
                unsc.append(f and grid.visits[iy, ix] == 0)
            ok = list(np.logical_and.accumulate(free)) if own_free else free
            good = [o and u for o, u in zip(ok, unsc, strict=True)]
            w[a, b] = sum(g for g, bb in zip(good, beyond, strict=True) if bb) / beyond.sum()
            entry[a, b] = good[first]
            blocked[a, b] = 1.0 - sum(ok) / m
    return w, entry, blocked


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 999), mixed=st.booleans())
def test_sample_rays_match_a_sample_by_sample_reference(seed, mixed):
    rng = np.random.default_rng(seed)
    obs = Obstacles(np.array([[60.0, 60.0]]), np.array([15.0]))
    grid = _square(120.0, 5.0, 4, obs)
    grid.visits[rng.random(grid.visits.shape) < 0.4] = 1
    pos = rng.uniform(-20.0, 140.0, (4, 2))  # some drones outside the grid
    cand = rng.uniform(-math.pi, math.pi, (4, 6))
    fp = np.array([5.0, 10.0, 5.0, 20.0]) if mixed else np.full(4, 10.0)
    got = sample_rays(grid, pos, cand, fp, 30.0, 9)
    w, entry, blocked = _rays_reference(grid, pos, cand, fp, 30.0, 9)
    # (Truncation of shifted coordinates and floor could only disagree within an ulp of
    # a cell edge, which random positions do not hit.)
    np.testing.assert_array_equal(got.w_unscan, w)
    np.testing.assert_array_equal(got.entry_unscanned, entry)
    np.testing.assert_array_equal(got.blocked, blocked)


# --- the engine's no-mask path equals its masked path ---------------------------------------


def test_engine_without_masks_equals_the_masked_path_for_the_same_drones():
    """3 drones alone vs the same 3 plus a 4th inactive one: the no-mask path (every drone
    active and reporting) and the masked path must give the others identical commands."""
    g3, g4 = _square(300.0, 5.0, 3), _square(300.0, 5.0, 4)
    e3 = ChaoticEngine(g3, _fleet(3), EngineConstants(), np.random.default_rng(1), 30.0)
    e4 = ChaoticEngine(g4, _fleet(4), EngineConstants(), np.random.default_rng(1), 30.0)
    e4.selector.chaos_x[:3] = e3.selector.chaos_x  # same chaotic states for the shared drones
    pos = np.array([[100.0, 100.0], [120.0, 100.0], [140.0, 110.0]])
    hdg = np.array([0.3, 1.0, -2.0])
    for k in range(80):
        g3.mark(pos, np.full(3, 5.0), np.ones(3, bool))
        g4.mark(np.vstack([pos, [[10.0, 10.0]]]), np.full(4, 5.0), np.array([1, 1, 1, 0], bool))
        o3 = Observation(
            k * 0.1, pos, hdg, np.zeros(3), np.ones(3, bool), np.ones(3, bool), np.zeros(3)
        )
        act4 = np.array([True, True, True, False])
        o4 = Observation(
            k * 0.1, np.vstack([pos, [[10.0, 10.0]]]), np.append(hdg, 0.0), np.zeros(4), act4, act4,
            np.zeros(4),
        )  # fmt: skip
        c3, c4 = e3.step(o3, BASELINE, 0.1), e4.step(o4, BASELINE, 0.1)
        np.testing.assert_array_equal(c3.heading_rad, c4.heading_rad[:3])
        np.testing.assert_array_equal(c3.speed_mps, c4.speed_mps[:3])
        assert c4.speed_mps[3] == 0.0
        hdg = c3.heading_rad
        pos = pos + (c3.speed_mps * 0.1)[:, None] * np.stack([np.cos(hdg), np.sin(hdg)], axis=1)


# --- coverage grid --------------------------------------------------------------------------


def _footprint_reference(grid, pos, radius):
    out = []
    for d, (p, r) in enumerate(zip(pos, radius, strict=True)):
        cells = np.flatnonzero(
            ((grid.centers_x - p[0]) ** 2 + (grid.centers_y - p[1]) ** 2 <= r * r) & grid.free
        )
        out += [(d, int(c)) for c in cells]
    return out


class _ReferenceMarks:
    """CoverageGrid.mark as first written (np.isin against the last footprint, np.unique),
    with the later rule that a drone left out of a mark keeps its last footprint."""

    def __init__(self, grid):
        self.visits = np.zeros(grid.nx * grid.ny, np.int64)
        self.prev = np.zeros(0, np.int64)
        self.n_scanned = self.events = self.redundant = 0
        self.size = grid.nx * grid.ny

    def mark(self, drone, cell, mask):
        keys = drone.astype(np.int64) * self.size + cell
        new = cell[~np.isin(keys, self.prev)]
        kept = self.prev[~mask[self.prev // self.size]]
        self.prev = np.concatenate([keys, kept])
        u, c = np.unique(new, return_counts=True)
        before = self.visits[u]
        self.visits[u] += c
        n_new = int(np.count_nonzero(before == 0))
        self.n_scanned += n_new
        self.events += new.size
        self.redundant += new.size - n_new
        return n_new


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 999), n=st.integers(1, 6))
def test_mark_and_footprint_equal_the_reference(seed, n):
    rng = np.random.default_rng(seed)
    obs = Obstacles(np.array([[50.0, 40.0]]), np.array([12.0]))
    grid = _square(100.0, 4.0, n, obs)
    ref = _ReferenceMarks(grid)
    radius = rng.choice([3.0, 6.0, 9.5], n)
    pos = rng.uniform(-10.0, 110.0, (n, 2))  # footprints cross the edges, some drones off Ω
    for _ in range(15):
        mask = rng.random(n) < 0.8
        d, c = grid.footprint_cells(pos[mask], radius[mask])
        assert list(zip(d.tolist(), c.tolist(), strict=True)) == _footprint_reference(
            grid, pos[mask], radius[mask]
        )
        idx = np.flatnonzero(mask)
        assert grid.mark(pos, radius, mask) == ref.mark(idx[d], c, mask)
        np.testing.assert_array_equal(grid.visits.ravel(), ref.visits)
        assert (grid.n_scanned, grid.events, grid.redundant_events) == (
            ref.n_scanned,
            ref.events,
            ref.redundant,
        )
        pos = pos + rng.normal(0.0, 3.0, pos.shape)


def test_flat_cell_of_equals_cell_of():
    grid = _square(100.0, 4.0)
    pos = np.random.default_rng(3).uniform(-20.0, 120.0, (50, 2))
    iy, ix = grid.cell_of(pos)
    np.testing.assert_array_equal(grid.flat_cell_of(pos), iy * grid.nx + ix)


# --- clusters -------------------------------------------------------------------------------


def test_label_clusters_centroids_are_exact_means_on_a_large_grid():
    mask = np.random.default_rng(5).random((300, 200)) > 0.45
    cl = label_clusters(mask, np.array([1.0, -2.0]), 2.5)
    iy, ix = np.nonzero(mask)
    lab = cl.labels[iy, ix]
    for k in (1, cl.count // 2, cl.count):
        sel = lab == k
        np.testing.assert_array_equal(cl.centroids_m[k - 1], [
            1.0 + (np.sum(ix[sel], dtype=np.float64) / sel.sum() + 0.5) * 2.5,
            -2.0 + (np.sum(iy[sel], dtype=np.float64) / sel.sum() + 0.5) * 2.5,
        ])  # fmt: skip


# --- grid plant shortcuts -------------------------------------------------------------------


def _u_territory():
    outer = [[0, 0], [120, 0], [120, 100], [80, 100], [80, 40], [40, 40], [40, 100], [0, 100]]
    obs = Obstacles(np.array([[20.0, 20.0], [100.0, 70.0]]), np.array([6.0, 8.0]))
    return Territory(outer, [[[95, 10], [110, 10], [110, 25], [95, 25]]], obs)


def test_clearance_raster_never_overstates_the_clearance():
    terr = _u_territory()
    ras = ClearanceRaster(terr, cells=24)
    rng = np.random.default_rng(0)
    p = rng.uniform(-5.0, 125.0, (4000, 2))
    bound = ras.clear_m(p)
    exact = shapely.distance(terr.polygon.boundary, shapely.points(p))
    for (cx, cy), r in zip(terr.obstacles.center_m, terr.obstacles.radius_m, strict=True):
        exact = np.minimum(exact, np.hypot(p[:, 0] - cx, p[:, 1] - cy) - r)
    inside = terr.free_xy(p[:, 0], p[:, 1])
    assert np.all(bound[inside] <= exact[inside])
    # Outside Ω (even off the raster) no segment may pass: the bound is negative there.
    assert np.all(bound[~terr.polygon.contains(shapely.points(p))] < 0.0)
    point = ras.exact_clear_m(p)
    np.testing.assert_allclose(point[inside], exact[inside] - 1e-6, atol=1e-9)
    assert (bound[inside] > 0).mean() > 0.5  # and it is not vacuous


def test_segment_shortcuts_agree_with_the_exact_test():
    terr = _u_territory()
    fleet = _fleet(1)
    plant = GridPlant(terr, fleet, np.array([[10.0, 50.0]]), np.zeros(1), 30.0,
                      power_models={"t": _power_model()})  # fmt: skip
    rng = np.random.default_rng(1)
    start = rng.uniform(0.0, 120.0, (3000, 2))
    start = start[terr.free_xy(start[:, 0], start[:, 1])]
    for length in (0.5, 2.0, 15.0):
        ang = rng.uniform(-math.pi, math.pi, start.shape[0])
        end = start + length * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        exact = plant._moves.segments_free_exact(start, end)
        np.testing.assert_array_equal(plant._moves.segments_free(start, end), exact)
        np.testing.assert_array_equal(
            plant._moves.segments_free(start, end, point_stage=False), exact
        )
        assert 0 < exact.mean() < 1  # both outcomes are exercised


def _power_model():
    from chaoswarm.core.airframes import load_airframe
    from chaoswarm.plants.energy import PowerModel

    return PowerModel.from_airframe(load_airframe("matrice300"))


def test_plant_power_equals_the_energy_module_and_the_bound_holds():
    from chaoswarm.plants.energy import shaft_power_w

    terr = _u_territory()
    pm = _power_model()
    plant = GridPlant(terr, _fleet(2), np.array([[10.0, 50.0], [10.0, 70.0]]), np.zeros(2), 30.0,
                      power_models={"t": pm})  # fmt: skip
    v = np.random.default_rng(2).uniform(0.0, 15.0, (50, 2))
    ref = shaft_power_w(v, pm.p0_w, pm.pi_w, pm.u_tip_mps, pm.v0_mps, pm.parasite_coeff_w_per_mps3,
                        pm.rotor_speed_ratio_at(v))  # fmt: skip
    np.testing.assert_array_equal(plant._power.electric_power_w(v), ref / pm.efficiency)
    dense = np.linspace(0.0, 15.0, 5001)[:, None] * np.ones(2)
    assert np.all(plant._power.electric_power_w(dense) < plant._power.bound_w)


# --- whole missions: small-n Python paths against the vectorised kernels --------------------


@pytest.mark.parametrize("seed", [0, 2])
def test_small_swarm_paths_reproduce_the_vectorised_mission_bit_for_bit(seed, monkeypatch):
    import json
    from dataclasses import replace
    from pathlib import Path

    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.scenario import load_scenario

    s = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml")
    # Every drone's cell counts as "already scanned": the swarm-stuck check fires, so the
    # redirect (goal) paths run whatever the draw.
    s = s.replace(engine=replace(s.engine, stuck_cell_visits_min=1))
    fast = run_mission(s, seed=seed).deterministic_json()
    monkeypatch.setattr(chem, "_PY_FORCES_MAX", 0)
    monkeypatch.setattr(chaos, "_PY_ORBIT_MAX", 0)
    slow = run_mission(s, seed=seed).deterministic_json()
    assert json.dumps(fast, sort_keys=True) == json.dumps(slow, sort_keys=True)
    assert fast["events"].get("redirect", 0) > 0


def test_silent_drone_keeps_its_footprint() -> None:
    """A drone left out of one mark is not re-counted as entering when it reports again."""
    import numpy as np

    from chaoswarm.algorithm.territory import CoverageGrid, Territory

    g = CoverageGrid(Territory([[0, 0], [200, 0], [200, 200], [0, 200]]), 10.0, 2)
    pos = np.array([[50.0, 50.0], [150.0, 150.0]])
    r = np.array([20.0, 20.0])
    g.mark(pos, r, np.array([True, True]))
    events0 = g.events
    g.mark(pos, r, np.array([True, False]))  # drone 1 silent this tick
    g.mark(pos, r, np.array([True, True]))  # and back, from the same place
    assert g.events == events0 and g.redundant_events == 0
    # Moving by one cell while silent: only the newly reached cells are entered.
    moved = pos + np.array([[0.0, 0.0], [10.0, 0.0]])
    g.mark(moved, r, np.array([True, True]))
    assert 0 < g.events - events0 < 10
    assert g.redundant_events == 0
