"""The chaotic area-movement engine: eq. (3), swarm chemistry, smoothing, anti-jamming.

No plant: the engine is driven with synthetic observations and, where motion matters,
a tiny kinematic integrator (position += speed · dt · (cos ψ, sin ψ)).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from chaoswarm.algorithm.engine import (
    ChaoticEngine,
    EngineConstants,
    EngineEvent,
    EventKind,
    GoalKind,
    Redirect,
    attractiveness,
    largest_cluster,
    logistic_orbit,
    neighbour_pairs,
    sample_rays,
    smooth_heading,
    swarm_forces,
    unit,
)
from chaoswarm.algorithm.params import BASELINE
from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.angles import wrap_angle
from chaoswarm.core.errors import ScenarioError, SimulationFailure
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.plant import Event, Observation

DT = 0.1


# --- helpers ----------------------------------------------------------------------------------


def square_grid(
    side_m: float = 400.0, cell_m: float = 5.0, n: int = 2, obstacles: Obstacles | None = None
) -> CoverageGrid:
    terr = Territory([[0, 0], [side_m, 0], [side_m, side_m], [0, side_m]], obstacles=obstacles)
    return CoverageGrid(terr, cell_m, n)


def make_fleet(n: int, cruise: float = 10.0, scan_width: float = 10.0, vmax: float = 15.0) -> Fleet:
    return Fleet(
        model=("t",) * n,
        group=np.zeros(n, np.int64),
        cruise_speed_mps=np.full(n, cruise),
        max_speed_mps=np.full(n, vmax),
        scan_width_m=np.full(n, scan_width),
        battery_wh=np.full(n, 100.0),
        max_turn_rate_radps=np.full(n, math.radians(90.0)),
    )


def observe(t, pos, hdg, active=None, reporting=None) -> Observation:
    pos = np.asarray(pos, dtype=float)
    n = pos.shape[0]
    return Observation(
        t_s=t,
        pos_m=pos,
        heading_rad=np.asarray(hdg, dtype=float),
        speed_mps=np.zeros(n),
        active=np.ones(n, bool) if active is None else np.asarray(active, bool),
        reporting=np.ones(n, bool) if reporting is None else np.asarray(reporting, bool),
        energy_wh=np.zeros(n),
    )


def make_engine(grid, n, *, seed=0, constants=None, scan_width=10.0, **kw) -> ChaoticEngine:
    return ChaoticEngine(
        grid,
        make_fleet(n, scan_width=scan_width),
        constants or EngineConstants(),
        np.random.default_rng(seed),
        30.0,
        **kw,
    )


def fly(engine, grid, pos, hdg, theta=BASELINE, ticks=50, mark=True):
    """Kinematic loop: mark, step, integrate (stopping at non-free cells). Returns histories."""
    pos = np.asarray(pos, float).copy()
    hdg = np.asarray(hdg, float).copy()
    n = pos.shape[0]
    radius = engine.fleet.scan_radius_m
    heads, poss, cmds = [hdg.copy()], [pos.copy()], []
    for k in range(ticks):
        if mark:
            grid.mark(pos, radius, np.ones(n, bool))
        c = engine.step(observe(k * DT, pos, hdg), theta, DT)
        cmds.append(c)
        hdg = c.heading_rad
        new = pos + (c.speed_mps * DT)[:, None] * unit(hdg)
        ok = grid.territory.free_xy(new[:, 0], new[:, 1])
        pos = np.where(ok[:, None], new, pos)
        heads.append(hdg.copy())
        poss.append(pos.copy())
    return np.array(heads), np.array(poss), cmds


def scanned_everywhere(grid: CoverageGrid) -> None:
    grid.visits[grid.free] = 1


def spy(obj, name: str) -> list:
    """Record every return value of ``obj.name`` (an instance-level wrapper of the method)."""
    calls = []
    orig = getattr(obj, name)

    def wrapper(*args, **kwargs):
        out = orig(*args, **kwargs)
        calls.append(out)
        return out

    setattr(obj, name, wrapper)
    return calls


def watch(eng: ChaoticEngine) -> dict[str, list]:
    """Spies on θ* (``selected``), ψ̂ (``desired``) and the four force vectors (``forces``)."""
    return {
        "selected": spy(eng.selector, "select"),
        "desired": spy(eng, "_desired_heading"),
        "forces": spy(eng.chemistry, "forces"),
    }


# --- shapes, limits, smoothing ----------------------------------------------------------------


def test_commands_are_finite_and_well_shaped():
    n = 5
    grid = square_grid(n=n)
    eng = make_engine(grid, n)
    pos = np.column_stack([np.linspace(100, 300, n), np.full(n, 200.0)])
    _, _, cmds = fly(eng, grid, pos, np.zeros(n), ticks=40)
    for c in cmds:
        for a in (c.heading_rad, c.speed_mps, c.altitude_m):
            assert a.shape == (n,)
            assert np.all(np.isfinite(a))
        assert np.all((c.heading_rad >= -math.pi) & (c.heading_rad < math.pi))
        np.testing.assert_array_equal(c.speed_mps, 10.0)  # cruise while exploring
        np.testing.assert_array_equal(c.altitude_m, 30.0)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), psi_max_deg=st.floats(5.0, 30.0))
def test_turn_per_tick_never_exceeds_psi_max(seed, psi_max_deg):
    n = 4
    grid = square_grid(side_m=200.0, n=n)
    theta = replace(BASELINE, psi_max_rad=math.radians(psi_max_deg))
    eng = make_engine(grid, n, seed=seed)
    rng = np.random.default_rng(seed)
    heads, _, _ = fly(eng, grid, rng.uniform(20, 180, (n, 2)), rng.uniform(-3, 3, n), theta, 40)
    turns = np.abs(wrap_angle(np.diff(heads[1:], axis=0)))
    assert turns.max() <= math.radians(psi_max_deg) + 1e-9


@settings(max_examples=50, deadline=None)
@given(
    u=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    desired=st.floats(-10, 10),
    prev=st.floats(-math.pi, math.pi - 1e-9),
    psi_max=st.floats(0.01, 1.0),
)
def test_smooth_heading_turn_is_clamped(u, desired, prev, psi_max):
    _, h = smooth_heading(np.array([u]), np.array([desired]), np.array([prev]), 0.25, psi_max)
    assert abs(wrap_angle(h[0] - prev)) <= psi_max + 1e-12
    assert -math.pi <= h[0] < math.pi


def test_ema_one_step_matches_alpha_by_hand():
    # From heading 0 (u = (1, 0)) toward ψ̂ = 90°: u = 0.75·(1,0) + 0.25·(0,1) = (0.75, 0.25).
    u, h = smooth_heading(np.array([[1.0, 0.0]]), np.array([math.pi / 2]), np.zeros(1), 0.25, 1.0)
    np.testing.assert_allclose(u, [[0.75, 0.25]])
    assert h[0] == pytest.approx(math.atan2(0.25, 0.75))  # 18.43° < ψ_max = 57°
    # With ψ_max = 10° the same step is clamped to 10°.
    _, h = smooth_heading(
        np.array([[1.0, 0.0]]), np.array([math.pi / 2]), np.zeros(1), 0.25, math.radians(10)
    )
    assert h[0] == pytest.approx(math.radians(10))
    # Across ±π the EMA on the unit vector stays continuous: 179° and −179° average to 180°.
    u0 = unit(np.array([math.radians(179)]))
    _, h = smooth_heading(u0, np.array([math.radians(-179)]), np.array([math.radians(179)]), 0.5, 1)
    assert abs(wrap_angle(h[0] - math.pi)) < 1e-9


def test_engine_wires_the_ema_with_alpha_s():
    grid = square_grid(n=1)
    eng = make_engine(grid, 1)
    w = watch(eng)
    h0 = 0.3
    theta = replace(BASELINE, psi_max_rad=math.radians(30))
    c = eng.step(observe(0.0, [[200.0, 200.0]], [h0]), theta, DT)
    desired = w["desired"][-1]
    _, expect = smooth_heading(
        unit(np.array([h0])), desired, np.array([h0]), 0.25, math.radians(30)
    )
    assert c.heading_rad[0] == pytest.approx(expect[0], abs=1e-12)


# --- eq. (3) ----------------------------------------------------------------------------------


def test_eq3_scoring_by_hand_on_a_tiny_grid():
    # 20 × 20 cells of 1 m; drone at the centre of cell (10, 10); footprint r = 1 m,
    # look-ahead 4 m, 5 samples → distances 1, 2, 3, 4, 5 m; samples past r: 2..5 m (4).
    grid = square_grid(side_m=20.0, cell_m=1.0, n=1)
    v = grid.visits
    v[:] = 1
    # East ray (θ = 0) crosses ix = 11 (inside the footprint), 12 (entry), 13, 14, 15.
    v[10, 11] = 0  # inside the footprint: must not count
    v[10, 12] = 1  # entry cell scanned
    v[10, 13:16] = 0  # three unscanned → w_unscan = 3/4, 1[unscan] = 0
    # North ray (θ = π/2) crosses iy = 12 (entry), 13, 14, 15.
    v[12:14, 10] = 0  # entry unscanned, two of four → w_unscan = 2/4, 1[unscan] = 1
    pos = np.array([[10.5, 10.5]])
    cand = np.array([[0.0, math.pi / 2]])
    rays = sample_rays(grid, pos, cand, np.array([1.0]), 4.0, 5)
    np.testing.assert_allclose(rays.w_unscan, [[0.75, 0.5]])
    np.testing.assert_array_equal(rays.entry_unscanned, [[False, True]])
    np.testing.assert_allclose(rays.blocked, [[0.0, 0.0]])
    psi = np.zeros(1)  # heading east
    # b = 1: east 0.75 + 0.15 = 0.90, north 0.5 + 0 = 0.5 → east.
    a1 = attractiveness(rays.w_unscan, rays.entry_unscanned, cand, psi, 1.0, 0.15)
    np.testing.assert_allclose(a1, [[0.90, 0.5]], atol=1e-12)
    # b = 2: north 0.5 · 2 = 1.0 > 0.9 → the unscanned-entry direction wins.
    a2 = attractiveness(rays.w_unscan, rays.entry_unscanned, cand, psi, 2.0, 0.15)
    np.testing.assert_allclose(a2, [[0.90, 1.0]], atol=1e-12)
    assert np.argmax(a1) == 0 and np.argmax(a2) == 1


def test_rays_are_truncated_at_walls_and_obstacles():
    obst = Obstacles(np.array([[14.0, 10.5]]), np.array([1.2]))
    grid = square_grid(side_m=20.0, cell_m=1.0, n=1, obstacles=obst)
    pos = np.array([[10.5, 10.5]])
    # East: the obstacle covers x ∈ [12.8, 15.2] → samples at 3, 4 m (x = 13.5, 14.5) hit it;
    # the sample at 5 m (x = 15.5) is free again but unreachable. West: free all the way.
    rays = sample_rays(grid, pos, np.array([[0.0, math.pi]]), np.array([1.0]), 4.0, 5)
    np.testing.assert_allclose(rays.w_unscan, [[0.25, 1.0]])
    np.testing.assert_allclose(rays.blocked, [[0.6, 0.0]])
    # A ray leaving Ω: from x = 18.5 east, samples at 19.5 (in), 20.5, 21.5, ... (out).
    rays = sample_rays(grid, np.array([[18.5, 10.5]]), np.array([[0.0]]), np.array([1.0]), 4.0, 5)
    np.testing.assert_allclose(rays.blocked, [[0.8]])
    assert rays.w_unscan[0, 0] == 0.0


def test_engine_prefers_the_unscanned_side():
    grid = square_grid(n=1)
    grid.visits[:, :40] = 1  # west half scanned, east half (x ≥ 200 m) unscanned
    eng = make_engine(grid, 1, constants=EngineConstants(w_area=0.0))  # eq. (3) alone
    w = watch(eng)
    eng.step(observe(0.0, [[195.0, 200.0]], [math.pi / 2]), BASELINE, DT)  # flying north
    assert math.cos(w["selected"][-1][0]) > 0.5  # turns east


def test_drone_at_a_wall_does_not_push_into_it():
    grid = square_grid(side_m=200.0, n=1)
    eng = make_engine(grid, 1)
    w = watch(eng)
    eng.step(observe(0.0, [[197.0, 100.0]], [0.0]), BASELINE, DT)  # 3 m from the east wall
    assert math.cos(w["selected"][-1][0]) < 0.5
    _, poss, _ = fly(eng, grid, [[197.0, 100.0]], [0.0], ticks=60)
    assert np.linalg.norm(poss[-1] - poss[0]) > 30.0  # it got away instead of pressing on


# --- swarm chemistry --------------------------------------------------------------------------


def test_separation_force_by_hand():
    pos = np.array([[0.0, 0.0], [4.0, 0.0], [100.0, 0.0]])
    i, j, d = neighbour_pairs(pos, 60.0)
    sep, _, _ = swarm_forces(
        pos, np.zeros(3), i, j, d, safe_distance_m=15.0, neighbour_radius_m=60.0, sep_gain_max=10
    )
    g = 15.0 / 4.0 - 1.0
    np.testing.assert_allclose(sep, [[-g, 0.0], [g, 0.0], [0.0, 0.0]])


def test_separation_pushes_two_close_drones_apart():
    grid = square_grid(n=2)
    scanned_everywhere(grid)  # nothing to prefer: the forces decide
    eng = make_engine(grid, 2)
    w = watch(eng)
    pos = np.array([[198.0, 200.0], [202.0, 200.0]])
    eng.step(observe(0.0, pos, [math.pi / 2, math.pi / 2]), BASELINE, DT)
    des = unit(w["desired"][-1])
    assert des[0] @ (pos[0] - pos[1]) > 0 and des[1] @ (pos[1] - pos[0]) > 0
    _, poss, _ = fly(eng, grid, pos, [math.pi / 2] * 2, ticks=40, mark=False)
    assert np.linalg.norm(poss[-1, 0] - poss[-1, 1]) > 15.0  # beyond SAFE_DISTANCE


def test_cohesion_pulls_a_loner_toward_the_group():
    group = [[150.0, 200.0], [150.0, 220.0], [150.0, 180.0]]
    pos = np.array([*group, [200.0, 200.0]])  # loner 50 m east, inside the 60 m radius
    hdg = np.full(4, math.pi / 2)
    rot = {}
    for xi in (0.3, 2.0):
        grid = square_grid(n=4)
        scanned_everywhere(grid)
        eng = make_engine(grid, 4)
        w = watch(eng)
        eng.step(observe(0.0, pos, hdg), replace(BASELINE, xi=xi), DT)
        cohesion = w["forces"][-1][1]
        # Local centroid of the loner's neighbours is (150, 200): cohesion = (−50/60, 0).
        np.testing.assert_allclose(cohesion[3], [-50.0 / 60.0, 0.0], atol=1e-12)
        to_group = np.array([-1.0, 0.0])
        desired, selected = w["desired"][-1][3], w["selected"][-1][3]
        rot[xi] = unit(desired) @ to_group - unit(selected) @ to_group
    assert rot[0.3] > 0 and rot[2.0] > rot[0.3]  # pulled toward the group, more with ξ


def test_alignment_is_the_neighbours_mean_heading():
    pos = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]])
    hdg = np.array([0.0, math.pi / 2, math.pi / 2])
    i, j, d = neighbour_pairs(pos, 60.0)
    _, _, ali = swarm_forces(
        pos, hdg, i, j, d, safe_distance_m=15.0, neighbour_radius_m=60.0, sep_gain_max=10
    )
    np.testing.assert_allclose(ali[0], [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ali[1], [0.5, 0.5], atol=1e-12)


def test_leash_engages_only_beyond_s_max():
    theta = replace(BASELINE, s_max_cells=10.0)  # 10 cells × 5 m = 50 m
    pos = np.array([[200.0, 200.0], [210.0, 200.0], [200.0, 210.0], [300.0, 200.0]])
    c = pos.mean(axis=0)  # (227.5, 202.5); the last drone is 72.6 m away, the others < 50 m
    grid = square_grid(n=4)
    eng = make_engine(grid, 4)
    hdg = np.zeros(4)
    eng.step(observe(0.0, pos, hdg), theta, DT)
    lea = eng.chemistry.leash
    np.testing.assert_array_equal(lea[:3], 0.0)
    pull = (c - pos[3]) / np.linalg.norm(c - pos[3])
    np.testing.assert_allclose(lea[3], 0.2 * pull)  # EMA: β · unit pull
    eng.step(observe(DT, pos, hdg), theta, DT)
    np.testing.assert_allclose(eng.chemistry.leash[3], 0.36 * pull)  # 0.8·0.2 + 0.2
    # A compact swarm never feels it.
    eng2 = make_engine(square_grid(n=4), 4)
    for k in range(20):
        eng2.step(observe(k * DT, [*pos[:3].tolist(), [220.0, 200.0]], hdg), theta, DT)
        np.testing.assert_array_equal(eng2.chemistry.leash, 0.0)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(0, 60),
    radius=st.floats(1.0, 80.0),
    seed=st.integers(0, 1000),
)
def test_kdtree_neighbours_equal_brute_force(n, radius, seed):
    pos = np.random.default_rng(seed).uniform(0, 200, (n, 2))
    i, j, d = neighbour_pairs(pos, radius)
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    dd = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    want = {(a, b) for a in range(n) for b in range(a + 1, n) if dd[a, b] <= radius}
    assert got == want
    np.testing.assert_allclose(d, dd[i, j])
    # Forces from the KD-tree pairs equal forces from the brute-force pairs.
    hdg = np.random.default_rng(seed + 1).uniform(-3, 3, n)
    bi = np.array([a for a, _ in sorted(want)], np.intp)
    bj = np.array([b for _, b in sorted(want)], np.intp)
    kw = dict(safe_distance_m=15.0, neighbour_radius_m=min(radius, 60.0), sep_gain_max=10.0)
    f1 = swarm_forces(pos, hdg, i, j, d, **kw)
    f2 = swarm_forces(pos, hdg, bi, bj, dd[bi, bj] if n else np.zeros(0), **kw)
    for a, b in zip(f1, f2, strict=True):
        np.testing.assert_allclose(a, b)


# --- chaos ------------------------------------------------------------------------------------


def test_logistic_candidates_follow_the_invariant_law_and_are_chaotic():
    rng = np.random.default_rng(3)
    u, _ = logistic_orbit(rng.uniform(0.01, 0.99, 50), 400, rng)
    # The conjugated orbit is uniform on [0, 1] (invariant density of the map).
    assert stats.kstest(u.ravel(), "uniform").pvalue > 1e-3
    # Lyapunov exponent ln 2: mean log |f'(x)| = mean log |4 (1 − 2x)| along an orbit.
    xs = np.sin(np.pi * u / 2.0) ** 2
    lyap = np.mean(np.log(np.abs(4.0 * (1.0 - 2.0 * xs[:-1]))))
    assert lyap == pytest.approx(math.log(2.0), abs=0.05)
    # Sensitive dependence: a 1e-12 difference grows to O(1) within ~45 iterations.
    a, _ = logistic_orbit(np.array([0.3]), 60, rng)
    b, _ = logistic_orbit(np.array([0.3 + 1e-12]), 60, rng)
    assert abs(a[5, 0] - b[5, 0]) < 1e-9 and np.max(np.abs(a[45:] - b[45:])) > 0.1


def test_logistic_guard_reseeds_degenerate_states():
    rng = np.random.default_rng(0)
    _, x = logistic_orbit(np.array([0.5, 0.75]), 3, rng)  # 0.5 → 1 → 0; 0.75 is fixed
    assert np.all((x > 0) & (x < 1)) and np.all(np.abs(x - 0.75) > 1e-9)


# --- anti-jamming -----------------------------------------------------------------------------


def test_stuck_drone_escapes_and_moving_drone_does_not():
    grid = square_grid(n=2)
    eng = make_engine(grid, 2)
    w = watch(eng)
    theta = replace(BASELINE, dt_c_s=1.0)  # window = 3 checks = 3 s
    for k in range(41):
        t = k * DT
        pos = np.array([[100.0, 100.0], [50.0 + 10.0 * t, 300.0]])  # 0 frozen, 1 at 10 m/s
        eng.step(observe(t, pos, [0.0, 0.0]), theta, DT)
    esc = [e for e in eng.events if e.kind is EventKind.ESCAPE]
    assert [e.drone for e in esc] == [0]
    assert esc[0].t_s == pytest.approx(3.0)  # third check: judged after 3 whole intervals
    assert eng.goal_kind[0] == GoalKind.ESCAPE and eng.goal_kind[1] == GoalKind.NONE
    iy, ix = grid.cell_of(np.array([esc[0].target_m]))
    assert grid.unscanned[iy[0], ix[0]]
    # The escape heads for its target: selection prefers its bearing.
    assert eng.goal_target_m[0] == pytest.approx(esc[0].target_m)
    eng.step(observe(4.05, [[100.0, 100.0], [90.5, 300.0]], [0.0, 0.0]), theta, DT)
    bearing = math.atan2(esc[0].target_m[1] - 100.0, esc[0].target_m[0] - 100.0)
    assert abs(wrap_angle(w["selected"][-1][0] - bearing)) < math.radians(45)
    # When its target cell gets scanned the escape ends.
    grid.visits[iy[0], ix[0]] = 1
    eng.step(observe(4.1, [[100.0, 100.0], [91.0, 300.0]], [0.0, 0.0]), theta, DT)
    assert eng.events[-1].kind is EventKind.ESCAPE_REACHED and eng.goal_kind[0] == GoalKind.NONE
    assert next(e.kind for e in eng.drain_events()) == "escape"


def test_escape_times_out_and_flies_at_max_speed_when_asked():
    grid = square_grid(n=1)
    const = EngineConstants(goal_timeout_s=2.0, goal_at_max_speed=True)
    eng = make_engine(grid, 1, constants=const)
    theta = replace(BASELINE, dt_c_s=0.5)
    speeds = []
    for k in range(40):
        c = eng.step(observe(k * DT, [[100.0, 100.0]], [0.0]), theta, DT)
        speeds.append(c.speed_mps[0])
    kinds = [e.kind for e in eng.events]
    assert kinds[:2] == [EventKind.ESCAPE, EventKind.ESCAPE_TIMEOUT]
    t_esc, t_out = eng.events[0].t_s, eng.events[1].t_s
    assert t_esc == pytest.approx(1.5) and t_out == pytest.approx(3.5)
    assert speeds[16] == 15.0 and speeds[10] == 10.0  # max speed only while escaping


def test_swarm_redirect_after_four_checks_and_cooldown():
    n = 4
    grid = square_grid(n=n)
    grid.visits[:, :40] = 2  # the west half was scanned twice: drones there re-scan
    theta = replace(BASELINE, dt_c_s=0.5, t_r_s=5.0, tau=0.35, z_cells=1.0)  # z = 1: no escapes
    eng = make_engine(grid, n)
    pos = np.array([[50.0, 50.0], [50.0, 150.0], [100.0, 100.0], [150.0, 300.0]])
    for k in range(101):
        eng.step(observe(k * DT, pos, np.zeros(n)), theta, DT)
    red = [e for e in eng.events if e.kind is EventKind.REDIRECT]
    # checks at 0.5, 1.0, … → the 4th (t = 2.0) fires; the next 4-run ends at 4.0 but
    # t_r holds it until 7.0.
    assert [e.t_s for e in red] == pytest.approx([2.0, 7.0])
    assert all(e.drone is None for e in red) and not any(
        e.kind is EventKind.ESCAPE for e in eng.events
    )
    # The target is an unscanned cell of the (single) unscanned cluster, nearest its centroid.
    # Cluster = x ≥ 200 m, centroid (300, 200); four cells tie at 2.5·√2 m, the first in
    # row-major order wins.
    assert red[0].target_m == pytest.approx((297.5, 197.5))
    np.testing.assert_array_equal(eng.goal_kind, GoalKind.REDIRECT)


def test_no_redirect_when_at_most_tau_of_the_swarm_is_in_scanned_cells():
    n = 4
    grid = square_grid(n=n)
    grid.visits[:, :20] = 2  # only x < 100 m re-scanned
    pos = np.array([[50.0, 50.0], [250.0, 150.0], [300.0, 100.0], [350.0, 300.0]])  # 1/4
    redirects = {}
    for tau in (0.35, 0.2):  # 1/4 of the swarm: at most 0.35, more than 0.2
        theta = replace(BASELINE, dt_c_s=0.5, z_cells=1.0, tau=tau)
        eng = make_engine(grid, n)
        for k in range(60):
            eng.step(observe(k * DT, pos, np.zeros(n)), theta, DT)
        redirects[tau] = sum(e.kind is EventKind.REDIRECT for e in eng.events)
    assert redirects == {0.35: 0, 0.2: 1}  # 0.2: fires at 2.0 s, then the t_r cooldown


def test_redirect_is_a_value_a_link_can_deliver_to_a_subset():
    n = 4
    grid = square_grid(n=n)
    eng = make_engine(grid, n)
    pos = np.array([[50.0, 50.0], [50.0, 150.0], [100.0, 100.0], [150.0, 300.0]])
    for k in range(3):
        eng.step(observe(k * DT, pos, np.zeros(n)), BASELINE, DT)
    np.testing.assert_array_equal(eng.goal_kind, GoalKind.NONE)
    r = Redirect(0.2, (297.5, 197.5))
    took = eng.apply_redirect(r, np.array([True, False, True, False]))
    assert took == 2
    np.testing.assert_array_equal(eng.goal_kind, [2, 0, 2, 0])
    np.testing.assert_allclose(eng.goal_target_m[0], r.target_m)
    assert r.to_json() == {"t_s": 0.2, "target_m": [297.5, 197.5]}


# --- area vector ------------------------------------------------------------------------------


def test_area_vector_points_at_the_largest_unscanned_cluster_and_updates_every_T_v():
    grid = square_grid(side_m=200.0, n=2)  # 40 × 40 cells of 5 m
    grid.visits[:] = 1
    grid.visits[30:40, 30:40] = 0  # big cluster, centroid (175, 175)
    grid.visits[0:5, 0:5] = 0  # small cluster
    eng = make_engine(grid, 2)
    pos = np.array([[90.0, 100.0], [110.0, 100.0]])  # centroid (100, 100)
    eng.step(observe(0.0, pos, [0.0, 0.0]), BASELINE, DT)
    np.testing.assert_allclose(eng.area_target_m, [175.0, 175.0])
    assert eng.area_vector_rad == pytest.approx(math.atan2(75.0, 75.0))
    # Now the SW cluster is the largest; φ changes only at the next T_v = 1.5 s.
    grid.visits[:] = 1
    grid.visits[0:40, 0:3] = 0  # 120 cells, centroid (7.5, 100)
    eng.step(observe(1.0, pos, [0.0, 0.0]), BASELINE, DT)
    assert eng.area_vector_rad == pytest.approx(math.pi / 4)
    eng.step(observe(1.5, pos, [0.0, 0.0]), BASELINE, DT)
    assert eng.area_vector_rad == pytest.approx(math.pi)


def test_scanned_drones_drift_along_the_area_vector():
    grid = square_grid(n=1)
    grid.visits[:] = 1
    grid.visits[:, 70:] = 0  # unscanned strip at x ≥ 350 m
    eng = make_engine(grid, 1)
    _, poss, _ = fly(eng, grid, [[100.0, 200.0]], [math.pi / 2], ticks=200, mark=False)
    assert poss[-1, 0, 0] > 250.0  # flew east from x = 100 m although it started north


# --- reports, activity, determinism -----------------------------------------------------------


def test_inactive_gets_zero_speed_and_silent_keeps_its_last_command():
    grid = square_grid(n=3)
    eng = make_engine(grid, 3)
    w = watch(eng)
    pos = np.array([[100.0, 100.0], [200.0, 200.0], [300.0, 300.0]])
    hdg = np.zeros(3)
    for k in range(3):
        last = eng.step(observe(k * DT, pos, hdg), BASELINE, DT)
    est0 = eng.position_estimate_m[1]
    c = eng.step(
        observe(0.3, pos, hdg, active=[False, True, True], reporting=[True, False, True]),
        BASELINE,
        DT,
    )
    assert c.speed_mps[0] == 0.0
    assert c.heading_rad[1] == last.heading_rad[1] and c.speed_mps[1] == last.speed_mps[1]
    assert w["selected"][-1].shape == (1,)  # only drone 2 (active, reporting) is steered
    # The silent drone is dead-reckoned along its last command.
    step = last.speed_mps[1] * DT * unit(np.array([last.heading_rad[1]]))[0]
    np.testing.assert_allclose(eng.position_estimate_m[1], est0 + step)


def test_same_seed_same_commands_and_other_seed_differs():
    def run(seed):
        n = 6
        grid = square_grid(n=n)
        eng = make_engine(grid, n, seed=seed)
        pos = np.column_stack([np.linspace(50, 350, n), np.full(n, 100.0)])
        heads, _, _ = fly(eng, grid, pos, np.zeros(n), ticks=60)
        return heads, [e.to_json() for e in eng.events]

    h1, e1 = run(11)
    h2, e2 = run(11)
    np.testing.assert_array_equal(h1, h2)
    assert e1 == e2
    h3, _ = run(12)
    assert not np.array_equal(h1, h3)


# --- constants and bad input ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("safe_distance_m", -1.0),
        ("alpha_s", 0.0),
        ("alpha_s", 1.5),
        ("anti_jamming_stuck_threshold", 0),
        ("swarm_stuck_consecutive", 2.5),
        ("goal_at_max_speed", 1),
        ("w_head", float("nan")),
        ("w_sep", -0.1),
    ],
)
def test_bad_constants_raise_scenario_error(field, value):
    with pytest.raises(ScenarioError, match=rf"engine\.{field}"):
        EngineConstants(**{field: value})


def test_scenario_loader_maps_an_engine_table_by_name():
    from chaoswarm.mission.scenario import build_dataclass

    c = build_dataclass(EngineConstants, {"safe_distance_m": 20, "w_head": 0.2}, "engine")
    assert c.safe_distance_m == 20.0 and c.w_head == 0.2 and c.w_align == 0.35
    with pytest.raises(ScenarioError, match=r"engine\.lookahead_m"):
        build_dataclass(EngineConstants, {"lookahead_m": 0.0}, "engine")
    assert set(EngineConstants().to_json()) >= {"safe_distance_m", "swarm_stuck_consecutive"}


def test_bad_step_input_raises():
    grid = square_grid(n=2)
    eng = make_engine(grid, 2)
    with pytest.raises(ValueError, match="dt_s"):
        eng.step(observe(0.0, [[1.0, 1.0], [2.0, 2.0]], [0.0, 0.0]), BASELINE, 0.0)
    with pytest.raises(ValueError, match="shapes"):
        eng.step(observe(0.0, [[1.0, 1.0]], [0.0]), BASELINE, DT)
    with pytest.raises(SimulationFailure):
        eng.step(observe(0.0, [[np.nan, 1.0], [2.0, 2.0]], [0.0, 0.0]), BASELINE, DT)
    with pytest.raises(ScenarioError, match=r"altitude_m"):
        ChaoticEngine(grid, make_fleet(2), None, np.random.default_rng(0), [1.0, 2.0, 3.0])


def test_events_serialise():
    e = EngineEvent(1.5, EventKind.ESCAPE, 3, (10.0, 20.0))
    assert e.to_json() == {"t_s": 1.5, "kind": "escape", "drone": 3, "target_m": [10.0, 20.0]}
    r = e.to_event()
    assert isinstance(r, Event) and r.kind == "escape" and r.drone == 3
    assert EngineEvent(2.0, EventKind.REDIRECT, None, None).to_json() == {
        "t_s": 2.0,
        "kind": "redirect",
    }


@settings(max_examples=25, deadline=None)
@given(
    ny=st.integers(1, 30),
    nx=st.integers(1, 30),
    p=st.floats(0.0, 1.0),
    seed=st.integers(0, 10_000),
)
def test_largest_cluster_equals_label_clusters(ny, nx, p, seed):
    from chaoswarm.algorithm.clusters import label_clusters

    mask = np.random.default_rng(seed).random((ny, nx)) < p
    origin = np.array([-3.0, 7.0])
    ref = label_clusters(mask, origin, 2.5)
    got = largest_cluster(mask, origin, 2.5)
    if ref.count == 0:
        assert got is None
        return
    big = ref.largest()
    assert got.label == big and got.size_cells == ref.sizes[big - 1] and got.count == ref.count
    np.testing.assert_array_equal(got.labels, ref.labels)
    np.testing.assert_allclose(got.centroid_m, ref.centroids_m[big - 1], rtol=0, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), p_block=st.floats(0.0, 0.3))
def test_area_vector_reuse_equals_a_fresh_labelling(seed, p_block):
    """The reused labelling (largest cluster untouched since the last update) gives the φ,
    target and redirect cell a fresh labelling gives, while cells are scanned in blocks that
    sometimes hit the largest cluster and sometimes only others (splitting them)."""
    from chaoswarm.algorithm.engine.area import AreaVector

    rng = np.random.default_rng(seed)
    grid = square_grid(side_m=100.0, cell_m=5.0)  # 20 × 20 cells
    visits = grid.visits.reshape(-1)
    visits[rng.random(visits.size) < p_block] = 1  # scattered scanned cells: many clusters
    kept = AreaVector(grid)
    pos = np.array([[10.0, 10.0], [60.0, 80.0]])
    active = np.ones(2, dtype=bool)
    for _ in range(30):
        kept.update(pos, active)
        fresh = AreaVector(grid)
        fresh.update(pos, active)
        assert kept.phi == fresh.phi
        np.testing.assert_array_equal(kept.target_m, fresh.target_m)
        r_kept, r_fresh = kept.redirect_target(), fresh.redirect_target()
        np.testing.assert_array_equal(r_kept, r_fresh)
        if kept.phi is None:
            break
        # Scan a 2 × 2 block: half the time inside the largest cluster, else anywhere.
        cells = kept._cells if rng.random() < 0.5 and kept._cells is not None else None
        c = int(rng.choice(cells)) if cells is not None else int(rng.integers(visits.size))
        iy, ix = divmod(c, grid.nx)
        grid.visits[iy : iy + 2, ix : ix + 2] += 1


def test_area_vector_relabels_only_when_the_largest_cluster_is_hit():
    """A scanned column splits 20 × 20 cells into 10 columns (left, L) and 9 (right): a scan
    on the right keeps L's labelling, a scan on the left relabels (L shrinks by one cell)."""
    from chaoswarm.algorithm.engine.area import AreaVector

    grid = square_grid(side_m=100.0, cell_m=5.0)
    grid.visits[:, 10] = 1
    av = AreaVector(grid)
    pos, active = np.array([[50.0, 50.0], [50.0, 50.0]]), np.ones(2, dtype=bool)
    av.update(pos, active)
    cells = av._cells
    assert cells.size == 200 and av._clusters.size_cells == 200
    np.testing.assert_allclose(av.target_m, [25.0, 50.0])  # centre of columns 0-9
    grid.visits[5, 15] = 1  # the right cluster only
    av.update(pos, active)
    assert av._cells is cells
    grid.visits[0, 0] = 1  # a corner of L
    av.update(pos, active)
    assert av._cells is not cells and av._clusters.size_cells == 199


def test_safe_distance_inflation_widens_separation():
    pos = np.array([[200.0, 200.0], [218.0, 200.0]])  # 18 m: outside 15 m, inside 15 + 5
    seps = []
    for extra in (0.0, 5.0):
        grid = square_grid(n=2)
        eng = make_engine(grid, 2, safe_distance_inflation_m=extra)
        w = watch(eng)
        eng.step(observe(0.0, pos, [0.0, 0.0]), BASELINE, DT)
        seps.append(w["forces"][-1][0][0])
    np.testing.assert_array_equal(seps[0], 0.0)
    np.testing.assert_allclose(seps[1], [-(20.0 / 18.0 - 1.0), 0.0])


def test_silent_drone_is_not_judged_stuck():
    grid = square_grid(n=1)
    eng = make_engine(grid, 1)
    theta = replace(BASELINE, dt_c_s=0.5)
    eng.step(observe(0.0, [[100.0, 100.0]], [0.0]), theta, DT)
    for k in range(1, 60):  # no report for 6 s = 12 check intervals
        eng.step(observe(k * DT, [[100.0, 100.0]], [0.0], reporting=[False]), theta, DT)
    assert not any(e.kind is EventKind.ESCAPE for e in eng.events)
