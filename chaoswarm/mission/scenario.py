"""Scenarios: TOML files validated into frozen dataclasses that reject unknown keys.

Every bad value raises :class:`~chaoswarm.core.errors.ScenarioError` naming the file, the
dotted key, the value and what is allowed; the CLI prints that one line and exits 2.
Degrees appear only here, at the config boundary (``from_deg``, ``psi_max``); the rest
of chaoswarm works in radians.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import logging
import math
import types
import typing
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import BASELINE, Params
from chaoswarm.algorithm.rules import RuleSet, default_rules, load_rules, rules_from_dict
from chaoswarm.core import limits as L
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
    check_fault_drones,
)
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.files import read_toml
from chaoswarm.core.fleet import FleetGroup

log = logging.getLogger(__name__)


class PlantKind(StrEnum):
    GRID = "grid"
    PHYSICS = "physics"


# --- sections -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    center_m: tuple[float, float]
    radius_m: float

    def __post_init__(self) -> None:
        for i, c in enumerate(self.center_m):
            _finite(f"center_m[{i}]", c, lo=-L.MAX_COORD_M, hi=L.MAX_COORD_M)
        _positive("radius_m", self.radius_m, L.MAX_COORD_M)


@dataclass(frozen=True, slots=True)
class RandomObstacles:
    """Per-trial random circular obstacles: ``count`` discs covering ``density`` of |Ω|."""

    count: int = 3
    density: tuple[float, float] = (0.032, 0.299)
    clearance_m: float = 5.0  #: minimum gap between discs and to the boundary

    def __post_init__(self) -> None:
        if not 1 <= self.count <= L.MAX_RANDOM_OBSTACLES:
            raise ScenarioError("count", self.count, f"an integer in [1, {L.MAX_RANDOM_OBSTACLES}]")
        lo, hi = self.density
        if not (0.0 <= lo <= hi < 0.9):
            raise ScenarioError("density", list(self.density), "[lo, hi] with 0 <= lo <= hi < 0.9")
        _nonneg("clearance_m", self.clearance_m, L.MAX_DISTANCE_M)


@dataclass(frozen=True, slots=True)
class TerritoryConfig:
    outer: tuple[tuple[float, float], ...]
    holes: tuple[tuple[tuple[float, float], ...], ...] = ()
    cell_size_m: float = 10.0
    obstacles: tuple[ObstacleSpec, ...] = ()
    random_obstacles: RandomObstacles | None = None
    #: GeoJSON file the polygon came from (relative to the scenario; chaoswarm.mission.geo)
    geojson: str | None = None
    #: (lat, lon) of the local frame's (0, 0), degrees; places the territory on the globe
    origin_lat_lon: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _finite("cell_size_m", self.cell_size_m, lo=L.MIN_CELL_SIZE_M, hi=L.MAX_CELL_SIZE_M)
        if self.origin_lat_lon is not None:
            from chaoswarm.mission.geo import check_lat_lon

            check_lat_lon("origin_lat_lon", list(self.origin_lat_lon))
        if len(self.outer) < 3:
            raise ScenarioError(
                "outer", [list(p) for p in self.outer], "at least 3 [x, y] points in metres"
            )
        if len(self.holes) > L.MAX_HOLES:
            raise ScenarioError("holes", len(self.holes), f"at most {L.MAX_HOLES} holes")
        n_vertices = len(self.outer) + sum(len(h) for h in self.holes)
        if n_vertices > L.MAX_POLYGON_VERTICES:
            raise ScenarioError(
                "outer" if not self.holes else "holes",
                f"{n_vertices} vertices",
                f"at most {L.MAX_POLYGON_VERTICES} vertices (outer ring and holes together)",
            )
        rings = (("outer", self.outer), *((f"holes[{i}]", h) for i, h in enumerate(self.holes)))
        for name, ring in rings:
            for j, pt in enumerate(ring):
                for c in pt:
                    _finite(f"{name}[{j}]", c, lo=-L.MAX_COORD_M, hi=L.MAX_COORD_M)
        if len(self.obstacles) > L.MAX_OBSTACLES:
            raise ScenarioError(
                "obstacles", len(self.obstacles), f"at most {L.MAX_OBSTACLES} obstacles"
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
    #: end the mission once true coverage reaches this fraction (None: fly to duration_s)
    stop_at_coverage: float | None = None
    #: a drone goes home when its energy left less the energy home reaches this fraction
    #: of battery_wh (chaoswarm.mission.homing; docs/sar.md)
    battery_reserve: float = 0.2
    return_to_launch: bool = True  #: false: drones search until their battery runs out

    def __post_init__(self) -> None:
        _finite("duration_s", self.duration_s, lo=L.MIN_TICK_S, hi=L.MAX_DURATION_S)
        _finite("tick_s", self.tick_s, lo=L.MIN_TICK_S, hi=min(L.MAX_TICK_S, self.duration_s))
        ticks = self.duration_s / self.tick_s
        # A tick that does not divide the duration would silently fly round(ticks) ticks,
        # i.e. another duration than the one asked for (60 s at 0.7 s: 60.2 s).
        if abs(ticks - round(ticks)) > 1e-9 * ticks:
            raise ScenarioError(
                "tick_s",
                self.tick_s,
                f"a tick that divides duration_s = {self.duration_s:g} "
                f"(it gives {ticks:.6g} ticks, which would fly {round(ticks) * self.tick_s:g} s)",
            )
        if round(ticks) > L.MAX_TICKS:
            raise ScenarioError(
                "tick_s",
                self.tick_s,
                f"at most {L.MAX_TICKS:.0e} ticks in duration_s = {self.duration_s:g} "
                f"(a tick >= {self.duration_s / L.MAX_TICKS:g} s)",
            )
        _positive("adapt_period_s", self.adapt_period_s, L.MAX_DURATION_S)
        _positive("slow_period_s", self.slow_period_s, L.MAX_DURATION_S)
        if self.start_m is not None:
            for i, c in enumerate(self.start_m):
                _finite(f"start_m[{i}]", c, lo=-L.MAX_COORD_M, hi=L.MAX_COORD_M)
        _nonneg("start_spacing_m", self.start_spacing_m, L.MAX_DISTANCE_M)
        if not 1 <= self.region_cells <= L.MAX_REGION_CELLS:
            raise ScenarioError(
                "region_cells", self.region_cells, f"an integer in [1, {L.MAX_REGION_CELLS}]"
            )
        _finite("region_threshold", self.region_threshold, lo=0.0, hi=1.0, strict_lo=True)
        if not 1 <= self.trajectory_every <= L.MAX_TICKS:
            raise ScenarioError(
                "trajectory_every", self.trajectory_every, f"an integer in [1, {L.MAX_TICKS}]"
            )
        if self.stop_at_coverage is not None:
            _finite("stop_at_coverage", self.stop_at_coverage, lo=0.0, hi=1.0, strict_lo=True)
        if not 0.0 <= self.battery_reserve < 1.0:  # NaN fails both comparisons
            raise ScenarioError(
                "battery_reserve", self.battery_reserve, "a fraction of battery_wh in [0, 1)"
            )

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s / self.tick_s)


@dataclass(frozen=True, slots=True)
class FleetConfig(FleetGroup):
    """A ``[[fleet]]`` table: a :class:`~chaoswarm.core.fleet.FleetGroup`, checked against
    the scenario limits."""

    def __post_init__(self) -> None:
        if not 1 <= self.count <= L.MAX_DRONES:
            raise ScenarioError("count", self.count, f"an integer in [1, {L.MAX_DRONES}]")
        _positive("cruise_speed_mps", self.cruise_speed_mps, L.MAX_SPEED_MPS)
        _positive("scan_width_m", self.scan_width_m, L.MAX_SCAN_WIDTH_M)
        _positive("battery_wh", self.battery_wh, L.MAX_BATTERY_WH)
        if self.max_speed_mps is not None:
            _positive("max_speed_mps", self.max_speed_mps, L.MAX_SPEED_MPS)
            if self.max_speed_mps < self.cruise_speed_mps:
                raise ScenarioError(
                    "max_speed_mps",
                    self.max_speed_mps,
                    f"a speed >= cruise_speed_mps ({self.cruise_speed_mps:g})",
                )
        _positive("max_turn_rate_deg_s", self.max_turn_rate_deg_s, L.MAX_TURN_RATE_DEG_S)


class TargetPlacement(StrEnum):
    """Where the people to find are (docs/scenarios.md, ``[targets]``)."""

    UNIFORM = "uniform"  #: uniform over the free area
    EDGES = "edges"  #: within a band along Ω's boundary and the obstacles
    CLUSTERS = "clusters"  #: a few Gaussian clusters


class DetectionLaw(StrEnum):
    """How a scan detects a person (docs/sar.md, "People to find")."""

    DEFINITE = "definite"  #: inside a drone's footprint at a tick
    EXPONENTIAL = "exponential"  #: Koopman's inverse-cube law with sweep width W


#: At most this many people per mission (every tick costs O(targets x drones)).
MAX_TARGETS = 100_000


@dataclass(frozen=True, slots=True)
class TargetsConfig:
    """``[targets]``: people to find (count 0, the default, means none)."""

    count: int = 0
    placement: TargetPlacement = TargetPlacement.UNIFORM
    detection: DetectionLaw = DetectionLaw.DEFINITE
    #: W of the exponential law, metres; None: each drone's footprint diameter (scan_width_m)
    sweep_width_m: float | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.count <= MAX_TARGETS:
            raise ScenarioError("count", self.count, f"an integer in [0, {MAX_TARGETS}]")
        if self.sweep_width_m is not None:
            if self.detection is not DetectionLaw.EXPONENTIAL:
                raise ScenarioError(
                    "sweep_width_m",
                    self.sweep_width_m,
                    "nothing unless detection = 'exponential' (definite detection uses the footprint)",
                )
            _positive("sweep_width_m", self.sweep_width_m, L.MAX_SCAN_WIDTH_M)


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """``[controller]``: the rule set (``rules`` names a rules file; docs/controller.md).

    The scenario keys ``controller.alpha``, ``controller.t_r_cap_s`` and
    ``mission.adapt_period_s`` are shorthands that change the default rule set; a scenario
    that names a rules file takes all four constants from it, and naming either shorthand
    as well is an error.
    """

    rules: RuleSet = field(default_factory=default_rules)
    #: mode adaptive_local: side W of each drone's square neighbourhood window, metres
    local_window_m: float = 200.0

    def __post_init__(self) -> None:
        _positive("local_window_m", self.local_window_m, L.MAX_DISTANCE_M)

    @property
    def alpha(self) -> float:
        """Interpolation rate toward θ* (from the rule set)."""
        return self.rules.alpha

    @property
    def t_r_cap_s(self) -> float:
        """Eq. (4): t_r* ≥ t_r0 − this, s (from the rule set)."""
        return self.rules.t_r_cap_s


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
    targets: TargetsConfig = field(default_factory=TargetsConfig)
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        # T_adapt is stored twice (the rule set and [mission], which the loop's readers
        # know); a variant that changes one alone would run with a silent mix.
        if self.mission.adapt_period_s != self.controller.rules.adapt_period_s:
            raise ScenarioError(
                "mission.adapt_period_s",
                self.mission.adapt_period_s,
                f"the rule set's adapt_period_s = {self.controller.rules.adapt_period_s:g} "
                "(change both with Scenario.with_rules)",
            )

    @property
    def n_drones(self) -> int:
        return sum(g.count for g in self.fleet)

    def with_rules(self, rules: RuleSet) -> Scenario:
        """A copy flying ``rules`` (its T_adapt goes to ``mission.adapt_period_s`` too)."""
        import dataclasses

        return dataclasses.replace(
            self,
            controller=dataclasses.replace(self.controller, rules=rules),
            mission=dataclasses.replace(self.mission, adapt_period_s=rules.adapt_period_s),
        )

    def to_json(self) -> dict[str, Any]:
        """The scenario as plain JSON (ψ_max in degrees), without ``source``."""
        d = _jsonable(self)
        d.pop("source", None)
        d["params"] = self.params.to_json()
        d["controller"]["rules"] = self.controller.rules.to_json()
        for k in ("geojson", "origin_lat_lon"):  # absent when unset: metric fingerprints unchanged
            if d["territory"][k] is None:
                del d["territory"][k]
        if self.targets == TargetsConfig():  # no people to find: fingerprints unchanged
            del d["targets"]
        grid = self.mission.plant is PlantKind.GRID
        if grid and self.physics.substeps == PhysicsConfig().substeps:  # grid: unchanged
            del d["physics"]["substeps"]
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


#: Annotations a TOML value must match as it is (no conversion), and the words for them.
_EXACT: dict[type, str] = {bool: "true or false", str: "a string"}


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
    if tp in _EXACT:
        if not isinstance(value, tp):
            raise ScenarioError(key, value, _EXACT[tp])
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, value, "an integer")
        if abs(value) > L.MAX_INT:
            raise ScenarioError(key, value, f"an integer in [-{L.MAX_INT}, {L.MAX_INT}]")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(key, value, "a number")
        huge_int = isinstance(value, int) and abs(value) > L.MAX_INT  # no float holds it
        if huge_int or not math.isfinite(value):
            raise ScenarioError(key, value, "a finite number")
        return float(value)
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
        if isinstance(tp, type) and isinstance(value, tp):  # already validated (a RuleSet)
            return value
        if not isinstance(value, dict):
            raise ScenarioError(key, value, "a table")
        return build_dataclass(tp, value, key)
    raise TypeError(f"unsupported annotation {tp!r} at {key}")


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    # get_type_hints evaluates every string annotation: most of a scenario's load time.
    return typing.get_type_hints(cls)


def build_dataclass(cls: type, table: dict[str, Any], prefix: str) -> Any:
    """Build the frozen dataclass ``cls`` from a TOML table, rejecting unknown keys."""
    hints = _hints(cls)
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
    "targets",
}


def check_document(raw: Any) -> None:
    """Refuse a raw mapping nested too deeply or holding an integer beyond int64.

    Walks the document without recursion, so no depth can raise RecursionError; runs
    before the schema, whose messages (and ``repr``) would otherwise meet the raw value.
    """
    stack: list[tuple[str, Any, int]] = [("", raw, 0)]
    while stack:
        key, node, depth = stack.pop()
        if isinstance(node, dict | list):
            if depth > L.MAX_NESTING:
                raise ScenarioError(
                    key, "nested arrays or tables", f"at most {L.MAX_NESTING} levels of nesting"
                )
            items = node.items() if isinstance(node, dict) else enumerate(node)
            for k, v in items:
                sub = f"{key}[{k}]" if isinstance(node, list) else (f"{key}.{k}" if key else str(k))
                stack.append((sub, v, depth + 1))
        elif isinstance(node, int) and not isinstance(node, bool) and abs(node) > L.MAX_INT:
            raise ScenarioError(key, node, f"an integer in [-{L.MAX_INT}, {L.MAX_INT}]")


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
        if not isinstance(raw, dict):
            raise ScenarioError("scenario", type(raw).__name__, "a table of sections")
        check_document(raw)
        return _scenario_from_dict(raw, source)
    except ScenarioError as e:
        raise (e.with_file(source) if source and not e.file else e) from None


def _fleet_from(fleet_raw: Any) -> tuple[FleetConfig, ...]:
    """The ``[[fleet]]`` groups, bounded in number and drones, of known airframes."""
    if not isinstance(fleet_raw, list) or not fleet_raw:
        raise ScenarioError("fleet", fleet_raw, "at least one [[fleet]] group with count >= 1")
    if len(fleet_raw) > L.MAX_DRONES:
        raise ScenarioError("fleet", f"{len(fleet_raw)} groups", f"at most {L.MAX_DRONES} groups")
    fleet = tuple(_coerce(FleetConfig, g, f"fleet[{i}]") for i, g in enumerate(fleet_raw))
    if sum(g.count for g in fleet) > L.MAX_DRONES:
        raise ScenarioError(
            "fleet", f"{sum(g.count for g in fleet)} drones", f"at most {L.MAX_DRONES} drones"
        )
    from chaoswarm.core.airframes import available_airframes

    known = available_airframes()
    for i, g in enumerate(fleet):
        if g.model not in known:
            raise ScenarioError(f"fleet[{i}].model", g.model, f"one of {', '.join(known)}")
    return fleet


def _scenario_from_dict(raw: dict[str, Any], source: str | None) -> Scenario:
    from chaoswarm.algorithm.engine import EngineConstants  # the engine owns its constants

    for k in raw:
        if k not in _TOP:
            raise ScenarioError(
                k, raw[k], f"a known top-level key (one of {', '.join(sorted(_TOP))})"
            )
    name = raw.get("name", Path(source).stem if source else "scenario")
    _check_name(name)
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= L.MAX_INT:
        raise ScenarioError("seed", seed, f"an integer in [0, {L.MAX_INT}]")
    description = raw.get("description", "")
    if not isinstance(description, str) or len(description) > L.MAX_DESCRIPTION_CHARS:
        raise ScenarioError(
            "description", description, f"a string of at most {L.MAX_DESCRIPTION_CHARS} characters"
        )
    if "territory" not in raw:
        raise ScenarioError("territory", None, "a [territory] table (required)")
    from chaoswarm.mission.geo import resolve_geo_tables

    geo_territory, geo_mission = resolve_geo_tables(
        raw["territory"], raw.get("mission", {}), source
    )
    raw = {**raw, "territory": geo_territory, "mission": geo_mission}
    territory = _coerce(TerritoryConfig, raw["territory"], "territory")
    fleet = _fleet_from(raw.get("fleet"))
    params_raw = raw.get("params", {})
    if not isinstance(params_raw, dict):
        raise ScenarioError("params", params_raw, "a table of θ by paper symbol")
    params = Params.from_symbols(params_raw, key="params")
    sections: dict[str, Any] = {}
    ctl_table = _controller_table(raw, source)
    raw = {**raw, "controller": ctl_table}
    if "rules" in ctl_table:  # T_adapt comes from the rule set (Scenario checks they agree)
        mission_raw = raw.get("mission", {})
        if isinstance(mission_raw, dict):
            period = ctl_table["rules"].adapt_period_s
            raw["mission"] = {**mission_raw, "adapt_period_s": period}
    for key, cls in (
        ("mission", MissionConfig),
        ("engine", EngineConstants),
        ("controller", ControllerConfig),
        ("physics", PhysicsConfig),
        ("wind", WindConfig),
        ("gnss", GnssConfig),
        ("link", LinkConfig),
        ("autopilot", AutopilotConfig),
        ("targets", TargetsConfig),
    ):
        sections[key] = _coerce(cls, raw.get(key, {}), key)
    faults_raw = raw.get("faults", [])
    if not isinstance(faults_raw, list):
        raise ScenarioError("faults", faults_raw, "an array of [[faults]] tables")
    if len(faults_raw) > L.MAX_FAULTS:
        raise ScenarioError("faults", f"{len(faults_raw)} faults", f"at most {L.MAX_FAULTS}")
    faults = tuple(_fault(f, f"faults[{i}]") for i, f in enumerate(faults_raw))
    scenario = Scenario(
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
    _check_engine(scenario.engine)
    _check_faults(scenario)
    _check_wind(scenario)
    check_plant(scenario, scenario.mission.plant)
    check_resources(scenario)
    return scenario


#: Scenario shorthands for the rule set's constants: raw key -> rules-file key.
_RULE_SHORTHANDS: dict[tuple[str, str], str] = {
    ("controller", "alpha"): "alpha",
    ("controller", "t_r_cap_s"): "t_r_cap_s",
    ("mission", "adapt_period_s"): "adapt_period_s",
}


def _controller_table(raw: dict[str, Any], source: str | None) -> dict[str, Any]:
    """The ``[controller]`` table with ``rules`` resolved to a :class:`RuleSet`.

    ``rules = "file.toml"`` (relative to the scenario file) loads that file; otherwise the
    default rule set, with the shorthands ``controller.alpha``, ``controller.t_r_cap_s`` and
    ``mission.adapt_period_s`` applied. Naming a file and a shorthand is refused.
    """
    table = raw.get("controller", {})
    if not isinstance(table, dict):
        raise ScenarioError("controller", table, "a table")
    given = {
        (sec, k): raw[sec][k]
        for sec, k in _RULE_SHORTHANDS
        if isinstance(raw.get(sec), dict) and k in raw[sec]
    }
    out = {k: v for k, v in table.items() if k not in ("alpha", "t_r_cap_s", "rules")}
    if "rules" in table:
        spec = table["rules"]
        if isinstance(spec, dict):  # the rules inline ([controller.rules]; Scenario.to_json)
            try:
                rs = rules_from_dict(spec)
            except ScenarioError as e:
                raise ScenarioError(f"controller.rules.{e.key}", e.value, e.allowed) from None
            what = "controller.rules"
        elif isinstance(spec, str) and spec.strip():
            path = Path(spec)
            if source and not path.is_absolute():
                path = Path(source).parent / path
            rs = load_rules(path)
            what = "the rules file"
        else:
            raise ScenarioError(
                "controller.rules", spec, "a rules file path (TOML) or a table of rules"
            )
        for (sec, k), v in given.items():
            # The same value is no conflict (a scenario's own JSON carries both); another is.
            if isinstance(v, bool) or not isinstance(v, int | float) or v != getattr(rs, k):
                raise ScenarioError(
                    f"{sec}.{k}",
                    v,
                    f"no {k} when controller.rules names a rule set, or its value "
                    f"{getattr(rs, k):g} (set it in {what})",
                )
        out["rules"] = rs
        return out
    if given:
        changes: dict[str, float] = {}
        for (sec, k), v in given.items():
            changes[k] = _coerce(float, v, f"{sec}.{k}")
        try:
            out["rules"] = default_rules().with_constants(**changes)
        except ScenarioError as e:
            sec = next(s for (s, k) in _RULE_SHORTHANDS if k == e.key)
            raise ScenarioError(f"{sec}.{e.key}", e.value, e.allowed) from None
    return out


def _check_name(name: Any) -> None:
    # A label: the CLI turns it into a safe folder name under runs/ (chaoswarm.app.outdir).
    if not isinstance(name, str) or not name.strip() or len(name) > L.MAX_NAME_CHARS:
        raise ScenarioError(
            "name", name, f"a non-empty string of at most {L.MAX_NAME_CHARS} characters"
        )


#: Upper bounds of the ``[engine]`` constants by field name (the engine checks the lower ones).
_ENGINE_BOUNDS: dict[str, tuple[float, str]] = {
    "ray_samples_max": (L.MAX_RAY_SAMPLES, ""),
    "anti_jamming_stuck_threshold": (L.MAX_ENGINE_COUNT, ""),
    "swarm_stuck_consecutive": (L.MAX_ENGINE_COUNT, ""),
    "stuck_cell_visits_min": (L.MAX_ENGINE_COUNT, ""),
}


def _check_engine(engine: Any) -> None:
    """Upper bounds on the ``[engine]`` constants: distances, times, weights, counts."""
    if engine is None:
        return
    for f in fields(engine):
        v = getattr(engine, f.name)
        if isinstance(v, bool):
            continue
        key = f"engine.{f.name}"
        if f.name in _ENGINE_BOUNDS:
            hi = _ENGINE_BOUNDS[f.name][0]
        elif f.name.endswith("_m"):
            hi = L.MAX_DISTANCE_M
        elif f.name.endswith("_s"):
            hi = L.MAX_TIME_CONSTANT_S
        elif isinstance(v, int):
            hi = L.MAX_ENGINE_COUNT
        else:
            hi = L.MAX_WEIGHT
        if v > hi:
            what = "an integer" if isinstance(v, int) else "a number"
            raise ScenarioError(key, v, f"{what} <= {hi:g}")


def _check_faults(scenario: Scenario) -> None:
    """Every fault starts within the mission; a drone index exists."""
    faults = scenario.faults
    n = scenario.n_drones
    end = scenario.mission.duration_s
    check_fault_drones(faults, n)
    for i, f in enumerate(faults):
        # A fault that starts at or after the end would be accepted and never happen.
        for k in ("at_s", "from_s"):
            t = getattr(f, k, None)
            if t is not None and t >= end:
                raise ScenarioError(
                    f"faults[{i}].{k}", t, f"a time < mission.duration_s = {end:g} s"
                )
        t = getattr(f, "to_s", None)
        if t is not None and t > end:
            log.warning(
                "%s: faults[%d].to_s = %g is after the mission's end (%g s): "
                "the fault lasts to the end",
                scenario.source or scenario.name,
                i,
                t,
                end,
            )


def _check_wind(scenario: Scenario) -> None:
    """Say so (one line) when a gust is scheduled after the mission's end: legal, but it never blows."""
    wc, end = scenario.wind, scenario.mission.duration_s
    if wc.model is WindModel.GUST and wc.gust_start_s >= end:
        log.warning(
            "%s: wind.gust_start_s = %g is not before the mission's end (%g s): the gust never blows",
            scenario.source or scenario.name,
            wc.gust_start_s,
            end,
        )


