"""Statistics of the paper's comparison (Tables 4–6), on top of :mod:`scipy.stats`.

Every function takes plain 1-D arrays of finite numbers (one value per trial) and
returns a frozen value object with ``to_json()``. Non-finite values are rejected with a
:class:`~chaoswarm.core.errors.ScenarioError`: a failed trial must be filtered (or counted)
by the caller on purpose, never silently dropped here.

Choices where the paper is silent (documented in docs/statistics.md and tested):

* :func:`describe` uses the sample standard deviation (``ddof=1``) and
  ``CV% = 100·std/|mean|``; CV is ``None`` when the mean is 0 and ``std`` is ``None``
  when ``n < 2``. ``None`` (not NaN) so that results stay valid JSON.
* :func:`mann_whitney` is the two-sided test with the normal approximation
  (``method="asymptotic"``), which includes the tie correction of the variance, and the
  continuity correction (``use_continuity=True``, scipy's default). When every value in
  both samples is equal the test has no information and ``p = 1``.
* The reported ``U`` of the paper is ``U_min = min(U1, n1·n2 − U1)``; ``U1`` is the
  statistic of the first sample (pairs won by ``a``, ties counted ½).
* Holm–Bonferroni is implemented here (statsmodels is not a dependency).
* :func:`coverage_bins` uses half-open bins ``[e_i, e_{i+1})`` with the top bin closed,
  so a coverage of exactly 0.4 counts in 40–50 % and 1.0 in 90–100 %.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as sps

from chaoswarm.core.errors import ScenarioError

#: Differences this close to a threshold count as equal to it (floating-point noise).
_BOUNDARY_EPS = 1e-12

#: Tenths of a coverage fraction, written as literals so that 0.3 is the same double a
#: computed coverage of 0.3 would be (``np.linspace`` gives 0.30000000000000004).
DEFAULT_COVERAGE_EDGES: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


def _sample(x: ArrayLike, name: str, *, min_n: int = 1) -> NDArray[np.float64]:
    """``x`` as a finite 1-D float array with at least ``min_n`` values, or raise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise ScenarioError(name, f"array of shape {arr.shape}", "a 1-D sequence of numbers")
    if arr.size < min_n:
        raise ScenarioError(name, arr.tolist(), f"at least {min_n} value(s)")
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][:3].tolist()
        raise ScenarioError(name, bad, "finite numbers only (filter failed trials first)")
    return arr


def _opt(v: float | None) -> float | None:
    return None if v is None else float(v)


# ---------------------------------------------------------------------------- describe


@dataclass(frozen=True, slots=True)
class Describe:
    """Summary of one sample (one metric, one mode), as in Table 4."""

    n: int
    mean: float
    median: float
    cv_pct: float | None  #: 100·std/|mean|; None when mean == 0 or n < 2
    std: float | None  #: sample standard deviation (ddof=1); None when n < 2
    min: float
    max: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def describe(x: ArrayLike) -> Describe:
    """n, mean, median, CV %, sample std, min and max of ``x``.

    Parameters
    ----------
    x
        Shape ``(n,)``, finite, ``n >= 1``. Any unit; the results share it (CV is in %).

    Examples
    --------
    >>> describe([2.0, 2.0, 2.0]).cv_pct
    0.0
    >>> describe([-1.0, 1.0]).cv_pct is None
    True
    """
    a = _sample(x, "x")
    mean = float(np.mean(a))
    std = float(np.std(a, ddof=1)) if a.size >= 2 else None
    cv = None if std is None or mean == 0.0 else 100.0 * std / abs(mean)
    return Describe(
        n=int(a.size),
        mean=mean,
        median=float(np.median(a)),
        cv_pct=cv,
        std=std,
        min=float(np.min(a)),
        max=float(np.max(a)),
    )


# ------------------------------------------------------------------ confidence intervals

CI_LEVEL = 0.95  #: the level of every confidence interval chaoswarm reports


