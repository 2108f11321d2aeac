"""Wall time of one paper mission (60 s, 600 ticks, 3 drones, adaptive, grid plant); prints JSON.

    python bench/mission_speed.py              # 9 timed runs after one warm-up
    python bench/mission_speed.py --runs 15 --scenario scenarios/paper.toml

The process is pinned to one core (``os.sched_setaffinity``, where the OS has it) so the
figure is a one-core figure. One untimed warm-up run loads every module and fills the
caches; then ``--runs`` missions are timed end to end with ``time.perf_counter``
(``run_mission`` from scenario to result, territory preparation included). Reported: the
median and the minimum wall time, the number of runs, ticks and drones, and the 1-minute
load average before and after, because other processes on a shared machine inflate the
figures (the minimum is the least disturbed run). Target: median ≤ 0.25 s.

``--breakdown`` adds the time per tick spent in the engine, the plant, the coverage marking
and the analyser, measured in a separate pass (the wrappers cost a little themselves).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from _timing import method_timers

from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _idle_ticks() -> dict[int, int]:
    """Idle jiffies per CPU from /proc/stat (empty where there is none)."""
    out = {}
    try:
        for line in Path("/proc/stat").read_text().splitlines():
            f = line.split()
            if f[0].startswith("cpu") and f[0] != "cpu":
                out[int(f[0][3:])] = int(f[4]) + int(f[5])  # idle + iowait
    except (OSError, ValueError, IndexError):
        return {}
    return out


def pin_to_one_core() -> int | None:
    """Pin this process to the idlest CPU it may run on (over 0.5 s); return it.

    None where the OS has no affinity call. Other processes on a shared machine still
    share that core; the load average in the output says how much.
    """
    if not hasattr(os, "sched_setaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    a = _idle_ticks()
    time.sleep(0.5)
    b = _idle_ticks()
    cpu = max(allowed, key=lambda c: (b.get(c, 0) - a.get(c, 0), c))
    os.sched_setaffinity(0, {cpu})
    return cpu


def breakdown(scenario, runs: int) -> dict[str, float]:
    """Mean µs per tick inside the engine, plant, marking and analyser (wrapped methods)."""
    import chaoswarm.algorithm.analyser as an
    import chaoswarm.algorithm.engine as en
    import chaoswarm.algorithm.territory as te
    import chaoswarm.plants.grid as gp

    with method_timers() as (wrap, acc):
        wrap(en.ChaoticEngine, "step", "engine_step_us")
        wrap(gp.GridPlant, "step", "plant_step_us")
        wrap(gp.GridPlant, "truth", "plant_truth_us")
        wrap(te.CoverageGrid, "mark", "mark_us")
        wrap(an.TerritoryAnalyser, "profile", "analyser_profile_us")
        n_ticks = 0
        for _ in range(runs):
            r = run_mission(scenario)
            n_ticks += len(r.time_s) - 1
    return {k: round(v / n_ticks * 1e6, 1) for k, v in sorted(acc.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.toml"))
    ap.add_argument("--runs", type=int, default=9, help="timed runs (>= 7 for the target)")
    ap.add_argument("--breakdown", action="store_true", help="also time the parts per tick")
    args = ap.parse_args()
    cpu = pin_to_one_core()
    scenario = load_scenario(args.scenario)
    load0 = os.getloadavg()[0]
    first = run_mission(scenario)  # warm-up: imports, caches, first-touch allocations
    times = []
    for _ in range(max(1, args.runs)):
        t0 = time.perf_counter()
        r = run_mission(scenario)
        times.append(time.perf_counter() - t0)
    assert r.coverage == first.coverage, "same seed, same mission"
    out = {
        "scenario": scenario.name,
        "mode": r.mode,
        "median_s": round(statistics.median(times), 4),
        "min_s": round(min(times), 4),
        "max_s": round(max(times), 4),
        "runs": len(times),
        "ticks": int(len(r.time_s) - 1),
        "drones": len(r.drones),
        "coverage": round(r.coverage, 6),
        "pinned_cpu": cpu,
        "load_avg_1min_start": round(load0, 2),
        "load_avg_1min_end": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    if args.breakdown:
        out["per_tick"] = breakdown(scenario, 3)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
