"""Speed of the software-in-the-loop stage: the paper's scenario on the PyBullet plant.

Usage::

    python bench/sitl_speed.py                      # scenarios/sitl_paper.toml, seed 0
    python bench/sitl_speed.py --seed 3 --profile   # plus the mission's hottest functions

One 60 s mission of ``scenarios/sitl_paper.toml`` (3 Matrice-class drones, 8 m/s wind,
consumer GNSS, 0.1 s / 5 % loss link) on the physics plant, then the same scenario and
seed on the grid plant. Prints JSON:

* ``rtf``: simulated time / wall time spent inside ``PhysicsPlant.step`` (the plant's own
  figure, ``MissionResult.extra["rtf"]``; target >= 50 on one core), the best of
  ``--repeat`` missions (``rtf_median`` beside it: the machine may be shared);
* ``wall_s``: the whole physics mission (plant + engine + analyser + controller +
  coverage marking), without the one-off imports and gain design (a warm-up mission
  pays those first); ``mission_rtf`` = 60 s / ``wall_s``;
* ``grid_wall_s``: the same mission on the grid plant (the algorithm's own cost);
* ``plant_wall_s`` = 60 s / rtf, and ``load_avg`` (the machine is shared: quote it).

With ``--profile`` the physics missions run under cProfile and the top functions by own
time are listed (profiling slows everything down; the rtf printed then is not the figure).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "sitl_paper.toml"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", action="store_true", help="cProfile the physics missions")
    ap.add_argument(
        "--repeat", type=int, default=3, help="missions per plant; the best and median are given"
    )
    args = ap.parse_args(argv)

    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    # Warm-up: imports (python-control, scipy, pybullet) and the cached gain design.
    import dataclasses

    warm = scenario.replace(mission=dataclasses.replace(scenario.mission, duration_s=0.5))
    run_mission(warm, seed=args.seed)

    prof = cProfile.Profile() if args.profile else None

    load0 = os.getloadavg()
    walls, rtfs, grid_walls = [], [], []
    for _ in range(max(1, args.repeat)):  # a shared machine: repeat, keep the best and median
        t0 = time.perf_counter()
        if prof is not None:  # the whole physics mission (plant, engine, analyser) profiled
            prof.enable()
        phys = run_mission(scenario, seed=args.seed, plant="physics")
        if prof is not None:
            prof.disable()
        walls.append(time.perf_counter() - t0)
        rtfs.append(float(phys.extra["rtf"]))
        t0 = time.perf_counter()
        grid = run_mission(scenario, seed=args.seed, plant="grid")
        grid_walls.append(time.perf_counter() - t0)
    load1 = os.getloadavg()
    wall, grid_wall = min(walls), min(grid_walls)

    rtf = max(rtfs)
    out = {
        "scenario": scenario.name,
        "seed": args.seed,
        "sim_s": phys.duration_s,
        "drones": len(phys.drones),
        "rtf": rtf,
        "rtf_median": float(sorted(rtfs)[len(rtfs) // 2]),
        "repeats": len(rtfs),
        "plant_wall_s": phys.duration_s / rtf if rtf > 0 else None,
        "wall_s": wall,
        "wall_s_median": float(sorted(walls)[len(walls) // 2]),
        "mission_rtf": phys.duration_s / wall,
        "grid_wall_s": grid_wall,
        "grid_rtf": grid.duration_s / grid_wall,
        "physics_hz": scenario.physics.physics_hz,
        "autopilot_hz": scenario.physics.autopilot_hz,
        "crashes": phys.extra["crashes"],
        "true_coverage": phys.extra["true_coverage"],
        "claimed_coverage": phys.extra["claimed_coverage"],
        "grid_coverage": grid.coverage,
        "load_avg": [round(x, 2) for x in load0],
        "load_avg_after": [round(x, 2) for x in load1],
        "cpu_count": os.cpu_count(),
        "profiled": bool(args.profile),
    }
    if prof is not None:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
        sys.stderr.write(buf.getvalue())
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