def t_half_width(std: ArrayLike, n: int, level: float = CI_LEVEL) -> Any:
    """Half-width ``t_{(1+level)/2, n−1}·s/√n`` of the t-interval of a mean (n >= 2).

    ``std`` (the sample standard deviation, ddof=1) may be an array, e.g. one value per
    time step; the result has its shape and unit.
    """
    return (
        float(sps.t.ppf(0.5 + level / 2.0, n - 1))
        * np.asarray(std, dtype=np.float64)
        / math.sqrt(n)
    )


@dataclass(frozen=True, slots=True)
class MeanCI:
    """Mean and two-sided t-interval of a sample; ``lo``/``hi`` are None when n < 2."""

    n: int
    mean: float | None
    lo: float | None
    hi: float | None

    def to_json(self) -> dict[str, Any]:
        return {"n": self.n, "mean": self.mean, "lo": self.lo, "hi": self.hi}


def mean_ci(x: ArrayLike, level: float = CI_LEVEL) -> MeanCI:
    """Mean and ``level`` t-interval ``mean ± t_{(1+level)/2, n−1}·s/√n`` of ``x`` (shape (n,)).

    Unlike the tests above, non-finite values are left out here (n counts the finite
    ones): a sweep cell pools whatever finished. With n = 0 the mean is None; with
    n = 1 the interval is None; identical values give a zero-width interval.
    """
    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    n = int(a.size)
    if n == 0:
        return MeanCI(0, None, None, None)
    m = float(np.mean(a))
    if n < 2:
        return MeanCI(n, m, None, None)
    half = float(t_half_width(float(np.std(a, ddof=1)), n, level))
    return MeanCI(n, m, m - half, m + half)


# ------------------------------------------------------------------ two-sample tests


@dataclass(frozen=True, slots=True)
class MannWhitney:
    """Two-sided Mann–Whitney U test of sample ``a`` against sample ``b``."""

    U1: float  #: statistic of ``a``: pairs with a > b, plus ½ per tie
    U_min: float  #: min(U1, n1·n2 − U1), the paper's reported U
    p: float  #: two-sided p-value
    method: str  #: "asymptotic" (normal approximation with tie correction)
    n1: int
    n2: int
    use_continuity: bool = True

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def mann_whitney(a: ArrayLike, b: ArrayLike) -> MannWhitney:
    """Two-sided Mann–Whitney U test, normal approximation with tie and continuity corrections.

    Parameters
    ----------
    a, b
        Shapes ``(n1,)`` and ``(n2,)``, finite, non-empty.

    Notes
    -----
    ``z = (|U1 − n1·n2/2| − ½) / σ`` with
    ``σ² = n1·n2/12 · ((N + 1) − Σ(t³ − t) / (N(N − 1)))``, ``N = n1 + n2`` and ``t`` the
    sizes of the groups of tied values; ``p = 2·(1 − Φ(z))``. When every value is equal
    (σ = 0) the result is ``p = 1``.
    """
    x = _sample(a, "a")
    y = _sample(b, "b")
    res = sps.mannwhitneyu(x, y, use_continuity=True, alternative="two-sided", method="asymptotic")
    u1 = float(res.statistic)
    p = float(res.pvalue)
    if not math.isfinite(p):  # σ = 0: all values tied; no evidence of a difference
        p = 1.0
    n1, n2 = int(x.size), int(y.size)
    return MannWhitney(
        U1=u1, U_min=min(u1, n1 * n2 - u1), p=min(p, 1.0), method="asymptotic", n1=n1, n2=n2
    )


