"""Scenarios: TOML files validated into frozen dataclasses that reject unknown keys.

Every bad value raises :class:`~chaoswarm.core.errors.ScenarioError` naming the file, the
dotted key, the value and what is allowed; the CLI prints that one line and exits 2.
Degrees appear only here, at the config boundary (``from_deg``, ``psi_max``); the rest
of chaoswarm works in radians.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import BASELINE, Params
from chaoswarm.core.config import (
    FAULT_TYPES,
    AutopilotConfig,
    DroneLoss,
    FaultConfig,
    FaultKind,
    GnssConfig,
    GnssDropout,
    GnssPreset,
    LinkBlackout,
    LinkConfig,
    PhysicsConfig,
    WindConfig,
    WindModel,
    _finite,
    _nonneg,
    _positive,
)
from chaoswarm.core.errors import ScenarioError


class PlantKind(StrEnum):
    GRID = "grid"
    PHYSICS = "physics"


# --- sections -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    center_m: tuple[float, float]
    radius_m: float

    def __post_init__(self) -> None:
        _positive("radius_m", self.radius_m)


@dataclass(frozen=True, slots=True)
class RandomObstacles:
    """Per-trial random circular obstacles: ``count`` discs covering ``density`` of |Ω|."""

    count: int = 3
    density: tuple[float, float] = (0.032, 0.299)
    clearance_m: float = 5.0  #: minimum gap between discs and to the boundary

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ScenarioError("count", self.count, "an integer >= 1")
        lo, hi = self.density
        if not (0.0 <= lo <= hi < 0.9):
            raise ScenarioError("density", list(self.density), "[lo, hi] with 0 <= lo <= hi < 0.9")
        _nonneg("clearance_m", self.clearance_m)


@dataclass(frozen=True, slots=True)
class TerritoryConfig:
    outer: tuple[tuple[float, float], ...]
    holes: tuple[tuple[tuple[float, float], ...], ...] = ()
    cell_size_m: float = 10.0
    obstacles: tuple[ObstacleSpec, ...] = ()
    random_obstacles: RandomObstacles | None = None

    def __post_init__(self) -> None:
        _positive("cell_size_m", self.cell_size_m)
        if len(self.outer) < 3:
            raise ScenarioError(
                "outer", [list(p) for p in self.outer], "at least 3 [x, y] points in metres"
            )


@dataclass(frozen=True, slots=True)
class MissionConfig:
    duration_s: float = 60.0
    tick_s: float = 0.1
    mode: Mode = Mode.ADAPTIVE
    plant: PlantKind = PlantKind.GRID
    adapt_period_s: float = 5.0  #: T_adapt: the profile goes to the controller this often
    slow_period_s: float = 10.0  #: Δt_slow: the analyser's slow-metric cache period
    start_m: tuple[float, float] | None = (
        None  #: launch point; None = a random free point per trial
    )
    start_spacing_m: float = 20.0  #: drones line up this far apart at the launch point
    region_cells: int = 5  #: region size for region coverage, cells
    region_threshold: float = 0.5  #: a region counts as covered at this scanned fraction
    nav_uncertainty_inflation: bool = (
        False  #: inflate SAFE_DISTANCE and z by 3σ of the navigation solution
    )
    trajectory_every: int = 10  #: keep one truth sample every this many ticks for plots

    def __post_init__(self) -> None:
        _positive("duration_s", self.duration_s)
        _positive("tick_s", self.tick_s)
        if self.tick_s > self.duration_s:
            raise ScenarioError(
                "tick_s", self.tick_s, f"a number in (0, duration_s = {self.duration_s:g}]"
            )
        _positive("adapt_period_s", self.adapt_period_s)
        _positive("slow_period_s", self.slow_period_s)
        _nonneg("start_spacing_m", self.start_spacing_m)
        if self.region_cells < 1:
            raise ScenarioError("region_cells", self.region_cells, "an integer >= 1")
        _finite("region_threshold", self.region_threshold, lo=0.0, hi=1.0, strict_lo=True)
        if self.trajectory_every < 1:
            raise ScenarioError("trajectory_every", self.trajectory_every, "an integer >= 1")

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s / self.tick_s)


@dataclass(frozen=True, slots=True)
class FleetConfig:
    model: str
    count: int
    cruise_speed_mps: float
    scan_width_m: float
    battery_wh: float
    max_speed_mps: float | None = None
    max_turn_rate_deg_s: float = 90.0

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ScenarioError("count", self.count, "an integer >= 1")
        _positive("cruise_speed_mps", self.cruise_speed_mps)
        _positive("scan_width_m", self.scan_width_m)
        _positive("battery_wh", self.battery_wh)
        if self.max_speed_mps is not None:
            _positive("max_speed_mps", self.max_speed_mps)
            if self.max_speed_mps < self.cruise_speed_mps:
                raise ScenarioError(
                    "max_speed_mps",
                    self.max_speed_mps,
                    f"a speed >= cruise_speed_mps ({self.cruise_speed_mps:g})",
                )
        _positive("max_turn_rate_deg_s", self.max_turn_rate_deg_s)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    alpha: float = 0.35  #: interpolation rate toward θ*
    t_r_cap_s: float = 3.0  #: eq. (4): t_r* ≥ t_r0 − this

    def __post_init__(self) -> None:
        _finite("alpha", self.alpha, lo=0.0, hi=1.0, strict_lo=True)
        _nonneg("t_r_cap_s", self.t_r_cap_s)


@dataclass(frozen=True, slots=True)
class Scenario:
    """A whole validated scenario. ``source`` is the file it came from (not part of the fingerprint)."""

    name: str
    territory: TerritoryConfig
    fleet: tuple[FleetConfig, ...]
    seed: int = 0
    description: str = ""
    mission: MissionConfig = field(default_factory=MissionConfig)
    params: Params = BASELINE
    engine: Any = (
        None  #: chaoswarm.algorithm.engine.EngineConstants (typed Any to keep the import lazy)
    )
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    faults: tuple[FaultConfig, ...] = ()
    source: str | None = field(default=None, compare=False)

    @property
    def n_drones(self) -> int:
        return sum(g.count for g in self.fleet)

    def to_json(self) -> dict[str, Any]:
        """The scenario as plain JSON (ψ_max in degrees), without ``source``."""
        d = _jsonable(self)
        d.pop("source", None)
        d["params"] = self.params.to_json()
        return d

    def fingerprint(self) -> str:
        """SHA-256 of the canonical JSON; two scenarios with equal content share it."""
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()

    def replace(self, **changes: Any) -> Scenario:
        """A copy with top-level sections replaced."""
        import dataclasses

        return dataclasses.replace(self, **changes)


def _jsonable(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, StrEnum):
        return obj.value
    if isinstance(obj, tuple | list):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, Path):
        return str(obj)
    return obj


# --- generic table -> dataclass ------------------------------------------------------------------


def _coerce(tp: Any, value: Any, key: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it; raise ScenarioError."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        return _coerce(non_none[0], value, key)
    if tp is Any:
        return value
    if isinstance(tp, type) and issubclass(tp, StrEnum):
        allowed = ", ".join(m.value for m in tp)
        if not isinstance(value, str) or value not in {m.value for m in tp}:
            raise ScenarioError(key, value, f"one of {allowed}")
        return tp(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(key, value, "true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, value, "an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(key, value, "a number")
        if not math.isfinite(value):
            raise ScenarioError(key, value, "a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(key, value, "a string")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ScenarioError(key, value, "a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(key, value, f"a list of {len(args)} values")
        return tuple(
            _coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(key, value, "a table")
        return build_dataclass(tp, value, key)
    raise TypeError(f"unsupported annotation {tp!r} at {key}")


def build_dataclass(cls: type, table: dict[str, Any], prefix: str) -> Any:
    """Build the frozen dataclass ``cls`` from a TOML table, rejecting unknown keys."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls) if f.init}
    for k in table:
        if k not in names:
            allowed = ", ".join(sorted(names))
            raise ScenarioError(
                f"{prefix}.{k}" if prefix else k, table[k], f"a known key (one of {allowed})"
            )
    kwargs = {}
    for f in fields(cls):
        if not f.init or f.name not in table:
            if f.init and f.default is MISSING and f.default_factory is MISSING:
                raise ScenarioError(
                    f"{prefix}.{f.name}" if prefix else f.name, None, "a value (required)"
                )
            continue
        kwargs[f.name] = _coerce(
            hints[f.name], table[f.name], f"{prefix}.{f.name}" if prefix else f.name
        )
    try:
        return cls(**kwargs)
    except ScenarioError as e:
        if prefix and not e.key.startswith(prefix + "."):
            raise ScenarioError(f"{prefix}.{e.key}", e.value, e.allowed) from None
        raise


