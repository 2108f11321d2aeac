"""Speed of a tuning run: Optuna trials × maps × paired trials on the grid, pool vs Dask.

Usage::

    python bench/tune_speed.py [--trials 100] [--maps 6] [--per-map 4] [--jobs 2]

Generates ``--maps`` maps (``chaoswarm maps`` seed 0, the paper's fleet and mission), then
runs the same study twice, in fresh folders: on a local 2-process pool, and on a 2-worker
Dask ``LocalCluster`` started beforehand (its start-up is reported apart). Prints one JSON
object: ``pool_s``, ``dask_s``, ``dask_overhead_pct = 100·(dask_s − pool_s)/pool_s``,
``missions`` (trials × maps × per-map adaptive runs plus the cached fixed ones),
``mission_s`` (pool wall time per mission) and the best objective of each side, which must
be equal (the executor adds no randomness). The targets (docs/benchmarks.md): 100 × 6 × 4
within 15 minutes on 2 cores, Dask within +10 %.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from chaoswarm.evaluation.executor import Execution
from chaoswarm.evaluation.tune import Tuner
from chaoswarm.mission.maps import PAPER_BASE, generate_maps
from chaoswarm.mission.scenario import scenario_from_dict


def _run(maps, out: Path, trials: int, per_map: int, **kw) -> tuple[float, float]:
    t0 = time.perf_counter()
    tuner = Tuner(maps, out, trials_per_map=per_map, **kw)
    res = tuner.run(trials)
    return time.perf_counter() - t0, res.best_value_pp


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--maps", type=int, default=6)
    ap.add_argument("--per-map", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    maps = [scenario_from_dict(doc) for _, doc in generate_maps(PAPER_BASE, a.maps, 0)]
    root = Path(tempfile.mkdtemp(prefix="tune-speed-"))
    pool_s, pool_best = _run(
        maps, root / "pool", a.trials, a.per_map, execution=Execution(jobs=a.jobs)
    )
    from distributed import LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=a.jobs, threads_per_worker=1, processes=True)
    startup = time.perf_counter() - t0
    try:
        dask_s, dask_best = _run(
            maps, root / "dask", a.trials, a.per_map,
            execution=Execution(scheduler=cluster.scheduler_address), batch=4 * a.jobs,
        )  # fmt: skip
    finally:
        cluster.close()
    missions = a.trials * a.maps * a.per_map + a.maps * a.per_map
    print(
        json.dumps(
            {
                "trials": a.trials,
                "maps": a.maps,
                "per_map": a.per_map,
                "jobs": a.jobs,
                "missions": missions,
                "pool_s": pool_s,
                "dask_s": dask_s,
                "dask_startup_s": startup,
                "dask_overhead_pct": 100.0 * (dask_s - pool_s) / pool_s,
                "mission_s": pool_s / missions,
                "best_pp": [pool_best, dask_best],
            }
        )
    )


if __name__ == "__main__":
    main()
