"""The evaluation commands: experiment, compare, sweep and optimize-recipe.

Each checks its options and ``--out`` before loading anything heavy; the evaluation
functions then validate every trial's draw and the executor settings before they write.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from chaoswarm.app.options import (
    add_executor_options,
    enum_value,
    execution_of,
    finite_float,
    nonneg_int,
    parse_modes,
    pos_int,
)
from chaoswarm.app.outdir import check_default_parent, check_out, default_out, refuse_finished

#: What experiment --json prints of summary.json.
_EXPERIMENT_JSON = (
    "trials",
    "modes",
    "tests",
    "bins",
    "pairwise",
    "anomalies",
    "plant",
    "scenario",
)


def _add_paired(p: argparse.ArgumentParser) -> None:
    """The options experiment and compare share."""
    p.add_argument("scenario")
    p.add_argument("--trials", type=pos_int, required=True)
    p.add_argument("--modes", default="adaptive,fixed")
    add_executor_options(p)
    p.add_argument("--out", required=True)
    p.add_argument("--force", action="store_true", help="replace a result of another shape")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--json", action="store_true")


def add_experiment(p: argparse.ArgumentParser) -> None:
    _add_paired(p)
    p.add_argument("--plant", help="grid | physics (default: the scenario's)")
    p.add_argument(
        "--drop-anomalies",
        action="store_true",
        help="leave zero-coverage runs out of the statistics",
    )


def handle_experiment(args: argparse.Namespace) -> int:
    """``chaoswarm experiment``: the paper's paired N-trial evaluation."""
    from chaoswarm.evaluation.experiment import render_report, run_experiment
    from chaoswarm.mission.scenario import PlantKind, check_plant, load_scenario

    out = check_out(Path(args.out), "experiment")
    modes = parse_modes(args.modes)
    plant = enum_value(PlantKind, args.plant, "--plant") if args.plant else None
    scenario = load_scenario(args.scenario)
    check_plant(scenario, plant or scenario.mission.plant)
    rep = run_experiment(
        scenario,
        trials=args.trials,
        modes=modes,
        out_dir=out,
        plant=plant,
        execution=execution_of(args),
        drop_anomalies=args.drop_anomalies,
        plots=not args.no_plots,
        force=args.force,
    )
    if args.json:
        j = rep.to_json()
        print(json.dumps({k: j[k] for k in _EXPERIMENT_JSON}))
    else:
        sys.stdout.write(render_report(rep))
        print(f"wrote {out}/trials.csv, summary.json, report.md and plots")
    return 0


def add_compare(p: argparse.ArgumentParser) -> None:
    _add_paired(p)
    p.add_argument("--energy-split", type=int, default=0, metavar="N")


def handle_compare(args: argparse.Namespace) -> int:
    """``chaoswarm compare``: the same trials on the grid and the physics plant."""
    from chaoswarm.evaluation.compare import render_compare, run_compare
    from chaoswarm.mission.scenario import PlantKind, check_plant, load_scenario

    out = check_out(Path(args.out), "compare")
    modes = parse_modes(args.modes)
    scenario = load_scenario(args.scenario)
    check_plant(scenario, PlantKind.PHYSICS)  # compare always flies the physics plant too
    rep = run_compare(
        scenario,
        trials=args.trials,
        modes=modes,
        out_dir=out,
        execution=execution_of(args),
        plots=not args.no_plots,
        force=args.force,
        energy_split_trials=max(0, args.energy_split),
    )
    if args.json:
        print(json.dumps(rep.to_json()))
    else:
        sys.stdout.write(render_compare(rep))
        what = "tables" if args.no_plots else "tables and plots"
        print(f"wrote {out}/compare.json, compare.md, grid/ and physics/ {what}")
    return 0


def add_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="sweep file (TOML): base scenario, trials, modes and [grid]")
    p.add_argument("--out", required=True, help="result directory (resumes if it exists)")
    add_executor_options(p)
    p.add_argument("--force", action="store_true", help="replace a result of another shape")
    p.add_argument("--no-plots", action="store_true", help="skip the heatmaps and curves")
    p.add_argument("--json", action="store_true", help="print points, runs, failed and summary")


def handle_sweep(args: argparse.Namespace) -> int:
    """``chaoswarm sweep``: a grid of scenario overrides, each point a paired experiment."""
    from chaoswarm.evaluation.sweep import load_sweep, run_sweep

    out = check_out(Path(args.out), "sweep")
    spec = load_sweep(args.sweep)
    res = run_sweep(
        spec,
        out_dir=out,
        execution=execution_of(args),
        plots=not args.no_plots,
        force=args.force,
    )
    if args.json:
        print(json.dumps(res.to_json(), allow_nan=False))
    else:
        sys.stdout.write(res.findings)
        print(
            f"{res.points} points, {res.runs} runs, {res.failed} failed; wrote {out}/runs.csv, "
            "summary.csv, report.md" + ("" if args.no_plots else " and plots")
        )
    return 0


def add_optimize(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario")
    p.add_argument("--out", help="output folder (default runs/<name>-recipe)")
    p.add_argument("--population", type=nonneg_int, default=10)
    p.add_argument("--generations", type=nonneg_int, default=20)
    p.add_argument("--energy-penalty", type=finite_float(0.0), default=0.1, help="λ, per Wh")
    p.add_argument("--coverage-weight", type=finite_float(0.0), default=0.0)
    add_executor_options(p)
    p.add_argument("--json", action="store_true")


def handle_optimize(args: argparse.Namespace) -> int:
    """``chaoswarm optimize-recipe``: the paper's GA over fleet recipes, eq. (5)."""
    from chaoswarm.core.files import write_json_atomic, write_text_atomic
    from chaoswarm.evaluation.ga import GaConfig, optimize_recipe
    from chaoswarm.evaluation.plots import fitness_plot
    from chaoswarm.mission.scenario import load_scenario

    if args.out:
        out = check_out(Path(args.out), "optimize-recipe")
        refuse_finished(out, "best_recipe.json", False)
    else:
        check_default_parent()
    scenario = load_scenario(args.scenario)
    cfg = GaConfig(
        population=args.population,
        generations=args.generations,
        energy_penalty_per_wh=args.energy_penalty,
        coverage_weight=args.coverage_weight,
    )
    if not args.out:
        out = default_out(f"{scenario.name}-recipe")
    result = optimize_recipe(scenario, cfg, store_dir=out, execution=execution_of(args))
    write_text_atomic(out / "best_fleet.toml", result.fleet_toml(scenario), overwrite=True)
    write_json_atomic(out / "best_recipe.json", result.to_json())
    fitness_plot(result.history, out)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(result.fleet_toml(scenario))
        print(f"wrote {out}/best_fleet.toml, best_recipe.json, fitness.png")
    return 0
