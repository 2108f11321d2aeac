"""The speed-ups of the autopilot, wind and swarm hot paths compute what their readable
reference forms compute.

* ``Cascade.step`` (the compiled per-drone kernel) against ``tests/oracles/cascade_reference.reference_step``
  (the equations one per line), on random saturated and unsaturated states, for quads
  with diagonal and full inertia and a hexacopter: equal to round-off (1e-12), the same
  saturation flags; a NaN command reaches the rotors as NaN (never a finite speed);
* the kernel's mixer (``autopilot._kernels.mix_kernel``) against ``Mixer.mix``;
* ``Mixer.mix`` (skips the saturation stages when every rotor fits, runs them on the
  unreachable rows only) against the stages applied to every row, and a batch against
  its rows mixed one by one (equal to round-off: BLAS may sum a 4-term product in another
  order for another row count);
* the vectorised wind estimator (one variance per drone, predict-only calls) against the
  filterpy reference on random validity masks;
* ``ConstantWind`` (cached mean) returns fresh arrays;
* ``MultirotorSwarm``'s conservative divergence fast path (|v| <= √3 max |v_i|) gives the
  exact verdict on both sides of the limit.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from oracles.cascade_reference import reference_step

from autopilot import _kernels
from autopilot.cascade import (
    Cascade,
    CascadeCommand,
    CascadeConfig,
    CascadeOutput,
    CascadeState,
    EstimatedState,
    YawMode,
    quat_xyzw_to_rotmat,
)
from autopilot.design import design_gains
from autopilot.mixer import Mixer
from autopilot.vehicle import VehicleParams
from autopilot.wind_estimator import Backend, WindEstimator, WindNoise
from chaoswarm.core.airframes import load_airframe
from sim3d.multirotor import MultirotorSwarm, OutReason
from sim3d.wind import ConstantWind
from sim3d.world import World

HZ = 48.0


def _hexa() -> VehicleParams:
    ang = math.pi / 6 + 2 * np.pi * np.arange(6) / 6
    pos = np.column_stack([0.4 * np.cos(ang), 0.4 * np.sin(ang), np.zeros(6)])
    return VehicleParams(
        mass_kg=4.0, inertia_kgm2=np.diag([0.1, 0.1, 0.18]), rotor_pos_m=pos,
        rotor_spin=np.where(np.arange(6) % 2 == 0, 1.0, -1.0), kf_n_per_radps2=4e-5,
        km_nm_per_radps2=6e-7, motor_tau_s=0.05, max_rotor_speed_radps=600.0,
        min_rotor_speed_radps=80.0, max_tilt_rad=math.radians(30), max_speed_mps=15.0,
        drag_coeff_xy_n_per_mps2=0.2,
    )  # fmt: skip


def _full_inertia(v: VehicleParams) -> VehicleParams:
    """The same airframe with products of inertia (J not diagonal): the general τ path."""
    j = v.inertia_kgm2.copy()
    j[0, 1] = j[1, 0] = 0.1 * j[0, 0]
    j[0, 2] = j[2, 0] = -0.05 * j[2, 2]
    fields = {f: getattr(v, f) for f in v.__dataclass_fields__}
    return VehicleParams(**{**fields, "inertia_kgm2": j})


VEHICLES = {
    "matrice300": VehicleParams.from_airframe(load_airframe("matrice300")),
    "crazyflie": VehicleParams.from_airframe(load_airframe("crazyflie")),
    "x500_full_inertia": _full_inertia(VehicleParams.from_airframe(load_airframe("x500"))),
    "hexa": _hexa(),
}
CONFIGS = {
    "default": CascadeConfig(),
    "hold_no_crab": CascadeConfig(
        yaw_mode=YawMode.HOLD, crab_compensation=False, drag_feedforward=False
    ),
}


def _random_case(
    rng: np.random.Generator, n: int, scale: float, v: VehicleParams
) -> tuple[CascadeState, EstimatedState, CascadeCommand, np.ndarray | None]:
    """Random states; ``scale`` sets how hard everything is pushed (tilt up to ~60° at 1)."""
    q = rng.normal(size=(n, 4))
    q[:, :2] *= rng.uniform(0, 0.5 * min(scale, 1.0), (n, 1))
    rot = quat_xyzw_to_rotmat(q)
    pos = rng.normal(0, 20, (n, 3))
    omega = rng.normal(0, scale, (n, 3))
    est = EstimatedState(pos, rng.normal(0, 3 * scale, (n, 3)), rot, omega)
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    state = CascadeState(
        rng.normal(0, scale, (n, 3)),
        rng.normal(0, 0.1 * scale, (n, 3)),
        omega + rng.normal(0, 0.1 * scale, (n, 3)),
        yaw + rng.normal(0, 2 * scale, n),
    )
    cmd = CascadeCommand(
        rng.uniform(-4, 4, n),
        rng.uniform(0, v.max_speed_mps, n) * min(scale, 1.0),
        pos[:, 2] + rng.normal(0, 3 * scale, n),
    )
    wind = rng.normal(0, 5 * scale, (n, 2)) if rng.random() < 0.7 else None
    return state, est, cmd, wind


def _assert_same(fast: object, ref: object, what: str) -> None:
    for name in fast.__dataclass_fields__:  # type: ignore[attr-defined]
        a, b = np.asarray(getattr(fast, name)), np.asarray(getattr(ref, name))
        if a.dtype == bool:
            np.testing.assert_array_equal(a, b, err_msg=f"{what}.{name}")
        elif name == "tilt_cmd_rad":
            # the reference's acos(b3*_z) resolves a tilt near 0 only to ~1e-8 rad (acos is
            # flat at 1); the fast path's atan2(|f_xy|, f_z) is the accurate one
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=3e-8, err_msg=f"{what}.{name}")
        else:
            tol = 1e-12 * max(float(np.abs(b).max(initial=0.0)), 1e-300)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=tol, err_msg=f"{what}.{name}")


@pytest.mark.parametrize("cfg_name", sorted(CONFIGS))
@pytest.mark.parametrize("v_name", sorted(VEHICLES))
def test_fast_cascade_step_equals_the_reference(v_name: str, cfg_name: str) -> None:
    v = VEHICLES[v_name]
    c = Cascade.build(v, design_gains(v, HZ), CONFIGS[cfg_name])
    rng = np.random.default_rng(sorted(VEHICLES).index(v_name) * 10 + len(cfg_name))
    kinds = {"saturated": 0, "clean": 0}
    for trial in range(60):
        scale = (0.02, 0.3, 1.0, 5.0)[trial % 4]
        state, est, cmd, wind = _random_case(rng, int(rng.integers(1, 25)), scale, v)
        fast, fast_state = c.step(state, est, cmd, wind, 1 / HZ)
        ref, ref_state = reference_step(c, state, est, cmd, wind, 1 / HZ)
        _assert_same(fast, ref, f"{v_name} trial {trial} out")
        _assert_same(fast_state, ref_state, f"{v_name} trial {trial} state")
        sat = bool((ref.mixer_saturated | ref.tilt_limited | ref.thrust_limited).any())
        kinds["saturated" if sat else "clean"] += 1
    assert kinds["saturated"] > 5 and kinds["clean"] > 5  # both paths were exercised


def test_fast_cascade_step_equals_the_reference_in_cruise() -> None:
    """Level flight near trim, 30 drones: nothing saturates, every skip-path is taken."""
    v = VEHICLES["matrice300"]
    c = Cascade.build(v, design_gains(v, HZ))
    rng = np.random.default_rng(7)
    n = 30
    q = np.column_stack([rng.normal(0, 0.02, (n, 2)), np.zeros(n), np.ones(n)])
    est = EstimatedState(
        np.column_stack([rng.normal(0, 50, (n, 2)), rng.normal(30, 0.2, n)]),
        np.column_stack([rng.normal(5, 0.2, n), rng.normal(0, 0.2, (n, 2))]),
        quat_xyzw_to_rotmat(q),
        rng.normal(0, 0.02, (n, 3)),
    )
    state = c.initial_state(est)
    cmd = CascadeCommand(np.zeros(n), np.full(n, 5.0), np.full(n, 30.0))
    for wind in (rng.normal(0, 0.05, (n, 2)), None):  # heading ≈ track: no yaw saturation
        fast, fast_state = c.step(state, est, cmd, wind, 1 / HZ)
        ref, ref_state = reference_step(c, state, est, cmd, wind, 1 / HZ)
        assert not (ref.mixer_saturated | ref.tilt_limited | ref.thrust_limited).any()
        assert isinstance(fast, CascadeOutput)
        _assert_same(fast, ref, "cruise")
        _assert_same(fast_state, ref_state, "cruise state")


def _random_wrench(
    rng: np.random.Generator, v: VehicleParams, rows: int, t_lo: float, t_hi: float, spread
) -> np.ndarray:
    """(rows, 4) wrenches: thrust in [t_lo, t_hi] weights, torques up to ``spread`` times
    the largest single-axis torque at hover (``spread``: a number or (rows, 1))."""
    tau = Mixer.from_vehicle(v).max_torque_at_hover_nm(v.weight_n)
    return np.column_stack(
        [v.weight_n * rng.uniform(t_lo, t_hi, rows), rng.uniform(-1, 1, (rows, 3)) * spread * tau]
    )


@pytest.mark.parametrize("v_name", ["matrice300", "hexa"])
def test_mixer_fast_paths_equal_the_stages_on_every_row(v_name: str) -> None:
    v = VEHICLES[v_name]
    m = Mixer.from_vehicle(v)
    rng = np.random.default_rng(11)
    cases = {
        "all fit": (20, 0.95, 1.05, 0.1),
        "mixed": (40, 0.2, 2.0, 1.0),
        "one": (1, 1.5, 1.6, 3),
    }
    for name, (rows, t_lo, t_hi, spread) in cases.items():
        w = _random_wrench(rng, v, rows, t_lo, t_hi, spread)
        out = m.mix(w)
        assert bool(out.saturated.any()) is (name != "all fit")
        # reference: the stages on every row, the exact solution where it is reachable
        u_full = m.rotor_speed_sq(w)
        reach = ((u_full >= m.min_speed_sq) & (u_full <= m.max_speed_sq)).all(axis=1)
        u_st, a_st, s_st = m._staged(w)
        u_ref = np.where(reach[:, None], u_full, u_st)
        np.testing.assert_array_equal(out.saturated, ~reach)
        np.testing.assert_allclose(out.rotor_speed_radps, np.sqrt(u_ref), rtol=1e-14)
        np.testing.assert_allclose(out.rp_scale, np.where(reach, 1.0, a_st), rtol=1e-14)
        np.testing.assert_allclose(out.yaw_scale, np.where(reach, 1.0, s_st), rtol=1e-14)
        # and a batch is its rows mixed one by one
        for i in range(min(rows, 5)):
            one = m.mix(w[i : i + 1])
            np.testing.assert_allclose(
                one.rotor_speed_radps[0], out.rotor_speed_radps[i], rtol=1e-14
            )
            assert one.saturated[0] == out.saturated[i]
    empty = m.mix(np.zeros((0, 4)))
    assert empty.rotor_speed_radps.shape == (0, m.n_rotors) and empty.saturated.shape == (0,)


@pytest.mark.parametrize("v_name", ["matrice300", "hexa"])
def test_compiled_mixer_equals_the_numpy_mixer(v_name: str) -> None:
    v = VEHICLES[v_name]
    m = Mixer.from_vehicle(v)
    rng = np.random.default_rng(13)
    rows = 300
    w = _random_wrench(rng, v, rows, 0.3, 1.7, rng.uniform(0.0, 1.5, (rows, 1)))
    ref = m.mix(w)
    k = m.n_rotors
    rotor, ach = np.empty((rows, k)), np.empty((rows, 4))
    a, s, sat = np.empty(rows), np.empty(rows), np.empty(rows, dtype=bool)
    room = np.ascontiguousarray(m._stage.room[0])
    inv, alloc = np.ascontiguousarray(m.inverse), np.ascontiguousarray(m.allocation)
    _kernels.mix_kernel(w, inv, alloc, room, m.min_speed_sq, m.max_speed_sq, rotor, ach, a, s, sat)
    assert 50 < int(ref.saturated.sum()) < rows - 50  # both paths, many times
    np.testing.assert_array_equal(sat, ref.saturated)
    np.testing.assert_allclose(rotor, ref.rotor_speed_radps, rtol=1e-12)
    np.testing.assert_allclose(ach, ref.wrench_achieved, rtol=1e-12, atol=1e-12 * v.weight_n)
    np.testing.assert_allclose(a, ref.rp_scale, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s, ref.yaw_scale, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("field", ["track", "speed", "altitude", "wind"])
def test_a_nan_command_reaches_the_rotors_as_nan(field: str) -> None:
    """The multirotor's non-finite check must see a NaN: the kernel never hides one."""
    v = VEHICLES["matrice300"]
    c = Cascade.build(v, design_gains(v, HZ))
    n = 3
    est = EstimatedState(
        np.array([[0.0, 0.0, 30.0]] * n), np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)),
        np.zeros((n, 3)),
    )  # fmt: skip
    track, speed, alt, wind = np.zeros(n), np.full(n, 5.0), np.full(n, 30.0), np.zeros((n, 2))
    {"track": track, "speed": speed, "altitude": alt, "wind": wind[:, 0]}[field][1] = np.nan
    out, _ = c.step(c.initial_state(est), est, CascadeCommand(track, speed, alt), wind, 1 / HZ)
    bad = ~np.isfinite(out.rotor_speed_radps).all(axis=1)
    np.testing.assert_array_equal(bad, [False, True, False])
    assert np.isfinite(out.rotor_speed_radps[[0, 2]]).all()


