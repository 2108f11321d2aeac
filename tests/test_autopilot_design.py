"""Gain design: one procedure, verified margins for airframes from 27 g to 50 kg."""

from __future__ import annotations

import json
import math
import pickle
from dataclasses import replace

import numpy as np
import pytest

from autopilot.design import (
    LOOPS,
    DesignError,
    DesignSpec,
    GainSet,
    design_gains,
    predicted_altitude_step,
    predicted_velocity_step,
)
from autopilot.mixer import Mixer
from autopilot.vehicle import VehicleParams, VehicleParamsError


def ring(k: int, radius_m: float, phase_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """k rotors on a circle, alternating spin (the usual flat multirotor layout)."""
    ang = phase_rad + 2 * np.pi * np.arange(k) / k
    pos = np.column_stack([radius_m * np.cos(ang), radius_m * np.sin(ang), np.zeros(k)])
    return pos, np.where(np.arange(k) % 2 == 0, 1.0, -1.0)


def make(
    mass_kg: float,
    diag_m: float,
    inertia: tuple[float, float, float],
    hover_radps: float,
    tw: float,
    tau_s: float,
    k: int = 4,
    km_over_kf_m: float = 0.016,
    tilt_deg: float = 35.0,
    speed_mps: float = 15.0,
    drag: float = 0.0,
) -> VehicleParams:
    """A plausible airframe from sizes: kf from the hover speed, ω_max from thrust/weight."""
    pos, spin = ring(k, diag_m / 2, math.pi / k)
    kf = mass_kg * 9.80665 / (k * hover_radps**2)
    return VehicleParams(
        mass_kg=mass_kg,
        inertia_kgm2=np.diag(inertia),
        rotor_pos_m=pos,
        rotor_spin=spin,
        kf_n_per_radps2=kf,
        km_nm_per_radps2=km_over_kf_m * kf,
        motor_tau_s=tau_s,
        max_rotor_speed_radps=hover_radps * math.sqrt(tw),
        min_rotor_speed_radps=0.2 * hover_radps * math.sqrt(tw),
        max_tilt_rad=math.radians(tilt_deg),
        max_speed_mps=speed_mps,
        drag_coeff_xy_n_per_mps2=drag,
    )


# Numbers written here (independent of chaoswarm.core.airframes): mass, diagonal wheelbase,
# inertia (box body + point-mass motors), hover speed of the prop size, T/W, motor lag.
HAND = {
    # DJI M300 class: 6.3 kg, 895 mm, 21" props hover ~2400 rpm
    "m300": make(6.3, 0.895, (0.22, 0.24, 0.43), 250.0, 2.3, 0.08, speed_mps=23.0, drag=0.07),
    # Holybro X500 class: 2 kg, 500 mm, 10" props
    "x500": make(2.0, 0.500, (0.019, 0.021, 0.038), 590.0, 2.2, 0.04, drag=0.05),
    # Crazyflie 2.x: 27 g, 92 mm; kf 3.16e-10 N/rpm² = 2.88e-8 N/(rad/s)², hover ~14500 rpm
    "crazyflie": make(0.027, 0.092, (1.45e-5, 1.45e-5, 2.85e-5), 1516.0, 2.25, 0.03, speed_mps=3.0),
    # made up, far from the others: a 50 kg coaxial-free flat octocopter with slow motors
    "octo50": make(50.0, 2.2, (9.0, 9.0, 16.0), 150.0, 1.8, 0.15, k=8, tilt_deg=25.0),
    # made up: 0.5 kg quad with snappy motors
    "quad05": make(0.5, 0.25, (2.5e-3, 2.5e-3, 4.5e-3), 900.0, 2.5, 0.025),
    # made up: hexacopter, 4 kg
    "hexa4": make(4.0, 0.80, (0.10, 0.10, 0.18), 420.0, 2.0, 0.06, k=6),
}

_CACHE: dict[tuple[str, float], GainSet] = {}


def gains_for(name: str, hz: float = 48.0) -> GainSet:
    """Designs are deterministic; cache them so the test file stays fast."""
    if (name, hz) not in _CACHE:
        _CACHE[(name, hz)] = design_gains(HAND[name], hz)
    return _CACHE[(name, hz)]


# ------------------------------------------------------------------ margins
@pytest.mark.parametrize("name", sorted(HAND))
def test_margins_meet_spec_for_every_airframe(name: str) -> None:
    g = gains_for(name)
    assert set(g.margins) == set(LOOPS)
    for loop, m in g.margins.items():
        assert m["pm_deg"] >= 45.0, (name, loop, m)
        assert m["gm_db"] >= 6.0, (name, loop, m)
        assert m["gm_low_db"] <= -6.0, (name, loop, m)  # gain may also halve (−inf: never unstable)


@pytest.mark.parametrize("hz", [48.0, 100.0, 240.0])
def test_margins_hold_across_autopilot_rates(hz: float) -> None:
    g = gains_for("x500", hz)
    assert all(m["pm_deg"] >= 45.0 and m["gm_db"] >= 6.0 for m in g.margins.values())


def test_real_airframes_design() -> None:
    airframes = pytest.importorskip("chaoswarm.core.airframes")  # tests may import chaoswarm
    for name in airframes.available_airframes():
        v = VehicleParams.from_airframe(airframes.load_airframe(name))
        g = design_gains(v, 48.0)
        for m in g.margins.values():
            assert m["pm_deg"] >= 45.0 and m["gm_db"] >= 6.0, (name, g.margins)


def test_outer_loops_sit_below_inner_loops() -> None:
    for name in ("m300", "crazyflie", "octo50"):
        m = gains_for(name).margins
        spec = DesignSpec()
        # velocity crossover = attitude bandwidth / outer_ratio; the attitude bandwidth is
        # below its actuator-loop crossover, so the ratio is at least outer_ratio
        assert (
            m["velocity"]["crossover_radps"] <= m["attitude"]["crossover_radps"] / spec.outer_ratio
        )
        assert m["altitude"]["crossover_radps"] <= m["attitude"]["crossover_radps"] * 1.05
        assert m["yaw"]["crossover_radps"] < m["attitude"]["crossover_radps"]


def test_slower_autopilot_gives_slower_loops() -> None:
    slow, fast = gains_for("x500", 48.0), gains_for("x500", 240.0)
    for loop in ("attitude", "velocity", "altitude"):
        assert slow.margins[loop]["crossover_radps"] < fast.margins[loop]["crossover_radps"]


def test_gain_margin_is_real() -> None:
    """Independent check of the reported altitude GM: scale the vertical-speed PI gains (the
    loop gain scales with them) just below / above the margin and watch the predicted step."""
    v = HAND["x500"]
    g = gains_for("x500")
    k_gm = 10 ** (g.margins["altitude"]["gm_db"] / 20)

    def peak(factor: float) -> float:
        vz = replace(g.vz, kp=g.vz.kp * factor, ki=g.vz.ki * factor)
        _t, z = predicted_altitude_step(v, replace(g, vz=vz), 1.0, 40.0)
        return float(np.max(np.abs(z[-50:] - 1.0)))

    assert peak(0.9 * k_gm) < 0.05  # still converges
    assert peak(1.1 * k_gm) > 1.0  # grows: the margin is where the report says


# ------------------------------------------------------------------ the procedure generalises
def test_normalised_gains_do_not_depend_on_size() -> None:
    """Mass and inertia enter through τ = J α and T = m a: scaling them leaves the normalised
    gains unchanged, only the integrator bounds (torque authority) move. No per-airframe tuning."""
    v = HAND["x500"]
    big = replace(
        v,
        mass_kg=v.mass_kg * 30,
        inertia_kgm2=v.inertia_kgm2 * 30,
        kf_n_per_radps2=v.kf_n_per_radps2 * 30,
        km_nm_per_radps2=v.km_nm_per_radps2 * 30,
    )
    a, b = gains_for("x500"), design_gains(big, 48.0)
    for loop in ("angle_rp", "rate_rp", "angle_yaw", "rate_yaw", "alt", "vz", "vel_xy"):
        ga, gb = getattr(a, loop), getattr(b, loop)
        assert (ga.kp, ga.ki, ga.kd) == pytest.approx((gb.kp, gb.ki, gb.kd), rel=1e-9)


def test_same_vehicle_same_gains() -> None:
    assert design_gains(HAND["crazyflie"], 48.0).to_json() == gains_for("crazyflie").to_json()


def test_design_error_when_the_spec_cannot_be_met() -> None:
    # a P-PID on a double integrator with lag and delay cannot reach 85° of phase margin at
    # any crossover: a clear error naming the loop, never silently poor gains
    with pytest.raises(DesignError, match=r"^(attitude|altitude): no crossover .* PM >= 85"):
        design_gains(HAND["x500"], 48.0, DesignSpec(min_pm_deg=80.0))


def test_bad_rate_raises() -> None:
    with pytest.raises(ValueError, match="autopilot_hz"):
        design_gains(HAND["x500"], 0.0)


# ------------------------------------------------------------------ JSON and predictions
def test_to_json_is_plain_json_with_null_for_infinite_margins() -> None:
    g = gains_for("m300")
    text = json.dumps(g.to_json(), allow_nan=False)  # raises on inf/nan
    back = json.loads(text)
    assert back["margins"]["attitude"]["pm_deg"] == pytest.approx(g.margins["attitude"]["pm_deg"])
    # the velocity loop (type 2) is never destabilised by lowering its gain: -inf -> null
    assert math.isinf(g.margins["velocity"]["gm_low_db"])
    assert back["margins"]["velocity"]["gm_low_db"] is None
    assert set(back["gains"]["rate_rp"]) == {"kp", "ki", "kd", "i_limit"}
    assert pickle.loads(pickle.dumps(g)).to_json() == g.to_json()


@pytest.mark.parametrize("name", ["m300", "crazyflie"])
def test_predicted_steps_settle_to_the_setpoint(name: str) -> None:
    v, g = HAND[name], gains_for(name)
    t, z = predicted_altitude_step(v, g, 2.0, 30.0)
    assert t[0] == 0.0 and z[0] == 0.0
    assert t[1] == pytest.approx(1 / 48)
    assert z[-1] == pytest.approx(2.0, abs=0.02)
    assert np.max(z) < 2.0 * 1.25  # overshoot below 25 % with these margins
    t, vel = predicted_velocity_step(v, g, 1.0, np.linspace(0.0, 30.0, 61))
    assert len(t) == 61 and vel[-1] == pytest.approx(1.0, abs=0.02)


def test_integrator_bounds_follow_authority() -> None:
    v, g = HAND["x500"], gains_for("x500")
    tau_max = Mixer.from_vehicle(v).max_torque_at_hover_nm(v.weight_n)
    assert g.rate_rp.i_limit == pytest.approx(0.3 * tau_max[0] / v.inertia_kgm2[0, 0], rel=0.11)
    assert g.vel_xy.i_limit == pytest.approx(0.5 * 9.80665 * math.tan(v.max_tilt_rad))


def test_vehicle_params_validation() -> None:
    v = HAND["x500"]
    with pytest.raises(VehicleParamsError, match="motor_tau_s"):
        replace(v, motor_tau_s=0.0)
    with pytest.raises(VehicleParamsError, match="rotor_spin"):
        replace(v, rotor_spin=np.array([1.0, 1.0, 0.5, -1.0]))
    with pytest.raises(VehicleParamsError, match="min_rotor_speed"):
        replace(v, min_rotor_speed_radps=v.max_rotor_speed_radps)
    with pytest.raises(VehicleParamsError, match="inertia"):
        replace(v, inertia_kgm2=np.diag([1.0, -1.0, 1.0]))


def test_from_airframe_reads_by_name() -> None:
    class Fake:
        pass

    src = HAND["quad05"]
    fake = Fake()
    for key in (
        "mass_kg", "inertia_kgm2", "rotor_pos_m", "rotor_spin", "kf_n_per_radps2",
        "km_nm_per_radps2", "motor_tau_s", "max_rotor_speed_radps", "min_rotor_speed_radps",
        "max_tilt_rad", "max_speed_mps",
    ):  # fmt: skip
        setattr(fake, key, getattr(src, key))
    v = VehicleParams.from_airframe(fake)
    assert v.drag_coeff_xy_n_per_mps2 == 0.0 and v.hover_rotor_speed_radps == pytest.approx(900.0)
    del fake.motor_tau_s
    with pytest.raises(VehicleParamsError, match="motor_tau_s"):
        VehicleParams.from_airframe(fake)


@pytest.mark.parametrize("name", ["m300", "crazyflie", "octo50", "quad05"])
def test_wind_feedforward_velocity_loop_has_the_lower_integral_zero(name: str) -> None:
    """Same crossover, PI zero integral_ratio / wind_ff_integral_ratio times lower, verified."""
    g, spec = gains_for(name), DesignSpec()
    zero, zero_ff = g.vel_xy.ki / g.vel_xy.kp, g.vel_xy_wind_ff.ki / g.vel_xy_wind_ff.kp
    assert zero / zero_ff == pytest.approx(spec.wind_ff_integral_ratio / spec.integral_ratio)
    m, m_ff = g.margins["velocity"], g.margins["velocity_wind_ff"]
    assert m_ff["crossover_radps"] == pytest.approx(m["crossover_radps"], rel=0.02)
    assert m_ff["pm_deg"] >= 45.0 and m_ff["gm_db"] >= 6.0
    assert m_ff["pm_deg"] > m["pm_deg"]  # less integral action: less phase lag at crossover
    assert g.vel_xy_wind_ff.i_limit == g.vel_xy.i_limit
    # the linear prediction uses the loop asked for: the ff loop's step has the smaller tail
    t = np.arange(0.0, 30.0, g.dt_s)
    y = predicted_velocity_step(HAND[name], g, 1.0, t).y
    y_ff = predicted_velocity_step(HAND[name], g, 1.0, t, wind_feedforward=True).y
    assert np.abs(y - y_ff).max() > 0.01
    assert y[-1] == pytest.approx(1.0, abs=0.02) and y_ff[-1] == pytest.approx(1.0, abs=0.05)
