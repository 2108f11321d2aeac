"""The onboard guards (sim3d.guards): the fast paths equal the full computations bit for bit.

The obstacle guard and the geofence skip every (drone, hazard) pair farther than a
conservative stopping distance (``_stop_bound_m``) and evaluate the rest in Python floats
(``_cap_pairs``); two corrections on one drone, a drone outside Ω or a NaN go to the
full, vectorised computation. These tests put drones right at the bound (on both sides)
and compare with the full computation bit for bit, on both scans (Python for a few
pairs, numpy for many), and check the fallbacks; the neighbour guard's relative cap
against the braking law by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.geometry import Obstacles

pytestmark = pytest.mark.physics

sg = pytest.importorskip("sim3d.guards")
obstacle_kernel = pytest.importorskip("sim3d._guard_kernel").obstacle_kernel

REACTION_S = sg.GUARD_REACTION_S
#: two discs whose guard zones a drone at DOUBLE_XY approaches at once when it flies north
DISCS = [((175.0, 220.0), 10.0), ((205.0, 220.0), 10.0), ((400.0, 100.0), 20.0)]
DOUBLE_XY = (190.0, 200.0)


def _reach_m(f: float, a: float) -> float:
    """The exact stopping distance f t_r + f² / (2 a), m (what the bound grows)."""
    return f * REACTION_S + f * f / (2.0 * a)


@pytest.fixture()
def guard() -> sg.ObstacleGuard:
    """The obstacle guard of three Matrice 300 on :data:`DISCS`."""
    af = load_airframe("matrice300")
    obstacles = Obstacles(np.array([c for c, _ in DISCS]), np.array([r for _, r in DISCS]))
    return sg.ObstacleGuard(obstacles, sg.DroneBodies.of([af] * 3))


def test_drone_bodies_of_an_airframe_by_hand() -> None:
    """A body's half span is its farthest rotor hub plus a rotor radius; its braking
    budget GUARD_BRAKE_FRACTION g tan(max tilt), one per drone."""
    af = load_airframe("matrice300")
    hub = max(math.hypot(*p) for p in af.rotor_pos_m.tolist())
    bodies = sg.DroneBodies.of([af, af])
    assert bodies.n == 2
    assert bodies.half_span_m.tolist() == pytest.approx([hub + af.rotor_radius_m] * 2, rel=1e-12)
    brake = sg.GUARD_BRAKE_FRACTION * 9.80665 * math.tan(af.max_tilt_rad)
    assert bodies.brake_mps2.tolist() == pytest.approx([brake] * 2, rel=1e-12)


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


# --- the bound ------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(
    f=st.floats(0.0, 40.0),
    a=st.floats(0.5, 10.0),
    reaction_s=st.sampled_from([0.0, 0.3, REACTION_S, 1.5]),
    cmd_frac=st.floats(0.0, 1.0),
    side=st.floats(-0.3, 0.3),
)
def test_a_pair_beyond_the_bound_gets_an_exact_zero_and_inside_the_reach_a_cap(
    f: float, a: float, reaction_s: float, cmd_frac: float, side: float
) -> None:
    """Just beyond ``_stop_bound_m`` the full cap changes nothing, bit for bit.

    Worst case: the current velocity points straight at the hazard at the bound's speed
    (brake-first rule at its limit), the command at it within ±0.3 rad. And the bound is
    not vacuous: a gap a millionth inside the exact stopping distance is capped.
    """
    toward = np.array([[[1.0, 0.0]]])  # (1, 1, 2): the hazard is due east
    v_now = np.array([[f, 0.0]])
    v_cmd = (cmd_frac * f * _unit(side))[None]
    bound = float(sg._stop_bound_m(np.array([f]), np.array([a]), reaction_s)[0])
    for gap in (np.nextafter(bound, np.inf), bound * (1.0 + 1e-12) + 1e-12):
        v_allow = sg.braking_speed_mps(np.array([[gap]]), a, reaction_s)
        out, hit = sg.cap_approach(v_cmd, toward, v_allow, v_now)
        assert not hit[0]
        assert np.array_equal(out, v_cmd)
    if f > 1e-3:  # at rest nothing approaches
        inside = (f * reaction_s + f * f / (2.0 * a)) * (1.0 - 1e-6)
        v_allow = sg.braking_speed_mps(np.array([[inside]]), a, reaction_s)
        assert sg.cap_approach(v_now, toward, v_allow, v_now)[1][0]


def test_the_scalar_bound_equals_the_vectorised_one() -> None:
    f = np.array([0.0, 3.0, 12.0, 17.5])
    a = np.array([3.4, 3.4, 1.0, 7.0])
    vec = sg._stop_bound_m(f, a, REACTION_S)
    assert [sg._stop_bound_m(x, y, REACTION_S) for x, y in zip(f, a, strict=True)] == list(vec)
    assert np.all(vec > f * REACTION_S + f * f / (2.0 * a))


# --- the sparse cap ------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_cap_pairs_equals_the_dense_cap_with_at_most_one_correction_per_drone(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m = 4, 5
    ang = rng.uniform(-math.pi, math.pi, (n, m))
    ux, uy = np.cos(ang), np.sin(ang)
    v_cmd = rng.normal(0.0, 8.0, (n, 2))
    v_now = rng.normal(0.0, 8.0, (n, 2))
    # one binding hazard per drone at most; the others allow more than any speed here
    v_allow = np.full((n, m), 1e3)
    for i in range(n):
        if rng.random() < 0.8:
            v_allow[i, rng.integers(m)] = rng.uniform(-2.0, 6.0)
    dense, hit = sg._cap_xy(v_cmd, ux, uy, v_allow, v_now)
    ii, jj = np.nonzero(v_allow < 1e3)
    capped = sg._cap_pairs(
        ii.tolist(),
        ux[ii, jj].tolist(),
        uy[ii, jj].tolist(),
        v_allow[ii, jj].tolist(),
        v_cmd.tolist(),
        v_now.tolist(),
    )
    assert capped is not None
    assert sorted(capped) == np.flatnonzero(hit).tolist()
    for i, vxy in capped.items():
        assert vxy == tuple(dense[i])


def test_cap_pairs_leaves_two_corrections_and_nan_to_the_dense_form() -> None:
    v = [[0.0, 10.0]]
    two = sg._cap_pairs([0, 0], [0.6, -0.6], [0.8, 0.8], [1.0, 1.0], v, None)
    assert two is None
    assert sg._cap_pairs([0], [math.nan], [0.8], [1.0], v, None) is None
    assert sg._cap_pairs([0], [0.0], [1.0], [20.0], v, None) == {}


# --- the obstacle guard ----------------------------------------------------------------------
def _guard_case(guard: sg.ObstacleGuard, rng: np.random.Generator, spread: float):  # type: ignore[no-untyped-def]
    """Three drones each at the bound (±spread, relative) of a random disc, flying at it."""
    n = guard.hits.size
    pos = np.zeros((n, 3))
    pos[:, 2] = 30.0
    vel = np.zeros((n, 3))
    track, speed = np.zeros(n), np.zeros(n)
    for i in range(n):
        j = int(rng.integers(len(DISCS)))
        (cx, cy), _r = DISCS[j]
        f_cmd, f_now = rng.uniform(0.0, 14.0, 2)
        f = max(f_cmd, f_now)
        gap = _reach_m(f, float(guard.brake_mps2[i])) * (1.0 + rng.uniform(-spread, spread))
        bearing = rng.uniform(-math.pi, math.pi)  # disc centre -> drone
        d = guard.guard_r[i, j] + gap
        pos[i, :2] = (cx + d * math.cos(bearing), cy + d * math.sin(bearing))
        at_disc = bearing + math.pi
        track[i] = at_disc + rng.uniform(-0.4, 0.4)
        speed[i] = f_cmd
        vel[i, :2] = f_now * _unit(at_disc + rng.uniform(-0.4, 0.4))
    return pos, vel, track, speed


@pytest.mark.parametrize("scan", ["python", "numpy"])
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(seed=st.integers(0, 2**32 - 1), spread=st.sampled_from([1e-12, 1e-9, 1e-6, 1e-2, 0.5]))
def test_guard_fast_path_equals_the_full_computation_at_the_bound(
    guard, monkeypatch, scan: str, seed: int, spread: float
) -> None:  # type: ignore[no-untyped-def]
    if scan == "numpy":
        monkeypatch.setattr(sg, "_SCALAR_PAIRS_MAX", 0)
    pos, vel, track, speed = _guard_case(guard, np.random.default_rng(seed), spread)
    hits0 = guard.hits.copy()
    got = guard.apply(pos, vel, track, speed)
    fast_hits = guard.hits - hits0
    ref = guard.dense(pos, vel, sg._heading_velocity(track, speed), track, speed)
    assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    assert np.array_equal(fast_hits, guard.hits - hits0 - fast_hits)


def test_guard_two_discs_at_once_goes_to_the_full_computation(guard, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    calls = []
    dense = sg.ObstacleGuard.dense

    def spy(self, *args):  # type: ignore[no-untyped-def]
        calls.append(1)
        return dense(self, *args)

    monkeypatch.setattr(sg.ObstacleGuard, "dense", spy)
    n = guard.hits.size
    pos = np.tile([DOUBLE_XY[0], DOUBLE_XY[1], 30.0], (n, 1))
    pos[1:, 0] += [200.0, 300.0]  # the others far from every disc
    vel = np.zeros((n, 3))
    track, speed = np.full(n, math.pi / 2), np.full(n, 12.0)  # north, between the discs
    new_track, new_speed = guard.apply(pos, vel, track, speed)
    assert calls == [1]
    assert new_speed[0] < 12.0 and new_speed[1] == 12.0  # capped by both discs
    ref = dense(guard, pos, vel, sg._heading_velocity(track, speed), track, speed)
    assert np.array_equal(new_track, ref[0]) and np.array_equal(new_speed, ref[1])


# --- the geofence ----------------------------------------------------------------------------
U_SHAPE = Polygon(
    [(0, 0), (300, 0), (300, 200), (200, 200), (200, 80), (100, 80), (100, 200), (0, 200)],
    holes=[[(30, 30), (60, 30), (60, 50), (30, 50)]],
)
MARGIN_M = 2.0 + 3.0 * 1.2


def test_geofence_caps_the_approach_to_the_braking_speed_by_hand() -> None:
    """Square 0..100 m, margin 5.6 m, a = 3 m/s², t_r = 0.6 s. A drone at x = 80 flying
    east at 12 m/s: gap 100 − 80 − 5.6 = 14.4 m, V = 3 (√(0.36 + 9.6) − 0.6) ≈ 7.668 m/s;
    the north component is kept. One in the middle is left alone."""
    segs = sg.BoundarySegments.from_polygon(Polygon([(0, 0), (100, 0), (100, 100), (0, 100)]))
    xy = np.array([[80.0, 50.0], [50.0, 50.0]])
    vel = np.array([[12.0, 3.0], [5.0, 0.0]])
    out, hit = sg.geofence_velocity(xy, vel, segs, MARGIN_M, np.full(2, 3.0))
    v_allow = 3.0 * (math.sqrt(0.36 + 2.0 * 14.4 / 3.0) - 0.6)
    assert v_allow == pytest.approx(7.668, abs=1e-3)
    assert hit.tolist() == [True, False]
    assert out[0, 0] == pytest.approx(v_allow, abs=1e-12) and out[0, 1] == 3.0
    assert out[1].tolist() == [5.0, 0.0]


def test_geofence_pulls_back_inside_the_margin_and_from_outside() -> None:
    """2 m inside the wall (3.6 m into the 5.6 m margin): the limit is the pull-back
    −3.6 / 2 = −1.8 m/s (V(0) = 0), so a hovering drone is sent inward at 1.8 m/s; 1 m
    outside, only the nearest wall pulls, at −min(6.6, 4) / 2 = −2 m/s (the cap)."""
    segs = sg.BoundarySegments.from_polygon(Polygon([(0, 0), (100, 0), (100, 100), (0, 100)]))
    xy = np.array([[98.0, 50.0], [101.0, 50.0]])
    out, hit = sg.geofence_velocity(xy, np.zeros((2, 2)), segs, MARGIN_M, np.full(2, 3.0))
    assert hit.tolist() == [True, True]
    np.testing.assert_allclose(out, [[-1.8, 0.0], [-2.0, 0.0]], atol=1e-12)


def test_contains_is_shapely_contains_xy_including_the_boundary() -> None:
    segs = sg.BoundarySegments.from_polygon(U_SHAPE)
    rng = np.random.default_rng(5)
    pts = np.vstack([rng.uniform(-10, 310, (200, 2)), segs.start_m, [[45.0, 40.0], [150, 80]]])
    expect = shapely.contains_xy(U_SHAPE, pts[:, 0], pts[:, 1])
    assert np.array_equal(segs.contains(pts), expect)
    assert not segs.contains(np.array([[45.0, 40.0]]))[0]  # in the hole


# --- the neighbour guard ---------------------------------------------------------------------
def test_neighbour_relative_cap_matches_the_braking_law_by_hand() -> None:
    """Drone 0 at the origin, its neighbour reported 40 m east closing at 5 m/s: the east
    component of a 12 m/s command at 30° is capped to V(gap) − 5 (the relative law), the
    north component is kept; already flying east at 12 m/s it brakes first (2 v_allow − u);
    a report 0.5 s old is extrapolated along its velocity."""
    half_span, a = 1.0, 3.0
    nbr = sg.NeighbourGuard(sg.DroneBodies(np.full(2, half_span), np.full(2, a)), 0.0)

    def fly(report_x: float, t_report_s: float, vel_now: float) -> tuple[float, float]:
        nbr.views = [([0.0, t_report_s], [[0.0, 0.0], [report_x, 0.0]],
                      [[0.0, 0.0], [-5.0, 0.0]], [True, True]), None]  # fmt: skip
        nav_pos = np.array([[0.0, 0.0, 30.0], [report_x, 0.0, 30.0]])
        nav_vel = np.array([[vel_now, 0.0, 0.0], [-5.0, 0.0, 0.0]])
        track, speed = nbr.apply(
            0.5, [True, True], nav_pos, nav_vel, np.array([math.radians(30.0), math.pi]),
            np.array([12.0, 5.0]),
        )  # fmt: skip
        return speed[0] * math.cos(track[0]), speed[0] * math.sin(track[0])

    assert 40.0 - 2 * half_span - sg.NEIGHBOUR_MARGIN_M == 35.0  # the gap, m
    # V = a (sqrt(t_r^2 + 2 gap / a) - t_r) = 3 (sqrt(0.36 + 70 / 3) - 0.6) ≈ 12.80 m/s
    v_allow = 3.0 * (math.sqrt(0.36 + 70.0 / 3.0) - 0.6) - 5.0
    assert v_allow == pytest.approx(7.8027, abs=1e-4)
    vx, vy = fly(40.0, 0.5, 0.0)
    assert vx == pytest.approx(v_allow, abs=1e-9) and vy == pytest.approx(6.0, abs=1e-9)
    vx, _ = fly(40.0, 0.5, 12.0)  # already closing at 12 + 5 relative: brake first
    assert vx == pytest.approx(2 * v_allow - 12.0, abs=1e-9)
    vx, _ = fly(42.5, 0.0, 0.0)  # reported 0.5 s ago at 42.5 m: now at 40 m
    assert vx == pytest.approx(v_allow, abs=1e-9)
    assert nbr.hits.tolist() == [3, 0]


def test_neighbour_guard_arms_only_when_a_pair_can_meet() -> None:
    """Two drones 500 m apart at 10 m/s cannot meet in a 0.1 s tick; 20 m apart they can;
    a stale relayed report arms it whatever the distance; one flying drone never does."""
    nbr = sg.NeighbourGuard(sg.DroneBodies(np.full(2, 1.0), np.full(2, 3.0)), 0.0)
    fresh = ([1.0, 1.0], [[0.0, 0.0], [500.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [True, True])
    nbr.views = [fresh, fresh]
    v = np.full(2, 10.0)
    nbr.arm(1.0, [0, 1], v, np.array([[0.0, 0.0], [500.0, 0.0]]), 0.1)
    assert not nbr.armed
    nbr.arm(1.0, [0, 1], v, np.array([[0.0, 0.0], [20.0, 0.0]]), 0.1)
    assert nbr.armed
    nbr.arm(2.5, [0, 1], v, np.array([[0.0, 0.0], [500.0, 0.0]]), 0.1)  # reports 1.5 s old
    assert nbr.armed
    nbr.arm(2.5, [0], v, np.array([[0.0, 0.0], [20.0, 0.0]]), 0.1)
    assert not nbr.armed


def test_obstacle_guard_arms_only_near_a_disc(guard) -> None:  # type: ignore[no-untyped-def]
    far = np.array([[450.0, 350.0, 30.0]] * 3)
    guard.arm(far, np.full(3, 12.0), 0.1)
    assert not guard.armed
    near = far.copy()
    near[1, :2] = (400.0, 100.0 + guard.guard_r[1, 2] + 5.0)  # 5 m off disc 2's guard zone
    guard.arm(near, np.full(3, 12.0), 0.1)
    assert guard.armed
    bodies = sg.DroneBodies(np.ones(3), guard.brake_mps2)
    off = sg.ObstacleGuard(Obstacles(guard.center_m, guard.radius_m), bodies, enabled=False)
    off.arm(near, np.full(3, 12.0), 0.1)
    assert not off.armed


def test_compiled_obstacle_scan_equals_the_full_computation_on_random_states() -> None:
    """sim3d._guard_kernel (the sparse scan of a few pairs) against the dense numpy form on
    random states around 1–5 random discs: every drone's (track, speed) bit for bit, the
    hit counts, with capped drones, NaN velocities and two-disc fallbacks among them."""
    rng = np.random.default_rng(12)
    af = load_airframe("matrice300")
    capped = fallbacks = 0
    for _ in range(40):
        m = int(rng.integers(1, 6))
        obstacles = Obstacles(rng.uniform(0.0, 200.0, (m, 2)), rng.uniform(5.0, 30.0, m))
        g = sg.ObstacleGuard(obstacles, sg.DroneBodies.of([af] * 3))
        for _ in range(50):
            pos = np.column_stack([rng.uniform(-20.0, 220.0, (3, 2)), np.full(3, 30.0)])
            vel = rng.normal(0.0, 8.0, (3, 3))
            track, speed = rng.uniform(-4.0, 4.0, 3), rng.uniform(-2.0, 16.0, 3)
            if rng.random() < 0.05:
                vel[int(rng.integers(3)), 0] = math.nan
            v = sg._heading_velocity(track, speed)
            out, hit = np.empty((3, 2)), np.empty(3, dtype=bool)
            status = obstacle_kernel(
                pos, vel, speed, v, g.cx, g.cy, g.guard_r, g.brake_mps2, sg.GUARD_REACTION_S,
                sg._SKIP_REL, sg._SKIP_ABS_M, out, hit,
            )  # fmt: skip
            fallbacks += status == 2
            hits0 = g.hits.copy()
            got = g.apply(pos, vel, track, speed)
            fast_hits, hits1 = g.hits - hits0, g.hits.copy()
            ref = g.dense(pos, vel, v, track, speed)  # counts again: the same drones
            assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
            assert np.array_equal(fast_hits, g.hits - hits1)
            capped += int(fast_hits.sum())
    assert capped > 100 and fallbacks > 5  # both paths were compared


def test_compiled_hypot_is_pythons_math_hypot_bit_for_bit() -> None:
    """sim3d._guard_kernel.py_hypot against math.hypot (which the C library's hypot misses
    in the last bit for ~0.5 % of inputs) on 60 000 random pairs over 1e-150–1e150 m, zeros
    and tiny ratios among them; inf, NaN and signed zeros as math.hypot; a subnormal
    largest coordinate gives the −1 that sends the guard to its Python scan."""
    hyp = pytest.importorskip("sim3d._guard_kernel").py_hypot
    rng = np.random.default_rng(5)
    for scale in (1e-150, 1e-3, 1.0, 30.0, 1e5, 1e150):
        x = rng.normal(size=10_000) * scale
        y = rng.normal(size=10_000) * scale * rng.uniform(0.0, 2.0, 10_000)
        x[::97], y[::89] = 0.0, y[::89] * 1e-12
        for a, b in zip(x.tolist(), y.tolist(), strict=True):
            assert hyp(a, b) == math.hypot(a, b), (a, b)
    for a, b in [(math.inf, math.nan), (math.nan, -math.inf), (-0.0, 0.0), (-3.0, 4.0)]:
        assert hyp(a, b) == math.hypot(a, b)
    assert math.isnan(hyp(math.nan, 1.0)) and hyp(1e-310, 0.0) == -1.0


def test_compiled_neighbour_scan_equals_the_python_scan_on_random_states() -> None:
    """NeighbourGuard.apply (sim3d._guard_kernel.neighbour_kernel on the view table) against
    its Python scan on 1 500 random states of 2–5 drones: missing, stale, kept and replaced
    views, dead drones, NaN velocities; (track, speed) and the hit counts bit for bit, with
    capped drones and the dense cap of a drone capped twice among them."""
    rng = np.random.default_rng(8)
    af = load_airframe("matrice300")
    capped = dense = 0
    for _ in range(50):
        n = int(rng.integers(2, 6))
        bodies = sg.DroneBodies.of([af] * n)
        sigma = float(rng.uniform(0.0, 3.0))
        fast, ref = sg.NeighbourGuard(bodies, sigma), sg.NeighbourGuard(bodies, sigma)
        spread = rng.uniform(5.0, 80.0)
        for _ in range(30):
            t = float(rng.uniform(0.0, 60.0))
            views: list = list(fast.views)
            if views[0] is None or rng.random() < 0.5:  # replaced (else the table is reused)
                views = []
                for _i in range(n):
                    w = rng.normal(0.0, 8.0, (n, 2))
                    if rng.random() < 0.02:
                        w[int(rng.integers(n)), 0] = math.nan
                    view = (
                        (t - rng.uniform(0.0, 1.5, n)).tolist(),
                        rng.normal(0.0, spread, (n, 2)).tolist(),
                        w.tolist(),
                        (rng.random(n) < 0.9).tolist(),
                    )
                    views.append(None if rng.random() < 0.1 else view)
            fast.views, ref.views = views, list(views)
            pos = np.column_stack([rng.normal(0.0, spread, (n, 2)), np.full(n, 30.0)])
            vel = np.column_stack([rng.normal(0.0, 8.0, (n, 2)), np.zeros(n)])
            if rng.random() < 0.02:
                vel[int(rng.integers(n)), 1] = math.nan
            track, speed = rng.uniform(-4.0, 4.0, n), rng.uniform(0.0, 16.0, n)
            flying = (rng.random(n) < 0.9).tolist()
            hits0 = fast.hits.copy()
            got = fast.apply(t, flying, pos, vel, track, speed)
            v = sg._heading_velocity(track, speed)
            want = ref._apply_python(t, flying, pos, vel, v, track, speed)
            assert np.array_equal(got[0], want[0], equal_nan=True)
            assert np.array_equal(got[1], want[1], equal_nan=True)
            assert np.array_equal(fast.hits, ref.hits)
            capped += int((fast.hits - hits0).sum())
            dense += int(sg._cap_pairs(*_scan(ref, t, flying, pos, vel, v)) is None)
    assert capped > 200 and dense > 20  # both the sparse and the dense cap were compared


def _scan(g: sg.NeighbourGuard, t: float, flying: list, pos, vel, v):  # type: ignore[no-untyped-def]
    """The Python scan's pairs and the (command, velocity) lists _cap_pairs takes."""
    vc, vn = v.tolist(), vel[:, :2].tolist()
    return (*g._pairs(t, flying, pos[:, :2].tolist(), vc, vn), vc, vn)


