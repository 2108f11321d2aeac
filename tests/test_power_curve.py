"""``chaoswarm power-curve``: the physics plant's flown power against the grid's model."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from chaoswarm.core.airframes import available_airframes, load_airframe
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rotor import level_trim
from chaoswarm.plants.energy import PowerModel
from sim3d.power_curve import power_curve

MODELS = available_airframes()


def _model_w(c) -> np.ndarray:
    """The grid plant's electric power at the curve's speeds, W."""
    return PowerModel.from_airframe(load_airframe(c.model)).power_w(np.asarray(c.speeds_mps))


@pytest.fixture(scope="module")
def curves() -> dict:
    """Hover, the grid model's least-power speed (or 0.4 top speed if beyond 0.8 top), 0.8 top.

    Short settle (the cascade reaches trim in about 3 s plus the speed ramp)."""
    out = {}
    for m in MODELS:
        af = load_airframe(m)
        top = 0.8 * af.max_speed_mps
        v_min = PowerModel.from_airframe(af).min_power_speed_mps()
        mid = v_min if v_min < top else 0.5 * top
        out[m] = power_curve(m, [0.0, round(mid, 2), top], settle_s=3.0, window_s=2.0)
    return out


@pytest.mark.parametrize("model", MODELS)
def test_physics_and_grid_power_agree_within_10_percent_from_hover_to_0_8_top_speed(
    curves: dict, model: str
) -> None:
    c = curves[model]
    phys, grid = np.array(c.physics_w), _model_w(c)
    # the drone flew the commanded speeds (steady, level)
    np.testing.assert_allclose(c.flown_mps, c.speeds_mps, atol=0.1)
    # still-air hover: the same momentum-theory formula on both plants
    assert phys[0] == pytest.approx(grid[0], rel=1e-3)
    np.testing.assert_allclose(phys, grid, rtol=0.10)


@pytest.mark.parametrize("model", MODELS)
def test_flown_power_is_the_algebraic_level_trim_of_the_same_laws(curves: dict, model: str) -> None:
    """The cascade in PyBullet settles where level_trim's force balance puts it."""
    af = load_airframe(model)
    c = curves[model]
    trim = [level_trim(af, v).power_w for v in c.flown_mps]
    np.testing.assert_allclose(c.physics_w, trim, rtol=0.015)


@pytest.mark.parametrize("model", MODELS)
def test_the_rotor_speed_schedule_is_what_closes_the_gap_to_zeng(curves: dict, model: str) -> None:
    """Zeng et al.'s constant rotor speed misses the physics by up to ~10 % (the Matrice's
    fixed-pitch rotors turn 10 % slower at 9 m/s, 13 % faster at 18 m/s); the grid model's
    trimmed schedule brings it within 3 % at every flown speed."""
    af = load_airframe(model)
    zeng = PowerModel.from_airframe(af, rotor_speed="hover").power_w(
        np.asarray(curves[model].speeds_mps)
    )
    phys, grid = np.array(curves[model].physics_w), _model_w(curves[model])
    np.testing.assert_allclose(phys, grid, rtol=0.03)
    if model == "matrice300":
        assert np.max(np.abs(phys / zeng - 1.0)) > 0.08
    assert np.max(np.abs(phys / grid - 1.0)) < np.max(np.abs(phys / zeng - 1.0))


@pytest.mark.parametrize("model", MODELS)
def test_both_curves_fall_below_hover_and_are_u_shaped_where_the_minimum_is_flyable(
    curves: dict, model: str
) -> None:
    af = load_airframe(model)
    c = curves[model]
    v_min = PowerModel.from_airframe(af).min_power_speed_mps()
    for w in (np.array(c.physics_w), _model_w(c)):
        assert w[1] < w[0]  # translational lift: cheaper than hover
        if v_min < 0.8 * af.max_speed_mps:  # the minimum inside the flight envelope
            assert w[1] < w[2]
    if v_min >= 0.8 * af.max_speed_mps:
        # the Crazyflie: v_h = 4 m/s, its least-power speed lies beyond its 3 m/s top speed,
        # so within its envelope the curve only falls
        assert model == "crazyflie" and c.physics_w[2] < c.physics_w[1] < c.physics_w[0]


def test_power_curve_rejects_a_speed_beyond_the_top_speed() -> None:
    with pytest.raises(ScenarioError, match="speeds-mps"):
        power_curve("x500", [0.0, 50.0])


def test_cli_power_curve_json_has_both_curves(tmp_path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "chaoswarm", "power-curve", "x500", "--speeds-mps", "0,4",
         "--json", "--out", str(tmp_path / "pc")],
        capture_output=True, text=True, check=True, timeout=300,
    )  # fmt: skip
    doc = json.loads(out.stdout)
    assert doc["model"] == "x500" and doc["speeds_mps"] == [0.0, 4.0]
    assert len(doc["physics_w"]) == len(doc["model_w"]) == len(doc["zeng_constant_speed_w"]) == 2
    assert doc["model_w"][0] == pytest.approx(doc["zeng_constant_speed_w"][0], rel=1e-12)  # hover
    assert doc["model_w"][1] < doc["zeng_constant_speed_w"][1]  # the rotors turn slower at 4 m/s
    assert (tmp_path / "pc" / "power_curve_x500.png").stat().st_size > 1000
    assert json.loads((tmp_path / "pc" / "power_curve.json").read_text())["model"] == "x500"
