"""Tables for docs/sar.md from ``chaoswarm experiment`` folders of the SAR scenarios.

``python results/sar/finding.py DIR [DIR ...]`` (each DIR an experiment's --out folder) prints,
per scenario and mode: true coverage reached, time to 90 %, POD at 10/20/30 min, people found,
energy left, drones home, depleted in air and how the missions ended; then each chaotic mode
against lawnmower and frontier, paired by trial (Wilcoxon signed-rank on the paired
differences, Vargha-Delaney A12), Holm-adjusted within the scenario.
"""

from __future__ import annotations

import csv
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon

from chaoswarm.evaluation.stats import holm, mean_ci, vargha_delaney_a12

csv.field_size_limit(1 << 28)
CHAOTIC = ("adaptive", "fixed", "adaptive_local")
PLANNERS = ("lawnmower", "frontier", "lawnmower_static")
AT_MIN = (10, 20, 30)


def _f(v: str | None) -> float:
    return float("nan") if v in (None, "", "None", "null") else float(v)


def _at(series: str, t_s: float, step_s: float = 1.0) -> float:
    """The value of a space-separated 1 s series at t_s (its last value after the end)."""
    vals = series.split()
    if not vals:
        return float("nan")
    return float(vals[min(round(t_s / step_s), len(vals) - 1)])


def _pod_series(d: Path) -> dict[tuple[str, str], str]:
    """(trial, mode) -> the 1 s POD samples of coverage_series.csv, space-separated."""
    out: dict[tuple[str, str], list[str]] = {}
    f = d / "coverage_series.csv"
    if f.exists():
        for r in csv.DictReader(f.open()):
            if r.get("pod"):
                out.setdefault((r["trial"], r["mode"]), []).append(r["pod"])
    return {k: " ".join(v) for k, v in out.items()}


def load(d: Path) -> tuple[str, dict[str, list[dict]]]:
    rows = [r for r in csv.DictReader((d / "trials.csv").open()) if r.get("status", "ok") == "ok"]
    pods = _pod_series(d)
    for r in rows:
        r["pod_series"] = pods.get((r["trial"], r["mode"]), "")
    meta = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() else {}
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["mode"], []).append(r)
    for m in by:
        by[m].sort(key=lambda r: int(r["trial"]))
    return meta.get("scenario", d.name), by


def _ci(x: np.ndarray, scale: float = 1.0, fmt: str = ".1f") -> str:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return "–"
    c = mean_ci(x)
    if x.size < 2 or not np.isfinite(c.lo):
        return format(scale * c.mean, fmt)
    return (
        f"{format(scale * c.mean, fmt)} [{format(scale * c.lo, fmt)}, {format(scale * c.hi, fmt)}]"
    )


def table(name: str, by: dict[str, list[dict]]) -> list[str]:
    out = [f"### {name}", "",
           "| mode | n | true coverage % | time to 90 % (min; reached) | POD 10 / 20 / 30 min % | found / total | energy left % | home / lost in air | ended by |",
           "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for m, rows in by.items():
        cov = np.array([_f(r.get("true_coverage") or r["coverage"]) for r in rows])
        t90 = np.array([_f(r.get("time_to_coverage_90_s")) for r in rows]) / 60
        reached = int(np.isfinite(t90).sum())
        t90s = (
            f"{np.nanmedian(t90):.1f} median ({reached}/{len(rows)})"
            if reached
            else f"– (0/{len(rows)})"
        )
        pods = []
        for mins in AT_MIN:
            p = np.array([_at(r.get("pod_series", ""), 60.0 * mins) for r in rows])
            pods.append(_ci(p, 100, ".0f") if np.isfinite(p).any() else "–")
        found = np.array([_f(r.get("targets_found")) for r in rows])
        total = np.array([_f(r.get("targets_total")) for r in rows])
        left = np.array([_f(r.get("energy_left_wh")) / _f(r.get("battery_wh")) for r in rows])
        home = np.array([_f(r.get("drones_returned")) for r in rows])
        dep = np.array([_f(r.get("depleted_in_air")) for r in rows])
        ended = Counter(r.get("mission_end", "?") for r in rows)
        out.append(
            f"| {m} | {len(rows)} | {_ci(cov, 100)} | {t90s} | {' / '.join(pods)} | "
            f"{np.nanmean(found):.1f} / {np.nanmean(total):.0f} | {_ci(left, 100, '.0f')} | "
            f"{np.nanmean(home):.1f} / {np.nansum(dep):.0f} | "
            + ", ".join(f"{k} {v}" for k, v in sorted(ended.items()))
            + " |"
        )
    return [*out, ""]


def paired_values(rows_a: list[dict], rows_b: list[dict], fn) -> tuple[np.ndarray, np.ndarray]:
    """``fn`` of the trials both row lists have, paired by trial, where both are finite."""
    ta = {r["trial"]: r for r in rows_a}
    tb = {r["trial"]: r for r in rows_b}
    common = sorted(set(ta) & set(tb), key=int)
    x = np.array([fn(ta[t]) for t in common])
    y = np.array([fn(tb[t]) for t in common])
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok]


def signed_rank_p(d: np.ndarray) -> float:
    """Wilcoxon signed-rank p of paired differences ``d`` (1 when they are all zero)."""
    return float(wilcoxon(d).pvalue) if np.any(d != 0) else 1.0


def paired(name: str, by: dict[str, list[dict]], planners: tuple[str, ...] = PLANNERS) -> list[str]:
    """Chaotic modes against the planners, paired by trial, on POD at 30 min and coverage
    (one Holm family per call)."""
    metrics = {
        "true coverage (pp)": lambda r: 100 * _f(r.get("true_coverage") or r["coverage"]),
        "POD at 30 min (pp)": lambda r: 100 * _at(r.get("pod_series", ""), 1800.0),
        "time to 90 % (min)": lambda r: _f(r.get("time_to_coverage_90_s")) / 60,
    }
    lines, ps = [], []
    for a in CHAOTIC:
        for b in planners:
            if a not in by or b not in by:
                continue
            for label, fn in metrics.items():
                x, y = paired_values(by[a], by[b], fn)
                if x.size < 5:
                    continue
                d = x - y
                p = signed_rank_p(d)
                ps.append(p)
                lines.append([a, b, label, int(x.size), float(d.mean()), mean_ci(d), p,
                              vargha_delaney_a12(x, y)])  # fmt: skip
    adj = holm(ps) if ps else []
    out = [f"#### {name}: chaotic swarm against the planners (paired by trial)", "",
           "| chaotic | planner | metric | pairs | mean Δ (chaotic − planner) [95 % CI] | Wilcoxon p (Holm) | A12 |",
           "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (a, b, label, n, mean, ci, p, a12), pa in zip(lines, adj, strict=True):
        out.append(f"| {a} | {b} | {label} | {n} | {mean:+.2f} [{ci.lo:+.2f}, {ci.hi:+.2f}] | "
                   f"{p:.3g} ({pa:.3g}) | {a12:.2f} |")  # fmt: skip
    return [*out, ""]


if __name__ == "__main__":
    merged: dict[str, dict[str, list[dict]]] = {}
    for d in sys.argv[1:]:  # folders of one scenario (other modes) are joined by trial
        name, by = load(Path(d))
        merged.setdefault(name, {}).update(by)
    for name, by in merged.items():
        print("\n".join(table(name, by) + paired(name, by)))
        if "random_search" in by:  # added in session 5: its own Holm family
            print("\n".join(paired(name, by, ("random_search",))))
