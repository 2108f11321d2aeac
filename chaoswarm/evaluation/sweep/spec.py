"""The sweep file and its grid points (see :mod:`chaoswarm.evaluation.sweep`)."""

from __future__ import annotations

import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from chaoswarm.core.errors import ScenarioError
from chaoswarm.mission.scenario import (
    Mode,
    PlantKind,
    Scenario,
    apply_overrides,
    build_dataclass,
    read_toml,
    scenario_from_dict,
)

#: Scenario keys a sweep may not put on an axis, and why.
_FORBIDDEN_AXES = {
    "seed": "a scenario path other than seed (trial seeds derive from it; set the sweep's seed)",
}
#: Unit shown after a value in report.md, by the suffix of the path's last part.
_UNITS = {
    "_s": " s",
    "_mps": " m/s",
    "_m": " m",
    "_deg": "°",
    "_deg_s": "°/s",
    "_hz": " Hz",
    "_wh": " Wh",
}


# --- the sweep file ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _SweepFile:
    """The raw shape of a sweep file (validated by :func:`build_dataclass`)."""

    base: str
    trials: int
    grid: Any
    modes: tuple[Mode, ...] = (Mode.ADAPTIVE, Mode.FIXED)
    plant: PlantKind | None = None
    seed: int | None = None
    name: str | None = None
    description: str = ""


@dataclass(frozen=True, slots=True)
class Axis:
    """One swept scenario key: its dotted path and the values it takes, in file order."""

    path: str
    values: tuple[Any, ...]

    @property
    def numeric(self) -> bool:
        """True when every value is an int or float (not bool): the curves use a real x axis."""
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)

    def to_json(self) -> dict[str, Any]:
        return {"path": self.path, "values": list(self.values)}


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    source
        The sweep file.
    base
        The base scenario file, resolved relative to the sweep file.
    trials
        Paired trials per point and mode, >= 1.
    modes
        Distinct modes flown at every point.
    axes
        The grid axes, in file order (the first varies slowest).
    plant
        Overrides ``mission.plant`` of every point when given.
    seed
        Overrides the base scenario's ``seed`` when given.
    """

    source: str
    base: Path
    trials: int
    modes: tuple[Mode, ...]
    axes: tuple[Axis, ...]
    plant: PlantKind | None = None
    seed: int | None = None
    name: str = "sweep"
    description: str = ""

    @property
    def n_points(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(a.path for a in self.axes)

    def fixed_overrides(self) -> dict[str, Any]:
        """The overrides every point shares (``seed``, ``plant``)."""
        out: dict[str, Any] = {}
        if self.seed is not None:
            out["seed"] = self.seed
        if self.plant is not None:
            out["mission.plant"] = self.plant.value
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "base": str(self.base),
            "trials": self.trials,
            "modes": [m.value for m in self.modes],
            "plant": None if self.plant is None else self.plant.value,
            "seed": self.seed,
            "grid": [a.to_json() for a in self.axes],
        }


def _flatten_grid(table: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``{"link": {"latency_s": [..]}}`` and ``{"link.latency_s": [..]}`` both give one axis."""
    out: list[tuple[str, Any]] = []
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out += _flatten_grid(v, path)
        else:
            out.append((path, v))
    return out


def _check_value(key: str, v: Any) -> None:
    """Axis values are TOML scalars, arrays or inline tables of such; floats must be finite."""
    if isinstance(v, bool | int | str):
        return
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ScenarioError(key, v, "finite numbers")
        return
    if isinstance(v, list):
        for x in v:
            _check_value(key, x)
        return
    if isinstance(v, dict):
        for x in v.values():
            _check_value(key, x)
        return
    raise ScenarioError(key, v, "numbers, strings, booleans, arrays or inline tables")


