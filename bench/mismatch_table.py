"""Wind error and steady track error against ``physics.model_mismatch``: a paired measurement.

Not a speed benchmark: it re-runs the table "Model mismatch" of docs/sitl.md. Per mismatch
m and seed, the mission (scenarios/sitl_wind.toml) is flown closed loop with crab
compensation on, its commands recorded, and the same command history flown open loop on
fresh plants with compensation on and off (as bench/crab_replay.py; same seed, hence the
same drawn airframes, wind, GNSS and link draws). Printed: mean ± sd over the seeds of
``wind_estimate_error_mps`` and ``track_error_deg`` for each (m, on/off).

Usage::

    python bench/mismatch_table.py                       # m = 0, 0.1, 0.2, 0.3; seeds 0-9
    python bench/mismatch_table.py --seeds 0 1 --duration-s 30 --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.mission.replay import record_mission, replay
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("wind_estimate_error_mps", "track_error_deg", "track_error_all_deg", "crashes")


def _one(job: tuple[str, float, int, float]) -> dict[str, Any]:
    scenario, m, seed, duration = job
    over = {"seed": seed, "mission.duration_s": duration, "physics.model_mismatch": m}
    on = load_scenario(scenario, {**over, "autopilot.crab_compensation": True})
    off = load_scenario(scenario, {**over, "autopilot.crab_compensation": False})
    _, log = record_mission(on)
    r_on, r_off = replay(on, log), replay(off, log)
    return {
        "m": m,
        "seed": seed,
        "on": {k: float(r_on[k]) for k in KEYS},
        "off": {k: float(r_off[k]) for k in KEYS},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "sitl_wind.toml"))
    ap.add_argument("--mismatch", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print one JSON object only")
    args = ap.parse_args(argv)
    jobs = [(args.scenario, m, s, args.duration_s) for m in args.mismatch for s in args.seeds]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_one, jobs))
    table = []
    for m in args.mismatch:
        for crab in ("on", "off"):
            sel = [r[crab] for r in rows if r["m"] == m]
            row: dict[str, Any] = {"model_mismatch": m, "crab": crab, "seeds": len(sel)}
            for k in KEYS:
                v = np.array([s[k] for s in sel])
                row[k] = [float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0]
            table.append(row)
    out = {"wall_s": time.perf_counter() - t0, "table": table, "per_seed": rows}
    if not args.json:
        print(
            "| m | crab | wind error (m/s) | steady track error (deg) | all-sample (deg) | crashes |"
        )
        print("|---|---|---|---|---|---|")
        for r in table:
            cells = " | ".join(f"{r[k][0]:.2f} ± {r[k][1]:.2f}" for k in KEYS)
            print(f"| {r['model_mismatch']:g} | {r['crab']} | {cells} |")
    print(json.dumps(out, default=float), file=sys.stderr if not args.json else sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
