"""Airframe URDFs and their parser: PyBullet agrees, physics sanity, clear errors."""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from chaoswarm.core.airframes import (
    AIR_DENSITY_KGPM3,
    G_MPS2,
    REQUIRED_PARAMS,
    Airframe,
    available_airframes,
    inertia_from_geometry,
    load_airframe,
    parse_airframe,
    urdf_dir,
)
from chaoswarm.core.errors import ScenarioError

NAMES = ("matrice300", "x500", "crazyflie")


@pytest.fixture(params=NAMES)
def af(request: pytest.FixtureRequest) -> Airframe:
    return load_airframe(request.param)


def test_the_three_airframes_ship() -> None:
    assert set(NAMES) <= set(available_airframes())


def test_loading_is_cached() -> None:
    assert load_airframe("x500") is load_airframe("x500")


def test_arrays_are_read_only(af: Airframe) -> None:
    with pytest.raises(ValueError):
        af.rotor_pos_m[0, 0] = 1.0


@pytest.mark.physics
def test_pybullet_loads_each_urdf_with_the_parsed_mass_and_inertia(af: Airframe) -> None:
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(
            str(af.urdf_path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid
        )
        info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        mass, inertia_diag, inertial_pos = info[0], info[2], info[3]
        assert mass == pytest.approx(af.mass_kg, rel=1e-9)
        # The tensor is diagonal (symmetric X frame), so PyBullet's principal moments are it.
        np.testing.assert_allclose(af.inertia_kgm2, np.diag(np.diag(af.inertia_kgm2)), atol=0)
        np.testing.assert_allclose(inertia_diag, np.diag(af.inertia_kgm2), rtol=1e-6)
        np.testing.assert_allclose(inertial_pos, 0.0, atol=1e-12)
        assert p.getNumJoints(body, physicsClientId=cid) == 0
    finally:
        p.disconnect(physicsClientId=cid)


def test_hover_thrust_equals_weight(af: Airframe) -> None:
    w = af.hover_rotor_speed_radps
    assert af.n_rotors * af.kf_n_per_radps2 * w**2 == pytest.approx(af.mass_kg * G_MPS2, rel=1e-12)
    assert af.min_rotor_speed_radps < w < af.max_rotor_speed_radps


def test_thrust_to_weight_in_sane_band(af: Airframe) -> None:
    assert 1.8 <= af.thrust_to_weight <= 2.5


def test_rotor_layout_is_balanced(af: Airframe) -> None:
    # Yaw torques cancel at equal speeds; the rotor centroid is the centre of mass;
    # diagonal rotors spin the same way (quad X).
    assert af.n_rotors == 4
    assert af.rotor_spin.sum() == 0
    np.testing.assert_allclose(af.rotor_pos_m.mean(axis=0), 0.0, atol=1e-9)
    for i in range(4):
        opposite = int(np.argmin(np.linalg.norm(af.rotor_pos_m + af.rotor_pos_m[i], axis=1)))
        assert af.rotor_spin[opposite] == af.rotor_spin[i]


@pytest.mark.parametrize(
    ("name", "wheelbase_m"), [("matrice300", 0.895), ("x500", 0.5), ("crazyflie", 0.092)]
)
def test_wheelbase_is_the_published_one(name: str, wheelbase_m: float) -> None:
    pos = load_airframe(name).rotor_pos_m
    diag = np.max(np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1))
    assert diag == pytest.approx(wheelbase_m, rel=1e-5)


def test_inertia_matches_the_stated_geometry(af: Airframe) -> None:
    geo = ET.parse(af.urdf_path).getroot().find("chaoswarm_airframe/inertia_geometry")
    assert geo is not None
    g = {
        k: float(geo.get(k))
        for k in ("body_mass_kg", "body_x_m", "body_y_m", "body_z_m", "motor_mass_kg")
    }
    # The stated masses add up to the take-off mass.
    assert g["body_mass_kg"] + af.n_rotors * g["motor_mass_kg"] == pytest.approx(
        af.mass_kg, rel=1e-9
    )
    i = inertia_from_geometry(
        g["body_mass_kg"],
        (g["body_x_m"], g["body_y_m"], g["body_z_m"]),
        g["motor_mass_kg"],
        af.rotor_pos_m,
    )
    np.testing.assert_allclose(af.inertia_kgm2, i, rtol=1e-5, atol=1e-12)