def test_command_velocity_is_computed_once_per_command_and_cleared_per_step() -> None:
    """The guards' shared command velocity: speed (cos, sin) of the track (hand values), the
    same array while the same (track, speed) arrays come back, a new one for a new command,
    and after clear() the values of arrays rewritten in place (the plant's delivered
    commands). A guard with it returns what a guard without it returns."""
    cv = sg.CommandVelocity()
    track, speed = np.array([0.0, math.pi / 2, math.pi]), np.array([2.0, 3.0, 4.0])
    v = cv.of(track, speed)
    np.testing.assert_allclose(v, [[2.0, 0.0], [0.0, 3.0], [-4.0, 0.0]], atol=1e-15)
    assert cv.of(track, speed) is v
    other = track.copy()
    assert cv.of(other, speed) is not v
    track[0] = math.pi / 2  # rewritten in place: only a clear() makes it seen
    cv.clear()
    np.testing.assert_allclose(cv.of(track, speed)[0], [0.0, 2.0], atol=1e-15)
    obstacles = Obstacles(np.array([[20.0, 0.0]]), np.array([5.0]))
    bodies = sg.DroneBodies.of([load_airframe("matrice300")] * 3)
    plain, shared = sg.ObstacleGuard(obstacles, bodies), sg.ObstacleGuard(obstacles, bodies)
    shared.command_velocity = sg.CommandVelocity()
    pos = np.array([[5.0, 0.0, 30.0], [-40.0, 0.0, 30.0], [8.0, 3.0, 30.0]])
    vel = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0], [9.0, 0.0, 0.0]])
    cmd = (np.zeros(3), np.array([12.0, 5.0, 10.0]))
    got, want = shared.apply(pos, vel, *cmd), plain.apply(pos, vel, *cmd)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert not np.array_equal(got[1], cmd[1])  # the guard capped someone
