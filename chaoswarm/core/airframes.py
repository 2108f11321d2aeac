"""Airframe models read from the shipped URDFs (``chaoswarm_models/urdf/<name>.urdf``).

Each URDF has one ``base_link`` (mass, inertia, collision, visual) for PyBullet and one
custom ``<chaoswarm_airframe>`` element, which PyBullet ignores, holding the propulsion,
drag, energy and limit parameters by name (see docs/airframes.md for the source of every
number). This module parses that element with the standard library only; it never
imports PyBullet.

Note for PyBullet users: load these URDFs with ``flags=p.URDF_USE_INERTIA_FROM_FILE``.
Without it PyBullet replaces the inertia below by one computed from the collision
cylinder, which is several times too large.

Frames: rotor positions are in the body frame FLU (x forward, y left, z up), metres,
relative to the centre of mass. ``spin = +1`` is a rotor turning counter-clockwise seen
from above; its reaction torque on the body about +z is ``-spin * km * ω²``.
"""

from __future__ import annotations

import functools
import importlib.resources
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.errors import ScenarioError

G_MPS2 = 9.80665  #: standard gravity
AIR_DENSITY_KGPM3 = 1.225  #: ISA sea-level air density

#: Parameters every ``<chaoswarm_airframe>`` must carry, all strictly positive.
REQUIRED_PARAMS: tuple[str, ...] = (
    "kf_n_per_radps2",
    "km_nm_per_radps2",
    "motor_tau_s",
    "max_rotor_speed_radps",
    "min_rotor_speed_radps",
    "drag_coeff_xy_n_per_mps2",
    "drag_coeff_z_n_per_mps2",
    "powertrain_efficiency",
    "max_speed_mps",
    "max_tilt_deg",
    "battery_wh",
    "rotor_radius_m",
    "blade_solidity",
    "profile_drag_coeff",
    "induced_power_factor",
    "fuselage_drag_ratio",
)


@dataclass(frozen=True, slots=True, eq=False)
class Airframe:
    """One airframe's physical parameters, SI units (arrays are read-only)."""

    name: str
    urdf_path: Path
    mass_kg: float
    inertia_kgm2: NDArray[np.float64]  #: (3, 3) about the centre of mass, body FLU axes
    rotor_pos_m: NDArray[np.float64]  #: (k, 3) rotor hubs, body FLU, metres
    rotor_spin: NDArray[np.float64]  #: (k,) +1 = CCW seen from above, -1 = CW
    kf_n_per_radps2: float  #: thrust per rotor T = kf ω²
    km_nm_per_radps2: float  #: drag torque per rotor Q = km ω²
    motor_tau_s: float  #: first-order motor lag
    max_rotor_speed_radps: float
    min_rotor_speed_radps: float  #: idle
    drag_coeff_xy_n_per_mps2: float  #: horizontal body drag F = -c |v_air| v_air
    drag_coeff_z_n_per_mps2: float  #: vertical body drag, same form
    powertrain_efficiency: float  #: shaft power / electrical power, (0, 1]
    max_speed_mps: float  #: top horizontal speed
    max_tilt_rad: float
    battery_wh: float  #: nominal battery energy (scenarios may override)
    rotor_radius_m: float
    blade_solidity: float  #: s of Zeng et al. 2019
    profile_drag_coeff: float  #: δ of Zeng et al. 2019
    induced_power_factor: float  #: k of Zeng et al. 2019
    fuselage_drag_ratio: float  #: d0 of Zeng et al. 2019
    #: H-force (rotor drag) per rotor H = k_h ω u_xy, N per (rad/s · m/s) = kg/rad. Default
    #: the blade-element value (σ δ / 4) ρ π R² R (docs/airframes.md, docs/physics.md).
    rotor_drag_coeff_kg_per_rad: float = 0.0

    @property
    def n_rotors(self) -> int:
        """Number of rotors k."""
        return int(self.rotor_spin.shape[0])

    @property
    def weight_n(self) -> float:
        """m g, newtons."""
        return self.mass_kg * G_MPS2

    @property
    def hover_rotor_speed_radps(self) -> float:
        """ω_h = sqrt(m g / (k kf)): every rotor at this speed carries the weight, rad/s."""
        return math.sqrt(self.weight_n / (self.n_rotors * self.kf_n_per_radps2))

    @property
    def thrust_to_weight(self) -> float:
        """k kf ω_max² / (m g)."""
        return self.n_rotors * self.kf_n_per_radps2 * self.max_rotor_speed_radps**2 / self.weight_n

    @property
    def disc_area_m2(self) -> float:
        """Total rotor disc area k π R², m²."""
        return self.n_rotors * math.pi * self.rotor_radius_m**2

    @property
    def hover_shaft_power_w(self) -> float:
        """Mechanical hover power of the rotor model, W: κ W v_h + k P0(ω_h), with
        v_h = sqrt(W / (2 ρ k π R²)) and P0 = (δ/8) ρ s π R² (ω_h R)³ (docs/physics.md).

        δ is fitted so that this equals the propeller-coefficient value k km ω_h³ to the
        rounding of the URDF (docs/airframes.md)."""
        rho, r = AIR_DENSITY_KGPM3, self.rotor_radius_m
        v_h = math.sqrt(self.weight_n / (2.0 * rho * self.disc_area_m2))
        p0 = self.profile_drag_coeff / 8.0 * rho * self.blade_solidity * math.pi * r**2
        p0 *= (self.hover_rotor_speed_radps * r) ** 3
        return (1.0 + self.induced_power_factor) * self.weight_n * v_h + self.n_rotors * p0


