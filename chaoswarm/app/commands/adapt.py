"""The adaptation commands: ``maps`` (generated territories) and ``tune-rules`` (issue #14).

Both check their options, their inputs and ``--out`` before anything is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from chaoswarm.app.options import (
    add_executor_options,
    execution_of,
    nonneg_int,
    pos_int,
)
from chaoswarm.app.outdir import check_out, refuse_finished


def add_maps(p: argparse.ArgumentParser) -> None:
    p.add_argument("--count", type=pos_int, required=True, help="number of maps")
    p.add_argument(
        "--seed", type=nonneg_int, default=0, help="map i comes from rng_for(seed, MAPS, i)"
    )
    p.add_argument("--out", required=True, help="folder for the map TOMLs and maps.csv")
    p.add_argument(
        "--base", help="scenario whose fleet and mission the maps keep (default: the paper's)"
    )
    p.add_argument("--force", action="store_true", help="replace a finished set of maps")
    p.add_argument("--json", action="store_true", help="print the maps.csv rows as JSON")


def handle_maps(args: argparse.Namespace) -> int:
    """``chaoswarm maps``: random non-convex territories as scenario files."""
    from chaoswarm.core.files import csv_text, write_text_atomic
    from chaoswarm.mission.maps import (
        CSV_COLUMNS,
        PAPER_BASE,
        THRESHOLDS,
        csv_row,
        generate_maps,
        to_toml,
    )
    from chaoswarm.mission.scenario import load_scenario, read_toml

    out = check_out(Path(args.out), "maps")
    refuse_finished(out, "maps.csv", args.force)
    if args.base:
        load_scenario(args.base)  # a bad base fails here, naming its file
        base = read_toml(args.base)
        ctl = base.get("controller", {})
        if isinstance(ctl, dict) and isinstance(ctl.get("rules"), str):
            # A rules file named relative to the base must still be found from DIR.
            rules = Path(ctl["rules"])
            if not rules.is_absolute():
                base = {
                    **base,
                    "controller": {**ctl, "rules": str((Path(args.base).parent / rules).resolve())},
                }
    else:
        base = PAPER_BASE
    maps = generate_maps(base, args.count, args.seed, base_source=args.base)
    rows = []
    for m, doc in maps:
        name = f"{m.name}.toml"
        write_text_atomic(out / name, to_toml(doc), overwrite=True)
        rows.append(csv_row(name, m))
    write_text_atomic(
        out / "maps.csv", csv_text(rows, CSV_COLUMNS), overwrite=True
    )  # the marker, last
    sides = {
        f"rule{THRESHOLDS[k][0]}_{k}": [
            sum(r[f"rule{THRESHOLDS[k][0]}_{k}"] for r in rows),
            len(rows),
        ]
        for k in THRESHOLDS
    }
    if args.json:
        print(json.dumps({"count": len(rows), "seed": args.seed, "fires": sides, "maps": rows}))
    else:
        for k, (n, total) in sides.items():
            print(f"{k}: condition holds on {n} of {total} maps")
        print(f"wrote {len(rows)} maps and {out}/maps.csv")
    return 0


def add_tune(p: argparse.ArgumentParser) -> None:
    p.add_argument("train", nargs="+", metavar="TRAIN.toml", help="training maps (scenarios)")
    p.add_argument("--budget", type=pos_int, required=True, help="COMPLETE trials of the study")
    p.add_argument("--out", required=True, help="study folder (resumes if it exists)")
    p.add_argument("--trials-per-map", type=pos_int, default=4, help="paired trials per map (K)")
    p.add_argument("--heldout", nargs="+", default=[], metavar="H.toml", help="maps to judge on")
    p.add_argument(
        "--heldout-trials", type=pos_int, default=10, help="paired trials per held-out map"
    )
    p.add_argument("--mode", default="adaptive", help="adaptive | adaptive_local")
    p.add_argument("--plant", help="grid | physics (default: the first map's)")
    p.add_argument(
        "--objective",
        default="coverage",
        help="coverage (pp) | time_to_90 (s, censored at duration_s) | pod (pp); docs/adaptation.md",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="TPE sampler seed")
    p.add_argument("--batch", type=pos_int, help="trials asked at once (default 4 per worker)")
    add_executor_options(p)
    p.add_argument("--no-plots", action="store_true", help="skip history.png and importances.png")
    p.add_argument("--json", action="store_true")


def handle_tune(args: argparse.Namespace) -> int:
    """``chaoswarm tune-rules``: learn the rule magnitudes, judge them on held-out maps."""
    from chaoswarm.app.options import enum_value
    from chaoswarm.evaluation.tune import Tuner, check_mode, check_objective, write_outputs
    from chaoswarm.mission.scenario import PlantKind, check_plant, load_scenario

    check_objective(args.objective)
    mode = check_mode(args.mode)
    out = check_out(Path(args.out), "tune-rules")
    plant = enum_value(PlantKind, args.plant, "--plant") if args.plant else None
    train = [load_scenario(f) for f in args.train]
    heldout = [load_scenario(f) for f in args.heldout]
    for sc in [*train, *heldout]:
        check_plant(sc, plant or sc.mission.plant)
    tuner = Tuner(
        train,
        out,
        trials_per_map=args.trials_per_map,
        mode=mode,
        plant=plant,
        objective=args.objective,
        seed=args.seed,
        batch=args.batch,
        execution=execution_of(args),
    )
    res = tuner.run(args.budget, heldout, args.heldout_trials)
    write_outputs(out, res, plots=not args.no_plots)
    if args.json:
        print(json.dumps(res.to_json(), allow_nan=False))
    else:
        from chaoswarm.evaluation.tune import render_report

        sys.stdout.write(render_report(res).split("## Best table")[0])
        plots = "" if args.no_plots else ", history.png, importances.png"
        print(f"wrote {out}/rules.toml, report.md, summary.json{plots}")
    return 0