def _parse_axes(grid: Any) -> tuple[Axis, ...]:
    if not isinstance(grid, dict) or not grid:
        raise ScenarioError(
            "grid", grid, 'a [grid] table of dotted scenario paths, e.g. "link.latency_s" = [0.0]'
        )
    axes: list[Axis] = []
    seen: set[str] = set()
    for path, values in _flatten_grid(grid):
        key = f'grid."{path}"'
        parts = path.split(".")
        if any(not p.strip() or p != p.strip() for p in parts):
            raise ScenarioError(key, values, "a dotted path of non-empty names")
        if path in _FORBIDDEN_AXES:
            raise ScenarioError(key, values, _FORBIDDEN_AXES[path])
        if path in seen:
            raise ScenarioError(key, values, "a path given once in [grid]")
        for other in seen:
            if path.startswith(other + ".") or other.startswith(path + "."):
                raise ScenarioError(key, values, f"a path that does not overlap {other!r}")
        seen.add(path)
        if not isinstance(values, list) or not values:
            raise ScenarioError(key, values, "a non-empty array of values")
        distinct: list[Any] = []
        for v in values:
            _check_value(key, v)
            if any(v == d for d in distinct):
                raise ScenarioError(
                    key, values, "distinct values (a repeated value repeats points)"
                )
            distinct.append(v)
        axes.append(Axis(path, tuple(values)))
    return tuple(axes)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (the scenarios of its points are not built yet).

    Raises
    ------
    ScenarioError
        Unknown key, bad value or malformed grid, naming the sweep file and the key.
    """
    src = str(path)
    raw = read_toml(path)
    try:
        f = build_dataclass(_SweepFile, raw, "")
        if f.trials < 1:
            raise ScenarioError("trials", f.trials, "an integer >= 1")
        if not f.modes:
            raise ScenarioError("modes", [], "at least one mode")
        if len(set(f.modes)) != len(f.modes):
            raise ScenarioError("modes", [m.value for m in f.modes], "distinct modes")
        if f.seed is not None and f.seed < 0:
            raise ScenarioError("seed", f.seed, "an integer >= 0")
        if f.name is not None and not f.name.strip():
            raise ScenarioError("name", f.name, "a non-empty string")
        if not f.base.strip():
            raise ScenarioError("base", f.base, "a scenario file path")
        axes = _parse_axes(f.grid)
        if f.plant is not None and "mission.plant" in {a.path for a in axes}:
            raise ScenarioError(
                "plant", f.plant.value, 'nothing when "mission.plant" is a grid axis'
            )
        base = Path(f.base)
        if not base.is_absolute():
            base = Path(path).parent / base
        if not base.is_file():
            raise ScenarioError("base", f.base, f"an existing scenario file (looked for {base})")
    except ScenarioError as e:
        raise (e if e.file else e.with_file(src)) from None
    return SweepSpec(
        source=src,
        base=base,
        trials=f.trials,
        modes=f.modes,
        axes=axes,
        plant=f.plant,
        seed=f.seed,
        name=f.name or Path(path).stem,
        description=f.description,
    )


# --- points --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SweepPoint:
    """One grid point: its index, its swept values (path, value) in axis order, its scenario."""

    index: int
    values: tuple[tuple[str, Any], ...]
    scenario: Scenario = field(repr=False)

    def value(self, path: str) -> Any:
        return dict(self.values)[path]

    def label(self) -> str:
        """``"link.latency_s = 0.1, gnss.sigma_m = 1"``."""
        return ", ".join(f"{p} = {_fmt(v)}" for p, v in self.values)


def _norm_key(key: str) -> str:
    """``"fleet[0].cruise_speed_mps"`` -> ``"fleet.0.cruise_speed_mps"``."""
    return re.sub(r"\[(\d+)\]", r".\1", key)


def _culprit(err_key: str, values: tuple[tuple[str, Any], ...]) -> tuple[str, Any] | None:
    """The swept (path, value) a scenario error is about, or None if it is about none alone."""
    k = _norm_key(err_key)
    hits = [
        (p, v)
        for p, v in values
        if k == p or p.startswith(k + ".") or k.startswith(p + ".") or k.startswith(p + "[")
    ]
    return max(hits, key=lambda pv: len(pv[0])) if hits else None


def build_points(spec: SweepSpec) -> tuple[SweepPoint, ...]:
    """Build and validate the scenario of every grid point, before anything runs.

    Raises
    ------
    ScenarioError
        The base scenario is invalid (naming the base file), or a point's overrides are
        (naming the sweep file and the swept path, with the scenario's complaint).
    """
    raw = read_toml(spec.base)
    fixed = spec.fixed_overrides()
    base_src = str(spec.base)
    try:
        scenario_from_dict(apply_overrides(raw, fixed), source=base_src)
    except ScenarioError as e:
        raise ScenarioError(
            e.key, e.value, f"{e.allowed} (in the base scenario of {spec.source})", file=base_src
        ) from None
    points: list[SweepPoint] = []
    for i, combo in enumerate(itertools.product(*(a.values for a in spec.axes))):
        values = tuple(zip(spec.paths, combo, strict=True))
        try:
            sc = scenario_from_dict(
                apply_overrides(raw, {**fixed, **dict(values)}), source=base_src
            )
        except ScenarioError as e:
            where = f"{e.allowed} ({_norm_key(e.key)} of {spec.base.name}, point {i})"
            hit = _culprit(e.key, values)
            if hit is None:  # a combination is invalid, no single axis: name them all
                raise ScenarioError("grid", dict(values), where, file=spec.source) from None
            raise ScenarioError(f'grid."{hit[0]}"', hit[1], where, file=spec.source) from None
        points.append(SweepPoint(i, values, sc))
    return tuple(points)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, bool | list | dict):
        return json.dumps(v)
    return str(v)


def _unit(path: str) -> str:
    last = path.rsplit(".", 1)[-1]
    for suffix in sorted(_UNITS, key=len, reverse=True):
        if last.endswith(suffix):
            return _UNITS[suffix]
    return ""
