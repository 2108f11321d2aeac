"""The paper's genetic recipe optimiser ("Genetic algorithm for offline baseline optimization").

A *recipe* is one gene group per ``[[fleet]]`` group: scan width w_s, cruise speed v,
max speed v_max and count. Fitness, eq. (5), is minimised:

    F(r) = Σ_i [ (100 − w_s,i) + 0.01 w_s,i² + 0.02 v_i² + λ (E_0,i − E_i) ]

summed over drones i, with w_s in metres, v in m/s and E in Wh: E_0,i is drone i's
battery at launch and E_i what is left after one grid mission flown with the recipe,
so E_0,i − E_i is the energy the mission used (docs/ga.md). λ defaults to 0.1 /Wh.

As the paper states it, eq. (5) has no coverage term: (100 − w) + 0.01 w² is minimal at
w = 50 m, the top of the w_s range, and the speed and energy terms both push v down to
v_min. The GA should therefore converge on (w_s = 50, v = v_min), and
``tests/test_ga.py`` checks that it does. ``coverage_weight`` (default 0, the paper's
F) adds −coverage_weight · 100 · coverage so that users who want the recipe to pay
for area can say so.

Operators, as in the paper: population P = 10, G = 20 generations, tournament
selection of size 2, uniform crossover at the recipe level (each fleet group's genes
come whole from one parent), mutation of w_s ∈ [30, 50] and of v ∈ [v_min, v_max],
each with probability 0.3 (a Gaussian step of 15% of the range, clipped). One elite
is carried over each generation (our choice), so the best-so-far fitness is
monotone. Fitness evaluations are tasks for :func:`chaoswarm.evaluation.executor.run_tasks`:
parallel, Dask-capable, resumable, and the same seed gives the same history.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.evaluation.executor import DEFAULT_EXECUTION, Execution
from chaoswarm.mission.scenario import FleetConfig, Mode, Scenario


@dataclass(frozen=True, slots=True)
class GaConfig:
    population: int = 10
    generations: int = 20
    tournament: int = 2
    mutation_prob: float = 0.3
    scan_width_range_m: tuple[float, float] = (30.0, 50.0)
    speed_range_mps: tuple[float, float] = (5.0, 15.0)
    energy_penalty_per_wh: float = 0.1  #: λ
    coverage_weight: float = 0.0  #: 0 = the paper's eq. (5)
    mode: Mode = Mode.FIXED  #: the mission flown to measure E_i (the GA tunes the baseline)

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ScenarioError("--population", self.population, "an integer >= 2")
        if self.generations < 1:
            raise ScenarioError("--generations", self.generations, "an integer >= 1")
        if not 1 <= self.tournament <= self.population:
            raise ScenarioError(
                "--tournament", self.tournament, f"an integer in [1, {self.population}]"
            )
        if not 0.0 <= self.mutation_prob <= 1.0:
            raise ScenarioError("--mutation-prob", self.mutation_prob, "a probability in [0, 1]")
        for key, (lo, hi) in (
            ("scan_width_range_m", self.scan_width_range_m),
            ("speed_range_mps", self.speed_range_mps),
        ):
            if not (0 < lo <= hi and math.isfinite(hi)):
                raise ScenarioError(key, [lo, hi], "[lo, hi] with 0 < lo <= hi")


@dataclass(frozen=True, slots=True)
class Gene:
    """One fleet group's recipe."""

    scan_width_m: float
    cruise_speed_mps: float
    max_speed_mps: float
    count: int


def fitness(genes: tuple[Gene, ...], used_wh: np.ndarray, coverage: float, cfg: GaConfig) -> float:
    """Eq. (5) for one evaluated recipe; ``used_wh`` (n,) is E_0,i − E_i per drone."""
    per_drone = []
    for g in genes:
        per_drone += [
            (100.0 - g.scan_width_m) + 0.01 * g.scan_width_m**2 + 0.02 * g.cruise_speed_mps**2
        ] * g.count
    base = float(np.sum(per_drone))
    return (
        base
        + cfg.energy_penalty_per_wh * float(np.sum(used_wh))
        - cfg.coverage_weight * 100.0 * coverage
    )


def apply_recipe(scenario: Scenario, genes: tuple[Gene, ...]) -> Scenario:
    fleet = tuple(
        dataclasses.replace(
            f,
            scan_width_m=g.scan_width_m,
            cruise_speed_mps=g.cruise_speed_mps,
            max_speed_mps=g.max_speed_mps,
            count=g.count,
        )
        for f, g in zip(scenario.fleet, genes, strict=True)
    )
    return scenario.replace(fleet=fleet)


@dataclass(frozen=True, slots=True)
class EvalTask:
    """Evaluate one individual: fly its recipe once (same seed for every individual)."""

    generation: int
    index: int
    scenario: Scenario
    genes: tuple[Gene, ...]
    cfg: GaConfig

    @property
    def key(self) -> str:
        return f"gen={self.generation}/ind={self.index}"


def evaluate(task: EvalTask) -> dict[str, Any]:
    """Executor task: one grid mission with the recipe, then eq. (5)."""
    from chaoswarm.mission.loop import run_mission

    sc = apply_recipe(task.scenario, task.genes)
    r = run_mission(sc, mode=task.cfg.mode, plant="grid")
    used = np.array([d.energy_wh for d in r.drones])
    return {
        "generation": task.generation,
        "index": task.index,
        "fitness": fitness(task.genes, used, r.coverage, task.cfg),
        "coverage": r.coverage,
        "energy_wh": float(used.sum()),
        "genes": json.dumps([dataclasses.asdict(g) for g in task.genes]),
    }


