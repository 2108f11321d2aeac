"""physics.model_mismatch: the drawn airframes, the nominal autopilot, a robust estimator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.wind_estimator import (
    Backend,
    ScaledWindEstimator,
    WindEstimator,
    WindNoise,
    air_velocity_from_specific_force,
    steady_flight,
    thrust_over_period,
)
from chaoswarm.app.cli import main
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.config import PhysicsConfig
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.plant import Commands
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
SQUARE = [[0.0, 0.0], [530.0, 0.0], [530.0, 400.0], [0.0, 400.0]]


# -- the key ------------------------------------------------------------------------------
def test_default_is_ten_percent_and_bounds_are_checked() -> None:
    assert PhysicsConfig().model_mismatch == 0.1
    for bad in (-0.01, 0.51, math.nan, math.inf):
        with pytest.raises(ScenarioError, match="model_mismatch"):
            PhysicsConfig(model_mismatch=bad)
    PhysicsConfig(model_mismatch=0.0)
    PhysicsConfig(model_mismatch=0.5)


@pytest.mark.parametrize("value", ["0.7", "-0.1", "nan"])
def test_bad_value_is_one_line_and_exit_2(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    scn = ROOT / "scenarios" / "sitl_wind.toml"
    code = main(["run", str(scn), "--set", f"physics.model_mismatch={value}", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "physics.model_mismatch" in err, err
    assert not out.exists()


# -- the draw -------------------------------------------------------------------------------
sim3d_plant = pytest.importorskip("sim3d.plant")
sim3d_mismatch = pytest.importorskip("sim3d.mismatch")
sim3d_world = pytest.importorskip("sim3d.world")


def test_draw_is_deterministic_per_seed_and_within_bounds() -> None:
    afs = [load_airframe("matrice300")] * 20
    a, fa = sim3d_mismatch.draw_true_airframes(afs, 0.2, seed=7)
    _, fb = sim3d_mismatch.draw_true_airframes(afs, 0.2, seed=7)
    _, fc = sim3d_mismatch.draw_true_airframes(afs, 0.2, seed=8)
    np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(fa, fc)
    assert fa.shape == (20, 4)
    assert np.all(fa >= 0.8) and np.all(fa <= 1.2)
    assert np.ptp(fa, axis=0).min() > 0.2  # 20 drones spread over the band (can fail)
    nom = afs[0]
    for af, f in zip(a, fa, strict=True):
        assert af.mass_kg == pytest.approx(nom.mass_kg * f[0], rel=1e-12)
        assert af.drag_coeff_xy_n_per_mps2 == pytest.approx(
            nom.drag_coeff_xy_n_per_mps2 * f[1], rel=1e-12
        )
        assert af.drag_coeff_z_n_per_mps2 == pytest.approx(
            nom.drag_coeff_z_n_per_mps2 * f[1], rel=1e-12
        )
        assert af.kf_n_per_radps2 == pytest.approx(nom.kf_n_per_radps2 * f[2], rel=1e-12)
        assert af.km_nm_per_radps2 == pytest.approx(nom.km_nm_per_radps2 * f[3], rel=1e-12)
        np.testing.assert_allclose(af.inertia_kgm2, nom.inertia_kgm2 * f[0], rtol=1e-12)
    # the same stream scaled: drone i's direction of error does not depend on m
    _, f1 = sim3d_mismatch.draw_true_airframes(afs, 0.1, seed=7)
    np.testing.assert_allclose(f1 - 1.0, 0.5 * (fa - 1.0), rtol=1e-12)
    z, f0 = sim3d_mismatch.draw_true_airframes(afs, 0.0, seed=7)
    np.testing.assert_array_equal(f0, 1.0)
    assert z[0].mass_kg == nom.mass_kg and z[0].kf_n_per_radps2 == nom.kf_n_per_radps2


def _scenario(mismatch: float, *, wind: float = 8.0, seed: int = 3, count: int = 2):
    return scenario_from_dict(
        {
            "name": "mismatch_test",
            "seed": seed,
            "territory": {"outer": SQUARE, "cell_size_m": 10.0},
            "mission": {"duration_s": 20.0, "plant": "physics", "mode": "adaptive",
                        "start_m": [265.0, 120.0]},
            "fleet": [{"model": "matrice300", "count": count, "cruise_speed_mps": 12.0,
                       "scan_width_m": 40.0, "battery_wh": 593.0}],
            "physics": {"model_mismatch": mismatch},
            "wind": {"model": "constant", "speed_mps": wind, "from_deg": 90.0},
            "gnss": {"preset": "consumer"},
        }
    )  # fmt: skip


@pytest.mark.physics
def test_bodies_fly_the_draw_and_the_autopilot_sees_nominal() -> None:
    plant = sim3d_plant.PhysicsPlant.from_spec(prepare(_scenario(0.3)).plant_spec())
    try:
        nom = load_airframe("matrice300")
        f = plant.mismatch.factors
        assert np.all(np.abs(f - 1.0) <= 0.3) and np.any(np.abs(f - 1.0) > 0.05)
        # the bodies: the drawn airframes, and PyBullet's mass scaled with them
        cid = plant.world.cid
        for i, (af, body) in enumerate(
            zip(plant.swarm.airframes, plant.swarm.body_ids, strict=True)
        ):
            assert af.mass_kg == pytest.approx(nom.mass_kg * f[i, 0])
            assert af.kf_n_per_radps2 == pytest.approx(nom.kf_n_per_radps2 * f[i, 2])
            mass = sim3d_world.p.getDynamicsInfo(body, -1, physicsClientId=cid)[0]
            assert mass == pytest.approx(nom.mass_kg * f[i, 0], rel=1e-6)
        # the autopilot: nominal drag per mass, nominal hover thrust, nominal gains
        ap = plant._ap
        (g,) = ap.groups
        assert g.drag_per_mass == nom.drag_coeff_xy_n_per_mps2 / nom.mass_kg
        np.testing.assert_allclose(ap.thrust_world[:, 2], nom.weight_n)
        assert g.cascade.vehicle.mass_kg == nom.mass_kg
        assert plant.extra_metrics()["model_mismatch"] == 0.3
    finally:
        plant.close()


# -- the estimator --------------------------------------------------------------------------
def _synthetic(est, theta: float, wind: np.ndarray, steps: int, seed: int, p_valid: float = 1.0):
    """z = v_ground = w + θ u + noise, u the nominal-drag air velocity: legs of 25 updates
    (5 s at 5 Hz) in a random direction each, as a surveying drone flies."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(steps):
        if k % 25 == 0:
            ang = rng.uniform(-math.pi, math.pi, est.n)
        u = 12.0 * np.column_stack([np.cos(ang), np.sin(ang)])
        v_ground = wind + theta * u + rng.normal(0.0, 0.5, (est.n, 2))
        est.update(v_ground, u, rng.random(est.n) < p_valid)
        out.append(est.estimate_mps)
    return np.array(out)