_FAULT_KEYS = ("drone", "at_s", "from_s", "to_s")


def _fault(table: Any, prefix: str) -> FaultConfig:
    """One ``[[faults]]`` table: its ``kind`` picks the type (:data:`FAULT_TYPES`); a key
    that kind does not use, or one it needs and lacks, is a one-line error."""
    if not isinstance(table, dict):
        raise ScenarioError(prefix, table, "a [[faults]] table")
    allowed = ", ".join(sorted((*_FAULT_KEYS, "kind")))
    for k in table:
        if k != "kind" and k not in _FAULT_KEYS:
            raise ScenarioError(f"{prefix}.{k}", table[k], f"a known key (one of {allowed})")
    if "kind" not in table:
        raise ScenarioError(f"{prefix}.kind", None, "a value (required)")
    kind = _coerce(FaultKind, table["kind"], f"{prefix}.kind")
    cls = FAULT_TYPES[kind]
    need = {f.name for f in fields(cls) if f.init}
    for k in _FAULT_KEYS:
        if k in need and k not in table:
            raise ScenarioError(
                f"{prefix}.{k}", None, f"a value (required for kind = {kind.value!r})"
            )
        if k not in need and k in table:
            v = _coerce(int if k == "drone" else float, table[k], f"{prefix}.{k}")
            raise ScenarioError(f"{prefix}.{k}", v, f"nothing (not used by kind = {kind.value!r})")
    return build_dataclass(cls, {k: v for k, v in table.items() if k != "kind"}, prefix)


