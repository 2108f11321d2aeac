"""Why GNSS noise raises true coverage: one factor switched off at a time (docs/sitl.md).

Not a speed benchmark. scenarios/sitl_wind.toml (adaptive, link latency 0.1 s), seeds 0-2,
60 s, at gnss.sigma_m 0 and 6 m, as flown, with the neighbour guard off and with the
geofence off; prints the mean true and claimed coverage, closest approach and guard steps.

The table of docs/sitl.md is now regenerated with 40 seeds by
``python bench/sitl_tables.py --table gnss_spread``; this script keeps the 3-seed original.

Usage::

    python bench/gnss_spread.py
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("base", "no_nbr", "no_fence")


def one(job: tuple[float, str, int]) -> dict:
    sigma, variant, seed = job
    over = {"seed": seed, "gnss.sigma_m": sigma, "link.latency_s": 0.1}
    if variant == "no_nbr":
        over["autopilot.neighbour_guard"] = False
    if variant == "no_fence":
        over["autopilot.geofence"] = False
    r = run_mission(load_scenario(ROOT / "scenarios" / "sitl_wind.toml", over))
    e = r.extra
    return {
        "sigma": sigma, "variant": variant, "seed": seed, "true": e["true_coverage"],
        "claimed": float(r.coverage), "minsep": e["min_separation_m"],
        "nbr": e["neighbour_guard_steps"], "fence": e["geofence_steps"],
    }  # fmt: skip


def main() -> int:
    jobs = [(s, v, seed) for s in (0.0, 6.0) for v in VARIANTS for seed in (0, 1, 2)]
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(one, jobs))
    for s in (0.0, 6.0):
        for v in VARIANTS:
            sel = [r for r in rows if r["sigma"] == s and r["variant"] == v]
            keys = ("true", "claimed", "minsep", "nbr", "fence")
            print(s, v, {k: round(float(np.mean([r[k] for r in sel])), 4) for k in keys})
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