def test_vectorised_estimator_matches_filterpy_on_random_masks() -> None:
    n = 9
    a = WindEstimator(n, 1 / 48, WindNoise(q=0.05, r=0.7, p0=16.0), backend=Backend.VECTORISED)
    b = WindEstimator(n, 1 / 48, WindNoise(q=0.05, r=0.7, p0=16.0), backend=Backend.FILTERPY)
    rng = np.random.default_rng(5)
    for k in range(200):
        prob = (0.0, 0.3, 1.0)[k % 3]  # predict-only, mixed and all-valid calls
        valid = rng.random(n) < prob
        v_g, v_a = rng.normal(0, 6, (n, 2)), rng.normal(0, 6, (n, 2))
        a.update(v_g, v_a, valid)
        b.update(v_g, v_a, valid)
    np.testing.assert_allclose(a.estimate_mps, b.estimate_mps, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-12, atol=1e-15)
    p_before = a.covariance[:, 0, 0]
    a.update(np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, dtype=bool))  # predict only
    np.testing.assert_allclose(a.covariance[:, 0, 0], p_before + 0.05 / 48, rtol=1e-14)
    np.testing.assert_allclose(a.covariance[:, 0, 1], 0.0, atol=0.0)


def test_constant_wind_returns_fresh_arrays() -> None:
    w = ConstantWind(5.0, math.radians(270.0))
    v = w.velocity(0.0, np.zeros((3, 3)))
    np.testing.assert_allclose(v, np.tile([5.0, 0.0, 0.0], (3, 1)), atol=1e-12)
    v[:] = 99.0
    m = w.mean_mps
    m[:] = -1.0
    np.testing.assert_allclose(w.velocity(1.0, np.zeros((1, 3))), [[5.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(w.mean_mps, [5.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("vel", "diverged"),
    [((60.0, 60.0, 0.0), False), ((62.0, 62.0, 62.0), True)],  # |v| = 84.9 / 107.4 m/s
)
def test_divergence_fast_path_gives_the_exact_verdict(
    vel: tuple[float, float, float], diverged: bool
) -> None:
    """60·√3 > 100 fails the fast bound although |v| < 100: the exact check must decide."""
    af = load_airframe("x500")
    with World() as w:
        s = MultirotorSwarm(w, [af], [[0, 0, 500.0]])
        p.resetBaseVelocity(s.body_ids[0], list(vel), [0, 0, 0], physicsClientId=w.cid)
        for _ in range(2):  # the second step reads the reset state
            s.step(np.full((1, 4), af.hover_rotor_speed_radps))
        assert (s.out_reason[0] is OutReason.DIVERGED) is diverged
        assert bool(s.alive[0]) is not diverged


def test_compiled_geofence_equals_its_numpy_form_bit_for_bit() -> None:
    """sim3d._fence_kernel (the cap and the distance) against the numpy form on random states: inside, outside, near
    vertices, with and without the brake-first velocity, a hole in the territory. Every
    hit row is bit-identical, every other row is the command, and the fallback (two
    segments at once) is exercised."""
    from shapely.geometry import Polygon

    from sim3d import guards as sg

    rng = np.random.default_rng(7)
    holed = Polygon(
        [(0, 0), (200, 0), (260, 150), (100, 220), (-30, 120)],
        holes=[[(60, 60), (120, 60), (90, 110)]],
    )
    polys = [Polygon([(0, 0), (530, 0), (530, 400), (0, 400)]), holed]
    hit_rows = 0
    fallbacks = 0
    for poly in polys:
        seg = sg.BoundarySegments.from_polygon(poly)
        minx, miny, maxx, maxy = poly.bounds
        for trial in range(1500):
            n = int(rng.integers(1, 6))
            if trial % 3 == 0:  # around the vertices
                xy = seg.start_m[rng.integers(0, len(seg.start_m), n)] + rng.normal(0, 5, (n, 2))
            else:
                xy = np.column_stack(
                    [rng.uniform(minx - 20, maxx + 20, n), rng.uniform(miny - 20, maxy + 20, n)]
                )
            v, now = rng.normal(0, 8, (n, 2)), rng.normal(0, 8, (n, 2))
            a, margin = rng.uniform(1, 4, n), float(rng.uniform(1, 8))
            now_or_none = now if trial % 2 else None
            inside = seg.contains(xy)
            dist = seg._components(xy)[3].min(axis=1)
            assert np.array_equal(seg.distance_m(xy).view(np.int64), dist.view(np.int64))
            got, hit = sg.geofence_velocity(xy, v, seg, margin, a, vel_now_mps=now_or_none)
            ref, ref_hit = sg._geofence_dense(
                xy, v, seg, margin, a, inside, 0.6, 2.0, 2.0, now_or_none
            )
            assert np.array_equal(hit, ref_hit)
            assert np.array_equal(got[hit].view(np.int64), ref[hit].view(np.int64))
            assert np.array_equal(got[~hit], v[~hit])
            hit_rows += int(hit.sum())
            out = np.empty_like(v)
            h = np.empty(n, dtype=bool)
            ax, ay, dx, dy, inv = seg._cols
            fallbacks += sg.fence_kernel(
                xy, v, v if now_or_none is None else now, now_or_none is not None,
                ax, ay, dx, dy, inv, inside, bool(inside.all()), margin, a, 0.6, 2.0, -4.0,
                out, h,
            )  # fmt: skip
    assert hit_rows > 1000 and fallbacks > 10  # both paths were compared


def test_compiled_inside_test_equals_shapely() -> None:
    """BoundarySegments.contains by the compiled crossing number (sim3d._fence_kernel.
    contains_kernel) against shapely's contains_xy on a rectangle, a concave polygon with
    a hole and a repeated vertex: random points, points near the vertices, points on the
    edges and vertices themselves, a NaN. Where the kernel is not certain (within its
    margin of the outline, non-finite) it says so and shapely answers."""
    from shapely.geometry import Polygon

    from sim3d import _fence_kernel
    from sim3d import guards as sg

    rng = np.random.default_rng(3)
    holed = Polygon(
        [(0, 0), (200, 0), (200, 0), (260, 150), (100, 220), (-30, 120)],
        holes=[[(60, 60), (120, 60), (90, 110)]],
    )
    uncertain = compiled = 0
    for poly in (Polygon([(0, 0), (530, 0), (530, 400), (0, 400)]), holed):
        seg = sg.BoundarySegments.from_polygon(poly)
        assert seg._edges is not None
        minx, miny, maxx, maxy = poly.bounds
        verts = seg.start_m
        for trial in range(3000):
            n = int(rng.integers(1, 6))
            if trial % 3 == 0:  # near the vertices (a few exactly on one)
                xy = verts[rng.integers(0, len(verts), n)] + rng.normal(0, 2, (n, 2))
                if trial % 30 == 0:
                    xy[0] = verts[int(rng.integers(len(verts)))]
            else:
                xy = np.column_stack(
                    [rng.uniform(minx - 20, maxx + 20, n), rng.uniform(miny - 20, maxy + 20, n)]
                )
            if trial % 7 == 0:  # a point on an edge
                j = int(rng.integers(len(verts)))
                xy[-1] = verts[j] + rng.uniform() * seg.delta_m[j]
            if trial % 101 == 0:
                xy[0, 1] = math.nan
            want = sg._contains_xy(seg.polygon, xy[:, 0], xy[:, 1])
            assert np.array_equal(seg.contains(xy), want)
            out = np.empty(n, dtype=np.bool_)
            if _fence_kernel.contains_kernel(xy, seg._edges, seg._edge_margin_m, out):
                compiled += 1
                assert np.array_equal(out, want)
            else:
                uncertain += 1
    assert compiled > 4000 and uncertain > 100  # both paths were taken


def test_compiled_wind_measurement_equals_the_numpy_forms() -> None:
    """autopilot._wind_kernel against the numpy reference (the period's acceleration,
    thrust_over_period, air_velocity_from_specific_force, steady_flight), bit for bit, on
    random states: cruise, hover, zero and downward thrust, a NaN, near-zero drag force,
    two airframes' drag per mass; both verdicts of each test occur."""
    from autopilot._wind_kernel import wind_measurement_kernel
    from autopilot.wind_estimator import (
        air_velocity_from_specific_force,
        steady_flight,
        thrust_over_period,
    )

    rng = np.random.default_rng(17)
    dt, g, v_min, a_max, w_max = 1 / 48, 9.80665, 1.0, 1.0, 0.45
    seen = np.zeros(2, dtype=int)
    for trial in range(400):
        n = int(rng.integers(1, 9))
        thrust = rng.normal(0, 8, (n, 3))
        thrust[:, 2] += rng.choice([60.0, 0.0, -5.0], n, p=[0.8, 0.1, 0.1])
        thrust[rng.random(n) < 0.05] = 0.0
        rot = quat_xyzw_to_rotmat(np.column_stack([rng.normal(0, 0.2, (n, 3)), np.ones(n)]))
        prev = rng.normal(0, 8, (n, 3))
        vel = prev + rng.normal(0, 0.05, (n, 3)) * rng.choice([0.1, 1.0, 5.0], (n, 1))
        omega = rng.normal(0, 0.4, (n, 3))
        beta = rng.choice([0.011, 0.05], n)
        if trial % 50 == 0:
            thrust[0, int(rng.integers(3))] = math.nan
        if trial % 7 == 0:  # the drag force cancels: d ≈ 0
            vel[0] = prev[0]
            thrust[0, :2] = 0.0
        want_v, want_ok = np.zeros((n, 2)), np.zeros(n, dtype=bool)
        accel = (vel - prev) / dt
        t = thrust_over_period(thrust, rot[:, :, 2])
        for b in np.unique(beta):
            m = beta == b
            want_v[m], want_ok[m] = air_velocity_from_specific_force(
                t[m], accel[m], float(b), g, min_airspeed_mps=v_min
            )
        want_ok &= steady_flight(accel, omega, a_max, w_max)
        v_air, ok = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        wind_measurement_kernel(thrust, rot, vel, prev, omega, beta, dt, g, v_min, a_max, w_max,
                                v_air, ok)  # fmt: skip
        nan = np.isnan(want_v)  # NaN where the NaN went, every other value bit for bit
        assert np.array_equal(np.isnan(v_air), nan)
        assert np.array_equal(v_air[~nan].view(np.int64), want_v[~nan].view(np.int64))
        assert np.array_equal(ok, want_ok)
        seen += [int(ok.sum()), int((~ok).sum())]
    assert seen.min() > 200