# --- loading ------------------------------------------------------------------------------------

_TOP = {
    "name",
    "seed",
    "description",
    "territory",
    "mission",
    "fleet",
    "params",
    "engine",
    "controller",
    "physics",
    "wind",
    "gnss",
    "link",
    "autopilot",
    "faults",
}


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; raise ScenarioError on a missing, unreadable or malformed file."""
    p = Path(path)
    if not p.exists():
        raise ScenarioError("file", str(p), "an existing TOML file", file=str(p))
    if p.is_dir():
        raise ScenarioError("file", str(p), "a TOML file, not a directory", file=str(p))
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("file", str(p), "a UTF-8 text file", file=str(p)) from None
    except OSError as e:
        raise ScenarioError(
            "file", str(p), f"a readable file ({e.strerror})", file=str(p)
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(
            "toml", str(e).splitlines()[0], "valid TOML syntax", file=str(p)
        ) from None


def apply_overrides(raw: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Set dotted-path keys (``"link.latency_s"``) in a copy of a raw TOML mapping.

    Array-of-tables entries are addressed by index: ``"fleet.0.count"``. Whether a key is
    known is decided by the schema when the result is validated.
    """
    out = copy.deepcopy(raw)
    for path, value in overrides.items():
        parts = path.split(".")
        node: Any = out
        for i, part in enumerate(parts[:-1]):
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ScenarioError(
                        path, value, f"an index into {'.'.join(parts[:i])} (0..{len(node) - 1})"
                    )
                node = node[int(part)]
            else:
                if part not in node:
                    node[part] = {}
                node = node[part]
                if not isinstance(node, dict | list):
                    raise ScenarioError(
                        path,
                        value,
                        f"a path through tables ({'.'.join(parts[: i + 1])} is a value)",
                    )
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise ScenarioError(path, value, "a valid index")
            node[int(last)] = value
        else:
            node[last] = value
    return out


