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


def main() -> None:
    if sys.argv[1:2] == ["--report"]:
        print(report(json.loads((HERE / "scale.json").read_text())))
        return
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


def report(rows: list[dict]) -> str:
    """Markdown: adaptive − fixed per fleet size (paired by trial), and the rules that fired."""
    from scipy.stats import wilcoxon

    from chaoswarm.evaluation.stats import mean_ci, vargha_delaney_a12

    out = [
        "| drones | pairs | Δ cov 10 min (pp) | Δ cov 20 min (pp) | Δ cov 30 min (pp) [95 % CI] "
        "| Wilcoxon p (30 min) | A12 (30 min) | t90 adaptive / fixed (min, median; reached) "
        "| rule firings per mission (adaptive) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n in SIZES:
        a = {r["trial"]: r for r in rows if r["drones"] == n and r["mode"] == "adaptive"}
        f = {r["trial"]: r for r in rows if r["drones"] == n and r["mode"] == "fixed"}
        ks = sorted(set(a) & set(f))
        if len(ks) < 2:
            continue
        cells = []
        for m in (10, 20, 30):
            d = np.array([100 * (a[k][f"cov_{m}min"] - f[k][f"cov_{m}min"]) for k in ks])
            ci = mean_ci(d)
            cells.append(f"{ci.mean:+.2f}" + (f" [{ci.lo:+.2f}, {ci.hi:+.2f}]" if m == 30 else ""))
        d30 = np.array([a[k]["cov_30min"] - f[k]["cov_30min"] for k in ks])
        p = float(wilcoxon(d30).pvalue) if np.any(d30 != 0) else 1.0
        a12 = vargha_delaney_a12([a[k]["cov_30min"] for k in ks], [f[k]["cov_30min"] for k in ks])

        def t90(side: dict, ks: list = ks) -> str:
            v = [side[k]["t90_s"] / 60 for k in ks if side[k]["t90_s"] is not None]
            return f"{np.median(v):.1f} ({len(v)}/{len(ks)})" if v else f"– (0/{len(ks)})"

        fired = Counter()
        for k in ks:
            fired.update({int(r): c for r, c in a[k]["rules"].items()})
        rules = ", ".join(f"R{r} {c / len(ks):.0f}" for r, c in sorted(fired.items()))
        out.append(f"| {n} | {len(ks)} | {' | '.join(cells)} | {p:.3g} | {a12:.2f} | "
                   f"{t90(a)} / {t90(f)} | {rules} |")  # fmt: skip
    return "\n".join(out)


if __name__ == "__main__":
    main()
