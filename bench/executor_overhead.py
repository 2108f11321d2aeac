"""Executor overhead: the same CPU-bound batch in-process, on a 2-process pool and on Dask.

Usage::

    python bench/executor_overhead.py [--tasks 40] [--task-s 0.2] [--repeat 2]

Prints one JSON object: ``serial_s``, ``pool2_s`` (includes starting the spawn pool),
``dask2_s`` (on an already running 2-worker LocalCluster; its start-up is reported
separately as ``dask_startup_s``), ``speedup_pool = serial_s / pool2_s`` and
``dask_overhead_pct = 100·(dask2_s − pool2_s)/pool2_s``; each the best of ``--repeat``
interleaved rounds (all rounds are in ``all_s``). ``noop_per_task_ms`` is the wall time
per no-op task on each executor (pool start-up included), i.e. the machinery's own cost. The rows of every run are checked to be
identical. On a shared machine the figures are noisy; the ideal speedup on two idle cores
is 2.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chaoswarm.evaluation.executor import ResultStore, fingerprint_of, run_tasks


@dataclass(frozen=True, slots=True)
class BurnTask:
    index: int
    n_rounds: int

    @property
    def key(self) -> str:
        return f"task={self.index}"


def burn(task: BurnTask) -> dict:
    """Single-threaded numpy work (sorting; no BLAS threads), deterministic from the task."""
    rng = np.random.default_rng(task.index)
    acc = 0.0
    for _ in range(task.n_rounds):
        x = np.sort(rng.random(200_000))
        acc += float(x[100_000])
    return {"index": task.index, "acc": acc}


def calibrate(task_s: float) -> int:
    """Rounds of :func:`burn` that take about ``task_s`` seconds here."""
    burn(BurnTask(0, 2))  # warm-up: first-touch allocations, imports
    t0 = time.perf_counter()
    burn(BurnTask(0, 10))
    per_round = (time.perf_counter() - t0) / 10
    return max(1, round(task_s / per_round))


def timed(tasks: list[BurnTask], root: Path, name: str, **kw) -> tuple[float, list[dict]]:
    store = ResultStore(root / name, fingerprint_of({"bench": "executor", "n": len(tasks)}))
    t0 = time.perf_counter()
    report = run_tasks(burn, tasks, store=store, progress=False, **kw)
    elapsed = time.perf_counter() - t0
    rows = [dict(r) for r in report.rows]
    if report.n_ok != len(tasks):
        raise SystemExit(f"{name}: {report.n_failed} tasks failed")
    return elapsed, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=40)
    ap.add_argument("--task-s", type=float, default=0.2)
    ap.add_argument("--repeat", type=int, default=2, help="interleaved rounds; the best is kept")
    ap.add_argument("--noop-tasks", type=int, default=200)
    args = ap.parse_args()

    from distributed import LocalCluster

    n_rounds = calibrate(args.task_s)
    tasks = [BurnTask(i, n_rounds) for i in range(args.tasks)]
    times: dict[str, list[float]] = {"serial": [], "pool2": [], "dask2": []}
    rows: dict[str, list[dict]] = {}
    t0 = time.perf_counter()
    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
    )
    startup_s = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            # Interleaved, so that a burst of load from other processes hits every executor.
            for r in range(args.repeat):
                for name, kw in (
                    ("serial", {"jobs": 1}),
                    ("pool2", {"jobs": 2}),
                    ("dask2", {"scheduler": cluster.scheduler_address}),
                ):
                    elapsed, rows[name] = timed(tasks, root, f"{name}-{r}", **kw)
                    times[name].append(elapsed)
            # Per-task cost of the machinery alone (no-op tasks, store writes included):
            # far less sensitive to other load on the machine than the timings above.
            noop = [BurnTask(i, 0) for i in range(args.noop_tasks)]
            per_task_ms = {}
            for name, kw in (
                ("serial", {"jobs": 1}),
                ("pool2", {"jobs": 2}),
                ("dask2", {"scheduler": cluster.scheduler_address}),
            ):
                elapsed, _ = timed(noop, root, f"noop-{name}", **kw)
                per_task_ms[name] = round(1e3 * elapsed / len(noop), 3)
    finally:
        cluster.close()
    if not rows["serial"] == rows["pool2"] == rows["dask2"]:
        raise SystemExit("rows differ between executors")
    best = {k: min(v) for k, v in times.items()}
    print(
        json.dumps(
            {
                "n_tasks": len(tasks),
                "task_s": round(best["serial"] / len(tasks), 4),
                "serial_s": round(best["serial"], 3),
                "pool2_s": round(best["pool2"], 3),
                "dask2_s": round(best["dask2"], 3),
                "dask_startup_s": round(startup_s, 3),
                "speedup_pool": round(best["serial"] / best["pool2"], 3),
                "speedup_dask": round(best["serial"] / best["dask2"], 3),
                "dask_overhead_pct": round(
                    100.0 * (best["dask2"] - best["pool2"]) / best["pool2"], 1
                ),
                "noop_per_task_ms": per_task_ms,
                "all_s": {k: [round(t, 3) for t in v] for k, v in times.items()},
                "rows_identical": True,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
