"""The figures docs/sitl.md quotes from a ``chaoswarm compare`` result, derived from its tables.

Not a speed benchmark: it reads the ``grid/trials.csv`` and ``physics/trials.csv`` of a
finished ``chaoswarm compare`` run and prints, per mode, the means of the section "Grid
against physics" (claimed and true coverage, falsely claimed, redundancy, distance, energy,
crashes, track and wind errors), the Mann-Whitney p of physics against grid, the per-trial
correlation of the two plants' coverage, and adaptive against fixed under physics (MWU p and
the paired wins over the same seeds).

Usage::

    chaoswarm compare scenarios/sitl_paper.toml --trials 50 --jobs 2 --out /tmp/cmp
    python bench/compare_figures.py /tmp/cmp
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from chaoswarm.evaluation.stats import mann_whitney

_MEANS = (
    "claimed_coverage",
    "true_coverage",
    "false_claimed",
    "redundancy",
    "distance_m",
    "energy_wh",
    "crashes",
    "track_error_deg",
    "wind_estimate_error_mps",
)


def _rows(path: Path) -> dict[str, dict[int, dict[str, str]]]:
    """Rows of a trials.csv by mode, then trial index (the seed pairs the plants and modes)."""
    out: dict[str, dict[int, dict[str, str]]] = {}
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            if r["status"] == "ok":
                out.setdefault(r["mode"], {})[int(r["trial"])] = r
    return out


def _col(rows: dict[int, dict[str, str]], key: str, trials: list[int]) -> np.ndarray:
    return np.array([float(rows[t][key] or "nan") for t in trials])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="a chaoswarm compare result directory")
    args = ap.parse_args()
    grid = _rows(args.out / "grid" / "trials.csv")
    phys = _rows(args.out / "physics" / "trials.csv")
    for mode in sorted(phys):
        trials = sorted(set(grid[mode]) & set(phys[mode]))
        print(f"## {mode} ({len(trials)} paired trials)")
        g_cov = _col(grid[mode], "coverage", trials)
        print(f"  grid coverage {g_cov.mean():.4f}")
        for key in ("redundancy", "distance_m", "energy_wh"):
            print(f"  grid {key} {_col(grid[mode], key, trials).mean():.4f}")
        for key in _MEANS:
            v = _col(phys[mode], key, trials)
            print(f"  physics {key} {np.nanmean(v):.4f} (sum {np.nansum(v):g})")
        for key in ("claimed_coverage", "true_coverage"):
            v = _col(phys[mode], key, trials)
            mw = mann_whitney(v, g_cov)
            r = float(np.corrcoef(v, g_cov)[0, 1])
            d = v.mean() - g_cov.mean()
            print(f"  {key} - grid: {100 * d:+.2f} pp, MWU p {mw.p:.3f}, per-trial r {r:.2f}")
        g_dist = _col(grid[mode], "distance_m", trials)
        p_dist = _col(phys[mode], "distance_m", trials)
        print(f"  distance physics/grid - 1: {100 * (p_dist.mean() / g_dist.mean() - 1):+.1f} %")
        g_e = _col(grid[mode], "energy_wh", trials)
        p_e = _col(phys[mode], "energy_wh", trials)
        print(f"  energy physics/grid - 1: {100 * (p_e.mean() / g_e.mean() - 1):+.1f} %")
    if {"adaptive", "fixed"} <= set(phys):
        trials = sorted(set(phys["adaptive"]) & set(phys["fixed"]))
        print(f"## physics, adaptive against fixed ({len(trials)} paired seeds)")
        for key in ("true_coverage", "claimed_coverage"):
            a = _col(phys["adaptive"], key, trials)
            f = _col(phys["fixed"], key, trials)
            mw = mann_whitney(a, f)
            wins = int(np.sum(a > f))
            print(
                f"  {key}: {a.mean():.4f} vs {f.mean():.4f}, MWU p {mw.p:.3f}, "
                f"adaptive better in {wins} of {len(trials)}"
            )
        trials = sorted(set(grid["adaptive"]) & set(grid["fixed"]))
        a = _col(grid["adaptive"], "coverage", trials)
        f = _col(grid["fixed"], "coverage", trials)
        print(
            f"## grid, adaptive against fixed: {a.mean():.4f} vs {f.mean():.4f}, "
            f"MWU p {mann_whitney(a, f).p:.3f}, adaptive better in {int(np.sum(a > f))}"
        )


if __name__ == "__main__":
    main()
