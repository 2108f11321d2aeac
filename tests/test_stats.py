"""Statistics: hand-computed cases (with ties), identities and edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.stats import (
    DEFAULT_COVERAGE_EDGES,
    cliffs_delta,
    compare_modes,
    coverage_bins,
    describe,
    holm,
    kruskal_wallis,
    large_deviations,
    mann_whitney,
    pairwise_holm,
    pairwise_record,
    u_critical,
    vargha_delaney_a12,
)

# ------------------------------------------------------------------------ describe


def test_describe_by_hand() -> None:
    d = describe([1.0, 2.0, 3.0, 6.0])
    # mean 3; deviations -2,-1,0,3 -> SS 14; sample var 14/3
    assert d.n == 4
    assert d.mean == 3.0
    assert d.median == 2.5
    assert d.std == pytest.approx(math.sqrt(14 / 3))
    assert d.cv_pct == pytest.approx(100 * math.sqrt(14 / 3) / 3)
    assert (d.min, d.max) == (1.0, 6.0)


def test_describe_constant_array_has_zero_spread() -> None:
    d = describe([2.5, 2.5, 2.5])
    assert d.std == 0.0
    assert d.cv_pct == 0.0
    assert d.median == d.mean == d.min == d.max == 2.5


def test_describe_zero_mean_and_single_value_give_none() -> None:
    assert describe([-1.0, 1.0]).cv_pct is None
    assert describe([0.0, 0.0]).cv_pct is None
    one = describe([5.0])
    assert one.std is None and one.cv_pct is None and one.n == 1
    assert one.to_json()["std"] is None


def test_describe_cv_uses_absolute_mean() -> None:
    assert describe([-1.0, -3.0]).cv_pct == pytest.approx(100 * math.sqrt(2) / 2)


@pytest.mark.parametrize("bad", [[], [1.0, float("nan")], [[1.0, 2.0]], [float("inf")]])
def test_describe_rejects_bad_input(bad) -> None:
    with pytest.raises(ScenarioError):
        describe(bad)


# -------------------------------------------------------------------- Mann-Whitney


def test_mann_whitney_complete_separation() -> None:
    r = mann_whitney([1, 2, 3], [4, 5, 6])
    assert r.U1 == 0.0 and r.U_min == 0.0 and (r.n1, r.n2) == (3, 3)
    # no ties: sigma^2 = 3*3*7/12 = 5.25; z = (|0 - 4.5| - 0.5)/sigma
    z = 4.0 / math.sqrt(5.25)
    assert r.p == pytest.approx(math.erfc(z / math.sqrt(2)), rel=1e-12)
    assert vargha_delaney_a12([1, 2, 3], [4, 5, 6]) == 0.0
    assert cliffs_delta([1, 2, 3], [4, 5, 6]) == -1.0
    assert vargha_delaney_a12([4, 5, 6], [1, 2, 3]) == 1.0
    assert mann_whitney([4, 5, 6], [1, 2, 3]).U_min == 0.0


def test_mann_whitney_with_ties_by_hand() -> None:
    a, b = [1, 2, 2, 3], [2, 3, 3, 4]
    # Pairs (a_i, b_j), ties count 1/2:
    #   a=1: beats none                        -> 0
    #   a=2: ties b=2, loses to 3,3,4          -> 0.5   (twice)
    #   a=3: beats b=2, ties 3,3, loses to 4   -> 2
    # U1 = 0 + 0.5 + 0.5 + 2 = 3; n1*n2 = 16 -> U2 = 13, U_min = 3
    r = mann_whitney(a, b)
    assert r.U1 == 3.0 and r.U_min == 3.0
    # Normal approximation with the tie term. Pooled: 1 x1, 2 x3, 3 x3, 4 x1; N = 8.
    # sum(t^3 - t) = 24 + 24 = 48
    # sigma^2 = 16/12 * ((8 + 1) - 48/(8*7)) = 10.857142857...
    # z = (|3 - 8| - 0.5)/sigma = 1.36569...; p = 2(1 - Phi(z)) = erfc(z/sqrt 2) = 0.17203...
    sigma = math.sqrt(16 / 12 * (9 - 48 / 56))
    z = (abs(3 - 8) - 0.5) / sigma
    assert r.p == pytest.approx(math.erfc(z / math.sqrt(2)), rel=1e-12)
    assert r.p == pytest.approx(0.17203, abs=1e-5)
    # wins 1 (3>2), losses 11, ties 4
    assert vargha_delaney_a12(a, b) == pytest.approx(3 / 16)
    assert cliffs_delta(a, b) == pytest.approx((1 - 11) / 16)


def test_mann_whitney_all_tied_is_p_one() -> None:
    r = mann_whitney([1.0, 1.0, 1.0], [1.0, 1.0])
    assert r.p == 1.0 and r.U1 == 3.0 and r.U_min == 3.0
    assert vargha_delaney_a12([1.0, 1.0], [1.0]) == 0.5
    assert cliffs_delta([1.0, 1.0], [1.0]) == 0.0


def test_u_critical_matches_paper_for_50_vs_50() -> None:
    # 1250 - 1.959964 * sqrt(2500*101/12) = 965.69 -> the paper's "U_crit ~ 966"
    assert round(u_critical(50, 50)) == 966
    with pytest.raises(ScenarioError):
        u_critical(0, 5)


ints = st.lists(st.integers(0, 5), min_size=1, max_size=15)


@settings(max_examples=60, deadline=None)
@given(ints, ints)
def test_effect_size_identities(a, b) -> None:
    a12 = vargha_delaney_a12(a, b)
    delta = cliffs_delta(a, b)
    assert delta == pytest.approx(2 * a12 - 1, abs=1e-12)
    # brute force over all pairs
    wins = sum(x > y for x in a for y in b)
    ties = sum(x == y for x in a for y in b)
    assert a12 == pytest.approx((wins + 0.5 * ties) / (len(a) * len(b)), abs=1e-12)
    r = mann_whitney(a, b)
    u1 = r.U1
    assert u1 == pytest.approx(a12 * len(a) * len(b), abs=1e-9)
    assert r.U_min <= len(a) * len(b) / 2
    assert 0.0 <= r.p <= 1.0
    # swapping the samples mirrors the effect sizes and keeps the p-value
    assert vargha_delaney_a12(b, a) == pytest.approx(1 - a12, abs=1e-12)
    assert mann_whitney(b, a).p == pytest.approx(r.p, rel=1e-9)


# ----------------------------------------------------------------- Kruskal and Holm


def test_kruskal_by_hand() -> None:
    # rank sums 6, 15, 24; H = 12/(9*10) * (36+225+576)/3 - 3*10 = 7.2; df 2 -> p = exp(-3.6)
    r = kruskal_wallis({"x": [1, 2, 3], "y": [4, 5, 6], "z": [7, 8, 9]})
    h = r.H
    assert h == pytest.approx(7.2)
    assert r.p == pytest.approx(math.exp(-3.6))
    assert r.df == 2 and r.groups == ("x", "y", "z")


def test_kruskal_all_equal_and_bad_input() -> None:
    r = kruskal_wallis({"a": [1.0, 1.0], "b": [1.0], "c": [1.0, 1.0]})
    assert (r.H, r.p) == (0.0, 1.0)
    with pytest.raises(ScenarioError):
        kruskal_wallis({"a": [1.0]})
    with pytest.raises(ScenarioError):
        kruskal_wallis({"a": [1.0], "b": []})


def test_holm_by_hand() -> None:
    # sorted: 0.01*3 = 0.03; 0.03*2 = 0.06; 0.04*1 = 0.04 -> max(0.06, 0.04) = 0.06
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([]) == []
    with pytest.raises(ScenarioError):
        holm([0.2, 1.5])


def test_pairwise_holm_adjusts_every_pair() -> None:
    groups = {"x": [1, 2, 3, 4], "y": [5, 6, 7, 8], "z": [2, 3, 4, 5]}
    pairs = pairwise_holm(groups)
    assert [(p.a, p.b) for p in pairs] == [("x", "y"), ("x", "z"), ("y", "z")]
    raw = [mann_whitney(groups[p.a], groups[p.b]).p for p in pairs]
    assert [p.p for p in pairs] == pytest.approx(raw)
    assert [p.p_holm for p in pairs] == pytest.approx(holm(raw))
    assert pairs[0].a12 == 0.0 and pairs[0].cliffs_delta == -1.0
    assert all(p.p_holm >= p.p for p in pairs)


# -------------------------------------------------------------- bins, record, Table 6


def test_coverage_bins_edges() -> None:
    x = [0.0, 0.05, 0.1, 0.3, 0.39999, 0.4, 0.45, 0.9999, 1.0]
    b = coverage_bins(x)
    # 0.0, 0.05 -> 0-10; 0.1 -> 10-20; 0.3, 0.39999 -> 30-40; 0.4 (exactly), 0.45 -> 40-50;
    # 0.9999 and 1.0 (top edge is inclusive) -> 90-100
    assert b.counts == (2, 1, 0, 2, 2, 0, 0, 0, 0, 2)
    assert sum(b.counts) == len(x)
    assert b.labels()[3] == "30-40 %"
    assert b.to_json()["bins"]["40-50 %"] == 2
    assert b.edges == DEFAULT_COVERAGE_EDGES


def test_coverage_bins_computed_fraction_three_tenths() -> None:
    # a coverage computed as 636/2120 is the double 0.3 and must land in 30-40 %
    assert coverage_bins([636 / 2120]).counts[3] == 1


def test_coverage_bins_rejects_out_of_range_and_bad_edges() -> None:
    with pytest.raises(ScenarioError):
        coverage_bins([1.01])
    with pytest.raises(ScenarioError):
        coverage_bins([-0.1])
    with pytest.raises(ScenarioError):
        coverage_bins([0.5], edges=(0.0, 0.5, 0.5, 1.0))
    assert coverage_bins([], edges=(0.0, 1.0)).counts == (0,)


def test_pairwise_record() -> None:
    r = pairwise_record([3, 2, 1, 5], [1, 2, 4, 4.9])
    assert (r.wins, r.losses, r.ties, r.n) == (2, 1, 1, 4)
    r = pairwise_record([3, 2, 1, 5], [1, 2, 4, 4.9], tol=0.2)
    assert (r.wins, r.losses, r.ties) == (1, 1, 2)
    with pytest.raises(ScenarioError):
        pairwise_record([1, 2], [1])


def test_large_deviations_table6_rows() -> None:
    # five rows of the paper's Table 6 in run order, plus two small deviations
    adap = [0.4812, 0.2686, 0.1668, 0.3720, 0.0, 0.4758, 0.4285, 0.35, 0.30]
    non = [0.3665, 0.4297, 0.3958, 0.0137, 0.3406, 0.3241, 0.0, 0.34, 0.40]
    labels = ["#0", "#5", "#10", "#13", "#40", "#41", "#49", "#7", "#8"]
    rows = large_deviations(adap, non, 0.10, labels, names=("adaptive", "non-adaptive"))
    assert [r.label for r in rows] == ["#49", "#13", "#40", "#10", "#5", "#41", "#0"]
    assert rows[0].delta == pytest.approx(0.4285)
    assert rows[2].winner == "non-adaptive" and rows[0].winner == "adaptive"
    assert all(abs(r.delta) > 0.10 for r in rows)
    # #8: 0.30 - 0.40 is exactly 10 pp in decimal (0.10000000000000003 in floating point): out


def test_large_deviations_default_labels_and_stable_ties() -> None:
    rows = large_deviations([0.5, 0.0, 0.6], [0.2, 0.3, 0.3], 0.1)
    assert [r.label for r in rows] == ["#0", "#1", "#2"]  # equal |Δ| keep run order
    with pytest.raises(ScenarioError):
        large_deviations([0.5], [0.2], labels=["a", "b"])


# ------------------------------------------------------------------- compare_modes


def test_compare_modes_two_modes_paired() -> None:
    values = {
        "adaptive": {"coverage": [0.4, 0.5, 0.45, 0.3], "energy_wh": [5.0, 6.0, 5.5, 5.0]},
        "fixed": {"coverage": [0.3, 0.35, 0.45, 0.4], "energy_wh": [4.0, 4.0, 4.5, 4.0]},
    }
    c = compare_modes(values, paired=True)
    cov = c.metrics["coverage"]
    mw = mann_whitney(values["adaptive"]["coverage"], values["fixed"]["coverage"])
    assert cov.test["U1"] == mw.U1 and cov.test["U"] == mw.U_min == cov.test["U_min"]
    assert cov.test["p"] == mw.p and cov.test["method"] == "asymptotic"
    assert cov.test["cliffs_delta"] == pytest.approx(2 * cov.test["a12"] - 1)
    assert cov.paired is not None
    assert (cov.paired.record.wins, cov.paired.record.losses, cov.paired.record.ties) == (2, 1, 1)
    assert cov.delta_mean == pytest.approx(0.4125 - 0.375)
    assert cov.delta_rel_pct == pytest.approx(100 * 0.0375 / 0.375)  # the paper's "+15.0 %"
    assert cov.kruskal is None and cov.pairs is None
    assert c.metrics["energy_wh"].test["a12"] == 1.0
    js = c.to_json()
    assert set(js["metrics"]["coverage"]["test"]) == {
        "U", "U1", "U_min", "p", "method", "a12", "cliffs_delta"
    }  # fmt: skip
    assert js["modes"] == ["adaptive", "fixed"]


def test_compare_modes_three_modes_adds_kruskal_and_holm() -> None:
    rng = np.random.default_rng(3)
    values = {m: {"coverage": rng.uniform(lo, lo + 0.2, 12)} for m, lo in
              [("adaptive", 0.3), ("fixed", 0.2), ("random", 0.1)]}  # fmt: skip
    c = compare_modes(values, paired=False).metrics["coverage"]
    assert c.paired is None
    assert c.kruskal is not None and c.kruskal.df == 2
    assert c.pairs is not None and len(c.pairs) == 3
    assert [p.p_holm for p in c.pairs] == pytest.approx(holm([p.p for p in c.pairs]))


def test_compare_modes_rejects_mismatch() -> None:
    with pytest.raises(ScenarioError):
        compare_modes({"a": {"x": [1.0]}}, paired=False)
    with pytest.raises(ScenarioError):
        compare_modes({"a": {"x": [1.0]}, "b": {"y": [1.0]}}, paired=False)
    with pytest.raises(ScenarioError):
        compare_modes({"a": {"x": [1.0, 2.0]}, "b": {"x": [1.0]}}, paired=True)