@dataclass(frozen=True, slots=True)
class GaResult:
    best: tuple[Gene, ...]
    best_fitness: float
    history: tuple[dict[str, float], ...]  #: per generation: best, mean, best_so_far

    def fleet_toml(self, scenario: Scenario) -> str:
        """The best recipe as ``[[fleet]]`` blocks a scenario can include."""
        out = [
            f"# best recipe from chaoswarm optimize-recipe on {scenario.name}: F = {self.best_fitness:.3f}"
        ]
        for f, g in zip(scenario.fleet, self.best, strict=True):
            out += [
                "[[fleet]]",
                f'model = "{f.model}"',
                f"count = {g.count}",
                f"cruise_speed_mps = {g.cruise_speed_mps:.3f}",
                f"max_speed_mps = {g.max_speed_mps:.3f}",
                f"scan_width_m = {g.scan_width_m:.3f}",
                f"battery_wh = {f.battery_wh}",
                "",
            ]
        return "\n".join(out)

    def to_json(self) -> dict[str, Any]:
        return {
            "best": {
                "fitness": self.best_fitness,
                "fleet": [dataclasses.asdict(g) for g in self.best],
            },
            "history": list(self.history),
        }


def _initial(scenario: Scenario, cfg: GaConfig, rng: np.random.Generator) -> list[tuple[Gene, ...]]:
    from chaoswarm.core.airframes import load_airframe

    pop = []
    for _ in range(cfg.population):
        genes = []
        for f in scenario.fleet:
            top = (
                f.max_speed_mps
                if f.max_speed_mps is not None
                else load_airframe(f.model).max_speed_mps
            )
            v = rng.uniform(cfg.speed_range_mps[0], min(cfg.speed_range_mps[1], top))
            genes.append(Gene(rng.uniform(*cfg.scan_width_range_m), v, max(top, v), f.count))
        pop.append(tuple(genes))
    return pop


def _mutate(genes: tuple[Gene, ...], cfg: GaConfig, rng: np.random.Generator) -> tuple[Gene, ...]:
    out = []
    for g in genes:
        w, v = g.scan_width_m, g.cruise_speed_mps
        lo, hi = cfg.scan_width_range_m
        if rng.random() < cfg.mutation_prob:
            w = float(np.clip(w + rng.normal(0.0, 0.15 * (hi - lo)), lo, hi))
        vlo, vhi = cfg.speed_range_mps[0], min(cfg.speed_range_mps[1], g.max_speed_mps)
        if rng.random() < cfg.mutation_prob:
            v = float(np.clip(v + rng.normal(0.0, 0.15 * (vhi - vlo)), vlo, vhi))
        out.append(dataclasses.replace(g, scan_width_m=w, cruise_speed_mps=v))
    return tuple(out)


def optimize_recipe(
    scenario: Scenario,
    cfg: GaConfig = GaConfig(),
    *,
    store_dir: Path,
    execution: Execution = DEFAULT_EXECUTION,
) -> GaResult:
    """Run the GA; every fitness evaluation is a resumable executor task in ``store_dir``.

    ``execution`` (where the evaluations run) and the scenario's own draw are checked
    before ``store_dir`` is written.
    """
    from chaoswarm.evaluation.executor import ResultStore, fingerprint_of
    from chaoswarm.evaluation.experiment import validate_draws

    execution.preflight()
    validate_draws(scenario, [scenario.seed])
    rng = rng_for(scenario.seed, Stream.GA)
    store = ResultStore(
        store_dir,
        fingerprint_of({"scenario": scenario.fingerprint(), "ga": _cfg_json(cfg)}),
        meta={"kind": "optimize-recipe", "scenario": scenario.name},
    )
    pop = _initial(scenario, cfg, rng)
    history: list[dict[str, float]] = []
    best: tuple[Gene, ...] | None = None
    best_f = math.inf
    for gen in range(cfg.generations):
        tasks = [EvalTask(gen, k, scenario, genes, cfg) for k, genes in enumerate(pop)]
        report = execution.run(evaluate, tasks, store, desc=f"gen {gen}")
        fit = np.array([r["fitness"] if r.get("status") == "ok" else math.inf for r in report.rows])
        k = int(np.argmin(fit))
        if fit[k] < best_f:
            best_f, best = float(fit[k]), pop[k]
        finite = fit[np.isfinite(fit)]
        history.append(
            {
                "generation": gen,
                "best": float(fit[k]),
                "mean": float(finite.mean()) if finite.size else math.nan,
                "best_so_far": best_f,
            }
        )
        if gen == cfg.generations - 1:
            break
        # Next generation: one elite, the rest by tournament + uniform recipe crossover + mutation.
        nxt = [best]
        while len(nxt) < cfg.population:
            parents = []
            for _ in range(2):
                cand = rng.choice(cfg.population, size=cfg.tournament, replace=False)
                parents.append(pop[int(cand[np.argmin(fit[cand])])])
            child = tuple(parents[int(rng.integers(2))][j] for j in range(len(scenario.fleet)))
            nxt.append(_mutate(child, cfg, rng))
        pop = nxt
    assert best is not None
    return GaResult(best, best_f, tuple(history))


def _cfg_json(cfg: GaConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    d["mode"] = cfg.mode.value
    d["scan_width_range_m"] = list(cfg.scan_width_range_m)
    d["speed_range_mps"] = list(cfg.speed_range_mps)
    return d


__all__ = [
    "EvalTask",
    "FleetConfig",
    "GaConfig",
    "GaResult",
    "Gene",
    "evaluate",
    "fitness",
    "optimize_recipe",
]
