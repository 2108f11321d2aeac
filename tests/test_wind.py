"""Wind fields: conventions, hand-computed gust values, Dryden statistics, shear, factory."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

import sim3d.wind as wind_mod
from chaoswarm.core.config import WindModel
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for
from sim3d.wind import (
    ConstantWind,
    DiscreteGust,
    DrydenWind,
    GustShape,
    NoWind,
    ShearedWind,
    WindField,
    dryden_params,
    make_wind,
    wind_velocity_enu,
)


def test_doctests() -> None:
    assert doctest.testmod(wind_mod).failed == 0


# ---------------------------------------------------------------- conventions


@pytest.mark.parametrize(
    ("from_deg", "expected"),
    [
        (0.0, (0.0, -1.0)),  # from the north: the air moves south
        (90.0, (-1.0, 0.0)),  # from the east: toward -x
        (180.0, (0.0, 1.0)),
        (270.0, (1.0, 0.0)),  # from the west: toward +x (east)
        (45.0, (-math.sqrt(0.5), -math.sqrt(0.5))),  # from the north-east: toward south-west
    ],
)
def test_wind_from_bearing_to_enu(from_deg: float, expected: tuple[float, float]) -> None:
    v = wind_velocity_enu(3.0, math.radians(from_deg))
    np.testing.assert_allclose(v, [3.0 * expected[0], 3.0 * expected[1], 0.0], atol=1e-12)


def test_no_wind_is_zero() -> None:
    pos = np.random.default_rng(0).normal(size=(4, 3))
    assert np.array_equal(NoWind().velocity(3.0, pos), np.zeros((4, 3)))
    assert isinstance(NoWind(), WindField)


def test_constant_wind_is_exact_everywhere() -> None:
    w = ConstantWind(6.0, math.radians(90.0))
    pos = np.random.default_rng(1).uniform(-500, 500, size=(7, 3))
    for t in (0.0, 13.7, 1e4):
        v = w.velocity(t, pos)
        assert v.shape == (7, 3)
        np.testing.assert_allclose(v, np.tile([-6.0, 0.0, 0.0], (7, 1)), atol=1e-12)
    assert isinstance(w, WindField)


def test_constant_wind_rejects_negative_speed() -> None:
    with pytest.raises(ScenarioError) as e:
        ConstantWind(-1.0, 0.0)
    assert e.value.key == "wind.speed_mps"


def test_bad_positions_shape() -> None:
    with pytest.raises(ValueError):
        ConstantWind(1.0).velocity(0.0, np.zeros((3, 2)))


# ---------------------------------------------------------------- discrete gust

# Mean 5 m/s from the north (air moves -y); gust V_m = 4 m/s, d_m = 20 m, front at the
# origin at t = 10 s, travelling with the mean wind at 5 m/s: x = 5 (t - 10) - d.


def _gust(shape: GustShape) -> DiscreteGust:
    return DiscreteGust(
        ConstantWind(5.0, 0.0), amplitude_mps=4.0, length_m=20.0, start_s=10.0, shape=shape
    )


@pytest.mark.parametrize(
    ("t_s", "g_ramp", "g_wave"),
    [
        (9.0, 0.0, 0.0),  # before the front
        (10.0, 0.0, 0.0),  # x = 0
        (12.0, 2.0, 2.0),  # x = 10 = d_m/2: (4/2)(1 - cos(π/2)) = 2
        (13.0, 2.0 * (1 - math.cos(0.75 * math.pi)), 2.0 * (1 - math.cos(0.75 * math.pi))),
        (14.0, 4.0, 4.0),  # x = d_m: peak
        (16.0, 4.0, 2.0),  # x = 30: ramp holds; wave: 2(1 - cos(1.5π)) = 2
        (18.0, 4.0, 0.0),  # x = 2 d_m: wave over
        (100.0, 4.0, 0.0),
    ],
)
def test_gust_shape_at_hand_computed_times(t_s: float, g_ramp: float, g_wave: float) -> None:
    at_origin = np.zeros((1, 3))
    for shape, g in ((GustShape.RAMP_HOLD, g_ramp), (GustShape.FULL_WAVE, g_wave)):
        v = _gust(shape).velocity(t_s, at_origin)
        # The gust adds along the downwind direction (-y) to the 5 m/s mean.
        np.testing.assert_allclose(v, [[0.0, -(5.0 + g), 0.0]], atol=1e-12)


def test_gust_peak_amplitude() -> None:
    g = _gust(GustShape.FULL_WAVE)
    t = np.linspace(0.0, 30.0, 30001)
    speeds = np.array([-g.velocity(ti, np.zeros((1, 3)))[0, 1] for ti in t[::10]])
    assert speeds.max() == pytest.approx(9.0, abs=1e-6)
    assert speeds.min() == pytest.approx(5.0, abs=1e-12)


def test_gust_front_reaches_downstream_drones_later() -> None:
    g = _gust(GustShape.RAMP_HOLD)
    # 10 m downstream (south of the origin) is reached 10 / 5 = 2 s later.
    pos = np.array([[0.0, 0.0, 20.0], [0.0, -10.0, 20.0], [50.0, 0.0, 20.0]])
    v = g.velocity(12.0, pos)
    assert v[0, 1] == pytest.approx(-7.0)
    assert v[1, 1] == pytest.approx(-5.0)  # x = 0 there
    assert v[2, 1] == pytest.approx(-7.0)  # cross-wind offset does not matter
    assert g.velocity(14.0, pos)[1, 1] == pytest.approx(-7.0)


def test_gust_direction_override_and_zero_mean() -> None:
    g = DiscreteGust(
        ConstantWind(0.0),
        amplitude_mps=2.0,
        length_m=10.0,
        start_s=0.0,
        direction_enu=(0.0, 0.0, 3.0),  # normalised: a vertical gust
        travel_speed_mps=10.0,
    )
    v = g.velocity(1.0, np.array([[0.0, 0.0, 5.0], [100.0, 100.0, 5.0]]))
    np.testing.assert_allclose(v, [[0.0, 0.0, 2.0], [0.0, 0.0, 2.0]], atol=1e-12)


def test_gust_needs_a_travel_speed_without_mean_wind() -> None:
    with pytest.raises(ScenarioError) as e:
        DiscreteGust(ConstantWind(0.0), amplitude_mps=1.0, length_m=10.0)
    assert e.value.key == "wind.gust_travel_speed_mps"
    with pytest.raises(ScenarioError) as e:
        DiscreteGust(ConstantWind(1.0), amplitude_mps=1.0, length_m=0.0)
    assert e.value.key == "wind.gust_length_m"


# ---------------------------------------------------------------- Dryden


def test_dryden_parameters_by_hand() -> None:
    # h = 50 ft (15.24 m): base = 0.177 + 0.000823*50 = 0.21815.
    p = dryden_params(15.24, 10.0)
    base = 0.21815
    assert p.L_w_m == pytest.approx(15.24)
    assert p.L_u_m == pytest.approx(50.0 / base**1.2 * 0.3048, rel=1e-9)
    assert p.L_v_m == p.L_u_m
    assert p.sigma_w_mps == pytest.approx(1.0)
    assert p.sigma_u_mps == pytest.approx(1.0 / base**0.4, rel=1e-9)
    assert p.sigma_v_mps == p.sigma_u_mps


def test_dryden_altitude_range() -> None:
    assert dryden_params(0.0, 5.0).altitude_m == pytest.approx(3.048)  # clipped at 10 ft
    with pytest.raises(ScenarioError) as e:
        dryden_params(400.0, 5.0)
    assert e.value.key == "wind.altitude_m"


def _dryden(seed: int = 3, dt_s: float = 0.5, from_deg: float = 270.0) -> DrydenWind:
    return DrydenWind(
        ConstantWind(8.0, math.radians(from_deg)),
        altitude_m=10.0,
        airspeed_mps=10.0,
        dt_s=dt_s,
        rng=rng_for(seed, Stream.WIND),
    )


def _series(w: DrydenWind, n: int, steps: int) -> NDArray:
    pos = np.zeros((n, 3))
    return np.stack([w.velocity(k * w.dt_s, pos) for k in range(steps)])  # (steps, n, 3)


def test_dryden_filters_have_the_spec_variance() -> None:
    w = _dryden()
    p = w.params
    np.testing.assert_allclose(
        w.stationary_sigma_mps, [p.sigma_u_mps, p.sigma_v_mps, p.sigma_w_mps], rtol=1e-9
    )


def test_dryden_mean_std_and_autocorrelation() -> None:
    # From the west: the mean (8, 0, 0) m/s is along +x, so u = x, v = y, w = z.
    w = _dryden(dt_s=2.0)
    p = w.params
    v = _series(w, n=400, steps=60)  # 24 000 samples, stationary from the start
    turb = v - np.array([8.0, 0.0, 0.0])
    np.testing.assert_allclose(turb.mean(axis=(0, 1)), 0.0, atol=0.1)
    std = np.sqrt((turb**2).mean(axis=(0, 1)))  # about the known mean
    np.testing.assert_allclose(std, [p.sigma_u_mps, p.sigma_v_mps, p.sigma_w_mps], rtol=0.1)
    u = turb[:, :, 0]
    rho = (u[1:] * u[:-1]).mean() / (u**2).mean()
    expected = math.exp(-w.airspeed_mps * w.dt_s / p.L_u_m)  # ≈ 0.743
    assert rho == pytest.approx(expected, abs=0.025)
    # w decorrelates much faster (L_w = 10 m vs L_u = 67 m).
    ww = turb[:, :, 2]
    assert (ww[1:] * ww[:-1]).mean() / (ww**2).mean() < 0.5 * expected


def test_dryden_u_axis_follows_the_mean_wind() -> None:
    # From the north: the air moves -y, so u is along y and v along x. σ_u = σ_v at low
    # altitude, so tell them apart by their correlation at lag ξ = V dt:
    # u (first order): exp(-ξ/L); v (second order): exp(-ξ/L) (1 - ξ/(2L)).
    w = _dryden(dt_s=2.0, from_deg=0.0)
    turb = _series(w, n=400, steps=40) - np.array([0.0, -8.0, 0.0])
    xi_over_l = w.airspeed_mps * w.dt_s / w.params.L_u_m

    def rho(c: int) -> float:
        s = turb[:, :, c]
        return float((s[1:] * s[:-1]).mean() / (s**2).mean())

    assert rho(1) == pytest.approx(math.exp(-xi_over_l), abs=0.025)
    assert rho(0) == pytest.approx(math.exp(-xi_over_l) * (1 - xi_over_l / 2), abs=0.025)
    var = (turb**2).mean(axis=(0, 1))
    np.testing.assert_allclose(np.sqrt(var[:2]), w.params.sigma_u_mps, rtol=0.1)


def test_dryden_same_seed_same_series_and_reset_replays() -> None:
    a = _series(_dryden(seed=11), n=3, steps=50)
    w = _dryden(seed=11)
    b = _series(w, n=3, steps=50)
    assert np.array_equal(a, b)
    w.reset()
    assert np.array_equal(_series(w, n=3, steps=50), a)
    assert not np.array_equal(a, _series(_dryden(seed=12), n=3, steps=50))


def test_dryden_drones_are_decorrelated() -> None:
    w = _dryden(dt_s=20.0)  # samples far apart: nearly independent in time too
    u = _series(w, n=200, steps=20)[:, :, 0] - 8.0
    r = np.corrcoef(u[:, 0::2].ravel(), u[:, 1::2].ravel())[0, 1]
    assert abs(r) < 0.1


def test_dryden_holds_between_samples_and_refuses_time_reversal() -> None:
    w = _dryden(dt_s=0.5)
    pos = np.zeros((2, 3))
    v0 = w.velocity(1.0, pos)
    assert np.array_equal(w.velocity(1.49, pos), v0)
    assert not np.array_equal(w.velocity(1.5, pos), v0)
    with pytest.raises(ValueError):
        w.velocity(0.2, pos)
    with pytest.raises(ValueError):
        w.velocity(2.0, np.zeros((3, 3)))


def test_dryden_no_wind_no_turbulence() -> None:
    w = DrydenWind(
        ConstantWind(0.0), altitude_m=20.0, airspeed_mps=5.0, dt_s=0.1, rng=rng_for(0, Stream.WIND)
    )
    assert np.allclose(_series(w, n=2, steps=10), 0.0)


# ---------------------------------------------------------------- shear


def test_shear_scales_the_mean_by_hand() -> None:
    w = ShearedWind(ConstantWind(10.0, math.radians(270.0)), ref_height_m=10.0, exponent=1 / 7)
    pos = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 40.0], [0.0, 0.0, -5.0]])
    v = w.velocity(0.0, pos)
    assert v[0, 0] == pytest.approx(10.0)
    assert v[1, 0] == pytest.approx(10.0 * 4.0 ** (1 / 7))  # 12.19 m/s
    assert v[2, 0] == pytest.approx(10.0 * 0.01 ** (1 / 7))  # clipped at 0.1 m
    np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-12)


def test_shear_leaves_the_gust_unscaled() -> None:
    inner = _gust(GustShape.RAMP_HOLD)
    w = ShearedWind(inner, ref_height_m=10.0, exponent=0.5)
    v = w.velocity(14.0, np.array([[0.0, 0.0, 40.0]]))
    assert v[0, 1] == pytest.approx(-(5.0 * 2.0 + 4.0))  # mean doubled, gust 4 m/s as is


# ---------------------------------------------------------------- factory


def test_factory_builds_each_model() -> None:
    rng = rng_for(0, Stream.WIND)
    assert isinstance(make_wind(WindModel.NONE, rng=rng), NoWind)
    c = make_wind(WindModel.CONSTANT, speed_mps=3.0, from_deg=0.0, rng=rng)
    np.testing.assert_allclose(c.mean_mps, [0.0, -3.0, 0.0], atol=1e-12)
    g = make_wind(WindModel.GUST, speed_mps=3.0, gust_amplitude_mps=2.0, rng=rng)
    assert isinstance(g, DiscreteGust)
    d = make_wind(WindModel.DRYDEN, speed_mps=3.0, rng=rng, shear_exponent=1 / 7)
    assert isinstance(d, ShearedWind) and isinstance(d.inner, DrydenWind)
    for w in (c, g, d):
        assert isinstance(w, WindField)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"model": "hurricane"}, "wind.model"),
        ({"model": "constant", "speed_mps": -2.0}, "wind.speed_mps"),
        (
            {"model": "gust", "speed_mps": 2.0, "gust_amplitude_mps": -1.0},
            "wind.gust_amplitude_mps",
        ),
        ({"model": "dryden", "speed_mps": 2.0, "airspeed_mps": 0.0}, "wind.airspeed_mps"),
        ({"model": "dryden", "speed_mps": 2.0, "dt_s": 0.0}, "wind.dt_s"),
        ({"model": "constant", "shear_exponent": -0.1}, "wind.shear_exponent"),
    ],
)
def test_factory_rejects_bad_input(kwargs: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as e:
        make_wind(rng=rng_for(0, Stream.WIND), **kwargs)
    assert e.value.key == key


@settings(max_examples=30, deadline=None)
@given(
    speed=st.floats(0.0, 30.0),
    from_deg=st.floats(-720.0, 720.0),
    h=st.floats(0.2, 100.0),
)
def test_sheared_constant_wind_keeps_direction(speed: float, from_deg: float, h: float) -> None:
    base = ConstantWind(speed, math.radians(from_deg))
    v = ShearedWind(base).velocity(0.0, np.array([[0.0, 0.0, h]]))[0]
    # Same direction as the mean, speed scaled by (h/10)^(1/7).
    assert np.linalg.norm(v) == pytest.approx(speed * (h / 10.0) ** (1 / 7), abs=1e-9)
    assert float(v @ base.mean_mps) >= -1e-12


@pytest.mark.parametrize(
    ("kw", "key", "allowed"),
    [
        ({"airspeed_mps": 0.0}, "wind.airspeed_mps", "a number > 0"),
        ({"dt_s": math.nan}, "wind.dt_s", "a number > 0"),
        ({"exponent": -0.1}, "wind.shear_exponent", "a number >= 0"),
        ({"min_height_m": math.inf}, "wind.shear_min_height_m", "a number > 0"),
    ],
)
def test_wind_models_name_the_bad_number(kw: dict, key: str, allowed: str) -> None:
    """A zero, negative, NaN or infinite value is refused with its key and the bound."""
    with pytest.raises(ScenarioError) as e:
        if "airspeed_mps" in kw or "dt_s" in kw:
            args = {"altitude_m": 20.0, "airspeed_mps": 5.0, "dt_s": 0.1} | kw
            DrydenWind(ConstantWind(1.0), rng=rng_for(0, Stream.WIND), **args)
        else:
            ShearedWind(ConstantWind(1.0), **kw)
    assert (e.value.key, e.value.allowed) == (key, allowed)
    assert ShearedWind(ConstantWind(1.0), exponent=0.0).exponent == 0.0  # 0 is allowed
