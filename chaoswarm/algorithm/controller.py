"""The adaptive parameter controller f: s(t) -> θ* (paper: "Adaptive parameter controller").

Nine rules (Table 3) fire independently on the territory profile s(t). Each fired rule
contributes fixed deltas relative to the baseline θ₀ (Table 1). The paper gives only the
directions; the magnitudes are ours and live in one table, :data:`RULES`, in internal
units (ψ_max in radians, written with :func:`math.radians` so it reads in degrees).

The target is composed in this order (docs/controller.md justifies every step):

1. **Fire.** Every rule whose condition holds contributes its deltas. Rule 1's τ delta
   has a guard, φ ≤ 0.7 (footnote of Table 3: Rule 9 takes precedence).
2. **Sum** the deltas per parameter (additive composition).
3. **Bounded composition.** Clip each parameter's summed Δ to ±``max_shift_frac`` of its
   Table 2 range (default 30 %), so no pile-up of rules moves a parameter further than
   that from θ₀. Every single-rule delta in :data:`RULES` is below this cap.
4. **Eq. (4).** t_r* ≥ t_r0 − ``t_r_cap_s`` (3.0 s).
5. **Table 2.** Clamp θ₀ + Δ into the safe bounds.
6. **Refine.** n_d and z are counts: when a rule moved them, the target is rounded to an
   integer inside the window that steps 3–5 allow, so every invariant above still holds.

Because every θ* is built from θ₀ (never from the current θ), the target cannot drift.

The applied θ follows θ* by per-parameter linear interpolation, θ ← θ + α(θ* − θ),
once per call of :meth:`AdaptiveController.update`; the mission loop calls it every
T_adapt = 5 s. θ and θ* both satisfy Table 2 and eq. (4), and both constraints are
convex, so every interpolated θ satisfies them too.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import BASELINE, BOUNDS_BY_SYMBOL, LOWER, SYMBOLS, UPPER, Params
from chaoswarm.algorithm.rules import (
    _INDEX,
    _SYMBOL,
    FIELD_NAMES,
    PROFILE_METRICS,
    Rule,
    RuleSet,
    _by_symbol,
    default_rules,
    to_config_units,
)
from chaoswarm.algorithm.rules import (
    Condition as Condition,  # re-exported: the rule types used to live here
)
from chaoswarm.algorithm.rules import Op as Op
from chaoswarm.algorithm.terrain_profile import TerritoryProfile
from chaoswarm.core.errors import ScenarioError, SimulationFailure

log = logging.getLogger(__name__)

#: Parameters that are counts in the paper; their target is rounded (step 6).
INTEGRAL_FIELDS: tuple[str, ...] = ("z_cells", "n_d")
_T_R = _INDEX["t_r_s"]

# The one magnitude table lives in the shipped rules file (chaoswarm/algorithm/
# default_rules.toml, justified entry by entry in docs/controller.md); these are its values.
_DEFAULT = default_rules()
RULES: tuple[Rule, ...] = _DEFAULT.rules

#: Defaults (paper: α = 0.35, eq. (4) cap 3.0 s; ours: the composition cap), from the file.
DEFAULT_ALPHA = _DEFAULT.alpha
DEFAULT_T_R_CAP_S = _DEFAULT.t_r_cap_s
DEFAULT_MAX_SHIFT_FRAC = _DEFAULT.max_shift_frac
DEFAULT_ADAPT_PERIOD_S = _DEFAULT.adapt_period_s

#: Convergence toward a constant target (docs/controller.md): θ has *converged* once every
#: parameter's remaining gap |θ* − θ| is at most 30 % of its initial gap, and has *settled*
#: at 20 %. With α = 0.35 the gap after k cycles is 0.65^k: 0.42 (k=2), 0.27 (k=3),
#: 0.18 (k=4), i.e. converged in three cycles and settled in four, the paper's
#: "convergence within three to four cycles".
CONVERGED_GAP_FRAC = 0.30
SETTLED_GAP_FRAC = 0.20


@dataclass(frozen=True, slots=True)
class RuleFiring:
    """Rule ``rule`` fired at ``t_s`` and contributed ``deltas`` (field name -> internal units)."""

    t_s: float
    rule: int
    name: str
    deltas: dict[str, float]
    drone: int | None = None  #: the drone whose neighbourhood fired it (adaptive_local)

    def to_json(self) -> dict[str, Any]:
        """By paper symbol, ψ_max in degrees."""
        out: dict[str, Any] = {
            "t_s": self.t_s,
            "rule": self.rule,
            "name": self.name,
            "deltas": _by_symbol(self.deltas),
        }
        if self.drone is not None:
            out["drone"] = self.drone
        return out


@dataclass(frozen=True, slots=True)
class Target:
    """The result of f(s(t)): the target θ* and how it was built.

    Attributes
    ----------
    theta
        θ*, inside Table 2 and satisfying eq. (4).
    fired
        Numbers of the rules that fired, ascending in table order.
    deltas
        Rule number -> the deltas it contributed (field name -> internal units).
    raw_delta
        Field name -> summed delta before any limit (only parameters some rule moved).
    limited
        ``(field name, stage)`` for each limit that changed the sum: stage is
        ``"composition"`` (step 3), ``"eq4"`` (step 4) or ``"table2"`` (step 5).
    """

    theta: Params
    fired: tuple[int, ...] = ()
    deltas: dict[int, dict[str, float]] = field(default_factory=dict)
    raw_delta: dict[str, float] = field(default_factory=dict)
    limited: tuple[tuple[str, str], ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "theta": self.theta.to_json(),
            "fired": list(self.fired),
            "raw_delta": _by_symbol(self.raw_delta),
            "limited": [[_SYMBOL[name], stage] for name, stage in self.limited],
        }


class Controller(Protocol):
    """What the mission loop needs from a controller (adaptive or fixed)."""

    mode: Mode

    @property
    def current(self) -> Params: ...

    @property
    def history(self) -> list[tuple[float, Params]]: ...

    @property
    def firings(self) -> list[RuleFiring]: ...

    def target(self, profile: TerritoryProfile) -> Target: ...

    def update(self, t_s: float, profile: TerritoryProfile) -> Params: ...

    def to_json(self) -> dict[str, Any]: ...


def smooth_step(theta: Params, target: Params, alpha: float) -> Params:
    """One interpolation cycle θ + α(θ* − θ), per parameter.

    Parameters
    ----------
    theta, target
        Current θ and target θ*.
    alpha
        Interpolation rate in (0, 1]; α = 1 returns ``target`` exactly.
    """
    if alpha == 1.0:
        return target
    cur = theta.as_array()
    return Params.from_array(cur + alpha * (target.as_array() - cur))


def cycles_to_converge(alpha: float, gap_frac: float) -> int:
    """Smallest k with (1 − α)^k ≤ ``gap_frac``: cycles to close a constant gap to that fraction.

    >>> cycles_to_converge(0.35, CONVERGED_GAP_FRAC), cycles_to_converge(0.35, SETTLED_GAP_FRAC)
    (3, 4)
    """
    if alpha == 1.0:
        return 1
    k = 0
    while (1.0 - alpha) ** k > gap_frac:
        k += 1
    return k


def validate_baseline(baseline: Params, key: str = "controller.baseline") -> Params:
    """Raise :class:`ScenarioError` unless every parameter of θ₀ is finite and inside Table 2."""
    for sym, name in SYMBOLS.items():
        value = to_config_units(name, getattr(baseline, name))
        lo, hi = BOUNDS_BY_SYMBOL[sym]
        # A tiny tolerance: ψ_max goes degrees -> radians -> degrees.
        if not (math.isfinite(value) and lo - 1e-9 <= value <= hi + 1e-9):
            raise ScenarioError(f"{key}.{sym}", value, f"a number in [{lo}, {hi}] (Table 2)")
    return baseline


def _check_unit_interval(key: str, value: Any) -> float:
    """(0, 1] check shared by α and the composition cap."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 < value <= 1.0:
        raise ScenarioError(key, value, "a number in (0, 1]")
    return float(value)