def inertia_from_geometry(
    body_mass_kg: float,
    body_size_m: tuple[float, float, float] | NDArray[np.float64],
    point_mass_kg: float,
    point_pos_m: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Inertia tensor of a solid box at the origin plus equal point masses.

    Parameters
    ----------
    body_mass_kg
        Mass of the central box, kg.
    body_size_m
        Box edges (lx, ly, lz), metres, aligned with the body axes.
    point_mass_kg
        Mass of each point (motor, ESC, propeller, outer arm), kg.
    point_pos_m
        (k, 3) positions of the points, metres, relative to the centre of mass.

    Returns
    -------
    (3, 3) inertia tensor about the origin, kg·m².
    """
    lx, ly, lz = (float(v) for v in body_size_m)
    box = (body_mass_kg / 12.0) * np.diag([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])
    p = np.asarray(point_pos_m, dtype=np.float64).reshape(-1, 3)
    # Parallel-axis term of a point mass: m (|p|² I − p pᵀ), summed over the points.
    points = point_mass_kg * (np.sum(p * p) * np.eye(3) - p.T @ p)
    return box + points


def urdf_dir() -> Path:
    """Directory of the shipped URDFs (installed package data, else the repository copy)."""
    try:
        d = Path(str(importlib.resources.files("chaoswarm_models"))) / "urdf"
        if d.is_dir():
            return d
    except ModuleNotFoundError:  # running from a source tree without the install
        pass
    return Path(__file__).resolve().parents[1] / "models" / "urdf"


def available_airframes() -> tuple[str, ...]:
    """Names of the shipped airframes, sorted."""
    return tuple(sorted(p.stem for p in urdf_dir().glob("*.urdf")))


@functools.cache
def load_airframe(name: str) -> Airframe:
    """The airframe called ``name`` (cached: the same object on every call).

    Raises
    ------
    ScenarioError
        ``fleet.model`` for an unknown name; a parameter key and the URDF file for a
        missing or invalid parameter.
    """
    names = available_airframes()
    if name not in names:
        raise ScenarioError("fleet.model", name, "one of " + ", ".join(repr(n) for n in names))
    return parse_airframe(urdf_dir() / f"{name}.urdf")


#: The required ``<param>`` values stored on :class:`Airframe` as they are (same name, SI
#: units); the one in degrees is converted.
_PLAIN_PARAMS = tuple(k for k in REQUIRED_PARAMS if k != "max_tilt_deg")


def parse_airframe(path: Path | str) -> Airframe:
    """Parse one airframe URDF (uncached; :func:`load_airframe` is the cached entry point).

    Parameters
    ----------
    path
        A URDF with a ``base_link`` inertial and a ``<chaoswarm_airframe>`` element.

    Raises
    ------
    ScenarioError
        Naming the file and the key, on a missing, non-numeric or out-of-range value.
    """
    path = Path(path)
    file = str(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ScenarioError("urdf", file, f"a readable URDF ({exc})", file=file) from None

    link = root.find("./link[@name='base_link']")
    inertial = link.find("inertial") if link is not None else None
    if inertial is None:
        raise ScenarioError("base_link.inertial", None, "a base_link with <inertial>", file=file)
    mass_el = inertial.find("mass")
    mass_kg = _positive(
        "base_link.inertial.mass", mass_el.get("value") if mass_el is not None else None, file
    )
    inertia_kgm2 = _inertia(inertial.find("inertia"), file)

    af = root.find("chaoswarm_airframe")
    if af is None:
        raise ScenarioError(
            "chaoswarm_airframe", None, "one <chaoswarm_airframe> element", file=file
        )
    v = _params(af, file)
    rotor_pos_m, rotor_spin = _rotors(af, file)
    arr_ro = lambda a: (a.setflags(write=False), a)[1]  # cached objects are shared
    frame = Airframe(
        name=root.get("name") or path.stem,
        urdf_path=path,
        mass_kg=mass_kg,
        inertia_kgm2=arr_ro(inertia_kgm2),
        rotor_pos_m=arr_ro(rotor_pos_m),
        rotor_spin=arr_ro(rotor_spin),
        max_tilt_rad=math.radians(v["max_tilt_deg"]),
        **{k: v[k] for k in _PLAIN_PARAMS},
        rotor_drag_coeff_kg_per_rad=_rotor_drag(af, v, file),
    )
    if frame.hover_rotor_speed_radps >= frame.max_rotor_speed_radps:
        raise ScenarioError(
            "max_rotor_speed_radps",
            frame.max_rotor_speed_radps,
            f"above the hover rotor speed ({frame.hover_rotor_speed_radps:.1f} rad/s)",
            file=file,
        )
    return frame


def _params(af: ET.Element, file: str) -> dict[str, float]:
    """The ``<param>`` values of a ``<chaoswarm_airframe>``, each present, positive and in range."""
    raw = {p.get("name"): p.get("value") for p in af.findall("param")}
    v = {key: _positive(key, raw.get(key), file) for key in REQUIRED_PARAMS}
    if v["powertrain_efficiency"] > 1.0:
        raise ScenarioError(
            "powertrain_efficiency", v["powertrain_efficiency"], "in (0, 1]", file=file
        )
    if v["max_tilt_deg"] >= 90.0:
        raise ScenarioError("max_tilt_deg", v["max_tilt_deg"], "in (0, 90) degrees", file=file)
    if v["min_rotor_speed_radps"] >= v["max_rotor_speed_radps"]:
        raise ScenarioError(
            "min_rotor_speed_radps",
            v["min_rotor_speed_radps"],
            f"below max_rotor_speed_radps ({v['max_rotor_speed_radps']:g})",
            file=file,
        )
    return v


def rotor_drag_blade_element(
    blade_solidity: float, profile_drag_coeff: float, rotor_radius_m: float
) -> float:
    """Blade-element H-force coefficient k_h = (σ δ / 4) ρ π R³, kg/rad (H = k_h ω u_xy).

    The in-plane drag of the blade sections (Leishman, Principles of Helicopter
    Aerodynamics, ch. 5) H = (σ C_d0 / 4) μ ρ A (Ω R)², linear in Ω and u = μ Ω R.
    """
    return (
        blade_solidity * profile_drag_coeff / 4.0 * AIR_DENSITY_KGPM3 * math.pi * rotor_radius_m**3
    )


def _rotor_drag(af: ET.Element, v: dict[str, float], file: str) -> float:
    """The optional ``rotor_drag_coeff_kg_per_rad`` (>= 0), default the blade-element value."""
    key = "rotor_drag_coeff_kg_per_rad"
    raw = {p.get("name"): p.get("value") for p in af.findall("param")}.get(key)
    if raw is None:
        return rotor_drag_blade_element(
            v["blade_solidity"], v["profile_drag_coeff"], v["rotor_radius_m"]
        )
    x = _number(key, raw, file)
    if x < 0.0:
        raise ScenarioError(key, x, "a number >= 0", file=file)
    return x


def _number(key: str, raw: str | None, file: str) -> float:
    if raw is None:
        raise ScenarioError(key, None, "a value (the parameter is missing)", file=file)
    try:
        x = float(raw)
    except ValueError:
        raise ScenarioError(key, raw, "a number", file=file) from None
    if not math.isfinite(x):
        raise ScenarioError(key, raw, "a finite number", file=file)
    return x


def _positive(key: str, raw: str | None, file: str) -> float:
    x = _number(key, raw, file)
    if x <= 0.0:
        raise ScenarioError(key, x, "a number > 0", file=file)
    return x


def _inertia(el: ET.Element | None, file: str) -> NDArray[np.float64]:
    if el is None:
        raise ScenarioError("base_link.inertial.inertia", None, "an <inertia> element", file=file)
    g = lambda k: _number(f"base_link.inertial.inertia.{k}", el.get(k), file)
    ixy, ixz, iyz = g("ixy"), g("ixz"), g("iyz")
    i = np.array(
        [[g("ixx"), ixy, ixz], [ixy, g("iyy"), iyz], [ixz, iyz, g("izz")]], dtype=np.float64
    )
    if np.any(np.linalg.eigvalsh(i) <= 0.0):
        raise ScenarioError(
            "base_link.inertial.inertia", i.tolist(), "a positive-definite tensor", file=file
        )
    return i


def _rotors(af: ET.Element, file: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    rotors = af.findall("rotor")
    if not rotors:
        raise ScenarioError("rotor", None, "at least one <rotor> element", file=file)
    by_index: dict[int, tuple[list[float], float]] = {}
    for el in rotors:
        idx_raw = el.get("index")
        try:
            idx = int(idx_raw) if idx_raw is not None else -1
        except ValueError:
            idx = -1
        key = f"rotor[{idx_raw}]"
        if idx < 0 or idx in by_index:
            raise ScenarioError(key + ".index", idx_raw, "distinct integers 0..k-1", file=file)
        pos = [_number(f"{key}.{c}", el.get(c), file) for c in ("x_m", "y_m", "z_m")]
        spin = _number(f"{key}.spin", el.get("spin"), file)
        if spin not in (1.0, -1.0):
            raise ScenarioError(f"{key}.spin", el.get("spin"), "1 (CCW) or -1 (CW)", file=file)
        by_index[idx] = (pos, spin)
    if sorted(by_index) != list(range(len(by_index))):
        raise ScenarioError("rotor.index", sorted(by_index), "distinct integers 0..k-1", file=file)
    order = range(len(by_index))
    pos_m = np.array([by_index[i][0] for i in order], dtype=np.float64)
    spin = np.array([by_index[i][1] for i in order], dtype=np.float64)
    return pos_m, spin