def scenario_from_dict(raw: dict[str, Any], *, source: str | None = None) -> Scenario:
    """Validate a raw mapping into a :class:`Scenario`."""
    try:
        return _scenario_from_dict(raw, source)
    except ScenarioError as e:
        raise (e.with_file(source) if source and not e.file else e) from None


def _scenario_from_dict(raw: dict[str, Any], source: str | None) -> Scenario:
    from chaoswarm.algorithm.engine import EngineConstants  # the engine owns its constants

    for k in raw:
        if k not in _TOP:
            raise ScenarioError(
                k, raw[k], f"a known top-level key (one of {', '.join(sorted(_TOP))})"
            )
    name = raw.get("name", Path(source).stem if source else "scenario")
    if not isinstance(name, str) or not name:
        raise ScenarioError("name", name, "a non-empty string")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError("seed", seed, "an integer >= 0")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError("description", description, "a string")
    if "territory" not in raw:
        raise ScenarioError("territory", None, "a [territory] table (required)")
    territory = _coerce(TerritoryConfig, raw["territory"], "territory")
    fleet_raw = raw.get("fleet")
    if not isinstance(fleet_raw, list) or not fleet_raw:
        raise ScenarioError("fleet", fleet_raw, "at least one [[fleet]] group with count >= 1")
    fleet = tuple(_coerce(FleetConfig, g, f"fleet[{i}]") for i, g in enumerate(fleet_raw))
    from chaoswarm.core.airframes import available_airframes

    known = available_airframes()
    for i, g in enumerate(fleet):
        if g.model not in known:
            raise ScenarioError(f"fleet[{i}].model", g.model, f"one of {', '.join(known)}")
    params_raw = raw.get("params", {})
    if not isinstance(params_raw, dict):
        raise ScenarioError("params", params_raw, "a table of θ by paper symbol")
    params = Params.from_symbols(params_raw, key="params")
    sections: dict[str, Any] = {}
    for key, cls in (
        ("mission", MissionConfig),
        ("engine", EngineConstants),
        ("controller", ControllerConfig),
        ("physics", PhysicsConfig),
        ("wind", WindConfig),
        ("gnss", GnssConfig),
        ("link", LinkConfig),
        ("autopilot", AutopilotConfig),
    ):
        sections[key] = _coerce(cls, raw.get(key, {}), key)
    faults_raw = raw.get("faults", [])
    if not isinstance(faults_raw, list):
        raise ScenarioError("faults", faults_raw, "an array of [[faults]] tables")
    faults = tuple(_fault(f, f"faults[{i}]") for i, f in enumerate(faults_raw))
    n = sum(g.count for g in fleet)
    for i, f in enumerate(faults):
        if not isinstance(f, LinkBlackout) and f.drone >= n:
            raise ScenarioError(f"faults[{i}].drone", f.drone, f"a drone index in 0..{n - 1}")
    return Scenario(
        name=name,
        seed=seed,
        description=description,
        territory=territory,
        fleet=fleet,
        params=params,
        faults=faults,
        source=source,
        **sections,
    )


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read, override (dotted paths) and validate a scenario file."""
    raw = read_toml(path)
    if overrides:
        raw = apply_overrides(raw, overrides)
    return scenario_from_dict(raw, source=str(path))


__all__ = [
    "AutopilotConfig",
    "ControllerConfig",
    "DroneLoss",
    "FaultConfig",
    "FaultKind",
    "FleetConfig",
    "GnssConfig",
    "GnssDropout",
    "GnssPreset",
    "LinkBlackout",
    "LinkConfig",
    "MissionConfig",
    "Mode",
    "ObstacleSpec",
    "PhysicsConfig",
    "PlantKind",
    "RandomObstacles",
    "Scenario",
    "TerritoryConfig",
    "WindConfig",
    "WindModel",
    "apply_overrides",
    "build_dataclass",
    "load_scenario",
    "read_toml",
    "scenario_from_dict",
]