def test_scaled_kernel_equals_filterpy() -> None:
    wind = np.array([-8.0, 1.0])
    a = ScaledWindEstimator(5, 0.2, WindNoise(q=0.05, r=1.0), backend=Backend.VECTORISED)
    b = ScaledWindEstimator(5, 0.2, WindNoise(q=0.05, r=1.0), backend=Backend.FILTERPY)
    ra = _synthetic(a, 0.85, wind, 80, seed=2, p_valid=0.7)
    rb = _synthetic(b, 0.85, wind, 80, seed=2, p_valid=0.7)
    np.testing.assert_allclose(ra, rb, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-9, atol=1e-12)


def test_scale_state_removes_the_drag_bias_the_plain_filter_keeps() -> None:
    """θ = 0.85 (drag per mass 38 % above nominal), 12 m/s air speed: the plain filter's
    wind is off by ~(1 − θ) 12 = 1.8 m/s along u; the scaled one learns θ."""
    wind, n = np.array([-8.0, 0.0]), 10
    scaled = ScaledWindEstimator(n, 0.2, WindNoise(q=0.05, r=1.0))
    plain = WindEstimator(n, 0.2, WindNoise(q=0.05, r=1.0))
    e_s = np.linalg.norm(_synthetic(scaled, 0.85, wind, 300, seed=4) - wind, axis=2)
    e_p = np.linalg.norm(_synthetic(plain, 0.85, wind, 300, seed=4) - wind, axis=2)
    assert np.sqrt(np.mean(e_s[150:] ** 2)) < 0.4
    assert np.sqrt(np.mean(e_p[150:] ** 2)) > 1.0
    np.testing.assert_allclose(scaled.airspeed_scale, 0.85, atol=0.03)


def test_specific_force_inversion_is_free_of_thrust_scale() -> None:
    """T = s m (β|v|v, g)/s: the inverted air speed does not depend on s (thrust/mass error)."""
    beta, g = 0.05, 9.80665
    v = np.array([[10.0, -4.0]])
    drag = beta * np.hypot(*v[0]) * v
    for s in (0.7, 1.0, 1.3):
        t = np.array([[drag[0, 0], drag[0, 1], g]]) / s
        u, ok = air_velocity_from_specific_force(t, np.zeros((1, 3)), beta, g, 1.0)
        np.testing.assert_allclose(u, v, rtol=1e-12)
        assert ok.all()