def u_critical(n1: int, n2: int, alpha: float = 0.05) -> float:
    """Critical U of the two-sided test under the normal approximation, without ties.

    ``U_crit = n1·n2/2 − z_{1−α/2}·sqrt(n1·n2·(n1 + n2 + 1)/12)``; ``U_min`` at or below it
    is significant. For ``n1 = n2 = 50`` and α = 0.05 this is 965.7, the paper's "≈ 966".
    """
    if n1 < 1 or n2 < 1:
        raise ScenarioError("n1, n2", (n1, n2), "positive sample sizes")
    if not 0.0 < alpha < 1.0:
        raise ScenarioError("alpha", alpha, "a number in (0, 1)")
    z = float(sps.norm.ppf(1.0 - alpha / 2.0))
    return n1 * n2 / 2.0 - z * math.sqrt(n1 * n2 * (n1 + n2 + 1) / 12.0)


def vargha_delaney_a12(a: ArrayLike, b: ArrayLike) -> float:
    """Vargha–Delaney A12 = P(A > B) + ½·P(A = B), over all n1·n2 pairs.

    Computed from the rank sum of ``a`` (``A12 = U1 / (n1·n2)``), O(N log N).
    0.5 means no effect; 1 means every ``a`` beats every ``b``.
    """
    x = _sample(a, "a")
    y = _sample(b, "b")
    ranks = sps.rankdata(np.concatenate([x, y]))  # average ranks: ties count ½
    n1, n2 = x.size, y.size
    u1 = float(np.sum(ranks[:n1])) - n1 * (n1 + 1) / 2.0
    return u1 / (n1 * n2)


def cliffs_delta(a: ArrayLike, b: ArrayLike) -> float:
    """Cliff's δ = P(A > B) − P(A < B), over all n1·n2 pairs; in [−1, 1].

    Counted directly with a sorted ``b`` (independently of :func:`vargha_delaney_a12`,
    so the identity δ = 2·A12 − 1 is a real check).
    """
    x = _sample(a, "a")
    y = np.sort(_sample(b, "b"))
    below = np.searchsorted(y, x, side="left")  # b values < each a
    above = y.size - np.searchsorted(y, x, side="right")  # b values > each a
    return float(np.sum(below) - np.sum(above)) / (x.size * y.size)


# --------------------------------------------------------------- k-sample and Holm


@dataclass(frozen=True, slots=True)
class KruskalWallis:
    """Kruskal–Wallis H test over k ≥ 2 groups (tie-corrected, χ² with k − 1 df)."""

    H: float
    p: float
    df: int
    groups: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"H": self.H, "p": self.p, "df": self.df, "groups": list(self.groups)}


