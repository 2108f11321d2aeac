"""The controller's rules as data: Table 3 and the interpolation constants in a TOML file.

A rules file (the shipped default is ``default_rules.toml`` next to this module) holds

* ``alpha``, ``adapt_period_s``, ``t_r_cap_s``, ``max_shift_frac``: α, T_adapt (s), the
  eq. (4) cap (s) and the bounded-composition fraction;
* ``[[rule]]`` tables: ``number`` (1–9), optional ``name``, ``condition = {metric, op,
  threshold}``, ``deltas`` by paper symbol in config units (ψ_max in degrees) and an
  optional ``only_if = {symbol = {metric, op, threshold}}`` guard per delta.

What a file may change and what it may not (docs/controller.md): each rule keeps Table 3's
metric and comparison (:data:`PAPER_TABLE`) and each delta keeps the paper's sign
(:func:`direction`); a rule may leave parameters out (they stay at θ₀) or be left out (it
never fires). Thresholds must be finite, magnitudes non-zero and at most one Table 2 range.
Every bad entry raises :class:`~chaoswarm.core.errors.ScenarioError` naming the file and the
dotted key, e.g. ``rules.toml: rule[2].deltas.xi = 0.5: expected a negative number (Table 3's
direction for Rule 3)``; ``rule[i]`` is the i-th ``[[rule]]`` table, counted from 0.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import operator
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from enum import StrEnum
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from chaoswarm.algorithm.params import BOUNDS_BY_SYMBOL, SYMBOLS, Params
from chaoswarm.algorithm.terrain_profile import TerritoryProfile
from chaoswarm.core import limits as L
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.files import read_toml, toml_value

#: Params field names in θ order.
FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Params))
_INDEX: dict[str, int] = {name: i for i, name in enumerate(FIELD_NAMES)}
_SYMBOL: dict[str, str] = {name: sym for sym, name in SYMBOLS.items()}

#: The metrics of s(t) a rule condition may test (attributes of TerritoryProfile).
PROFILE_METRICS: tuple[str, ...] = (
    "kappa",
    "rho_o",
    "gamma",
    "delta",
    "phi",
    "rho_r",
    "C_u",
    "beta",
)


def to_config_units(name: str, value: float) -> float:
    """A value of field ``name`` in config units (ψ_max in degrees, everything else as is)."""
    return math.degrees(value) if name == "psi_max_rad" else float(value)


def from_config_units(name: str, value: float) -> float:
    """Inverse of :func:`to_config_units`."""
    return math.radians(value) if name == "psi_max_rad" else float(value)


def _by_symbol(values: Mapping[str, float]) -> dict[str, float]:
    """Field-name mapping -> paper-symbol mapping in config units (for JSON)."""
    return {_SYMBOL[k]: to_config_units(k, v) for k, v in values.items()}


class Op(StrEnum):
    """Comparison of a profile metric with a threshold."""

    GT = ">"
    GE = ">="
    LT = "<"
    LE = "<="


_OP_FUNC: dict[Op, Callable[[float, float], bool]] = {
    Op.GT: operator.gt,
    Op.GE: operator.ge,
    Op.LT: operator.lt,
    Op.LE: operator.le,
}


@dataclass(frozen=True, slots=True)
class Condition:
    """``metric op threshold`` over a :class:`TerritoryProfile`, e.g. κ > 0.3."""

    metric: str  #: one of PROFILE_METRICS
    op: Op
    threshold: float

    def __post_init__(self) -> None:
        if self.metric not in PROFILE_METRICS:
            raise ScenarioError(
                "controller.rule.condition.metric",
                self.metric,
                f"one of {', '.join(PROFILE_METRICS)}",
            )
        object.__setattr__(self, "op", Op(self.op))

    def holds(self, profile: TerritoryProfile) -> bool:
        """True when the condition holds on ``profile``."""
        return bool(_OP_FUNC[self.op](getattr(profile, self.metric), self.threshold))

    def __str__(self) -> str:
        return f"{self.metric} {self.op.value} {self.threshold:g}"

    def to_json(self) -> dict[str, Any]:
        """``{metric, op, threshold}``, the threshold exact (a rules-file entry)."""
        return {"metric": self.metric, "op": self.op.value, "threshold": float(self.threshold)}


@dataclass(frozen=True, slots=True)
class Rule:
    """One row of Table 3 with our magnitudes.

    Parameters
    ----------
    number
        The rule's number in Table 3.
    name
        Short human name.
    condition
        When the rule fires.
    deltas
        Params field name -> additive delta from θ₀, internal units (ψ_max in rad,
        s_max and z in cells, times in s).
    only_if
        Field name -> extra condition for that one delta (Rule 1's τ part: φ ≤ 0.7).
    """

    number: int
    name: str
    condition: Condition
    deltas: Mapping[str, float]
    only_if: Mapping[str, Condition] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, value in self.deltas.items():
            if name not in _INDEX:
                raise ScenarioError(
                    f"controller.rule{self.number}.deltas", name, f"one of {', '.join(FIELD_NAMES)}"
                )
            if not math.isfinite(value):
                raise ScenarioError(
                    f"controller.rule{self.number}.deltas.{name}", value, "a finite number"
                )
        for name in self.only_if:
            if name not in self.deltas:
                raise ScenarioError(
                    f"controller.rule{self.number}.only_if", name, "a parameter the rule adjusts"
                )
        # Read-only views: a rule table is shared state and must not be mutated.
        object.__setattr__(self, "deltas", MappingProxyType(dict(self.deltas)))
        object.__setattr__(self, "only_if", MappingProxyType(dict(self.only_if)))

    def __reduce__(self) -> tuple[Any, ...]:
        # mappingproxy does not pickle; rebuild from plain dicts (worker processes).
        return (
            Rule,
            (self.number, self.name, self.condition, dict(self.deltas), dict(self.only_if)),
        )

    def fires(self, profile: TerritoryProfile) -> bool:
        """True when the rule's condition holds."""
        return self.condition.holds(profile)

    def effective_deltas(self, profile: TerritoryProfile) -> dict[str, float]:
        """The deltas this rule contributes on ``profile`` once it fires (guards applied)."""
        return {
            name: value
            for name, value in self.deltas.items()
            if name not in self.only_if or self.only_if[name].holds(profile)
        }

    def to_json(self) -> dict[str, Any]:
        """The rule in config units (ψ_max in degrees), by paper symbol."""
        return {
            "number": self.number,
            "name": self.name,
            "condition": str(self.condition),
            "deltas": _by_symbol(self.deltas),
            "only_if": {_SYMBOL[k]: str(c) for k, c in self.only_if.items()},
        }

    def to_entry(self) -> dict[str, Any]:
        """The rule as a rules-file ``[[rule]]`` table (exact numbers, config units)."""
        out: dict[str, Any] = {
            "number": self.number,
            "name": self.name,
            "condition": self.condition.to_json(),
            "deltas": _by_symbol(self.deltas),
        }
        if self.only_if:
            out["only_if"] = {_SYMBOL[k]: c.to_json() for k, c in self.only_if.items()}
        return out


# --- Table 3: what a rules file may not change ------------------------------------------------

#: Rule number -> (metric, comparison, {field name: paper sign}) of Table 3. The magnitudes
#: are ours (the default file); these directions are the paper's and every file keeps them.
PAPER_TABLE: Mapping[int, tuple[str, Op, Mapping[str, int]]] = MappingProxyType(
    {
        1: ("kappa", Op.GT, {"b": +1, "xi": +1, "tau": -1}),
        2: ("rho_o", Op.GT, {"z_cells": +1, "dt_c_s": -1, "n_d": +1}),
        3: ("gamma", Op.LT, {"xi": -1, "s_max_cells": -1}),
        4: ("phi", Op.GT, {"T_v_s": -1, "b": +1}),
        5: ("C_u", Op.GT, {"t_r_s": -1}),
        6: ("rho_r", Op.GT, {"b": +1, "t_r_s": -1, "T_v_s": -1}),
        7: ("beta", Op.GT, {"s_max_cells": +1, "xi": -1, "t_r_s": -1}),
        8: ("delta", Op.LT, {"psi_max_rad": +1, "n_d": +1}),
        9: ("phi", Op.GT, {"tau": +1}),
    }
)


def direction(rule_number: int, field_name: str) -> int:
    """The paper's sign (+1 or −1) of rule ``rule_number``'s adjustment of ``field_name``.

    ``field_name`` is a :class:`Params` field name (``"s_max_cells"``) or its paper symbol
    (``"s_max"``). Raises ``KeyError`` when Table 3's rule does not adjust that parameter.
    """
    name = SYMBOLS.get(field_name, field_name)
    try:
        return PAPER_TABLE[rule_number][2][name]
    except KeyError:
        raise KeyError(f"Rule {rule_number} of Table 3 does not adjust {field_name!r}") from None


# --- the rule set -----------------------------------------------------------------------------


@dataclass(frozen=True)
class RuleSet:
    """A rule table and the controller's constants: everything a rules file holds.

    Attributes
    ----------
    rules
        The rules, in the order they are evaluated (unique numbers).
    alpha
        Interpolation rate α in (0, 1].
    adapt_period_s
        T_adapt, s: the mission loop calls the controller this often.
    t_r_cap_s
        Eq. (4): t_r* ≥ t_r0 − ``t_r_cap_s``, s.
    max_shift_frac
        Bounded composition: a parameter's summed Δ is clipped to ± this fraction of its
        Table 2 range, in (0, 1].
    """

    rules: tuple[Rule, ...]
    alpha: float
    adapt_period_s: float
    t_r_cap_s: float
    max_shift_frac: float

    def to_json(self) -> dict[str, Any]:
        """The rule set as the plain mapping a rules file holds (exact numbers)."""
        constants = {k: getattr(self, k) for k in _CONSTANTS}
        return {**constants, "rule": [r.to_entry() for r in self.rules]}

    def fingerprint(self) -> str:
        """SHA-256 of the canonical JSON: equal content, equal fingerprint."""
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()

    def to_toml(self) -> str:
        """The rule set as a rules file; :func:`load_rules` reads it back equal."""
        d = self.to_json()
        lines = [f"{k} = {toml_value(d[k])}" for k in _CONSTANTS]
        for entry in d["rule"]:
            lines += ["", "[[rule]]"]
            lines += [f"{k} = {toml_value(v)}" for k, v in entry.items()]
        return "\n".join(lines) + "\n"

    def with_constants(self, **changes: float) -> RuleSet:
        """A copy with some of the four constants changed, validated like a file."""
        raw = self.to_json()
        for k, v in changes.items():
            if k not in _CONSTANTS:
                raise ScenarioError(k, v, f"one of {', '.join(_CONSTANTS)}")
            raw[k] = v
        return rules_from_dict(raw)


_CONSTANTS: tuple[str, ...] = ("alpha", "adapt_period_s", "t_r_cap_s", "max_shift_frac")


def _number(key: str, value: Any, allowed: str = "a finite number") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(key, value, allowed)
    return float(value)


def _table(key: str, value: Any, known: tuple[str, ...], required: tuple[str, ...]) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(key or "rules", value, "a table")
    for k in value:
        if k not in known:
            raise ScenarioError(
                f"{key}.{k}" if key else k, value[k], f"a known key (one of {', '.join(known)})"
            )
    for k in required:
        if k not in value:
            raise ScenarioError(f"{key}.{k}" if key else k, None, "a value (required)")
    return value


def _condition(key: str, raw: Any) -> Condition:
    t = _table(key, raw, ("metric", "op", "threshold"), ("metric", "op", "threshold"))
    if t["metric"] not in PROFILE_METRICS:
        raise ScenarioError(f"{key}.metric", t["metric"], f"one of {', '.join(PROFILE_METRICS)}")
    ops = [o.value for o in Op]
    if t["op"] not in ops:
        raise ScenarioError(f"{key}.op", t["op"], f"one of {', '.join(ops)}")
    threshold = _number(f"{key}.threshold", t["threshold"])
    return Condition(t["metric"], Op(t["op"]), threshold)


def _rule(key: str, raw: Any) -> Rule:
    t = _table(
        key,
        raw,
        ("number", "name", "condition", "deltas", "only_if"),
        ("number", "condition", "deltas"),
    )
    number = t["number"]
    if isinstance(number, bool) or not isinstance(number, int) or number not in PAPER_TABLE:
        raise ScenarioError(f"{key}.number", number, "a rule number of Table 3 (1 to 9)")
    metric, op, signs = PAPER_TABLE[number]
    name = t.get("name", _PAPER_NAMES[number])
    if not isinstance(name, str) or not name.strip() or len(name) > L.MAX_NAME_CHARS:
        raise ScenarioError(f"{key}.name", name, "a non-empty string")
    cond = _condition(f"{key}.condition", t["condition"])
    if (cond.metric, cond.op) != (metric, op):
        raise ScenarioError(
            f"{key}.condition",
            f"{cond.metric} {cond.op.value}",
            f"{metric} {op.value} (Table 3's condition for Rule {number})",
        )
    deltas_raw = t["deltas"]
    if not isinstance(deltas_raw, dict) or not deltas_raw:
        raise ScenarioError(f"{key}.deltas", deltas_raw, "a non-empty table of deltas by symbol")
    allowed_syms = [_SYMBOL[n] for n in signs]
    deltas: dict[str, float] = {}
    for sym, v in deltas_raw.items():
        dkey = f"{key}.deltas.{sym}"
        if SYMBOLS.get(sym) not in signs:
            raise ScenarioError(
                dkey, v, f"a parameter Rule {number} adjusts (one of {', '.join(allowed_syms)})"
            )
        fname = SYMBOLS[sym]
        sign = signs[fname]
        word = "positive" if sign > 0 else "negative"
        lo, hi = BOUNDS_BY_SYMBOL[sym]
        what = f"a {word} number (Table 3's direction for Rule {number})"
        x = _number(dkey, v, what)
        if x * sign <= 0:
            raise ScenarioError(dkey, v, what)
        if abs(x) > hi - lo:
            raise ScenarioError(dkey, v, f"a magnitude of at most {hi - lo:g} (the Table 2 range)")
        deltas[fname] = from_config_units(fname, x)
    only_if: dict[str, Condition] = {}
    guards = t.get("only_if", {})
    if not isinstance(guards, dict):
        raise ScenarioError(f"{key}.only_if", guards, "a table of conditions by symbol")
    for sym, g in guards.items():
        fname = SYMBOLS.get(sym)
        if fname not in deltas:
            raise ScenarioError(f"{key}.only_if.{sym}", g, "a parameter this rule's deltas adjust")
        only_if[fname] = _condition(f"{key}.only_if.{sym}", g)
    return Rule(number, name, cond, deltas, only_if)


def rules_from_dict(raw: Any, source: str | None = None) -> RuleSet:
    """Validate a raw mapping (a parsed rules file) into a :class:`RuleSet`.

    Raises :class:`ScenarioError` naming ``source`` and the dotted key on any bad entry.
    """
    try:
        t = _table("", raw, (*_CONSTANTS, "rule"), (*_CONSTANTS, "rule"))
        alpha = _number("alpha", t["alpha"], "a number in (0, 1]")
        frac = _number("max_shift_frac", t["max_shift_frac"], "a number in (0, 1]")
        for k, v in (("alpha", alpha), ("max_shift_frac", frac)):
            if not 0.0 < v <= 1.0:
                raise ScenarioError(k, t[k], "a number in (0, 1]")
        period = _number("adapt_period_s", t["adapt_period_s"], "a number > 0 (s)")
        if not 0.0 < period <= L.MAX_DURATION_S:
            raise ScenarioError(
                "adapt_period_s", t["adapt_period_s"], f"a number in (0, {L.MAX_DURATION_S:g}] (s)"
            )
        cap = _number("t_r_cap_s", t["t_r_cap_s"], "a number >= 0 (s)")
        if not 0.0 <= cap <= L.MAX_TIME_CONSTANT_S:
            raise ScenarioError(
                "t_r_cap_s", t["t_r_cap_s"], f"a number in [0, {L.MAX_TIME_CONSTANT_S:g}] (s)"
            )
        entries = t["rule"]
        if not isinstance(entries, list):
            raise ScenarioError("rule", entries, "an array of [[rule]] tables")
        if len(entries) > len(PAPER_TABLE):
            raise ScenarioError("rule", f"{len(entries)} rules", f"at most {len(PAPER_TABLE)}")
        rules: list[Rule] = []
        for i, e in enumerate(entries):
            r = _rule(f"rule[{i}]", e)
            if any(q.number == r.number for q in rules):
                raise ScenarioError(f"rule[{i}].number", r.number, "a rule number not used before")
            rules.append(r)
        return RuleSet(tuple(rules), alpha, period, cap, frac)
    except ScenarioError as e:
        raise (e.with_file(source) if source and not e.file else e) from None


def load_rules(path: str | Path) -> RuleSet:
    """Read and validate a rules file; errors name the file and the dotted key."""
    p = Path(path)
    return rules_from_dict(read_toml(p, "rules file (TOML)"), source=str(p))


#: The shipped rules file (the paper's directions with our magnitudes).
DEFAULT_RULES_FILE = "default_rules.toml"

#: Table 3's short names, the default of a rule's ``name``.
_PAPER_NAMES: Mapping[int, str] = MappingProxyType(
    {
        1: "concave pockets",
        2: "dense obstacles",
        3: "narrow corridors",
        4: "late coverage",
        5: "fragmented remainder",
        6: "redundant scanning",
        7: "boundary pressure",
        8: "sparse envelope",
        9: "late stuck threshold",
    }
)


@functools.cache
def default_rules() -> RuleSet:
    """The shipped default rule set (cached; a RuleSet is immutable)."""
    text = resources.files("chaoswarm.algorithm").joinpath(DEFAULT_RULES_FILE).read_text("utf-8")
    return rules_from_dict(tomllib.loads(text), source=DEFAULT_RULES_FILE)


#: Rule number -> threshold of the default file (a tuner's search space: ±30 % of these).
DEFAULT_THRESHOLDS: Mapping[int, float] = MappingProxyType(
    {r.number: r.condition.threshold for r in default_rules().rules}
)

__all__ = [
    "DEFAULT_RULES_FILE",
    "DEFAULT_THRESHOLDS",
    "FIELD_NAMES",
    "PAPER_TABLE",
    "PROFILE_METRICS",
    "Condition",
    "Op",
    "Rule",
    "RuleSet",
    "default_rules",
    "direction",
    "load_rules",
    "rules_from_dict",
    "to_config_units",
]