def test_thrust_over_period_takes_the_mid_period_direction() -> None:
    """A 10 N thrust along z at the start, the body rolled by 2α about x at the end: the
    period's mean direction is z rolled by α, (0, −sin α, cos α); no thrust stays no thrust."""
    a = 0.1
    t0 = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 0.0]])
    z1 = np.array([[0.0, -math.sin(2 * a), math.cos(2 * a)], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(
        thrust_over_period(t0, z1), [[0.0, -10 * math.sin(a), 10 * math.cos(a)], [0, 0, 0]],
        atol=1e-12,
    )  # fmt: skip
    np.testing.assert_allclose(thrust_over_period(t0[:1], t0[:1] / 10.0), t0[:1])  # no roll


def test_steady_flight_needs_small_acceleration_and_small_tilt_rate() -> None:
    accel = np.array([[0.5, 0.0, 3.0], [0.0, 1.2, 0.0], [0.3, 0.3, 0.0], [0.0, 0.0, 0.0]])
    omega = np.array([[0.0, 0.2, 2.0], [0.0, 0.0, 0.0], [0.3, 0.4, 0.0], [0.3, -0.39, 0.0]])
    # z acceleration and yaw rate do not count; |(0.3, 0.4)| = 0.5 and |(0.3, 0.39)| < 0.5
    np.testing.assert_array_equal(steady_flight(accel, omega, 1.0, 0.5), [1, 0, 0, 1])


def _calm_weave_scenario():
    return scenario_from_dict(
        {
            "name": "calm_weave", "seed": 3,
            "territory": {"outer": SQUARE, "cell_size_m": 10.0},
            "mission": {"duration_s": 20.0, "plant": "physics", "mode": "adaptive",
                        "start_m": [265.0, 60.0]},
            "fleet": [{"model": "matrice300", "count": 3, "cruise_speed_mps": 12.0,
                       "scan_width_m": 40.0, "battery_wh": 593.0}],
            "physics": {"model_mismatch": 0.1},
            "wind": {"model": "none"},
            "gnss": {"preset": "perfect"},
        }
    )  # fmt: skip


@pytest.mark.physics
def test_calm_air_weaves_leave_no_phantom_wind_and_filterpy_agrees() -> None:
    """Still air, m = 0.1, perfect GNSS (a fix every autopilot step), 3 drones weaving ±20°
    (2.5 s) then flying straight (2 s), north for 10 s and east for 10 s, as the chaotic
    swarm flies: the RMS wind error over the second half stays below 0.5 m/s (0.26 measured;
    1.54 before the tilt-rate gate and the mid-period thrust direction, when the drag balance
    was read where a weave reverses and θ ran off to 0.85-0.91 for a phantom wind along the
    legs; docs/sitl.md "The calm-air wind error"). The gate lets a share of the fixes through,
    and filterpy fed the same (z, u, valid) gives the same numbers."""
    plant = sim3d_plant.PhysicsPlant.from_spec(prepare(_calm_weave_scenario()).plant_spec())
    est = plant._ap.estimator
    fed: list[tuple[np.ndarray, ...]] = []
    update = est.update

    def spy(z: np.ndarray, u: np.ndarray, valid: np.ndarray) -> None:
        fed.append((z.copy(), u.copy(), np.array(valid, copy=True)))
        update(z, u, valid)

    est.update = spy
    try:
        for k in range(200):
            t = 0.1 * k
            phase = t % 4.5
            weave = 0.35 * math.sin(2 * math.pi * phase / 2.5) if phase < 2.5 else 0.0
            track = math.pi / 2 + weave - (math.pi / 2 if t >= 10.0 else 0.0)
            plant.step(Commands(np.full(3, track), np.full(3, 12.0), np.full(3, 30.0)), 0.1)
        m = plant.extra_metrics()
    finally:
        plant.close()
    assert m["crashes"] == 0
    assert m["wind_estimate_error_mps"] < 0.5, m["wind_estimate_error_mps"]
    valid = np.array([f[2] for f in fed])
    assert 0.05 < valid.mean() < 0.8, valid.mean()  # the gate acts, and does not starve θ
    ref = ScaledWindEstimator(3, est.dt_s, est.noise, backend=Backend.FILTERPY)
    for z, u, ok in fed:
        ref.update(z, u, ok)
    np.testing.assert_allclose(ref.state, est.state, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ref.covariance, est.covariance, rtol=1e-8, atol=1e-12)


@pytest.mark.physics
def test_wind_error_stays_bounded_at_mismatch_0_2_in_a_steady_wind() -> None:
    """Scripted legs (north, then 45° east of north, 5 s each) in 8 m/s from the east, 20 s,
    consumer GNSS, 3 drones at m = 0.2 (seed 3): RMS wind error over the second half below
    0.4 m/s (measured 0.15; 0.06 at m = 0; the plain filter on the nominal drag inversion,
    the estimator before the scale state, gave 1.78 here)."""
    plant = sim3d_plant.PhysicsPlant.from_spec(prepare(_scenario(0.2, count=3)).plant_spec())
    try:
        for k in range(200):
            track = math.pi / 2 - (math.pi / 4 if (k // 50) % 2 else 0.0)
            plant.step(Commands(np.full(3, track), np.full(3, 12.0), np.full(3, 30.0)), 0.1)
        m = plant.extra_metrics()
        assert m["crashes"] == 0
        assert m["wind_estimate_error_mps"] < 0.4, m["wind_estimate_error_mps"]
    finally:
        plant.close()