def test_inertia_from_geometry_by_hand() -> None:
    # 1 kg cube of edge 1 m: I = 1/6; one 2 kg point at (1, 0, 0): adds 2 to Iyy and Izz only.
    i = inertia_from_geometry(1.0, (1.0, 1.0, 1.0), 2.0, np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(i, np.diag([1 / 6, 1 / 6 + 2, 1 / 6 + 2]))
    # A point at (1, 1, 0) gives the product of inertia -m x y.
    i = inertia_from_geometry(0.0, (0.0, 0.0, 0.0), 1.0, np.array([[1.0, 1.0, 0.0]]))
    assert i[0, 1] == pytest.approx(-1.0)


def test_crazyflie_inertia_near_foerster_identification() -> None:
    # Förster 2015 identified Ixx ≈ Iyy ≈ 1.66e-5, Izz ≈ 2.93e-5 kg m² for the 27 g Crazyflie 2.0.
    i = np.diag(load_airframe("crazyflie").inertia_kgm2)
    np.testing.assert_allclose(i, [1.66e-5, 1.66e-5, 2.93e-5], rtol=0.2)


def test_crazyflie_kf_is_foerster_converted_to_si() -> None:
    kf = load_airframe("crazyflie").kf_n_per_radps2
    assert kf == pytest.approx(3.16e-10 * (60.0 / (2.0 * math.pi)) ** 2, rel=1e-4)


def test_figure_of_merit_is_physical(af: Airframe) -> None:
    # Momentum theory: ideal hover power W^1.5 / sqrt(2 rho A) must be below the shaft
    # power k km ω_h³ with a figure of merit typical of real propellers.
    ideal_w = af.weight_n**1.5 / math.sqrt(2.0 * AIR_DENSITY_KGPM3 * af.disc_area_m2)
    assert 0.4 < ideal_w / af.hover_shaft_power_w < 0.8


@pytest.mark.parametrize(
    ("name", "lo_w", "hi_w"),
    [("matrice300", 550.0, 650.0), ("x500", 150.0, 250.0), ("crazyflie", 7.0, 10.0)],
)
def test_electric_hover_power_band(name: str, lo_w: float, hi_w: float) -> None:
    af = load_airframe(name)
    assert lo_w < af.hover_shaft_power_w / af.powertrain_efficiency < hi_w


def test_matrice_matches_the_spec_sheet() -> None:
    af = load_airframe("matrice300")
    assert af.mass_kg == 6.3
    assert af.max_speed_mps == 23.0
    assert af.battery_wh == 548.0
    assert af.rotor_radius_m == pytest.approx(0.2667)
    # Published endurance ~55 min on 548 Wh at hover.
    endurance_min = 60.0 * af.battery_wh / (af.hover_shaft_power_w / af.powertrain_efficiency)
    assert 50.0 < endurance_min < 60.0


def test_top_speed_is_reachable_within_max_tilt(af: Airframe) -> None:
    # Steady level flight at top speed: tan(tilt) = drag / weight.
    tilt = math.atan(af.drag_coeff_xy_n_per_mps2 * af.max_speed_mps**2 / af.weight_n)
    assert tilt < af.max_tilt_rad


def test_unknown_model_names_the_allowed_ones() -> None:
    with pytest.raises(ScenarioError) as e:
        load_airframe("phantom4")
    assert e.value.key == "fleet.model"
    for n in NAMES:
        assert n in str(e.value)


def _broken_copy(tmp_path: Path, mutate) -> Path:
    src = urdf_dir() / "x500.urdf"
    dst = tmp_path / "broken.urdf"
    shutil.copy(src, dst)
    tree = ET.parse(dst)
    mutate(tree.getroot())
    tree.write(dst)
    return dst


@pytest.mark.parametrize("key", REQUIRED_PARAMS)
def test_missing_parameter_names_file_and_key(tmp_path: Path, key: str) -> None:
    def drop(root: ET.Element) -> None:
        af = root.find("chaoswarm_airframe")
        af.remove(af.find(f"param[@name='{key}']"))

    path = _broken_copy(tmp_path, drop)
    with pytest.raises(ScenarioError) as e:
        parse_airframe(path)
    assert e.value.key == key
    assert e.value.file == str(path)
    assert str(path) in str(e.value) and key in str(e.value)


@pytest.mark.parametrize("bad", ["0", "-1.5", "nan", "abc"])
def test_non_positive_parameter_is_rejected(tmp_path: Path, bad: str) -> None:
    def set_bad(root: ET.Element) -> None:
        root.find("chaoswarm_airframe/param[@name='kf_n_per_radps2']").set("value", bad)

    with pytest.raises(ScenarioError) as e:
        parse_airframe(_broken_copy(tmp_path, set_bad))
    assert e.value.key == "kf_n_per_radps2"


def test_parameters_are_read_by_name_not_position(tmp_path: Path) -> None:
    def shuffle(root: ET.Element) -> None:
        af = root.find("chaoswarm_airframe")
        kids = list(af)
        for k in kids:
            af.remove(k)
        for k in reversed(kids):
            af.append(k)

    a = parse_airframe(_broken_copy(tmp_path, shuffle))
    b = load_airframe("x500")
    for field in ("kf_n_per_radps2", "km_nm_per_radps2", "battery_wh", "fuselage_drag_ratio"):
        assert getattr(a, field) == getattr(b, field)
    np.testing.assert_array_equal(a.rotor_pos_m, b.rotor_pos_m)


def test_efficiency_above_one_is_rejected(tmp_path: Path) -> None:
    def set_bad(root: ET.Element) -> None:
        root.find("chaoswarm_airframe/param[@name='powertrain_efficiency']").set("value", "1.2")

    with pytest.raises(ScenarioError, match="powertrain_efficiency"):
        parse_airframe(_broken_copy(tmp_path, set_bad))


def test_max_rotor_speed_below_hover_is_rejected(tmp_path: Path) -> None:
    def set_bad(root: ET.Element) -> None:
        root.find("chaoswarm_airframe/param[@name='max_rotor_speed_radps']").set("value", "500")
        root.find("chaoswarm_airframe/param[@name='min_rotor_speed_radps']").set("value", "100")

    with pytest.raises(ScenarioError, match="max_rotor_speed_radps"):
        parse_airframe(_broken_copy(tmp_path, set_bad))
