"""Physics sweep throughput: a 96-run sweep (20 s missions, 3 drones) and its overhead per run.

Targets (issue: robustness sweeps): the 96-run physics sweep takes at most 5 minutes of wall
time on the 2-core machine, and the time per run inside the sweep is within 10% of the same
run flown alone. Both sides are measured in this one run:

* ``alone_s``: the mean wall time of a sample of the sweep's runs, each flown alone in this
  process through :func:`chaoswarm.evaluation.experiment.run_trial` (no executor, no store);
* ``per_run_in_sweep_s``: sweep wall time × workers / runs, i.e. the worker-seconds the
  sweep spent per run (pool start-up, pickling and row writing included).

Usage: ``python bench/sweep_speed.py [--jobs 2] [--sample 6] [--json]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--sample", type=int, default=6, help="runs flown alone for the comparison")
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from chaoswarm.evaluation.executor import Execution
    from chaoswarm.evaluation.experiment import run_trial
    from chaoswarm.evaluation.sweep import build_points, load_sweep, run_sweep, sweep_tasks

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = (
            (ROOT / "scenarios" / "sitl_wind.toml")
            .read_text()
            .replace("duration_s = 60.0", f"duration_s = {args.duration_s}")
        )
        (tmp / "sitl_wind.toml").write_text(base)
        sweep = (
            (ROOT / "scenarios" / "sweeps" / "latency_gnss.toml")
            .read_text()
            .replace('base = "../sitl_wind.toml"', 'base = "sitl_wind.toml"')
        )
        (tmp / "sweep.toml").write_text(sweep)
        spec = load_sweep(tmp / "sweep.toml")
        points = build_points(spec)
        tasks = sweep_tasks(spec, points)
        step = max(1, len(tasks) // args.sample)
        sample = tasks[::step][: args.sample]
        t0 = time.perf_counter()
        for t in sample:
            run_trial(t.trial)
        alone = (time.perf_counter() - t0) / len(sample)
        load_before = os.getloadavg()
        t0 = time.perf_counter()
        res = run_sweep(spec, out_dir=tmp / "out", execution=Execution(jobs=args.jobs), plots=False)
        wall = time.perf_counter() - t0
        j = res.to_json()
    per_run = wall * args.jobs / j["runs"]
    out = {
        "runs": j["runs"],
        "failed": j["failed"],
        "jobs": args.jobs,
        "mission_s": args.duration_s,
        "sweep_wall_s": round(wall, 2),
        "alone_s": round(alone, 3),
        "per_run_in_sweep_s": round(per_run, 3),
        "overhead_pct": round(100 * (per_run / alone - 1), 1),
        "target_wall_s": 300,
        "loadavg_before": [round(x, 2) for x in load_before],
        "python": platform.python_version(),
    }
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
