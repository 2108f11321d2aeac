"""Sweep statistics: rows indexed by point, mode and trial, and the per-point summary."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from chaoswarm.evaluation.stats import MeanCI, mean_ci
from chaoswarm.evaluation.sweep.spec import SweepPoint

#: Metrics summarised per point and mode (fractions); the physics ones only when present.
SUMMARY_METRICS = ("coverage", "region_coverage")
SUMMARY_PHYSICS_METRICS = (
    "true_coverage",
    "false_claimed",
    "crashes",
    "min_separation_m",
    "track_error_deg",
)
ALPHA = 0.05  #: significance level of every verdict in report.md


@dataclass(frozen=True, slots=True)
class Comparison:
    """Adaptive vs fixed coverage over a set of paired runs (a point or a marginal cell)."""

    n: int  #: paired runs
    adaptive: float
    fixed: float
    delta: MeanCI  #: paired differences adaptive − fixed, fraction
    p: float | None  #: two-sided Mann–Whitney p; None when n < 2
    a12: float | None
    wins: int
    losses: int
    ties: int

    @property
    def verdict(self) -> str:
        """ "pays" / "hurts" (p < α and the mean difference's sign) or "ns"."""
        if self.p is None or self.p >= ALPHA or self.delta.mean in (None, 0.0):
            return "ns"
        return "pays" if self.delta.mean > 0 else "hurts"


def primary_metric(rows: Sequence[dict[str, Any]]) -> str:
    """The metric sweeps compare on: ``true_coverage`` when the runs have it (the physics
    plant, where the swarm's claim can be false), else ``coverage`` (the grid: claimed =
    true)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    return "true_coverage" if any(r.get("true_coverage") is not None for r in ok) else "coverage"


def _compare(a: np.ndarray, f: np.ndarray) -> Comparison | None:
    from chaoswarm.evaluation.stats import mann_whitney, pairwise_record, vargha_delaney_a12

    if a.size == 0:
        return None
    rec = pairwise_record(a, f)
    tested = a.size >= 2
    return Comparison(
        n=int(a.size),
        adaptive=float(np.mean(a)),
        fixed=float(np.mean(f)),
        delta=mean_ci(a - f),
        p=mann_whitney(a, f).p if tested else None,
        a12=vargha_delaney_a12(a, f) if tested else None,
        wins=rec.wins,
        losses=rec.losses,
        ties=rec.ties,
    )


class _Table:
    """Finished rows indexed by point, mode and trial."""

    def __init__(self, rows: list[dict[str, Any]], points: Sequence[SweepPoint]) -> None:
        self.points = points
        self.primary = primary_metric(rows)
        self.ok: dict[int, dict[str, dict[int, dict[str, Any]]]] = {p.index: {} for p in points}
        self.failed: dict[tuple[int, str], int] = {}
        for r in rows:
            if r.get("status") == "ok":
                self.ok[r["point"]].setdefault(r["mode"], {})[r["trial"]] = r
            else:
                k = (r["point"], r["mode"])
                self.failed[k] = self.failed.get(k, 0) + 1

    def values(self, pts: Sequence[int], mode: str, metric: str) -> np.ndarray:
        out = [
            r[metric] if r.get(metric) is not None else math.nan
            for p in pts
            for r in self.ok[p].get(mode, {}).values()
        ]
        return np.asarray(out, dtype=np.float64)

    def paired(
        self, pts: Sequence[int], metric: str | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        metric = metric or self.primary
        a: list[float] = []
        f: list[float] = []
        for p in pts:
            ra, rf = self.ok[p].get("adaptive", {}), self.ok[p].get("fixed", {})
            for t in sorted(set(ra) & set(rf)):
                a.append(ra[t][metric])
                f.append(rf[t][metric])
        return np.asarray(a, dtype=np.float64), np.asarray(f, dtype=np.float64)

    def compare(self, pts: Sequence[int]) -> Comparison | None:
        return _compare(*self.paired(pts))


def _both(modes: Sequence[str]) -> bool:
    return "adaptive" in modes and "fixed" in modes


def summarise_sweep(
    rows: list[dict[str, Any]], points: Sequence[SweepPoint], modes: Sequence[str]
) -> list[dict[str, Any]]:
    """summary.csv as dicts: one per (point, mode), in point then mode order.

    Columns: ``point``, the swept paths, ``mode``, ``n`` (finished runs), ``failed``, then
    ``<metric>_mean``, ``<metric>_ci_lo``, ``<metric>_ci_hi`` for coverage and region
    coverage (and true_coverage / false_claimed when the rows have them), then the
    point's adaptive-vs-fixed block, the same on each of its rows: ``n_paired``,
    ``delta_coverage`` (+ ``_ci_lo``/``_ci_hi``; paired adaptive − fixed, fraction, of the
    primary metric: true coverage on the physics plant, where a ``primary_metric`` column
    says so, the coverage otherwise),
    ``mwu_p``, ``mwu_p_holm`` (Holm over the points), ``a12``, ``wins``, ``losses``, ``ties``.
    Before that block, the search-theory metrics of the runs (coverage factor, times to
    coverage, POD and detection times; :func:`chaoswarm.evaluation.experiment.search_summary`).
    Empty (None) where undefined.
    """
    from chaoswarm.evaluation.experiment import search_metrics_in, search_summary
    from chaoswarm.evaluation.stats import holm

    tab = _Table(rows, points)
    search = search_metrics_in(rows)
    metrics = list(SUMMARY_METRICS) + [
        k for k in SUMMARY_PHYSICS_METRICS if any(k in r for r in rows if r.get("status") == "ok")
    ]
    cmp = {p.index: tab.compare([p.index]) for p in points} if _both(modes) else {}
    tested = [i for i, c in cmp.items() if c is not None and c.p is not None]
    adjusted = dict(zip(tested, holm([cmp[i].p for i in tested]), strict=True)) if tested else {}
    out: list[dict[str, Any]] = []
    for p in points:
        c = cmp.get(p.index)
        block: dict[str, Any] = {}
        if _both(modes):
            block = {} if tab.primary == "coverage" else {"primary_metric": tab.primary}
            block |= {
                "n_paired": 0 if c is None else c.n,
                "delta_coverage": None if c is None else c.delta.mean,
                "delta_coverage_ci_lo": None if c is None else c.delta.lo,
                "delta_coverage_ci_hi": None if c is None else c.delta.hi,
                "mwu_p": None if c is None else c.p,
                "mwu_p_holm": adjusted.get(p.index),
                "a12": None if c is None else c.a12,
                "wins": None if c is None else c.wins,
                "losses": None if c is None else c.losses,
                "ties": None if c is None else c.ties,
            }
        for m in modes:
            d: dict[str, Any] = {"point": p.index, **dict(p.values), "mode": m}
            d["n"] = len(tab.ok[p.index].get(m, {}))
            d["failed"] = tab.failed.get((p.index, m), 0)
            for k in metrics:
                ci = mean_ci(tab.values([p.index], m, k))
                d[f"{k}_mean"], d[f"{k}_ci_lo"], d[f"{k}_ci_hi"] = ci.mean, ci.lo, ci.hi
            # C, POD, times to coverage and detection (nulls counted in <k>_reached): additive
            d.update(search_summary(list(tab.ok[p.index].get(m, {}).values()), search))
            d.update(block)
            out.append(d)
    return out
