"""The physics variant against the grid mission it flies, mode by mode, paired by trial.

``python results/sar/physics_vs_grid.py PHYSICS_DIR [...] -- GRID_DIR [...]`` (experiment
--out folders: ``sar_valley_wind`` on the physics plant, ``sar_valley_search`` on the grid).
Both scenarios have seed 0, so trial k has the same people and the same launch in both;
only the plant (and its wind, GNSS and link) differs. Prints, per mode, the mean paired
difference physics − grid with its 95 % CI and the Wilcoxon signed-rank p, for true
coverage at the end, time to 90 % (trials that reached it on both), POD at 10/20/30 min,
people found and energy left.
"""

from __future__ import annotations

import sys
from pathlib import Path

from finding import _at, _f, load, paired_values, signed_rank_p

from chaoswarm.evaluation.stats import mean_ci

METRICS = {
    "true coverage at the end (pp)": lambda r: 100 * _f(r.get("true_coverage") or r["coverage"]),
    "time to 90 % (min)": lambda r: _f(r.get("time_to_coverage_90_s")) / 60,
    "POD at 10 min (pp)": lambda r: 100 * _at(r.get("pod_series", ""), 600.0),
    "POD at 20 min (pp)": lambda r: 100 * _at(r.get("pod_series", ""), 1200.0),
    "POD at 30 min (pp)": lambda r: 100 * _at(r.get("pod_series", ""), 1800.0),
    "people found": lambda r: _f(r.get("targets_found")),
    "energy left (% of battery)": lambda r: (
        100 * _f(r.get("energy_left_wh")) / _f(r.get("battery_wh"))
    ),
}


def _join(dirs: list[str]) -> dict[str, list[dict]]:
    by: dict[str, list[dict]] = {}
    for d in dirs:
        by.update(load(Path(d))[1])
    return by


def main(phys_dirs: list[str], grid_dirs: list[str]) -> list[str]:
    phys, grid = _join(phys_dirs), _join(grid_dirs)
    out = ["| mode | metric | pairs | physics | grid | Δ physics − grid [95 % CI] | Wilcoxon p |",
           "|---|---|---|---|---|---|---|"]  # fmt: skip
    for mode in phys:
        if mode not in grid:
            continue
        for label, fn in METRICS.items():
            x, y = paired_values(phys[mode], grid[mode], fn)
            if x.size < 3:
                out.append(f"| {mode} | {label} | {x.size} | – | – | – | – |")
                continue
            d = x - y
            ci = mean_ci(d)
            p = signed_rank_p(d)
            out.append(
                f"| {mode} | {label} | {x.size} | {x.mean():.1f} | {y.mean():.1f} | "
                f"{d.mean():+.1f} [{ci.lo:+.1f}, {ci.hi:+.1f}] | {p:.3g} |"
            )
    return out


if __name__ == "__main__":
    args = sys.argv[1:]
    cut = args.index("--")
    print("\n".join(main(args[:cut], args[cut + 1 :])))