def _check_profile(profile: TerritoryProfile) -> None:
    # A NaN metric would silently switch its rules off; it means the analyser broke.
    for metric in PROFILE_METRICS:
        if math.isnan(getattr(profile, metric)):
            raise SimulationFailure(f"territory profile metric {metric} is NaN")


class _Record:
    """θ(t) trajectory, targets and rule firings, shared by both controllers."""

    __slots__ = ("firings", "history", "targets")

    def __init__(self, t0_s: float, theta0: Params) -> None:
        if not math.isfinite(t0_s):
            raise ScenarioError("controller.t0_s", t0_s, "a finite time in s")
        self.history: list[tuple[float, Params]] = [(float(t0_s), theta0)]
        self.targets: list[tuple[float, Params]] = []
        self.firings: list[RuleFiring] = []

    def check_time(self, t_s: float) -> float:
        last = self.history[-1][0]
        if not (math.isfinite(t_s) and t_s >= last):
            # The mission clock is monotonic; anything else is a caller bug.
            raise ValueError(
                f"controller update at t_s={t_s!r} s, before the last record at {last} s"
            )
        return float(t_s)

    def to_json(self) -> dict[str, Any]:
        return {
            "trajectory": [{"t_s": t, "theta": p.to_json()} for t, p in self.history],
            "targets": [{"t_s": t, "theta": p.to_json()} for t, p in self.targets],
            "firings": [f.to_json() for f in self.firings],
        }


