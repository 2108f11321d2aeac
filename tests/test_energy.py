"""Zeng et al. 2019 rotary-wing power model for the shipped airframes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chaoswarm.core.airframes import AIR_DENSITY_KGPM3, G_MPS2, load_airframe
from chaoswarm.plants.energy import PowerModel, shaft_power_w

NAMES = ("matrice300", "x500", "crazyflie")


@pytest.fixture(params=NAMES)
def model(request: pytest.FixtureRequest) -> PowerModel:
    return PowerModel.from_airframe(load_airframe(request.param))


def test_hover_is_p0_plus_pi_by_hand() -> None:
    af = load_airframe("matrice300")
    rho, n, r = AIR_DENSITY_KGPM3, 4, af.rotor_radius_m
    area = n * math.pi * r**2
    w = af.mass_kg * G_MPS2
    omega = math.sqrt(w / (n * af.kf_n_per_radps2))
    p0 = af.profile_drag_coeff / 8 * rho * af.blade_solidity * area * omega**3 * r**3
    pi = (1 + af.induced_power_factor) * w**1.5 / math.sqrt(2 * rho * area)
    m = PowerModel.from_airframe(af)
    assert m.p0_w == pytest.approx(p0, rel=1e-12)
    assert m.pi_w == pytest.approx(pi, rel=1e-12)
    assert float(m.shaft_power_w(0.0)) == pytest.approx(p0 + pi, rel=1e-12)
    assert float(m.power_w(0.0)) == pytest.approx((p0 + pi) / af.powertrain_efficiency, rel=1e-12)
    assert m.hover_power_w == pytest.approx(float(m.power_w(0.0)), rel=1e-12)


def test_eq12_at_one_speed_by_hand() -> None:
    # Zeng et al.'s own Table I numbers (W = 20 N, ρ = 1.225, R = 0.4, A = 0.503, Ω = 300,
    # s = 0.05, δ = 0.012, k = 0.1, d0 = 0.6) give P0 ≈ 79.86 W and Pi ≈ 88.63 W.
    rho, a, omega, r, s = 1.225, 0.503, 300.0, 0.4, 0.05
    p0 = 0.012 / 8 * rho * s * a * omega**3 * r**3
    pi = 1.1 * 20.0**1.5 / math.sqrt(2 * rho * a)
    v0 = math.sqrt(20.0 / (2 * rho * a))
    assert p0 == pytest.approx(79.86, abs=0.01)
    assert pi == pytest.approx(88.63, abs=0.01)
    v = 10.0
    expected = (
        p0 * (1 + 3 * v**2 / (omega * r) ** 2)
        + pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
        + 0.5 * 0.6 * rho * s * a * v**3
    )
    got = shaft_power_w(v, p0, pi, omega * r, v0, 0.5 * 0.6 * rho * s * a)
    assert float(got) == pytest.approx(expected, rel=1e-12)


def test_hover_agrees_with_the_urdf_propulsion(model: PowerModel) -> None:
    # profile_drag_coeff is derived so that P0 + Pi equals n km ω_h³ (docs/airframes.md).
    af = load_airframe(model.name)
    assert model.p0_w + model.pi_w == pytest.approx(af.hover_shaft_power_w, rel=1e-3)


def test_parasite_term_equals_the_urdf_body_drag(model: PowerModel) -> None:
    af = load_airframe(model.name)
    assert model.parasite_coeff_w_per_mps3 == pytest.approx(af.drag_coeff_xy_n_per_mps2, rel=1e-3)


def test_u_shape_minimum_power_speed_exists(model: PowerModel) -> None:
    v_star = model.min_power_speed_mps()
    assert v_star > 1.0
    p_star = float(model.power_w(v_star))
    assert p_star < model.hover_power_w
    assert p_star < float(model.power_w(2.0 * v_star))
    # Local minimum: neighbours on both sides are higher.
    assert p_star <= float(model.power_w(v_star - 0.1))
    assert p_star <= float(model.power_w(v_star + 0.1))
    # Max-range speed is faster than max-endurance speed.
    assert model.max_range_speed_mps() > v_star


def test_matrice_min_power_speed_is_plausible() -> None:
    m = PowerModel.from_airframe(load_airframe("matrice300"))
    assert 6.0 < m.min_power_speed_mps() < 14.0


@pytest.mark.parametrize(
    ("name", "lo_w", "hi_w"),
    [("matrice300", 300.0, 900.0), ("x500", 100.0, 350.0), ("crazyflie", 4.0, 15.0)],
)
def test_magnitude_band_hover_to_cruise(name: str, lo_w: float, hi_w: float) -> None:
    # Hundreds of watts for the Matrice (not kW), tens-to-hundreds for the X500, watts for the
    # Crazyflie, from hover to the minimum-power speed.
    m = PowerModel.from_airframe(load_airframe(name))
    p = m.power_w(np.linspace(0.0, m.min_power_speed_mps(), 20))
    assert np.all((p > lo_w) & (p < hi_w))


def test_vectorised_matches_scalar(model: PowerModel) -> None:
    v = np.array([[0.0, 1.0, 2.5], [7.0, 12.0, 23.0]])
    p = model.power_w(v)
    assert p.shape == v.shape
    for idx in np.ndindex(v.shape):
        assert p[idx] == pytest.approx(float(model.power_w(float(v[idx]))), rel=1e-14)


def test_broadcast_over_drones() -> None:
    ms = [PowerModel.from_airframe(load_airframe(n)) for n in NAMES]
    col = lambda f: np.array([getattr(m, f) for m in ms])
    v = np.array([5.0, 5.0, 5.0])
    p = shaft_power_w(
        v,
        col("p0_w"),
        col("pi_w"),
        col("u_tip_mps"),
        col("v0_mps"),
        col("parasite_coeff_w_per_mps3"),
        np.array([float(m.rotor_speed_ratio_at(5.0)) for m in ms]),
    )
    np.testing.assert_allclose(p, [float(m.shaft_power_w(5.0)) for m in ms], rtol=1e-14)


@settings(max_examples=40, deadline=None)
@given(v=st.floats(0.0, 200.0))
def test_power_positive_finite_and_symmetric(v: float) -> None:
    m = PowerModel.from_airframe(load_airframe("matrice300"))
    p = float(m.power_w(v))
    assert math.isfinite(p) and p > 0.0
    assert float(m.power_w(-v)) == p
    # Induced term never negative: the profile power at the flown rotor speed is a floor.
    assert float(m.shaft_power_w(v)) >= m.p0_w * float(m.rotor_speed_ratio_at(v)) ** 3


def test_high_speed_no_cancellation() -> None:
    # At very high V the induced term ~ Pi v0² / V; the stable form keeps it positive.
    m = PowerModel.from_airframe(load_airframe("crazyflie"))
    v = 1e4
    induced = float(shaft_power_w(v, 0.0, m.pi_w, m.u_tip_mps, m.v0_mps, 0.0))
    assert induced == pytest.approx(m.pi_w * m.v0_mps / v, rel=1e-6)


def test_to_json_round_trip_fields() -> None:
    m = PowerModel.from_airframe(load_airframe("x500"))
    j = m.to_json()
    assert j["name"] == "x500"
    assert j["hover_power_w"] == pytest.approx(m.hover_power_w)


# -- the rotor-speed schedule of a fixed-pitch multirotor --------------------------------
def test_profile_term_at_a_rotor_speed_is_zengs_p0_at_that_speed_by_hand() -> None:
    # Zeng's P0 = (δ/8) ρ s A Ω³ R³ and U_tip = Ω R, with Ω = r Ω_h: P0 r³ (1 + 3 V²/(r U)²).
    p0, u_tip, r, v = 80.0, 120.0, 0.9, 10.0
    expected = p0 * r**3 * (1.0 + 3.0 * v**2 / (r * u_tip) ** 2)
    got = shaft_power_w(v, p0, 0.0, u_tip, 4.0, 0.0, r)
    assert float(got) == pytest.approx(expected, rel=1e-14)
    # r = 1 is Zeng's eq. (12) exactly, bit for bit
    assert float(shaft_power_w(v, p0, 50.0, u_tip, 4.0, 0.01, 1.0)) == float(
        shaft_power_w(v, p0, 50.0, u_tip, 4.0, 0.01)
    )


@pytest.mark.parametrize("name", NAMES)
def test_schedule_is_the_level_trim_between_its_nodes(name: str) -> None:
    from chaoswarm.core.rotor import level_trim

    af = load_airframe(name)
    m = PowerModel.from_airframe(af)
    assert m.rotor_speed_ratio[0] == pytest.approx(1.0, abs=1e-9)  # hover: Ω_h
    assert len(m.rotor_speed_ratio) == math.ceil(af.max_speed_mps / 0.5) + 1
    for v in np.linspace(0.1, af.max_speed_mps - 0.1, 13):
        trimmed = level_trim(af, float(v)).rotor_speed_radps / af.hover_rotor_speed_radps
        assert float(m.rotor_speed_ratio_at(v)) == pytest.approx(trimmed, abs=1e-3)
    # held beyond the top speed, as np.interp
    top = m.rotor_speed_ratio[-1]
    assert float(m.rotor_speed_ratio_at(3.0 * af.max_speed_mps)) == top
    assert float(m.rotor_speed_ratio_at(-1.0)) == float(m.rotor_speed_ratio_at(1.0))


def test_fixed_pitch_rotor_slows_in_cruise_so_the_model_draws_less_than_zeng() -> None:
    af = load_airframe("matrice300")
    trimmed = PowerModel.from_airframe(af)
    zeng = PowerModel.from_airframe(af, rotor_speed="hover")
    assert zeng.rotor_speed_ratio == (1.0,)
    assert trimmed.hover_power_w == zeng.hover_power_w
    v = 9.0  # translational lift: r < 1, so the profile power falls by r³
    r = float(trimmed.rotor_speed_ratio_at(v))
    assert 0.85 < r < 0.95
    d_profile = trimmed.p0_w * (
        (1 + 3 * v**2 / trimmed.u_tip_mps**2) - r * (r * r + 3 * v**2 / trimmed.u_tip_mps**2)
    )
    drop = float(zeng.shaft_power_w(v) - trimmed.shaft_power_w(v))
    assert drop == pytest.approx(d_profile, rel=1e-12)
    with pytest.raises(ValueError, match="rotor_speed"):
        PowerModel.from_airframe(af, rotor_speed="governed")


def test_fleet_power_pads_each_schedule_with_its_last_entry() -> None:
    from chaoswarm.plants.energy import FleetPower

    ms = [PowerModel.from_airframe(load_airframe(n)) for n in NAMES]  # 47, 25 and 7 nodes
    fleet = FleetPower(ms, np.array([23.0, 12.0, 3.0]))
    v = np.array([[0.0, 0.0, 0.0], [9.3, 9.3, 9.3], [30.0, 30.0, 30.0]])
    want = np.array([[float(m.power_w(x)) for m, x in zip(ms, row, strict=True)] for row in v])
    np.testing.assert_allclose(fleet.electric_power_w(v), want, rtol=1e-14)


def test_schedule_ends_where_the_trim_does_and_is_held_from_there(monkeypatch) -> None:
    from dataclasses import replace

    import chaoswarm.plants.energy as energy
    from chaoswarm.core.errors import ScenarioError
    from chaoswarm.core.rotor import level_trim

    def trim_below_5(af, v):
        if v > 5.0:
            raise ScenarioError("speed_mps", v, "an airspeed it can trim at")
        return level_trim(af, v)

    monkeypatch.setattr(energy, "level_trim", trim_below_5)
    af = replace(load_airframe("x500"), name="x500-test-trim")  # a key of its own
    m = PowerModel.from_airframe(af)
    assert len(m.rotor_speed_ratio) == 11  # 0, 0.5, ..., 5 m/s
    assert float(m.rotor_speed_ratio_at(9.0)) == m.rotor_speed_ratio[-1]


def test_fleet_power_reuses_the_last_result_only_for_the_same_speeds() -> None:
    from chaoswarm.plants.energy import FleetPower

    m = PowerModel.from_airframe(load_airframe("matrice300"))
    fleet = FleetPower([m, m], np.array([23.0, 23.0]))
    v = np.array([12.0, 9.0])
    first = fleet.electric_power_w(v)
    assert fleet.electric_power_w(v.copy()) is first  # same speeds: the same result
    with pytest.raises(ValueError):
        first[0] = 0.0  # read-only, so no caller can spoil the next hit
    v[1] = 3.0  # the caller rewrites its array in place: a new answer, not the old one
    np.testing.assert_array_equal(
        fleet.electric_power_w(v), [float(m.power_w(12.0)), float(m.power_w(3.0))]
    )
    both = fleet.electric_power_w(np.array([[12.0, 9.0], [0.0, 0.0]]))
    np.testing.assert_array_equal(both[0], first)  # (k, n) calls are computed, never reused
