"""Wall time of the paper's experiment (N trials × 2 modes, grid plant) on 1 and 2 workers and on Dask.

    python bench/experiment_speed.py                 # 50 trials, as the paper
    python bench/experiment_speed.py --trials 10     # smoke test
    python bench/experiment_speed.py --cli           # also time the CLI command (plots on)

Runs :func:`chaoswarm.evaluation.experiment.run_experiment` three times on the same work, each into
a fresh temporary directory with ``plots=False``:

* ``serial_s``: ``jobs=1`` (in this process);
* ``pool2_s``: ``jobs=2`` (a ``spawn`` process pool; its start-up is inside the figure);
* ``dask2_s``: ``scheduler=`` a ``distributed.LocalCluster(n_workers=2, processes=True,
  threads_per_worker=1)`` started beforehand (its start-up is reported apart as
  ``dask_startup_s``, as the CLI takes the address of a running cluster).

Pool and Dask runs alternate for ``--rounds`` rounds (the Dask workers stay up, so its
first round pays their imports, as the pool pays its own in every round); the best round
of each is reported and every round is listed. ``speedup = serial_s / pool2_s`` (2 is
ideal on two idle cores) and ``dask_overhead_pct = 100 · (dask2_s − pool2_s) / pool2_s``
(``dask_first_round_overhead_pct``: the same for the first, cold round). ``pool_startup_s`` is the time to start a 2-worker
spawn pool and import the mission stack in both workers, i.e. the fixed cost inside
``pool2_s``. The three summaries are checked to be identical (the executor must not change
results). ``parallel_capacity_cores`` = 2 · t(a CPU burn alone) / t(two burns side by
side) says how many cores the two workers really got (2.0 on two idle cores), and
``speedup_per_available_core`` = speedup / capacity (1.0 = linear in what was available).
Every figure comes with the 1-minute load average at its start: on a shared machine other
processes inflate them. Target: ``pool2_s`` ≤ 30 s for 50 trials.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _import_stack(_: int = 0) -> float:
    """Worker warm-up: import what a trial needs; returns the import time, s."""
    t0 = time.perf_counter()

    return time.perf_counter() - t0


def _burn(n: int = 4_000_000) -> float:
    """A fixed pure-Python CPU load; returns its wall time, s."""
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def parallel_capacity(workers: int = 2) -> float:
    """Cores this process tree really gets: workers · t(one burn alone) / t(burns side by side).

    2.0 on two idle cores; about 1 when other processes keep one core busy. The pool's
    speedup can only be judged against this.
    """
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        list(pool.map(_burn, [100_000] * workers))  # start the workers
        alone = min(pool.submit(_burn).result() for _ in range(2))
        side_by_side = max(pool.map(_burn, [4_000_000] * workers))
    return workers * alone / side_by_side


def pool_startup_s(workers: int = 2) -> float:
    """Start a spawn pool of ``workers`` and import the mission stack in each worker."""
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_import_stack, range(workers)))
    return time.perf_counter() - t0


def _stable(summary: dict) -> str:
    s = dict(summary)
    s.pop("run", None)  # executor name, elapsed time
    return json.dumps(s, sort_keys=True, default=str)


def timed(label: str, *, scenario: str, trials: int, **execution) -> tuple[float, str, float]:
    from chaoswarm.evaluation.executor import Execution
    from chaoswarm.evaluation.experiment import run_experiment
    from chaoswarm.mission.scenario import load_scenario

    sc = load_scenario(scenario)
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix=f"exp_{label}_") as d:
        t0 = time.perf_counter()
        rep = run_experiment(
            sc, trials=trials, out_dir=Path(d), plots=False, execution=Execution(**execution)
        )
        dt = time.perf_counter() - t0
    return dt, _stable(rep.to_json()), load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.toml"))
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--no-dask", action="store_true", help="skip the Dask run")
    ap.add_argument("--rounds", type=int, default=2, help="alternating pool/Dask rounds")
    ap.add_argument(
        "--cli", action="store_true", help="also time `chaoswarm experiment` (plots on)"
    )
    args = ap.parse_args()
    out: dict = {
        "trials": args.trials,
        "modes": 2,
        "missions": 2 * args.trials,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }
    out["load_avg_1min_capacity"] = round(os.getloadavg()[0], 2)
    out["parallel_capacity_cores"] = round(parallel_capacity(2), 2)
    out["load_avg_1min_pool_startup"] = round(os.getloadavg()[0], 2)
    out["pool_startup_s"] = round(pool_startup_s(2), 3)

    serial_s, ref, load = timed("serial", scenario=args.scenario, trials=args.trials, jobs=1)
    out.update(serial_s=round(serial_s, 3), load_avg_1min_serial=round(load, 2))
    out["serial_per_mission_s"] = round(serial_s / (2 * args.trials), 4)

    # Pool and Dask alternate for --rounds rounds, so that both see the same mix of load;
    # the best round of each is reported (all rounds are in *_all_s).
    cluster = None
    if not args.no_dask:
        from distributed import LocalCluster

        t0 = time.perf_counter()
        cluster = LocalCluster(
            n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0"
        )
        out["dask_startup_s"] = round(time.perf_counter() - t0, 3)
    pool_all, dask_all, same = [], [], True
    try:
        for _ in range(max(1, args.rounds)):
            pool_s, summ, load = timed("pool2", scenario=args.scenario, trials=args.trials, jobs=2)
            pool_all.append((round(pool_s, 3), round(load, 2)))
            same = same and summ == ref
            if cluster is not None:
                dask_s, summ, load = timed(
                    "dask2",
                    scenario=args.scenario,
                    trials=args.trials,
                    scheduler=cluster.scheduler_address,
                )
                dask_all.append((round(dask_s, 3), round(load, 2)))
                same = same and summ == ref
    finally:
        if cluster is not None:
            cluster.close()
    pool_s, load = min(pool_all)
    out.update(pool2_s=pool_s, load_avg_1min_pool2=load, pool2_all_s=pool_all)
    out["speedup"] = round(serial_s / pool_s, 3)
    out["speedup_per_available_core"] = round(out["speedup"] / out["parallel_capacity_cores"], 3)
    if dask_all:
        dask_s, load = min(dask_all)
        out.update(dask2_s=dask_s, load_avg_1min_dask2=load, dask2_all_s=dask_all)
        out["dask_overhead_pct"] = round(100.0 * (dask_s - pool_s) / pool_s, 1)
        out["dask_first_round_overhead_pct"] = round(
            100.0 * (dask_all[0][0] - pool_all[0][0]) / pool_all[0][0], 1
        )
    out["same_results"] = same

    if args.cli:
        with tempfile.TemporaryDirectory(prefix="exp_cli_") as d:
            cmd = [sys.executable, "-m", "chaoswarm", "experiment", args.scenario,
                   "--trials", str(args.trials), "--jobs", "2", "--out", d]  # fmt: skip
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            out["cli_jobs2_with_plots_s"] = round(time.perf_counter() - t0, 3)
            out["load_avg_1min_cli"] = round(load, 2)
    out["load_avg_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
