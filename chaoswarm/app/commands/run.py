"""``chaoswarm run`` and ``chaoswarm analyze``: one mission, one territory."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from chaoswarm.app.options import enum_value, nonneg_int, show_progress
from chaoswarm.app.outdir import check_default_parent, check_out, default_out, refuse_finished
from chaoswarm.app.replay_cmd import add_visual_options


def add_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario")
    p.add_argument(
        "--mode",
        help="adaptive | fixed | lawnmower | random | levy | frontier | adaptive_local"
        " | lawnmower_static",
    )
    p.add_argument("--plant", help="grid | physics")
    p.add_argument("--seed", type=nonneg_int)
    p.add_argument("--out", help="output folder (default: a fresh folder under runs/)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--force", action="store_true", help="overwrite a finished result in --out")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_visual_options(p, also=True)


def _print_summary(result, out: Path, seed: int, written: list[str], *, as_json: bool) -> None:
    """The run's summary on stdout: one JSON line, or a few lines of text."""
    summary = result.summary()
    summary["out_dir"] = str(out)
    if as_json:
        print(json.dumps(summary))
    else:
        print(
            f"{result.scenario}: {result.mode} on the {result.plant} plant, seed {seed}, {result.duration_s:g} s"
        )
        print(
            f"  coverage {100 * result.coverage:.2f}%   region coverage {100 * result.region_coverage:.2f}%"
        )
        print(
            f"  distance {result.distance_m:,.0f} m   energy {result.energy_wh:.1f} Wh   redundancy {100 * result.redundancy:.1f}%"
        )
        counts = result.event_counts()
        if counts:
            print("  events  " + "  ".join(f"{k} {v}" for k, v in sorted(counts.items())))
        for k in (
            "true_coverage",
            "false_claimed",
            "crashes",
            "wind_estimate_error_mps",
            "track_error_deg",
            "rtf",
        ):
            if k in result.extra:
                print(f"  {k} {result.extra[k]:.4g}")
        print(f"  wrote {out}/result.json and plots ({result.wall_time_s:.2f} s)")
        for line in written:
            print(f"  {line}")


def add_analyze(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario")
    p.add_argument("--json", action="store_true")


def _progress(enabled: bool, desc: str):
    """A tqdm bar on stderr when enabled, else None."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=0, desc=desc, unit="tick", leave=False, file=sys.stderr, dynamic_ncols=True)


def handle_run(args: argparse.Namespace) -> int:
    """``chaoswarm run``: fly one mission, write result.json and plots, print a summary."""
    from chaoswarm.app import replay_cmd  # series.npz, maps, --animate, --rerun
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.scenario import Mode, PlantKind, check_plant, load_scenario

    if args.out:
        out = check_out(Path(args.out), "run")
        refuse_finished(out, "result.json", args.force)
    else:
        check_default_parent()
    scenario = load_scenario(args.scenario)
    mode = enum_value(Mode, args.mode, "--mode") if args.mode else scenario.mission.mode
    plant = enum_value(PlantKind, args.plant, "--plant") if args.plant else scenario.mission.plant
    check_plant(scenario, plant)  # the physics plant's rate rules, before its start-up
    seed = scenario.seed if args.seed is None else args.seed
    setup = prepare(scenario, seed)  # validates the territory draw before anything is written
    if not args.out:
        out = default_out(f"{scenario.name}-{mode.value}-{plant.value}-seed{seed}")
    factory, recorders = replay_cmd.prepare_run(out, plant, args)
    bar = _progress(show_progress(args), f"{scenario.name} {mode.value}")

    def on_tick(k: int, n: int) -> None:
        if bar is not None:
            bar.total = n
            bar.n = k
            if k % 10 == 0 or k == n:
                bar.refresh()

    try:
        result = run_mission(
            scenario,
            mode=mode,
            seed=seed,
            plant=plant,
            setup=setup,
            on_tick=on_tick,
            plant_factory=factory,
        )
    finally:
        if bar is not None:
            bar.close()
    written = replay_cmd.write_run(out, result, recorders[0], setup, args)
    if not args.no_plots:
        from chaoswarm.app.plots import save_mission_plots

        save_mission_plots(result, out, overwrite=True)
        if result.arrays.true_visits is not None:  # a plant whose truth differs from its reports
            from chaoswarm.app.physics_plots import save_physics_plots

            save_physics_plots(result, out)
    _print_summary(result, out, seed, written, as_json=args.json)
    return 0


def handle_analyze(args: argparse.Namespace) -> int:
    """``chaoswarm analyze``: the static profile and the θ* targeted at mission start."""
    from chaoswarm.algorithm.analyser import TerritoryAnalyser
    from chaoswarm.algorithm.controller import AdaptiveController
    from chaoswarm.algorithm.territory import CoverageGrid
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    setup = prepare(scenario, scenario.seed)
    grid = CoverageGrid(setup.territory, scenario.territory.cell_size_m, setup.fleet.n)
    analyser = TerritoryAnalyser(
        setup.territory, grid, slow_period_s=scenario.mission.slow_period_s
    )
    profile = analyser.profile(0.0)
    ctl = AdaptiveController.from_rule_set(scenario.controller.rules, scenario.params)
    target = ctl.target(profile)
    out = {
        "static": analyser.static.to_json(),
        "dynamic": profile.dynamic.to_json(),
        "target_params": target.theta.to_json(),
        "fired_rules": list(target.fired),
    }
    if args.json:
        print(json.dumps(out))
    else:
        s = out["static"]
        print(f"{scenario.name}: static profile")
        for k in ("kappa", "rho_o", "gamma", "delta", "Q"):
            print(f"  {k:6s} {s[k]:.4f}")
        print(f"  rules firing at start: {', '.join(map(str, target.fired)) or 'none'}")
        print("  target θ* at start (ψ_max in degrees, times in seconds):")
        base = scenario.params.to_json()
        for k, v in out["target_params"].items():
            print(f"  {k:8s} {v:8.3f}   (baseline {base[k]:.3f})")
    return 0
