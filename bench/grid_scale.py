"""Mission tick cost and peak memory versus swarm size and grid size (grid plant); prints JSON.

    python bench/grid_scale.py                 # the full sweep (a few minutes)
    python bench/grid_scale.py --quick         # small sizes, short missions (smoke test)
    python bench/grid_scale.py --one --drones 100 --side 1000 --duration-s 60   # one point

Every point is a real adaptive mission (:func:`chaoswarm.mission.loop.run_mission`, grid plant)
on a square territory of ``side × side`` cells of 5 m with the paper's random obstacles
(3 discs, 3–30 % of the area), drones starting uniformly at random on free cells (so the
neighbour queries see a spread swarm, not one launch pad), 40 m scan width, 12 m/s. The
slow metrics run at their mission rates, so their cost is amortised as in a mission: the
analyser's profile every T_adapt = 5 s, its slow refresh (cluster labelling, β) every
Δt_slow = 10 s, the engine's cluster re-aim every T_v.

Per point, in µs per tick (means over the mission; wrapped methods, wall clock):
``engine_us`` (ChaoticEngine.step), ``analyser_us`` (TerritoryAnalyser.profile incl. its
refreshes), ``controller_us``, ``mark_us`` (CoverageGrid.mark), ``plant_us``
(GridPlant.step); ``engine_plus_analyser_ms`` is the target figure (≤ 5 ms at 100 drones on
10⁶ cells). One-off costs: ``setup_s`` (territory draw, launch, grids) and
``analyser_init_s`` (static profile and boundary band). Memory, each point in a fresh
process: ``tracemalloc_peak_mb`` (numpy and Python allocations, from a second run of the
same point under tracemalloc) and ``maxrss_mb`` (the process's peak resident set, imports
included, from ``resource.getrusage``). Target: ≤ 300 MB.

The 1-minute load average is printed with every point: on a shared machine other processes
inflate the timings.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
from _timing import method_timers

ROOT = Path(__file__).resolve().parents[1]
CELL_M = 5.0


def _scenario(n_drones: int, side_cells: int, duration_s: float):
    from chaoswarm.mission.scenario import load_scenario

    side_m = side_cells * CELL_M
    return load_scenario(
        ROOT / "scenarios" / "paper.toml",
        {
            "territory.outer": [[0.0, 0.0], [side_m, 0.0], [side_m, side_m], [0.0, side_m]],
            "territory.cell_size_m": CELL_M,
            "fleet.0.count": n_drones,
            "mission.duration_s": duration_s,
            # a short launch line (the uniform spread below replaces it): keeps the
            # launch-slot search of prepare() cheap for 1000 drones
            "mission.start_spacing_m": min(20.0, 0.05 * side_m / max(n_drones, 1)),
        },
    )


def _spread(setup, seed: int):
    """The setup with drones at uniformly random free cell centres, random headings."""
    from chaoswarm.algorithm.territory import CoverageGrid

    grid = CoverageGrid(setup.territory, CELL_M, setup.fleet.n)
    rng = np.random.default_rng(seed)
    fy, fx = np.nonzero(grid.free)
    pick = rng.choice(fy.size, size=setup.fleet.n, replace=False)
    pos = grid.cell_center(fy[pick], fx[pick])
    hdg = rng.uniform(-np.pi, np.pi, setup.fleet.n)
    return dataclasses.replace(setup, start_pos_m=pos, start_heading_rad=hdg)


def run_point(n_drones: int, side_cells: int, duration_s: float, seed: int = 0) -> dict:
    """One mission; per-tick costs of its parts (in this process)."""
    import chaoswarm.algorithm.analyser as an
    import chaoswarm.algorithm.controller as co
    import chaoswarm.algorithm.engine as en
    import chaoswarm.algorithm.territory as te
    import chaoswarm.plants.grid as gp
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.loop import run_mission

    scenario = _scenario(n_drones, side_cells, duration_s)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    setup = _spread(prepare(scenario, seed), seed)
    setup_s = time.perf_counter() - t0
    with method_timers() as (wrap, acc):
        wrap(en.ChaoticEngine, "step", "engine")
        wrap(an.TerritoryAnalyser, "profile", "analyser")
        wrap(an.TerritoryAnalyser, "__init__", "analyser_init")
        wrap(co.AdaptiveController, "update", "controller")
        wrap(te.CoverageGrid, "mark", "mark")
        wrap(gp.GridPlant, "step", "plant")
        t0 = time.perf_counter()
        r = run_mission(scenario, setup=setup)
        wall_s = time.perf_counter() - t0
    ticks = len(r.time_s) - 1
    per = {k: acc[k] / ticks * 1e6 for k in ("engine", "analyser", "controller", "mark", "plant")}
    return {
        "drones": n_drones,
        "cells": side_cells * side_cells,
        "ticks": ticks,
        "engine_us": round(per["engine"], 1),
        "analyser_us": round(per["analyser"], 1),
        "controller_us": round(per["controller"], 1),
        "mark_us": round(per["mark"], 1),
        "plant_us": round(per["plant"], 1),
        "engine_plus_analyser_ms": round((per["engine"] + per["analyser"]) / 1e3, 3),
        "mission_wall_s": round(wall_s, 3),
        "setup_s": round(setup_s, 3),
        "analyser_init_s": round(acc["analyser_init"], 3),
        "coverage": round(r.coverage, 4),
        "load_avg_1min": round(load0, 2),
    }


def _maxrss_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return kb / 1024.0 if sys.platform != "darwin" else kb / 2**20


def one(args) -> dict:
    """A point measured in this (fresh) process: timing run, then a tracemalloc run."""
    out = run_point(args.drones, args.side, args.duration_s)
    out["maxrss_mb"] = round(_maxrss_mb(), 1)
    if not args.no_trace:
        tracemalloc.start()
        run_point(args.drones, args.side, args.duration_s)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        out["tracemalloc_peak_mb"] = round(peak / 2**20, 1)
        out["maxrss_mb_after_trace"] = round(_maxrss_mb(), 1)
    return out


def point_in_subprocess(drones: int, side: int, duration_s: float, no_trace: bool) -> dict:
    cmd = [sys.executable, __file__, "--one", "--drones", str(drones), "--side", str(side),
           "--duration-s", str(duration_s)] + (["--no-trace"] if no_trace else [])  # fmt: skip
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(res.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--one", action="store_true", help="measure one point in this process")
    ap.add_argument("--drones", type=int, default=100)
    ap.add_argument("--side", type=int, default=1000, help="cells per side")
    ap.add_argument("--duration-s", type=float, default=30.0, help="mission length per point")
    ap.add_argument(
        "--main-duration-s", type=float, default=60.0, help="length of the target point"
    )
    ap.add_argument("--no-trace", action="store_true", help="skip the tracemalloc runs")
    ap.add_argument("--quick", action="store_true", help="small sizes, short missions")
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args)))
        return
    if args.quick:
        drones, sides, big, dur, main_dur = (10, 30), (100, 316), 316, 10.0, 10.0
    else:
        drones, sides, big, dur, main_dur = (
            (10, 30, 100, 300, 1000),
            (100, 316, 1000),
            1000,
            args.duration_s,
            args.main_duration_s,
        )
    out: dict = {
        "cell_size_m": CELL_M,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load_avg_1min_start": round(os.getloadavg()[0], 2),
        "target": point_in_subprocess(100, big, main_dur, args.no_trace),
        "vs_drones": [point_in_subprocess(n, big, dur, args.no_trace) for n in drones],
        "vs_cells": [point_in_subprocess(100, s, dur, args.no_trace) for s in sides],
        "load_avg_1min_end": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