def kruskal_wallis(groups: Mapping[str, ArrayLike]) -> KruskalWallis:
    """Kruskal–Wallis H test of ``groups`` (name -> sample, each non-empty and finite).

    When every value in every group is equal, H = 0 and p = 1 (scipy gives NaN).
    """
    if len(groups) < 2:
        raise ScenarioError("groups", list(groups), "at least two groups")
    samples = [_sample(v, f"groups[{k!r}]") for k, v in groups.items()]
    if np.ptp(np.concatenate(samples)) == 0.0:
        h, p = 0.0, 1.0
    else:
        res = sps.kruskal(*samples)
        h, p = float(res.statistic), float(res.pvalue)
    return KruskalWallis(H=h, p=p, df=len(samples) - 1, groups=tuple(groups))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values, in the order given.

    With p sorted ascending, ``p̃_(i) = max_{j ≤ i} min(1, (m − j + 1)·p_(j))`` (1-based).
    Rejecting every ``p̃ ≤ α`` controls the family-wise error rate at α.

    >>> [round(v, 10) for v in holm([0.01, 0.04, 0.03])]
    [0.03, 0.06, 0.06]
    """
    p = np.asarray(p_values, dtype=np.float64)
    if p.ndim != 1 or np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ScenarioError("p_values", list(p_values), "a sequence of numbers in [0, 1]")
    m = p.size
    order = np.argsort(p, kind="stable")
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(scaled)  # step-down: never below an earlier one
    return adjusted.tolist()


@dataclass(frozen=True, slots=True)
class PairTest:
    """Mann–Whitney test of group ``a`` against group ``b`` within a Holm family."""

    a: str
    b: str
    U1: float
    U_min: float
    p: float  #: unadjusted two-sided p
    p_holm: float  #: Holm-adjusted over every pair of the family
    a12: float
    cliffs_delta: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def pairwise_holm(groups: Mapping[str, ArrayLike]) -> list[PairTest]:
    """Mann–Whitney for every pair of ``groups`` with Holm-adjusted p-values.

    Pairs come in ``itertools.combinations`` order of the mapping's keys; ``a`` is the
    earlier key, so ``a12 > 0.5`` means the earlier group tends to be larger.
    """
    if len(groups) < 2:
        raise ScenarioError("groups", list(groups), "at least two groups")
    samples = {k: _sample(v, f"groups[{k!r}]") for k, v in groups.items()}
    pairs = list(itertools.combinations(samples, 2))
    tests = [mann_whitney(samples[i], samples[j]) for i, j in pairs]
    adjusted = holm([t.p for t in tests])
    return [
        PairTest(
            a=i,
            b=j,
            U1=t.U1,
            U_min=t.U_min,
            p=t.p,
            p_holm=ph,
            a12=vargha_delaney_a12(samples[i], samples[j]),
            cliffs_delta=cliffs_delta(samples[i], samples[j]),
        )
        for (i, j), t, ph in zip(pairs, tests, adjusted, strict=True)
    ]


# ------------------------------------------------------------- the paper's other views


@dataclass(frozen=True, slots=True)
class CoverageBins:
    """Counts of trials per coverage bin (Table 5). Bin i is ``[edges[i], edges[i+1])``;
    the last bin is closed."""

    edges: tuple[float, ...]
    counts: tuple[int, ...]

    def labels(self) -> list[str]:
        """Bin labels in percent, e.g. ``"30-40 %"``."""
        return [f"{100 * lo:g}-{100 * hi:g} %" for lo, hi in itertools.pairwise(self.edges)]

    def to_json(self) -> dict[str, Any]:
        return {
            "edges": list(self.edges),
            "counts": list(self.counts),
            "bins": dict(zip(self.labels(), self.counts, strict=True)),
        }


def coverage_bins(x: ArrayLike, edges: Sequence[float] = DEFAULT_COVERAGE_EDGES) -> CoverageBins:
    """Count coverage fractions ``x`` (shape ``(n,)``, in ``[edges[0], edges[-1]]``) per bin.

    Bins are half-open ``[e_i, e_{i+1})`` except the top one, which includes ``edges[-1]``,
    so every value in range lands in exactly one bin. Values outside the range raise.
    """
    a = _sample(x, "x", min_n=0)
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or not np.all(np.diff(e) > 0) or not np.all(np.isfinite(e)):
        raise ScenarioError("edges", list(edges), "at least two strictly increasing numbers")
    outside = a[(a < e[0]) | (a > e[-1])]
    if outside.size:
        raise ScenarioError(
            "x", outside[:3].tolist(), f"coverage fractions in [{e[0]:g}, {e[-1]:g}]"
        )
    idx = np.searchsorted(e, a, side="right") - 1  # value == e_i goes to bin i
    idx = np.minimum(idx, e.size - 2)  # the top edge belongs to the last bin
    counts = np.bincount(idx, minlength=e.size - 1)
    return CoverageBins(edges=tuple(float(v) for v in e), counts=tuple(int(c) for c in counts))


@dataclass(frozen=True, slots=True)
class PairwiseRecord:
    """Run-by-run record of paired trials: how often ``a`` beat ``b`` ("33 of 50")."""

    wins: int  #: a > b + tol
    losses: int  #: a < b − tol
    ties: int  #: |a − b| ≤ tol
    n: int

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _paired(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x = _sample(a, "a", min_n=0)
    y = _sample(b, "b", min_n=0)
    if x.size != y.size:
        raise ScenarioError("b", f"{y.size} values", f"{x.size} values, paired with a")
    return x, y


def pairwise_record(a: ArrayLike, b: ArrayLike, *, tol: float = 0.0) -> PairwiseRecord:
    """Wins, losses and ties of paired trials ``a[i]`` vs ``b[i]`` (shapes ``(n,)``).

    ``tol`` (same unit as the data, ≥ 0) widens what counts as a tie; 0 means exact equality.
    """
    x, y = _paired(a, b)
    if not tol >= 0.0:
        raise ScenarioError("tol", tol, "a number >= 0")
    d = x - y
    wins = int(np.sum(d > tol))
    losses = int(np.sum(d < -tol))
    return PairwiseRecord(wins=wins, losses=losses, ties=int(d.size) - wins - losses, n=int(d.size))


@dataclass(frozen=True, slots=True)
class Deviation:
    """One paired run whose difference exceeds the threshold (a row of Table 6)."""

    label: str
    a: float
    b: float
    delta: float  #: a − b
    winner: str  #: name of the larger side, or "tie"

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def large_deviations(
    a: ArrayLike,
    b: ArrayLike,
    threshold: float = 0.10,
    labels: Sequence[str] | None = None,
    *,
    names: tuple[str, str] = ("a", "b"),
) -> list[Deviation]:
    """Paired runs with ``|a − b| > threshold``, largest ``|Δ|`` first (Table 6).

    Parameters
    ----------
    a, b
        Paired values, shape ``(n,)`` each (e.g. coverage fractions; threshold 0.10 is the
        paper's 10 pp).
    threshold
        Strict lower bound on ``|Δ|``, same unit as the data.
    labels
        Run labels, length ``n``; default ``"#0"``, ``"#1"``, ...
    names
        What to call ``a`` and ``b`` in :attr:`Deviation.winner`.

    Equal ``|Δ|`` keep run order (stable sort). A ``|Δ|`` within 1e-12 of the threshold
    counts as equal to it and is left out, so that 0.30 − 0.40 (the double
    0.10000000000000003) is not a "> 10 pp" run.
    """
    x, y = _paired(a, b)
    if labels is None:
        labels = [f"#{i}" for i in range(x.size)]
    if len(labels) != x.size:
        raise ScenarioError("labels", f"{len(labels)} labels", f"{x.size} labels")
    d = x - y
    keep = np.flatnonzero(np.abs(d) > threshold + _BOUNDARY_EPS)
    keep = keep[np.argsort(-np.abs(d[keep]), kind="stable")]
    return [
        Deviation(
            label=str(labels[i]),
            a=float(x[i]),
            b=float(y[i]),
            delta=float(d[i]),
            winner=names[0] if d[i] > 0 else names[1] if d[i] < 0 else "tie",
        )
        for i in keep
    ]


# ------------------------------------------------------------------- convenience


@dataclass(frozen=True, slots=True)
class PairedBlock:
    """Paired-trial views of the first mode against the second."""

    record: PairwiseRecord
    wilcoxon_p: float  #: two-sided Wilcoxon signed-rank p (zero differences dropped); 1 if all zero

    def to_json(self) -> dict[str, Any]:
        return {"record": self.record.to_json(), "wilcoxon_p": self.wilcoxon_p}


@dataclass(frozen=True, slots=True)
class MetricComparison:
    """Every statistic of one metric across the modes."""

    describe: dict[str, Describe]
    test: dict[str, Any]  #: first vs second mode: U, U1, U_min, p, method, a12, cliffs_delta
    delta_mean: float  #: mean(first) − mean(second)
    delta_median: float
    delta_rel_pct: float | None  #: 100·delta_mean/|mean(second)|; None when that mean is 0
    paired: PairedBlock | None
    kruskal: KruskalWallis | None  #: only with ≥ 3 modes
    pairs: tuple[PairTest, ...] | None  #: only with ≥ 3 modes

    def to_json(self) -> dict[str, Any]:
        return {
            "describe": {m: d.to_json() for m, d in self.describe.items()},
            "test": dict(self.test),
            "delta_mean": self.delta_mean,
            "delta_median": self.delta_median,
            "delta_rel_pct": self.delta_rel_pct,
            "paired": None if self.paired is None else self.paired.to_json(),
            "kruskal": None if self.kruskal is None else self.kruskal.to_json(),
            "pairs": None if self.pairs is None else [p.to_json() for p in self.pairs],
        }


@dataclass(frozen=True, slots=True)
class ModeComparison:
    """Result of :func:`compare_modes`: one :class:`MetricComparison` per metric."""

    modes: tuple[str, ...]
    paired: bool
    metrics: dict[str, MetricComparison]

    def to_json(self) -> dict[str, Any]:
        return {
            "modes": list(self.modes),
            "paired": self.paired,
            "metrics": {k: v.to_json() for k, v in self.metrics.items()},
        }


def _wilcoxon_p(x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    d = x - y
    if not np.any(d != 0.0):
        return 1.0  # no non-zero difference: no evidence either way
    return float(sps.wilcoxon(x, y, zero_method="wilcox", alternative="two-sided").pvalue)


def compare_modes(values: Mapping[str, Mapping[str, ArrayLike]], *, paired: bool) -> ModeComparison:
    """Compare modes metric by metric, the first mode against the second (Table 4).

    Parameters
    ----------
    values
        ``mode -> metric -> samples`` (shape ``(n_mode,)``), at least two modes, every mode
        with the same metrics. Mode order matters: the test block is first vs second.
    paired
        Trial ``i`` of every mode ran on the same seed: adds the win/loss/tie record and the
        Wilcoxon signed-rank p (all modes then need the same length).

    Returns
    -------
    ModeComparison
        Per metric: :func:`describe` of each mode; a test block
        ``{"U", "U1", "U_min", "p", "method", "a12", "cliffs_delta"}`` with ``U = U_min``
        (the paper's reported U); and, with three or more modes, Kruskal–Wallis over all of
        them plus Holm-adjusted Mann–Whitney for every pair.
    """
    modes = tuple(values)
    if len(modes) < 2:
        raise ScenarioError("values", list(modes), "at least two modes")
    metrics = tuple(values[modes[0]])
    for m in modes[1:]:
        if tuple(values[m]) != metrics:
            raise ScenarioError(f"values[{m!r}]", list(values[m]), f"the metrics {list(metrics)}")
    out: dict[str, MetricComparison] = {}
    for metric in metrics:
        samples = {m: _sample(values[m][metric], f"values[{m!r}][{metric!r}]") for m in modes}
        first, second = samples[modes[0]], samples[modes[1]]
        mw = mann_whitney(first, second)
        test = {
            "U": mw.U_min,
            "U1": mw.U1,
            "U_min": mw.U_min,
            "p": mw.p,
            "method": mw.method,
            "a12": vargha_delaney_a12(first, second),
            "cliffs_delta": cliffs_delta(first, second),
        }
        block = None
        if paired:
            for m in modes[1:]:
                _paired(first, samples[m])  # same length for every mode
            block = PairedBlock(
                record=pairwise_record(first, second), wilcoxon_p=_wilcoxon_p(first, second)
            )
        many = len(modes) >= 3
        delta_mean = float(np.mean(first) - np.mean(second))
        base = float(np.mean(second))
        out[metric] = MetricComparison(
            describe={m: describe(s) for m, s in samples.items()},
            test=test,
            delta_mean=delta_mean,
            delta_rel_pct=None if base == 0.0 else 100.0 * delta_mean / abs(base),
            delta_median=float(np.median(first) - np.median(second)),
            paired=block,
            kruskal=kruskal_wallis(samples) if many else None,
            pairs=tuple(pairwise_holm(samples)) if many else None,
        )
    return ModeComparison(modes=modes, paired=paired, metrics=out)