class _Recorded:
    """The recorded trajectory views both controllers share (they keep a ``_record``)."""

    _record: _Record

    @property
    def history(self) -> list[tuple[float, Params]]:
        """θ(t): ``(t_s, θ)`` from t0 (θ₀) and after every update; θ holds until the next entry."""
        return self._record.history

    @property
    def targets(self) -> list[tuple[float, Params]]:
        """``(t_s, θ*)`` for every update."""
        return self._record.targets

    @property
    def firings(self) -> list[RuleFiring]:
        """Every rule firing, in time then table order."""
        return self._record.firings


class AdaptiveController(_Recorded):
    """Rule-based policy f: s(t) -> θ* with bounded composition, eq. (4) and smoothing.

    The controller keeps no clock: the mission loop calls :meth:`update` every
    T_adapt = 5 s with the current time, which is recorded.

    Parameters
    ----------
    baseline
        θ₀ (Table 1 by default); must lie inside Table 2.
    alpha
        Interpolation rate α in (0, 1] (paper: 0.35).
    rules
        The rule table (default :data:`RULES`); rule numbers must be unique.
    t_r_cap_s
        Eq. (4): t_r* ≥ t_r0 − ``t_r_cap_s``, s (paper: 3.0).
    max_shift_frac
        Bounded composition: a parameter's summed delta is clipped to ± this fraction of
        its Table 2 range, in (0, 1].
    t0_s
        Time of the initial history entry (θ₀), s.
    """

    mode = Mode.ADAPTIVE

    def __init__(
        self,
        baseline: Params = BASELINE,
        *,
        alpha: float = DEFAULT_ALPHA,
        rules: Iterable[Rule] = RULES,
        t_r_cap_s: float = DEFAULT_T_R_CAP_S,
        max_shift_frac: float = DEFAULT_MAX_SHIFT_FRAC,
        t0_s: float = 0.0,
    ) -> None:
        self.baseline = validate_baseline(baseline)
        self.alpha = _check_unit_interval("controller.alpha", alpha)
        self.max_shift_frac = _check_unit_interval("controller.max_shift_frac", max_shift_frac)
        if (
            isinstance(t_r_cap_s, bool)
            or not isinstance(t_r_cap_s, int | float)
            or not (math.isfinite(t_r_cap_s) and t_r_cap_s >= 0.0)
        ):
            raise ScenarioError("controller.t_r_cap_s", t_r_cap_s, "a finite number >= 0 (s)")
        self.t_r_cap_s = float(t_r_cap_s)
        self.rules: tuple[Rule, ...] = tuple(rules)
        numbers = [r.number for r in self.rules]
        if len(set(numbers)) != len(numbers):
            raise ScenarioError("controller.rules", numbers, "unique rule numbers")
        self._theta0: NDArray[np.float64] = baseline.as_array()  # (10,)
        self._cap: NDArray[np.float64] = self.max_shift_frac * (UPPER - LOWER)  # (10,)
        self._t_r_floor_s = float(self._theta0[_T_R] - self.t_r_cap_s)
        self._current = baseline
        self._record = _Record(t0_s, baseline)

    @classmethod
    def from_rule_set(
        cls, rule_set: RuleSet, baseline: Params = BASELINE, *, t0_s: float = 0.0
    ) -> AdaptiveController:
        """The controller of a :class:`~chaoswarm.algorithm.rules.RuleSet` (its rules, α,
        eq. (4) cap and composition fraction; T_adapt is the mission loop's)."""
        return cls(
            baseline,
            alpha=rule_set.alpha,
            rules=rule_set.rules,
            t_r_cap_s=rule_set.t_r_cap_s,
            max_shift_frac=rule_set.max_shift_frac,
            t0_s=t0_s,
        )

    # -- state ---------------------------------------------------------------------------
    @property
    def current(self) -> Params:
        """θ in force now."""
        return self._current

    @property
    def caps(self) -> dict[str, float]:
        """Bounded-composition cap per field, internal units."""
        return dict(zip(FIELD_NAMES, (float(c) for c in self._cap), strict=True))

    # -- policy --------------------------------------------------------------------------
    def target(self, profile: TerritoryProfile) -> Target:
        """θ* = f(s(t)): fire, sum, cap, eq. (4), clamp to Table 2, refine (module docstring).

        Pure: does not change the controller's state.
        """
        _check_profile(profile)
        theta0 = self._theta0
        raw = np.zeros_like(theta0)  # (10,) summed deltas
        fired: list[int] = []
        contributions: dict[int, dict[str, float]] = {}
        for rule in self.rules:
            if not rule.fires(profile):
                continue
            d = rule.effective_deltas(profile)
            fired.append(rule.number)
            contributions[rule.number] = d
            for name, value in d.items():
                raw[_INDEX[name]] += value
        limited: list[tuple[str, str]] = []

        # Step 3, bounded composition: |Δ| ≤ max_shift_frac · range, per parameter.
        delta = np.clip(raw, -self._cap, self._cap)
        limited += [(FIELD_NAMES[i], "composition") for i in np.flatnonzero(delta != raw)]
        theta = theta0 + delta

        # Step 4, eq. (4): t_r* ≥ t_r0 − 3.0 s (written on θ so the inequality is exact).
        if theta[_T_R] < self._t_r_floor_s:
            theta[_T_R] = self._t_r_floor_s
            limited.append(("t_r_s", "eq4"))

        # Step 5, Table 2. θ₀ is inside the bounds, so clamping only moves a parameter back
        # toward θ₀: it keeps step 3, and (t_r0 ≤ 15 s) it keeps eq. (4).
        clamped = np.clip(theta, LOWER, UPPER)
        limited += [(FIELD_NAMES[i], "table2") for i in np.flatnonzero(clamped != theta)]
        theta = clamped

        # Step 6, refinement: counts are integers. Round only parameters a rule moved, so
        # θ* = θ₀ exactly when nothing fires, and only inside the window steps 3–5 allow.
        for name in INTEGRAL_FIELDS:
            i = _INDEX[name]
            if raw[i] == 0.0:
                continue
            lo = math.ceil(max(LOWER[i], theta0[i] - self._cap[i]))
            hi = math.floor(min(UPPER[i], theta0[i] + self._cap[i]))
            if lo <= hi:  # else no integer is reachable (tiny cap, odd θ₀): keep it continuous
                theta[i] = float(min(max(math.floor(theta[i] + 0.5), lo), hi))

        raw_delta = {FIELD_NAMES[i]: float(raw[i]) for i in np.flatnonzero(raw != 0.0)}
        return Target(
            theta=Params.from_array(theta),
            fired=tuple(fired),
            deltas=contributions,
            raw_delta=raw_delta,
            limited=tuple(limited),
        )

    def update(self, t_s: float, profile: TerritoryProfile) -> Params:
        """One adaptation cycle at mission time ``t_s``: θ* = f(s), θ ← θ + α(θ* − θ).

        Records θ, θ* and the firings at ``t_s`` and returns the new θ.
        Raises ``ValueError`` if ``t_s`` is earlier than the last record.
        """
        t_s = self._record.check_time(t_s)
        tgt = self.target(profile)
        new = smooth_step(self._current, tgt.theta, self.alpha).as_array()
        # θ and θ* both satisfy Table 2 and eq. (4); this only removes float round-off.
        new = np.clip(new, LOWER, UPPER)
        new[_T_R] = max(new[_T_R], self._t_r_floor_s)
        self._current = Params.from_array(new)
        self._record.history.append((t_s, self._current))
        self._record.targets.append((t_s, tgt.theta))
        self._record.firings.extend(
            RuleFiring(t_s, n, self._name_of(n), d) for n, d in tgt.deltas.items()
        )
        if tgt.fired:
            log.debug("t=%.1f s: rules %s fired; limited %s", t_s, tgt.fired, tgt.limited)
        return self._current

    def _name_of(self, number: int) -> str:
        return next(r.name for r in self.rules if r.number == number)

    def to_json(self) -> dict[str, Any]:
        """Configuration, θ(t), θ*(t) and firings; ψ_max in degrees."""
        return {
            "mode": self.mode.value,
            "alpha": self.alpha,
            "t_r_cap_s": self.t_r_cap_s,
            "max_shift_frac": self.max_shift_frac,
            "baseline": self.baseline.to_json(),
            "rules": [r.to_json() for r in self.rules],
            **self._record.to_json(),
        }


