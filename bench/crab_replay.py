"""What crab-angle compensation buys under the chaotic engine: a paired measurement.

Not a speed benchmark: it measures track error, so that the claim in docs/sitl.md ("The
crab angle: what compensation buys") can be re-run on the current code.

Two runs of the chaotic engine diverge within seconds, so two missions compare two
different flights. The pairing here: each seed's mission is flown once closed loop with
compensation on, its commands are recorded, and the same command history is then flown
open loop on fresh plants with compensation on and off (same seed, same wind, GNSS and
link draws). The difference is the autopilot's alone.

Per seed it prints the steady-flight track error (``track_error_deg``: samples where the
command has been held, the wind's bias) and the all-sample one, and over the seeds the
mean ± sd of the paired difference (off − on) with a Wilcoxon signed-rank test.

Usage::

    python bench/crab_replay.py                    # scenarios/sitl_wind.toml, seeds 0-9
    python bench/crab_replay.py --seeds 0 1 2 --duration-s 30 --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats
from tqdm import tqdm

from chaoswarm.mission.replay import record_mission, replay
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("track_error_deg", "track_error_all_deg", "wind_estimate_error_mps", "crashes")


def _pick(extra: dict[str, Any]) -> dict[str, float]:
    return {k: float(extra[k]) for k in KEYS}


def _summary(on: list[float], off: list[float]) -> dict[str, float]:
    a, b = np.asarray(on), np.asarray(off)
    diff = b - a
    ok = np.isfinite(diff)
    out = {
        "on_mean": float(np.nanmean(a)),
        "on_sd": float(np.nanstd(a, ddof=1)) if a.size > 1 else math.nan,
        "off_mean": float(np.nanmean(b)),
        "off_sd": float(np.nanstd(b, ddof=1)) if b.size > 1 else math.nan,
        "paired_off_minus_on_mean": float(diff[ok].mean()) if ok.any() else math.nan,
        "paired_off_minus_on_sd": float(diff[ok].std(ddof=1)) if ok.sum() > 1 else math.nan,
        "off_worse_in": int((diff[ok] > 0).sum()),
        "pairs": int(ok.sum()),
    }
    if ok.sum() >= 5 and np.any(diff[ok] != 0):
        out["wilcoxon_p"] = float(stats.wilcoxon(diff[ok]).pvalue)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "sitl_wind.toml"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--json", action="store_true", help="print one JSON object only")
    args = ap.parse_args(argv)

    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for seed in tqdm(args.seeds, desc="seeds", disable=args.json, file=sys.stderr):
        over = {"seed": seed, "mission.duration_s": args.duration_s}
        on_scn = load_scenario(args.scenario, {**over, "autopilot.crab_compensation": True})
        off_scn = load_scenario(args.scenario, {**over, "autopilot.crab_compensation": False})
        result, log = record_mission(on_scn)
        rows.append(
            {
                "seed": seed,
                "closed_loop_on": _pick(result.extra),
                "replay_on": _pick(replay(on_scn, log)),
                "replay_off": _pick(replay(off_scn, log)),
            }
        )
    out: dict[str, Any] = {
        "scenario": Path(args.scenario).name,
        "duration_s": args.duration_s,
        "seeds": args.seeds,
        "wall_s": time.perf_counter() - t0,
        "per_seed": rows,
        "replay": {
            key: _summary([r["replay_on"][key] for r in rows], [r["replay_off"][key] for r in rows])
            for key in ("track_error_deg", "track_error_all_deg")
        },
    }
    if not args.json:
        for r in rows:
            on, off = r["replay_on"], r["replay_off"]
            print(
                f"seed {r['seed']}: steady on {on['track_error_deg']:.2f} off "
                f"{off['track_error_deg']:.2f} deg; all on {on['track_error_all_deg']:.1f} "
                f"off {off['track_error_all_deg']:.1f} deg; wind err "
                f"{on['wind_estimate_error_mps']:.2f} m/s; crashes {on['crashes']:.0f}/"
                f"{off['crashes']:.0f}"
            )
    print(json.dumps(out, indent=None if args.json else 2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
