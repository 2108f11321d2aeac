"""Held-out judgement of a rule table: paired trials per map, MWU per map, Holm across maps.

Input: for each map, K paired values (adaptive, fixed) of the objective (true coverage
or POD at the end, fractions; or a time to coverage, seconds: chaoswarm.evaluation.objectives).
Output (docs/adaptation.md):

* per map: the mean paired difference Δ (``scale`` × the values' difference, oriented so
  that Δ > 0 is adaptive better: percentage points for fractions, seconds for times), the
  two-sided Mann–Whitney p of adaptive against fixed
  (:func:`~chaoswarm.evaluation.stats.mann_whitney`), its Holm-adjusted p across the maps
  (:func:`~chaoswarm.evaluation.stats.holm`) and Vargha–Delaney A12 (the probability that
  adaptive is better than fixed in a random pair: larger, or with ``higher_is_better``
  False, smaller);
* overall: Δ = the mean of the per-map Δ, with a 95 % t-interval over the maps (the map
  is the unit: the question is about maps not seen, so the spread between maps is the
  error that counts), p of the Wilcoxon signed-rank test of the per-map Δ against 0,
  and A12 = the mean of the per-map A12.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as sps

from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.stats import holm, mann_whitney, mean_ci, vargha_delaney_a12


@dataclass(frozen=True, slots=True)
class MapVerdict:
    """One map's paired comparison (means in the values' units, Δ in the judgement's unit)."""

    name: str
    n: int
    adaptive_mean: float
    fixed_mean: float
    delta_pp: float
    p: float
    p_holm: float
    a12: float

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__slots__}


@dataclass(frozen=True, slots=True)
class Judgement:
    """Overall verdict over maps; ``lo_pp``/``hi_pp`` is the 95 % interval of ``delta_pp``."""

    maps: tuple[MapVerdict, ...]
    delta_pp: float
    lo_pp: float | None
    hi_pp: float | None
    p: float
    a12: float
    n_pairs: int

    @property
    def wins(self) -> int:
        """Maps where adaptive is better with Holm-adjusted p < 0.05."""
        return sum(m.p_holm < 0.05 and m.delta_pp > 0 for m in self.maps)

    @property
    def losses(self) -> int:
        """Maps where adaptive is worse with Holm-adjusted p < 0.05."""
        return sum(m.p_holm < 0.05 and m.delta_pp < 0 for m in self.maps)

    def to_json(self) -> dict[str, Any]:
        return {
            "delta_pp": self.delta_pp,
            "ci95_pp": [self.lo_pp, self.hi_pp],
            "p": self.p,
            "a12": self.a12,
            "n_maps": len(self.maps),
            "n_pairs": self.n_pairs,
            "maps_better": self.wins,
            "maps_worse": self.losses,
            "maps": [m.to_json() for m in self.maps],
        }


def judge(
    pairs: Mapping[str, Sequence[tuple[float, float]]],
    *,
    scale: float = 100.0,
    higher_is_better: bool = True,
) -> Judgement:
    """Judge adaptive against fixed from ``map name -> [(adaptive, fixed), ...]``.

    ``scale`` turns a difference of values into the unit of Δ (100: fractions to pp; 1:
    seconds stay seconds); with ``higher_is_better`` False, Δ = scale × (fixed − adaptive)
    and A12 = P(adaptive < fixed) (a time: shorter is better).

    Raises
    ------
    ScenarioError
        No map, or a map with no pair, or a non-finite value.
    """
    if not pairs:
        raise ScenarioError("maps", 0, "at least one map with paired trials")
    names = list(pairs)
    per: list[tuple[str, np.ndarray, np.ndarray]] = []
    for name in names:
        arr = np.asarray(pairs[name], dtype=np.float64).reshape(-1, 2)
        if arr.size == 0 or not np.all(np.isfinite(arr)):
            raise ScenarioError(f"maps.{name}", arr.tolist(), "finite paired values")
        per.append((name, arr[:, 0], arr[:, 1]))
    ps = [mann_whitney(a, f).p for _, a, f in per]
    adj = holm(ps)
    sign = 1.0 if higher_is_better else -1.0
    verdicts = tuple(
        MapVerdict(
            name=name,
            n=int(a.size),
            adaptive_mean=float(a.mean()),
            fixed_mean=float(f.mean()),
            delta_pp=sign * scale * float(np.mean(a - f)),
            p=float(p),
            p_holm=float(q),
            a12=float(vargha_delaney_a12(a, f) if higher_is_better else vargha_delaney_a12(f, a)),
        )
        for (name, a, f), p, q in zip(per, ps, adj, strict=True)
    )
    d = np.array([v.delta_pp for v in verdicts])
    ci = mean_ci(d)
    if np.any(d != 0.0) and d.size >= 2:
        p_all = float(sps.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)
    else:
        p_all = 1.0
    return Judgement(
        maps=verdicts,
        delta_pp=float(d.mean()),
        lo_pp=ci.lo,
        hi_pp=ci.hi,
        p=p_all,
        a12=float(np.mean([v.a12 for v in verdicts])),
        n_pairs=int(sum(v.n for v in verdicts)),
    )


__all__ = ["Judgement", "MapVerdict", "judge"]
