"""The calm-air fix of the wind estimator, paired on the same commands (docs/sitl.md, "The
calm-air wind error").

Not a speed benchmark. Per seed the mission is flown closed loop with crab compensation on
and the estimator as it was before the fix (no tilt-rate bound, the start-of-period thrust
direction), its commands recorded, and the same command history replayed open loop three
times: before the fix, after it (crab on both), and crab off. Printed: per seed and mean ±
sd of ``wind_estimate_error_mps`` and ``track_error_deg``, and the paired after − before
difference with its standard error. "Before" is emulated in ``sim3d.autopilots`` by an
infinite tilt-rate bound and, in place of the compiled measurement, the numpy reference
forms of ``autopilot.wind_estimator`` without ``thrust_over_period`` (the kernel equals them
bit for bit, tests/test_fast_paths.py, so this reproduces the pre-fix numbers exactly).

Usage::

    python bench/wind_gate_replay.py --scenario scenarios/sitl_wind.toml --seeds 10
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

import sim3d.autopilots as aps
from autopilot.wind_estimator import air_velocity_from_specific_force, steady_flight
from chaoswarm.mission.replay import record_mission, replay
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("wind_estimate_error_mps", "track_error_deg")
_FIX = (aps.WIND_MAX_TILT_RATE_RADPS, aps.wind_measurement_kernel)


def _measurement_before_fix(
    thrust, _rot, vel, prev_vel, omega_b, drag, dt_s, g, v_min, a_max, w_max, v_air, ok
) -> None:
    """``wind_measurement_kernel``'s arguments, with the start-of-period thrust direction
    (no ``thrust_over_period``), from the numpy reference forms."""
    a = (vel - prev_vel) / dt_s
    steady = steady_flight(a, omega_b, a_max, w_max)
    for beta in np.unique(drag):  # the nominal drag per mass of each airframe
        sel = drag == beta
        v_air[sel], valid = air_velocity_from_specific_force(
            thrust[sel], a[sel], float(beta), g, v_min
        )
        ok[sel] = valid & steady[sel]


def _fix(on: bool) -> None:
    """The estimator after (True) or before (False) the calm-air fix."""
    if on:
        aps.WIND_MAX_TILT_RATE_RADPS, aps.wind_measurement_kernel = _FIX
    else:
        aps.WIND_MAX_TILT_RATE_RADPS = math.inf
        aps.wind_measurement_kernel = _measurement_before_fix


def _one(job: tuple[str, int, float, float]) -> dict[str, Any]:
    scenario, seed, duration, m = job
    over = {"seed": seed, "mission.duration_s": duration, "physics.model_mismatch": m}
    on = load_scenario(scenario, {**over, "autopilot.crab_compensation": True})
    off = load_scenario(scenario, {**over, "autopilot.crab_compensation": False})
    _fix(False)
    _, log = record_mission(on)
    out: dict[str, Any] = {"seed": seed}
    for name, fix, sc in (("before", False, on), ("after", True, on), ("crab_off", True, off)):
        _fix(fix)
        r = replay(sc, log)
        out[name] = {k: float(r[k]) for k in KEYS}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "sitl_wind.toml"))
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0 .. N-1")
    ap.add_argument("--duration-s", type=float, default=40.0)
    ap.add_argument("--mismatch", type=float, default=0.1)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    jobs = [(args.scenario, s, args.duration_s, args.mismatch) for s in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_one, jobs))
    summary: dict[str, Any] = {}
    for k in KEYS:
        for name in ("before", "after", "crab_off"):
            v = np.array([r[name][k] for r in rows])
            summary[f"{k}.{name}"] = [float(v.mean()), float(v.std(ddof=1))]
        d = np.array([r["after"][k] - r["before"][k] for r in rows])
        summary[f"{k}.after_minus_before"] = [
            float(d.mean()),
            float(d.std(ddof=1) / np.sqrt(d.size)),
        ]
    print(json.dumps({"per_seed": rows, "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
