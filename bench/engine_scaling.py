"""Engine step cost per tick versus swarm size and grid size; prints JSON.

    python bench/engine_scaling.py            # full sweep
    python bench/engine_scaling.py --quick    # fewer ticks, smaller sizes (smoke test)

Drones fly a tiny kinematic integrator (no plant): position += speed · dt · (cos ψ, sin ψ),
stopped at the territory boundary; the grid is marked from their positions before each
engine step, as the mission loop does. Only :meth:`ChaoticEngine.step` is timed. Start
positions are uniform over the square territory, so the neighbour queries see a realistic
density rather than one launch pad.

Each configuration runs ``--repeats`` times and the run with the lowest mean is reported,
so that other processes on a shared machine inflate the figures less; the 1-minute load
average is printed with them. Reported per configuration: mean / median / p95 / max step time in ms; the mean of the
ticks that re-label the unscanned clusters (every T_v) and of the ticks that do not, so
the amortisation is visible. Target: mean ≤ ~3 ms for 100 drones on 10⁶ cells.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time

import numpy as np

from chaoswarm.algorithm.clusters import label_clusters
from chaoswarm.algorithm.engine import ChaoticEngine, EngineConstants
from chaoswarm.algorithm.params import BASELINE
from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.plant import Observation

CELL_M = 5.0
DT_S = 0.1
CRUISE_MPS = 10.0
SCAN_WIDTH_M = 40.0


def _fleet(n: int) -> Fleet:
    return Fleet(
        model=("bench",) * n,
        group=np.zeros(n, np.int64),
        cruise_speed_mps=np.full(n, CRUISE_MPS),
        max_speed_mps=np.full(n, 15.0),
        scan_width_m=np.full(n, SCAN_WIDTH_M),
        battery_wh=np.full(n, 500.0),
        max_turn_rate_radps=np.full(n, math.radians(90.0)),
    )


def measure(n_drones: int, side_cells: int, ticks: int, seed: int = 0) -> dict[str, float]:
    side_m = side_cells * CELL_M
    terr = Territory([[0.0, 0.0], [side_m, 0.0], [side_m, side_m], [0.0, side_m]])
    grid = CoverageGrid(terr, CELL_M, n_drones)
    fleet = _fleet(n_drones)
    rng = np.random.default_rng(seed)
    engine = ChaoticEngine(grid, fleet, EngineConstants(), np.random.default_rng(seed + 1), 40.0)
    pos = rng.uniform(0.05 * side_m, 0.95 * side_m, (n_drones, 2))
    hdg = rng.uniform(-math.pi, math.pi, n_drones)
    ones = np.ones(n_drones, bool)
    radius = fleet.scan_radius_m
    times = np.empty(ticks)
    relabel = np.zeros(ticks, bool)
    for k in range(ticks):
        t = k * DT_S
        grid.mark(pos, radius, ones)
        obs = Observation(
            t, pos.copy(), hdg.copy(), np.full(n_drones, CRUISE_MPS), ones, ones, np.zeros(n_drones)
        )
        next_area = engine.area.next_s  # the engine's own schedule (read for the split only)
        t0 = time.perf_counter()
        cmd = engine.step(obs, BASELINE, DT_S)
        times[k] = time.perf_counter() - t0
        relabel[k] = engine.area.next_s != next_area
        hdg = cmd.heading_rad
        step = (cmd.speed_mps * DT_S)[:, None] * np.stack([np.cos(hdg), np.sin(hdg)], axis=1)
        pos = np.clip(pos + step, 0.0, side_m - 1e-6)
    ms = times[1:] * 1e3  # tick 0 includes one-off start-up
    rl = relabel[1:]
    t0 = time.perf_counter()
    label_clusters(grid.unscanned, grid.origin_m, grid.cell_size_m)
    label_ms = (time.perf_counter() - t0) * 1e3
    return {
        "drones": n_drones,
        "cells": side_cells * side_cells,
        "ticks": ticks,
        "mean_ms": round(float(ms.mean()), 3),
        "median_ms": round(float(np.median(ms)), 3),
        "p95_ms": round(float(np.percentile(ms, 95)), 3),
        "max_ms": round(float(ms.max()), 3),
        "relabel_tick_mean_ms": round(float(ms[rl].mean()), 3) if rl.any() else None,
        "plain_tick_mean_ms": round(float(ms[~rl].mean()), 3),
        "label_clusters_ms": round(label_ms, 3),
        "coverage": round(grid.phi, 4),
        "events": len(engine.events),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=150, help="ticks per configuration")
    ap.add_argument("--quick", action="store_true", help="small sizes, few ticks")
    ap.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="runs per configuration; the one with the lowest mean is reported (other load)",
    )
    args = ap.parse_args()
    reps = max(1, args.repeats)

    def best(n: int, side: int) -> dict[str, float]:
        runs = [measure(n, side, ticks) for _ in range(reps)]
        return min(runs, key=lambda r: r["mean_ms"])

    if args.quick:
        drones, cells_sides, ticks, big = (10, 30), (100, 316), min(args.ticks, 40), 316
    else:
        drones, cells_sides, ticks, big = (
            (10, 30, 100, 300, 1000),
            (100, 316, 1000),
            args.ticks,
            1000,
        )
    out = {
        "dt_s": DT_S,
        "cell_size_m": CELL_M,
        "T_v_s": BASELINE.T_v_s,
        "machine": platform.machine(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_avg_1min_start": round(os.getloadavg()[0], 2),
        "repeats": reps,
        "vs_drones": [best(n, big) for n in drones],
        "vs_cells": [best(100, s) for s in cells_sides],
        "load_avg_1min_end": round(os.getloadavg()[0], 2),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
