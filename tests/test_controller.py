"""Adaptive parameter controller: Table 3 rules, bounded composition, eq. (4), smoothing."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chaoswarm.algorithm.controller import (
    CONVERGED_GAP_FRAC,
    FIELD_NAMES,
    RULES,
    SETTLED_GAP_FRAC,
    AdaptiveController,
    FixedController,
    cycles_to_converge,
    make_controller,
)
from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import BASELINE, BOUNDS_BY_SYMBOL, LOWER, SYMBOLS, UPPER, Params
from chaoswarm.algorithm.terrain_profile import DynamicProfile, StaticProfile, TerritoryProfile
from chaoswarm.core.errors import ScenarioError, SimulationFailure

# A profile on which no rule fires: convex, obstacle-free, wide, compact, nothing scanned.
NEUTRAL = {
    "kappa": 0.1,
    "rho_o": 0.0,
    "gamma": 1.0,
    "delta": 1.0,
    "phi": 0.0,
    "rho_r": 0.0,
    "C_u": 0,
    "beta": 0.0,
}


def profile(**over: float) -> TerritoryProfile:
    m = {**NEUTRAL, **over}
    return TerritoryProfile(
        StaticProfile(
            kappa=m["kappa"], rho_o=m["rho_o"], gamma=m["gamma"], delta=m["delta"], Q=0.8
        ),
        DynamicProfile(phi=m["phi"], rho_r=m["rho_r"], C_u=m["C_u"], beta=m["beta"]),
    )


ALL_FIRE = profile(kappa=0.5, rho_o=0.2, gamma=0.2, delta=0.5, phi=0.8, rho_r=0.5, C_u=5, beta=0.9)

# Table 3 transcribed from the paper (directions only), independent of the code's table:
# rule -> (metric, value just on the firing side, threshold value that must not fire,
#          {paper symbol: +1 for ↑, -1 for ↓}).
TABLE3 = {
    1: ("kappa", 0.31, 0.3, {"b": +1, "xi": +1, "tau": -1}),
    2: ("rho_o", 0.11, 0.1, {"z": +1, "dt_c": -1, "n_d": +1}),
    3: ("gamma", 0.49, 0.5, {"xi": -1, "s_max": -1}),
    4: ("phi", 0.71, 0.7, {"T_v": -1, "b": +1}),
    5: ("C_u", 4, 3, {"t_r": -1}),
    6: ("rho_r", 0.26, 0.25, {"b": +1, "t_r": -1, "T_v": -1}),
    7: ("beta", 0.61, 0.6, {"s_max": +1, "xi": -1, "t_r": -1}),
    8: ("delta", 0.69, 0.7, {"psi_max": +1, "n_d": +1}),
    9: ("phi", 0.51, 0.5, {"tau": +1}),
}


def test_neutral_profile_fires_nothing_and_targets_baseline() -> None:
    tgt = AdaptiveController().target(profile())
    assert tgt.fired == ()
    assert tgt.theta == BASELINE
    assert tgt.limited == ()


@pytest.mark.parametrize("number", sorted(TABLE3))
def test_each_rule_fires_on_its_condition_and_not_off_it(number: int) -> None:
    metric, on_value, off_value, directions = TABLE3[number]
    ctl = AdaptiveController()
    on = ctl.target(profile(**{metric: on_value}))
    off = ctl.target(profile(**{metric: off_value}))
    far = ctl.target(profile(**{metric: NEUTRAL[metric]}))
    assert number in on.fired
    assert number not in off.fired  # strict inequality: the threshold itself does not fire
    assert number not in far.fired
    # Rule 4 (φ > 0.7) cannot be isolated from Rule 9 (φ > 0.5): compare with φ = 0.7,
    # where Rule 9 fires too, so the difference is Rule 4 alone.
    assert set(on.fired) - set(off.fired) == {number}
    for sym, name in SYMBOLS.items():
        got, ref = getattr(on.theta, name), getattr(off.theta, name)
        expected = directions.get(sym, 0)
        if expected > 0:
            assert got > ref, f"rule {number} must raise {sym}"
        elif expected < 0:
            assert got < ref, f"rule {number} must lower {sym}"
        else:
            assert got == ref, f"rule {number} must not touch {sym}"


def test_code_table_matches_paper_directions_and_magnitude_claims() -> None:
    assert [r.number for r in RULES] == list(range(1, 10))
    cap = AdaptiveController().caps
    for rule in RULES:
        directions = TABLE3[rule.number][3]
        assert {SYMBOLS[s] for s in directions} == set(rule.deltas)
        for sym, sign in directions.items():
            name = SYMBOLS[sym]
            value = rule.deltas[name]
            assert math.copysign(1.0, value) == sign
            i = FIELD_NAMES.index(name)
            frac = abs(value) / (UPPER[i] - LOWER[i])
            assert 0.10 - 1e-12 <= frac <= 0.30 + 1e-12, (rule.number, sym, frac)
            assert abs(value) <= cap[name]  # a single rule is never truncated by the cap


def test_rule1_does_not_lower_tau_after_phi_07_and_rule9_raises_it() -> None:
    ctl = AdaptiveController()
    concave_late = ctl.target(profile(kappa=0.5, phi=0.8))
    convex_late = ctl.target(profile(kappa=0.1, phi=0.8))
    assert 1 in concave_late.fired and 9 in concave_late.fired
    assert "tau" not in concave_late.deltas[1]
    assert concave_late.theta.tau == convex_late.theta.tau  # Rule 1 contributes nothing to τ
    assert concave_late.theta.tau > BASELINE.tau  # Rule 9 raises it
    # Up to φ = 0.7 inclusive Rule 1 still lowers τ (on top of Rule 9 once φ > 0.5).
    for phi in (0.0, 0.6, 0.7):
        with_r1 = ctl.target(profile(kappa=0.5, phi=phi)).theta.tau
        without = ctl.target(profile(kappa=0.1, phi=phi)).theta.tau
        assert with_r1 < without


@pytest.mark.parametrize("t_r0_s", [5.0, 6.0, 10.0, 15.0])
def test_eq4_cap_holds_when_rules_5_6_7_fire(t_r0_s: float) -> None:
    baseline = replace(BASELINE, t_r_s=t_r0_s)
    ctl = AdaptiveController(baseline)
    tgt = ctl.target(profile(C_u=5, rho_r=0.5, beta=0.9))
    assert {5, 6, 7} <= set(tgt.fired)
    assert tgt.raw_delta["t_r_s"] < -3.0  # the three reductions together exceed the cap
    assert tgt.theta.t_r_s >= t_r0_s - 3.0
    assert tgt.theta.t_r_s == max(t_r0_s - 3.0, BOUNDS_BY_SYMBOL["t_r"][0])
    stages = {stage for name, stage in tgt.limited if name == "t_r_s"}
    # −4.0 s exceeds the 30 % cap (3.75 s) and eq. (4) (3.0 s); with Table 1's 5 s the eq. (4)
    # floor (2 s) lies below Table 2's 2.5 s, so the clamp binds as well.
    assert stages == {"composition", "eq4"} | ({"table2"} if t_r0_s - 3.0 < 2.5 else set())
    # The applied θ never crosses the floor on the way either.
    for k in range(8):
        assert ctl.update(5.0 * (k + 1), profile(C_u=5, rho_r=0.5, beta=0.9)).t_r_s >= t_r0_s - 3.0


def test_eq4_cap_is_configurable() -> None:
    baseline = replace(BASELINE, t_r_s=10.0)
    tgt = AdaptiveController(baseline, t_r_cap_s=1.0).target(profile(C_u=5, rho_r=0.5, beta=0.9))
    assert tgt.theta.t_r_s == 9.0


def test_all_rules_firing_is_bounded_and_integral() -> None:
    ctl = AdaptiveController()
    tgt = ctl.target(ALL_FIRE)
    assert tgt.fired == tuple(range(1, 10))
    theta = tgt.theta.as_array()
    theta0 = BASELINE.as_array()
    cap = np.array([ctl.caps[n] for n in FIELD_NAMES])
    assert np.all(np.abs(theta - theta0) <= cap + 1e-12)
    # b: +0.8 +0.6 +0.6 = +2.0 exceeds 30 % of 4.5 = 1.35, so the composition cap binds.
    assert tgt.theta.b == pytest.approx(BASELINE.b + 0.3 * 4.5)
    # n_d: +4 +3 = +7 capped at +4.5 -> 14.5, then rounded inside the cap window -> 14.
    assert tgt.theta.n_d == 14.0
    assert tgt.theta.z_cells == 5.0


def _baselines() -> st.SearchStrategy[Params]:
    per_symbol = {
        SYMBOLS[sym]: st.floats(lo, hi, allow_nan=False)
        for sym, (lo, hi) in BOUNDS_BY_SYMBOL.items()
    }

    def build(values: dict[str, float]) -> Params:
        return Params(**{**values, "psi_max_rad": math.radians(values["psi_max_rad"])})

    return st.fixed_dictionaries(per_symbol).map(build)


_extreme = st.floats(allow_nan=False, allow_infinity=True) | st.sampled_from(
    [0.0, 0.1, 0.25, 0.3, 0.5, 0.6, 0.7, 1.0, -1.0, 1e300]
)
_profiles = st.builds(
    lambda v, c: profile(
        **dict(zip(["kappa", "rho_o", "gamma", "delta", "phi", "rho_r", "beta"], v, strict=True)),
        C_u=c,
    ),
    st.lists(_extreme, min_size=7, max_size=7),
    st.integers(min_value=-10, max_value=10**9),
)


def _assert_invariants(theta: Params, ctl: AdaptiveController) -> None:
    a = theta.as_array()
    assert np.all(np.isfinite(a))
    assert np.all(a >= LOWER) and np.all(a <= UPPER), theta
    assert theta.t_r_s >= ctl.baseline.t_r_s - ctl.t_r_cap_s


@settings(max_examples=60, deadline=None)
@given(baseline=_baselines(), profiles=st.lists(_profiles, min_size=1, max_size=5))
def test_bounds_and_cap_hold_under_random_profiles(baseline: Params, profiles: list) -> None:
    ctl = AdaptiveController(baseline)
    theta0 = baseline.as_array()
    cap = np.array([ctl.caps[n] for n in FIELD_NAMES])
    for k, prof in enumerate(profiles):
        tgt = ctl.target(prof)
        _assert_invariants(tgt.theta, ctl)
        assert np.all(np.abs(tgt.theta.as_array() - theta0) <= cap + 1e-9)
        for name in ("n_d", "z_cells"):
            if name in tgt.raw_delta:
                assert float(getattr(tgt.theta, name)).is_integer()
            else:
                assert getattr(tgt.theta, name) == getattr(baseline, name)
        _assert_invariants(ctl.update(5.0 * (k + 1), prof), ctl)


def _gap_fractions(ctl: AdaptiveController, target: Params, n_cycles: int) -> list[float]:
    """Largest remaining-gap fraction |θ* − θ| / |θ* − θ₀| over the parameters, per cycle."""
    theta0 = BASELINE.as_array()
    initial = np.abs(target.as_array() - theta0)
    moved = initial > 0
    out = []
    for k in range(n_cycles):
        theta = ctl.update(5.0 * (k + 1), ALL_FIRE).as_array()
        out.append(float(np.max(np.abs(target.as_array() - theta)[moved] / initial[moved])))
    return out


def test_interpolation_converges_in_three_to_four_cycles_not_two() -> None:
    ctl = AdaptiveController()
    target = ctl.target(ALL_FIRE).theta
    fracs = _gap_fractions(ctl, target, 4)
    assert fracs == pytest.approx([0.65, 0.65**2, 0.65**3, 0.65**4])
    assert fracs[1] > CONVERGED_GAP_FRAC  # 2 cycles: not converged
    assert SETTLED_GAP_FRAC < fracs[2] <= CONVERGED_GAP_FRAC  # 3 cycles: converged
    assert fracs[3] <= SETTLED_GAP_FRAC  # 4 cycles: settled
    assert cycles_to_converge(0.35, CONVERGED_GAP_FRAC) == 3
    assert cycles_to_converge(0.35, SETTLED_GAP_FRAC) == 4


def test_slower_alpha_does_not_converge_in_three() -> None:
    ctl = AdaptiveController(alpha=0.2)
    fracs = _gap_fractions(ctl, ctl.target(ALL_FIRE).theta, 3)
    assert fracs[2] > CONVERGED_GAP_FRAC


def test_alpha_one_jumps_to_target() -> None:
    ctl = AdaptiveController(alpha=1.0)
    assert ctl.update(5.0, ALL_FIRE) == ctl.target(ALL_FIRE).theta


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.01, float("nan"), float("inf"), True, "0.35"])
def test_alpha_is_validated(alpha: object) -> None:
    with pytest.raises(ScenarioError) as err:
        AdaptiveController(alpha=alpha)  # type: ignore[arg-type]
    assert err.value.key == "controller.alpha"


@pytest.mark.parametrize(
    ("build", "key"),
    [
        (lambda: AdaptiveController(replace(BASELINE, t_r_s=20.0)), "controller.baseline.t_r"),
        (lambda: FixedController(replace(BASELINE, b=0.1)), "controller.baseline.b"),
        (lambda: AdaptiveController(t_r_cap_s=-1.0), "controller.t_r_cap_s"),
        (lambda: AdaptiveController(max_shift_frac=0.0), "controller.max_shift_frac"),
        (lambda: AdaptiveController(rules=(RULES[0], RULES[0])), "controller.rules"),
        (lambda: make_controller("sometimes"), "mission.mode"),
    ],
)
def test_other_configuration_is_validated(build, key: str) -> None:
    with pytest.raises(ScenarioError) as err:
        build()
    assert err.value.key == key


def test_nan_profile_is_a_simulation_failure() -> None:
    with pytest.raises(SimulationFailure, match="phi"):
        AdaptiveController().target(profile(phi=float("nan")))


def test_target_is_pure_and_no_rule_keeps_a_non_integral_baseline() -> None:
    baseline = replace(BASELINE, z_cells=3.4)
    ctl = AdaptiveController(baseline)
    assert ctl.target(profile()).theta == baseline
    ctl.target(ALL_FIRE)
    assert ctl.current == baseline and len(ctl.history) == 1 and ctl.firings == []


@settings(max_examples=25, deadline=None)
@given(profiles=st.lists(_profiles, min_size=1, max_size=6))
def test_fixed_controller_never_changes_theta(profiles: list) -> None:
    ctl = make_controller("fixed", alpha=0.9)
    assert isinstance(ctl, FixedController) and ctl.mode is Mode.FIXED
    for k, prof in enumerate(profiles):
        assert ctl.update(5.0 * k, prof) == BASELINE
        assert ctl.target(prof).theta == BASELINE and ctl.target(prof).fired == ()
    assert ctl.current == BASELINE
    assert ctl.firings == []
    assert [p for _, p in ctl.history] == [BASELINE] * (len(profiles) + 1)


@pytest.mark.parametrize(
    "mode", ["lawnmower", "lawnmower_static", "random", "random_search", "levy", "frontier"]
)
def test_baseline_modes_fly_a_fixed_theta(mode: str) -> None:
    ctl = make_controller(mode, alpha=0.9, t0_s=2.0)
    assert isinstance(ctl, FixedController) and ctl.history == [(2.0, BASELINE)]
    assert isinstance(make_controller(Mode.ADAPTIVE, alpha=0.9), AdaptiveController)


def test_history_and_firings_are_recorded() -> None:
    ctl = make_controller(Mode.ADAPTIVE)
    assert ctl.history == [(0.0, BASELINE)]
    ctl.update(5.0, profile(kappa=0.5))
    ctl.update(10.0, profile(C_u=7, phi=0.6))
    ctl.update(15.0, profile())
    assert [t for t, _ in ctl.history] == [0.0, 5.0, 10.0, 15.0]
    assert ctl.history[-1][1] == ctl.current
    assert [(f.t_s, f.rule) for f in ctl.firings] == [(5.0, 1), (10.0, 5), (10.0, 9)]
    assert ctl.firings[0].name == "concave pockets"
    assert ctl.firings[0].deltas == dict(RULES[0].deltas)
    # θ keeps relaxing toward θ₀ once nothing fires: b went up at 5 s, comes down at 15 s.
    assert ctl.history[1][1].b > ctl.history[3][1].b > BASELINE.b
    with pytest.raises(ValueError, match="before the last record"):
        ctl.update(12.0, profile())


def test_to_json_is_serialisable_with_degrees() -> None:
    ctl = AdaptiveController()
    ctl.update(5.0, profile(delta=0.5))
    doc = json.loads(json.dumps(ctl.to_json()))
    assert doc["mode"] == "adaptive"
    assert doc["trajectory"][0] == {"t_s": 0.0, "theta": BASELINE.to_json()}
    assert doc["trajectory"][0]["theta"]["psi_max"] == pytest.approx(10.0)
    assert doc["targets"][0]["theta"]["psi_max"] == pytest.approx(15.0)
    assert doc["firings"] == [
        {
            "t_s": 5.0,
            "rule": 8,
            "name": "sparse envelope",
            "deltas": {"psi_max": pytest.approx(5.0), "n_d": 3.0},
        }
    ]
    assert doc["trajectory"][1]["theta"]["psi_max"] == pytest.approx(10.0 + 0.35 * 5.0)
    fixed = json.loads(json.dumps(FixedController().to_json()))
    assert fixed["mode"] == "fixed" and fixed["firings"] == []
