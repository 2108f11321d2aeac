"""Grid-only against physics: the same trials, seeds and territories on both plants, in both modes.

Every (plant, trial, mode) is one task of the experiment machinery
(:func:`chaoswarm.evaluation.experiment.run_trial`), so ``compare`` is parallel, resumable and
Dask-capable exactly like ``experiment``. Trial i uses ``trial_seed(scenario.seed, i)``
on both plants, hence the same territory draw and launch; what differs is only the
vehicle model under the engine.

For each mode and metric the report gives the grid and physics means side by side,
their difference (physics − grid) and a two-sided Mann–Whitney U test of the two
samples with its A12 (P(physics > grid)).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.experiment import (
    METRICS,
    PHYSICS_METRICS,
    ExperimentReport,
    _tasks,
    _with_task_fields,
    parse_modes,
    run_trial,
    summarise,
)
from chaoswarm.mission.scenario import Mode, PlantKind, Scenario, load_scenario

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


def run_compare(
    scenario: Scenario,
    *,
    trials: int,
    modes: tuple[Mode, ...] = (Mode.ADAPTIVE, Mode.FIXED),
    out_dir: Path,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    plots: bool = True,
) -> CompareReport:
    """Run (or resume) the grid-vs-physics comparison in ``out_dir``."""
    from chaoswarm.core.files import write_json_atomic
    from chaoswarm.evaluation.executor import ResultStore, fingerprint_of, run_tasks
    from chaoswarm.evaluation.experiment import write_outputs

    if trials < 1:
        raise ScenarioError("--trials", trials, "an integer >= 1")
    store = ResultStore(
        out_dir,
        fingerprint_of({"kind": "compare", "scenario": scenario.fingerprint()}),
        meta={"kind": "compare", "scenario": scenario.name, "source": scenario.source},
    )
    tasks = _tasks(scenario, trials, modes, PLANTS)
    run = run_tasks(
        run_trial,
        tasks,
        store=store,
        jobs=jobs,
        scheduler=scheduler,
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
    rep = CompareReport(scenario.name, trials, names, per_plant, _delta(rows, names), run.to_json())
    write_json_atomic(out_dir / "compare.json", rep.to_json(), overwrite=True)
    from chaoswarm.core.files import write_text_atomic

    write_text_atomic(out_dir / "compare.md", render_compare(rep), overwrite=True)
    if plots:
        _plot(out_dir, rows, names)
    return rep


def render_compare(rep: CompareReport) -> str:
    out = [
        f"# Grid against physics: {rep.scenario}",
        "",
        f"{rep.trials} paired trials per mode and plant.",
        "",
    ]
    scale = {
        "coverage": 100,
        "region_coverage": 100,
        "redundancy": 100,
        "distance_m": 1,
        "energy_wh": 1,
    }
    unit = {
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
        for k, d in rep.delta[m].items():
            s = scale[k]
            out.append(
                f"| {k} ({unit[k]}) | {s * d['grid_mean']:.2f} | {s * d['physics_mean']:.2f} | {s * d['delta']:+.2f} | {d['p']:.3g} | {d['a12']:.2f} |"
            )
        extra = rep.per_plant["physics"].run.get("physics_means", {}).get(m, {})
        if extra:
            out += ["", "Physics only: " + ", ".join(f"{k} {v:.3g}" for k, v in extra.items())]
        out.append("")
    return "\n".join(out) + "\n"


def _plot(out_dir: Path, rows: list[dict[str, Any]], modes: tuple[str, ...]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chaoswarm.app.plots import plot_coverage_band
    from chaoswarm.core.files import save_figure_atomic

    fig, ax = plt.subplots(figsize=(7, 4))
    for plant, ls in (("grid", "-"), ("physics", "--")):
        for m in modes:
            sub = [
                r
                for r in rows
                if r.get("status") == "ok" and r["plant"] == plant and r["mode"] == m
            ]
            plot_coverage_band(ax, sub, label=f"{plant} · {m}", ls=ls, alpha=0.15)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean coverage (%), 95% CI")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("coverage vs time: grid against physics")
    fig.tight_layout()
    save_figure_atomic(out_dir / "coverage_vs_time.png", fig, overwrite=True)
    plt.close(fig)


def _add_args(p: argparse.ArgumentParser) -> None:
    from chaoswarm.app.cli import _nonneg_int

    p.add_argument("scenario")
    p.add_argument("--trials", type=_nonneg_int("--trials"), required=True)
    p.add_argument("--modes", default="adaptive,fixed")
    p.add_argument("--jobs", type=_nonneg_int("--jobs"))
    p.add_argument("--scheduler")
    p.add_argument("--out", required=True)
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--json", action="store_true")


def cmd_compare(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    rep = run_compare(
        scenario,
        trials=args.trials,
        modes=parse_modes(args.modes),
        out_dir=Path(args.out),
        jobs=args.jobs,
        scheduler=args.scheduler,
        progress=sys.stderr.isatty() and not args.json,
        plots=not args.no_plots,
    )
    if args.json:
        print(json.dumps(rep.to_json()))
    else:
        sys.stdout.write(render_compare(rep))
        print(f"wrote {args.out}/compare.json, compare.md, grid/ and physics/ tables and plots")
    return 0


def _register() -> None:
    from chaoswarm.app.cli import EXTRA_COMMANDS

    EXTRA_COMMANDS["compare"] = (
        _add_args,
        cmd_compare,
        "the same trials on the grid and the physics plant",
    )


_register()
