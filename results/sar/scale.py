"""The paper's scale prediction: adaptive against fixed on the 2 km valley with 3, 6 and 12 drones.

The paper (discussion of scale) expects the adaptive advantage to widen on a larger footprint
with more drones, because larger areas sustain the high C_u and β that activate Rules 5 and 7.
This flies ``scenarios/sar_valley.toml`` (30 min, grid plant) with 3, 6 and 12 Matrice-class
drones, ``TRIALS`` paired trials each (trial k: the same seed in both modes), and writes
``scale.json``: per mission the true coverage at 10/20/30 min, the time to 90 %, and how often
each rule fired. Run from the repository root: ``python results/sar/scale.py [TRIALS] [JOBS]``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from chaoswarm.evaluation.experiment import trial_seeds
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario

SIZES = (3, 6, 12)
MODES = ("adaptive", "fixed")
HERE = Path(__file__).parent


def _scenario(n: int):
    sc = load_scenario("scenarios/sar_valley.toml")
    fleet = tuple(dataclasses.replace(f, count=n) for f in sc.fleet)
    # the SAR scenarios' 0.5 s tick (docs/sar.md): 6 m per tick at 12 m/s, under a 10 m cell; T_adapt = 10 ticks
    mission = dataclasses.replace(sc.mission, tick_s=0.5)
    return sc.replace(fleet=fleet, mission=mission, name=f"sar_valley_{n}")


def _fly(job: tuple[int, str, int, int]) -> dict:
    n, mode, trial, seed = job
    r = run_mission(_scenario(n), mode=mode, seed=seed)
    t, c = np.asarray(r.time_s), np.asarray(r.coverage_series)
    at = {f"cov_{m}min": float(c[np.searchsorted(t, 60.0 * m - 1e-9)]) for m in (10, 20, 30)}
    hit = np.flatnonzero(c >= 0.9)
    rules = Counter(e.detail["rule"] for e in r.events if e.kind == "rule")
    return {
        "drones": n, "mode": mode, "trial": trial, "seed": seed, "coverage": r.coverage, **at,
        "t90_s": float(t[hit[0]]) if hit.size else None,
        "rules": {str(k): v for k, v in sorted(rules.items())},
        "wall_s": r.wall_time_s,
    }  # fmt: skip


if __name__ == "__main__":
    trials = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    jobs = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    out = HERE / "scale.json"
    done = json.loads(out.read_text()) if out.exists() else []
    have = {(r["drones"], r["mode"], r["trial"]) for r in done}
    seeds = trial_seeds(_scenario(3), trials)
    todo = [(n, m, k, int(seeds[k])) for n in SIZES for k in range(trials) for m in MODES
            if (n, m, k) not in have]  # fmt: skip
    with ProcessPoolExecutor(jobs) as ex:
        for i, row in enumerate(ex.map(_fly, todo)):
            done.append(row)
            out.write_text(json.dumps(done, indent=0))
            print(f"{i + 1}/{len(todo)}", row["drones"], row["mode"], row["trial"],
                  round(row["coverage"], 4), round(row["wall_s"], 1), flush=True)  # fmt: skip
