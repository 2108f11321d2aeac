"""Grid-only against physics: the same trials, seeds and territories on both plants, in both modes.

Every (plant, trial, mode) is one task of the experiment machinery
(:func:`chaoswarm.evaluation.experiment.run_trial`), so ``compare`` is parallel, resumable and
Dask-capable exactly like ``experiment``. Trial i uses ``trial_seed(scenario.seed, i)``
on both plants, hence the same territory draw and launch; what differs is only the
vehicle model under the engine.

For each mode and metric the report gives the grid and physics means side by side,
their difference (physics − grid) and a two-sided Mann–Whitney U test of the two
samples with its A12 (P(physics > grid)).

True coverage first: the first row of each mode is ``true_coverage`` (the grid's coverage,
where claimed = true, against the physics plant's true coverage, from the true positions);
``coverage`` is then labelled as the swarm's *claimed* coverage, and the physics plant's
falsely claimed share stands beside it (:func:`_true_coverage_first`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.executor import DEFAULT_SCHEDULER_TIMEOUT_S
from chaoswarm.evaluation.experiment import (
    METRICS,
    PHYSICS_METRICS,
    ExperimentReport,
    _tasks,
    _with_task_fields,
    experiment_shape,
    run_trial,
    summarise,
    trial_seeds,
    validate_draws,
)
from chaoswarm.mission.scenario import Mode, PlantKind, Scenario

PLANTS = (PlantKind.GRID, PlantKind.PHYSICS)


@dataclass(frozen=True)
class CompareReport:
    scenario: str
    trials: int
    modes: tuple[str, ...]
    per_plant: dict[str, ExperimentReport]
    delta: dict[str, dict[str, dict[str, Any]]]  #: mode -> metric -> {grid, physics, delta, p, a12}
    run: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {p: self.per_plant[p].per_mode for p in self.per_plant}
        out["delta"] = self.delta
        out["trials"] = self.trials
        out["scenario"] = self.scenario
        out["physics_extra"] = {
            m: {k: v for k, v in self._physics_means(m).items()} for m in self.modes
        }
        return out

    def _physics_means(self, mode: str) -> dict[str, float]:
        return self.per_plant["physics"].run.get("physics_means", {}).get(mode, {})


def _delta(
    rows: list[dict[str, Any]], modes: tuple[str, ...]
) -> dict[str, dict[str, dict[str, Any]]]:
    from chaoswarm.evaluation.stats import mann_whitney, vargha_delaney_a12

    ok = [r for r in rows if r.get("status") == "ok"]
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for m in modes:
        out[m] = {}
        for k in METRICS:
            g = np.array([r[k] for r in ok if r["mode"] == m and r["plant"] == "grid"], dtype=float)
            p = np.array(
                [r[k] for r in ok if r["mode"] == m and r["plant"] == "physics"], dtype=float
            )
            if g.size == 0 or p.size == 0:
                continue
            mw = mann_whitney(p, g)
            out[m][k] = {
                "grid_mean": float(g.mean()),
                "physics_mean": float(p.mean()),
                "delta": float(p.mean() - g.mean()),
                "U": mw.U_min,
                "p": mw.p,
                "a12": vargha_delaney_a12(p, g),
            }
    return out


def _true_coverage_first(
    rows: list[dict[str, Any]], delta: dict[str, dict[str, dict[str, Any]]]
) -> dict[str, dict[str, dict[str, Any]]]:
    """``delta`` with a ``true_coverage`` row first in each mode (when the physics rows
    have it): grid coverage (claimed = true there) against the physics true coverage."""
    from chaoswarm.evaluation.stats import mann_whitney, vargha_delaney_a12

    ok = [r for r in rows if r.get("status") == "ok"]
    if not any("true_coverage" in r for r in ok if r["plant"] == "physics"):
        return delta
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for m, block in delta.items():
        g = np.array(
            [r.get("true_coverage", r["coverage"]) for r in ok
             if r["mode"] == m and r["plant"] == "grid"], dtype=float,
        )  # fmt: skip
        p = np.array(
            [r["true_coverage"] for r in ok
             if r["mode"] == m and r["plant"] == "physics" and "true_coverage" in r], dtype=float,
        )  # fmt: skip
        if g.size == 0 or p.size == 0:
            out[m] = block
            continue
        mw = mann_whitney(p, g)
        first = {
            "grid_mean": float(g.mean()),
            "physics_mean": float(p.mean()),
            "delta": float(p.mean() - g.mean()),
            "U": mw.U_min,
            "p": mw.p,
            "a12": vargha_delaney_a12(p, g),
        }
        out[m] = {"true_coverage": first, **block}
    return out


def run_compare(
    scenario: Scenario,
    *,
    trials: int,
    modes: tuple[Mode, ...] = (Mode.ADAPTIVE, Mode.FIXED),
    out_dir: Path,
    jobs: int | None = None,
    scheduler: str | None = None,
    scheduler_timeout_s: float = DEFAULT_SCHEDULER_TIMEOUT_S,
    progress: bool = False,
    plots: bool = True,
    force: bool = False,
) -> CompareReport:
    """Run (or resume) the grid-vs-physics comparison in ``out_dir``.

    Checks and the shape rule are those of :func:`chaoswarm.evaluation.experiment.run_experiment`.
    """
    from chaoswarm.core.files import write_json_atomic, write_text_atomic
    from chaoswarm.evaluation.executor import ResultStore, fingerprint_of, preflight, run_tasks
    from chaoswarm.evaluation.experiment import write_outputs

    if trials < 1:
        raise ScenarioError("--trials", trials, "an integer >= 1")
    if len(set(modes)) != len(modes):
        raise ScenarioError("--modes", [m.value for m in modes], "distinct modes")
    preflight(jobs=jobs, scheduler=scheduler, timeout_s=scheduler_timeout_s)
    validate_draws(scenario, trial_seeds(scenario, trials))
    store = ResultStore(
        out_dir,
        fingerprint_of({"kind": "compare", "scenario": scenario.fingerprint()}),
        meta={"kind": "compare", "scenario": scenario.name, "source": scenario.source},
        shape=experiment_shape(trials, modes),
        force=force,
    )
    tasks = _tasks(scenario, trials, modes, PLANTS)
    run = run_tasks(
        run_trial,
        tasks,
        store=store,
        jobs=jobs,
        scheduler=scheduler,
        scheduler_timeout_s=scheduler_timeout_s,
        progress=progress,
        desc=f"{scenario.name} grid vs physics",
    )
    rows = _with_task_fields(run.rows, tasks)
    names = tuple(m.value for m in modes)
    per_plant: dict[str, ExperimentReport] = {}
    for plant in PLANTS:
        sub = [r for r in rows if r["plant"] == plant.value]
        rep = summarise(sub, names, scenario=scenario.name, plant=plant.value, trials=trials)
        extra = {}
        if plant is PlantKind.PHYSICS:
            ok = [r for r in sub if r.get("status") == "ok"]
            extra = {
                m: {
                    k: float(np.mean([r[k] for r in ok if r["mode"] == m and k in r]))
                    for k in PHYSICS_METRICS
                    if any(k in r for r in ok)
                }
                for m in names
            }
        per_plant[plant.value] = ExperimentReport(
            **{**rep.__dict__, "run": {"physics_means": extra}}
        )
        write_outputs(out_dir / plant.value, sub, per_plant[plant.value], plots=plots)
    delta = _true_coverage_first(rows, _delta(rows, names))
    rep = CompareReport(scenario.name, trials, names, per_plant, delta, run.to_json())
    write_json_atomic(out_dir / "compare.json", rep.to_json(), overwrite=True)
    write_text_atomic(out_dir / "compare.md", render_compare(rep), overwrite=True)
    if plots:
        from chaoswarm.evaluation.plots import compare_plot

        compare_plot(out_dir, rows, names)
    return rep


def render_compare(rep: CompareReport) -> str:
    out = [
        f"# Grid against physics: {rep.scenario}",
        "",
        f"{rep.trials} paired trials per mode and plant.",
        "",
    ]
    if any("true_coverage" in rep.delta[m] for m in rep.modes):
        out += [
            "**True coverage is the primary metric**: cells a drone really scanned, from the "
            "true positions. *Claimed coverage* is what the swarm believes from its reports "
            "(equal to the true one on the grid); the falsely claimed share (physics only) is "
            "the fraction of the claimed cells never truly scanned.",
            "",
        ]
    scale = {
        "true_coverage": 100,
        "coverage": 100,
        "region_coverage": 100,
        "redundancy": 100,
        "distance_m": 1,
        "energy_wh": 1,
    }
    unit = {
        "true_coverage": "%",
        "coverage": "%",
        "region_coverage": "%",
        "redundancy": "%",
        "distance_m": "m",
        "energy_wh": "Wh",
    }
    for m in rep.modes:
        out += [
            f"## {m}",
            "",
            "| metric | grid | physics | Δ (physics − grid) | p (MWU) | A12 |",
            "|---|---|---|---|---|---|",
        ]
        primary = "true_coverage" in rep.delta[m]
        label = {"true_coverage": "**true coverage**", "coverage": "claimed coverage"}
        for k, d in rep.delta[m].items():
            s = scale[k]
            name = label.get(k, k) if primary else k
            out.append(
                f"| {name} ({unit[k]}) | {s * d['grid_mean']:.2f} | {s * d['physics_mean']:.2f} | {s * d['delta']:+.2f} | {d['p']:.3g} | {d['a12']:.2f} |"
            )
        extra = rep.per_plant["physics"].run.get("physics_means", {}).get(m, {})
        if extra:
            out += ["", "Physics only: " + ", ".join(f"{k} {v:.3g}" for k, v in extra.items())]
        out.append("")
    return "\n".join(out) + "\n"