class FixedController(_Recorded):
    """Mode "fixed": θ = θ₀ always, nothing fires; same interface as :class:`AdaptiveController`.

    :meth:`update` still records ``(t_s, θ₀)`` so both modes give trajectories of the
    same shape.
    """

    mode = Mode.FIXED

    def __init__(self, baseline: Params = BASELINE, *, t0_s: float = 0.0) -> None:
        self.baseline = validate_baseline(baseline)
        self._record = _Record(t0_s, baseline)

    @property
    def current(self) -> Params:
        return self.baseline

    def target(self, profile: TerritoryProfile) -> Target:
        """θ* = θ₀, no rule fired."""
        return Target(theta=self.baseline)

    def update(self, t_s: float, profile: TerritoryProfile) -> Params:
        """Record ``(t_s, θ₀)`` and return θ₀."""
        t_s = self._record.check_time(t_s)
        self._record.history.append((t_s, self.baseline))
        self._record.targets.append((t_s, self.baseline))
        return self.baseline

    def to_json(self) -> dict[str, Any]:
        return {
            "mode": self.mode.value,
            "baseline": self.baseline.to_json(),
            **self._record.to_json(),
        }


class LocalAdaptiveController:
    """Mode "adaptive_local": one :class:`AdaptiveController` per drone, fed its window's s(t).

    Every drone's θ follows its own neighbourhood (``LocalAnalyser.profiles``); the
    engine receives them stacked as a :class:`~chaoswarm.algorithm.engine.DroneParams`.
    :attr:`history` is the swarm-mean θ(t) (what the swarm-level fields fly);
    :attr:`drone_history` holds every drone's own θ(t) and :attr:`firings` every drone's
    firings, each with its drone index.

    Parameters
    ----------
    n
        Number of drones.
    baseline, kwargs
        θ₀ and the options of :class:`AdaptiveController` (the same for every drone).
    """

    mode = Mode.ADAPTIVE_LOCAL

    def __init__(self, n: int, baseline: Params = BASELINE, **kwargs: Any) -> None:
        from chaoswarm.algorithm.engine.drone_params import DroneParams

        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ScenarioError("fleet", n, "at least one drone")
        self._drone_params = DroneParams
        self.drones: tuple[AdaptiveController, ...] = tuple(
            AdaptiveController(baseline, **kwargs) for _ in range(n)
        )
        self.baseline = self.drones[0].baseline
        self._current = DroneParams.from_params([baseline] * n)
        t0 = kwargs.get("t0_s", 0.0)
        self._history: list[tuple[float, Params]] = [(float(t0), self._current.swarm())]
        self._firings: list[RuleFiring] = []

    @property
    def n(self) -> int:
        return len(self.drones)

    @property
    def current(self) -> Any:
        """The per-drone θ in force now (a DroneParams)."""
        return self._current

    @property
    def history(self) -> list[tuple[float, Params]]:
        """Swarm-mean θ(t): ``(t_s, mean θ)`` from t0 and after every update."""
        return self._history

    @property
    def drone_history(self) -> list[list[tuple[float, Params]]]:
        """Per drone, its θ(t) as :attr:`AdaptiveController.history`."""
        return [c.history for c in self.drones]

    @property
    def firings(self) -> list[RuleFiring]:
        """Every drone's firings, in time, then drone, then table order."""
        return self._firings

    def target(self, profile: TerritoryProfile) -> Target:
        """θ* of one profile (the policy is the same for every drone)."""
        return self.drones[0].target(profile)

    def update(self, t_s: float, profiles: list[TerritoryProfile]) -> Any:
        """One adaptation cycle: drone i moves toward f(s_i(t)); returns the DroneParams."""
        if len(profiles) != self.n:
            raise ValueError(f"{len(profiles)} profiles for {self.n} drones")
        thetas = []
        for i, (ctl, prof) in enumerate(zip(self.drones, profiles, strict=True)):
            before = len(ctl.firings)
            thetas.append(ctl.update(t_s, prof))
            self._firings.extend(
                RuleFiring(f.t_s, f.rule, f.name, f.deltas, drone=i) for f in ctl.firings[before:]
            )
        self._current = self._drone_params.from_params(thetas)
        self._history.append((float(t_s), self._current.swarm()))
        return self._current

    def to_json(self) -> dict[str, Any]:
        """Configuration, every drone's record, firings with drone indices."""
        first = self.drones[0]
        return {
            "mode": self.mode.value,
            "alpha": first.alpha,
            "t_r_cap_s": first.t_r_cap_s,
            "max_shift_frac": first.max_shift_frac,
            "baseline": self.baseline.to_json(),
            "rules": [r.to_json() for r in first.rules],
            "trajectory": [{"t_s": t, "theta": p.to_json()} for t, p in self._history],
            "drones": [c._record.to_json() for c in self.drones],
            "firings": [f.to_json() for f in self._firings],
        }


def make_controller(
    mode: Mode | str, baseline: Params = BASELINE, *, n_drones: int = 1, **kwargs: Any
) -> AdaptiveController | FixedController | LocalAdaptiveController:
    """The controller of a mission in ``mode``; ``kwargs`` go to :class:`AdaptiveController`.

    Mode "adaptive" adapts θ, "adaptive_local" adapts one θ per drone (``n_drones`` of
    them, :class:`LocalAdaptiveController`); every other mode ("fixed" and the baselines) flies θ₀
    (:class:`FixedController`, which uses only ``t0_s`` and ignores adaptive options).

    Raises :class:`ScenarioError` (key ``mission.mode``) on an unknown mode.
    """
    try:
        mode = Mode(mode)
    except ValueError:
        raise ScenarioError(
            "mission.mode", mode, f"one of {', '.join(m.value for m in Mode)}"
        ) from None
    if mode is Mode.ADAPTIVE:
        return AdaptiveController(baseline, **kwargs)
    if mode is Mode.ADAPTIVE_LOCAL:
        return LocalAdaptiveController(n_drones, baseline, **kwargs)
    # A scenario may carry adaptive options whatever its mode; the other modes ignore them.
    return FixedController(baseline, t0_s=kwargs.get("t0_s", 0.0))