def check_plant(scenario: Scenario, plant: PlantKind) -> None:
    """Check that the scenario can run on ``plant`` (call it when ``--plant`` overrides).

    The physics plant steps a tick in whole physics steps (``sim3d``'s rule, mirrored
    here so that a bad tick fails at load, not after the plant's start-up).

    Raises
    ------
    ScenarioError
        ``mission.tick_s`` that is not a whole number (>= 1) of 1/physics_hz steps.
    """
    if plant is not PlantKind.PHYSICS:
        return
    hz = scenario.physics.physics_hz
    tick = scenario.mission.tick_s
    steps = tick * hz
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
        raise ScenarioError(
            "mission.tick_s",
            tick,
            f"a whole number of physics steps of 1/{hz} s on the physics plant "
            f"(physics.physics_hz = {hz})",
        )


def check_resources(scenario: Scenario) -> None:
    """Refuse a mission whose grid or memory estimate exceeds the limits, before allocating.

    Raises
    ------
    ScenarioError
        Naming the key that dominates the estimate, e.g. ``territory.cell_size_m = 0.01:
        expected at most 2e+07 grid cells (this gives 2.1e+09)``.
    """
    tc = scenario.territory
    xs = [p[0] for p in tc.outer]
    ys = [p[1] for p in tc.outer]
    cell = tc.cell_size_m
    nx = max(1, math.ceil((max(xs) - min(xs)) / cell - 1e-9))
    ny = max(1, math.ceil((max(ys) - min(ys)) / cell - 1e-9))
    if nx * ny > L.MAX_GRID_CELLS:
        raise ScenarioError(
            "territory.cell_size_m",
            cell,
            f"at most {L.MAX_GRID_CELLS:.0e} grid cells (this cell gives {nx} x {ny} = "
            f"{nx * ny:.2g})",
        )
    mc = scenario.mission
    n = scenario.n_drones
    widest = max(range(len(scenario.fleet)), key=lambda i: scenario.fleet[i].scan_width_m)
    half_cells = math.ceil(scenario.fleet[widest].scan_width_m / 2 / cell) + 1
    n_obst = len(tc.obstacles) + (tc.random_obstacles.count if tc.random_obstacles else 0)
    terms = L.mission_memory_bytes(
        nx=nx,
        ny=ny,
        n_ticks=mc.n_ticks,
        n_drones=n,
        n_obstacles=n_obst,
        footprint_half_cells=half_cells,
        trajectory_every=mc.trajectory_every,
        in_flight_ticks=math.ceil((scenario.link.latency_s + scenario.link.jitter_s) / mc.tick_s)
        + 1,
        physics=mc.plant is PlantKind.PHYSICS,
    )
    total = sum(terms.values())
    if total > L.MAX_MEMORY_BYTES:
        key, value = {
            "grid": ("territory.cell_size_m", cell),
            "footprint": (f"fleet[{widest}].scan_width_m", scenario.fleet[widest].scan_width_m),
            "ticks": ("mission.tick_s", mc.tick_s),
            "trajectory": ("mission.trajectory_every", mc.trajectory_every),
            "links": ("link.latency_s", scenario.link.latency_s),
        }.get(max(terms, key=terms.__getitem__), ("fleet", f"{n} drones"))
        raise ScenarioError(
            key,
            value,
            f"a mission within the memory limit: it would need {L.format_bytes(total)}; "
            f"at most {L.format_bytes(L.MAX_MEMORY_BYTES)}",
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
    "DetectionLaw",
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
    "TargetPlacement",
    "TargetsConfig",
    "TerritoryConfig",
    "WindConfig",
    "WindModel",
    "apply_overrides",
    "build_dataclass",
    "load_scenario",
    "read_toml",
    "scenario_from_dict",
]
