"""Whole-mission speed on the 2 km valley (issue #13): grid wall time and physics RTF, one core.

    python bench/sar_speed.py                       # grid: 3 timed runs of 30 min; physics: 1 run
    python bench/sar_speed.py --physics-s 600       # a shorter physics slice
    python bench/sar_speed.py --skip-physics

The mission is ``scenarios/sar_valley_search.toml`` with ``stop_at_coverage`` off and
``duration_s`` = 1800 s (30 min), six Matrice-class drones, mode adaptive, seed 0, its 40
people included. The process is pinned to one core, as in ``bench/mission_speed.py``.
Targets: grid median <= 5 s; physics RTF (simulated s / wall s, whole mission loop with the
engine, analyser, controller, coverage and targets) >= 40. The 1-minute load average before
and after is printed: on a shared machine other processes inflate the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

from mission_speed import pin_to_one_core

from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import PlantKind, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _mission(duration_s: float, plant: PlantKind):
    sc = load_scenario(ROOT / "scenarios" / "sar_valley_search.toml")
    mc = dataclasses.replace(sc.mission, duration_s=duration_s, stop_at_coverage=None, plant=plant)
    return sc.replace(mission=mc)


def _timed(sc) -> tuple[float, object]:
    t0 = time.perf_counter()
    r = run_mission(sc)
    return time.perf_counter() - t0, r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed grid runs")
    ap.add_argument("--physics-s", type=float, default=1800.0, help="simulated physics seconds")
    ap.add_argument("--skip-physics", action="store_true")
    args = ap.parse_args()
    cpu = pin_to_one_core()
    load0 = os.getloadavg()[0]
    grid = _mission(1800.0, PlantKind.GRID)
    run_mission(grid)  # warm-up: imports, airframes, the territory's caches
    times = []
    for _ in range(max(1, args.runs)):
        dt, r = _timed(grid)
        times.append(dt)
    out: dict = {
        "grid_median_s": round(statistics.median(times), 3),
        "grid_runs_s": [round(t, 3) for t in times],
        "grid_coverage": round(r.coverage, 4),  # type: ignore[attr-defined]
        "grid_ticks": len(r.time_s) - 1,  # type: ignore[attr-defined]
    }
    if not args.skip_physics:
        phys = _mission(args.physics_s, PlantKind.PHYSICS)
        run_mission(_mission(5.0, PlantKind.PHYSICS))  # warm-up: numba kernels, PyBullet
        dt, rp = _timed(phys)
        sim_s = float(rp.duration_s)  # type: ignore[attr-defined]
        out.update(
            physics_sim_s=sim_s,
            physics_wall_s=round(dt, 2),
            physics_rtf=round(sim_s / dt, 2),
            physics_true_coverage=round(float(rp.extra.get("true_coverage", rp.coverage)), 4),  # type: ignore[attr-defined]
        )
    out.update(
        pinned_cpu=cpu,
        load_avg_1min_start=round(load0, 2),
        load_avg_1min_end=round(os.getloadavg()[0], 2),
        python=platform.python_version(),
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
