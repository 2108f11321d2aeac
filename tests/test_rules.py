"""Rules as data (issue #14 item 1): the rules file, its checks and the scenario's [controller] rules."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from chaoswarm.algorithm.controller import RULES, AdaptiveController
from chaoswarm.algorithm.rules import (
    DEFAULT_THRESHOLDS,
    PAPER_TABLE,
    RuleSet,
    default_rules,
    direction,
    load_rules,
    rules_from_dict,
)
from chaoswarm.core.errors import ScenarioError
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def _raw() -> dict:
    return tomllib.loads(default_rules().to_toml())


def test_default_file_is_todays_table() -> None:
    # Values transcribed from the table as it was in code before it became data.
    rs = default_rules()
    assert (rs.alpha, rs.adapt_period_s, rs.t_r_cap_s, rs.max_shift_frac) == (0.35, 5.0, 3.0, 0.30)
    assert RULES is rs.rules
    by = {r.number: r for r in rs.rules}
    assert [r.number for r in rs.rules] == list(range(1, 10))
    assert dict(by[1].deltas) == {"b": 0.8, "xi": 0.3, "tau": -0.08}
    assert str(by[1].only_if["tau"]) == "phi <= 0.7"
    assert dict(by[8].deltas) == {"psi_max_rad": math.radians(5.0), "n_d": 3.0}
    assert str(by[5].condition) == "C_u > 3"
    assert DEFAULT_THRESHOLDS == {
        1: 0.3,
        2: 0.1,
        3: 0.5,
        4: 0.7,
        5: 3,
        6: 0.25,
        7: 0.6,
        8: 0.7,
        9: 0.5,
    }


def test_every_default_delta_has_the_papers_sign() -> None:
    for r in default_rules().rules:
        assert set(r.deltas) == set(PAPER_TABLE[r.number][2])
        for name, v in r.deltas.items():
            assert math.copysign(1, v) == direction(r.number, name)
    assert direction(3, "xi") == -1 and direction(3, "s_max") == -1 and direction(8, "psi_max") == 1
    with pytest.raises(KeyError):
        direction(3, "b")


def test_toml_round_trip_json_fingerprint_and_pickle(tmp_path: Path) -> None:
    rs = default_rules()
    p = tmp_path / "r.toml"
    p.write_text(rs.to_toml(), encoding="utf-8")
    back = load_rules(p)
    assert back == rs and back.fingerprint() == rs.fingerprint()
    assert pickle.loads(pickle.dumps(rs)) == rs
    moved = rules_from_dict({**_raw(), "alpha": 0.36})
    assert moved.fingerprint() != rs.fingerprint()
    raw = _raw()
    raw["rule"][2]["condition"]["threshold"] = 0.5 + 1e-12  # a tiny change is seen
    assert rules_from_dict(raw).fingerprint() != rs.fingerprint()
    assert rs.to_json()["rule"][0]["only_if"] == {
        "tau": {"metric": "phi", "op": "<=", "threshold": 0.7}
    }


def _bad(mutate) -> ScenarioError:
    raw = _raw()
    mutate(raw)
    with pytest.raises(ScenarioError) as err:
        rules_from_dict(raw, source="rules.toml")
    return err.value


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (
            lambda r: r["rule"][2]["deltas"].update(xi=0.5),
            "rules.toml: rule[2].deltas.xi = 0.5: expected a negative number "
            "(Table 3's direction for Rule 3)",
        ),
        (
            lambda r: r["rule"][0]["deltas"].update(b=0.0),
            "rules.toml: rule[0].deltas.b = 0.0: expected a positive number "
            "(Table 3's direction for Rule 1)",
        ),
        (
            lambda r: r["rule"][2]["deltas"].update(b=0.5),
            "rules.toml: rule[2].deltas.b = 0.5: expected a parameter Rule 3 adjusts "
            "(one of xi, s_max)",
        ),
        (
            lambda r: r["rule"][1]["condition"].update(threshold=math.inf),
            "rules.toml: rule[1].condition.threshold = inf: expected a finite number",
        ),
        (
            lambda r: r["rule"][1]["condition"].update(metric="kapa"),
            "rules.toml: rule[1].condition.metric = 'kapa': expected one of kappa, rho_o, "
            "gamma, delta, phi, rho_r, C_u, beta",
        ),
        (
            lambda r: r["rule"][1]["condition"].update(metric="kappa"),
            "rules.toml: rule[1].condition = 'kappa >': expected rho_o > "
            "(Table 3's condition for Rule 2)",
        ),
        (
            lambda r: r["rule"][1].update(colour="red"),
            "rules.toml: rule[1].colour = 'red': expected a known key "
            "(one of number, name, condition, deltas, only_if)",
        ),
        (lambda r: r.update(beta=1), "rules.toml: beta = 1: expected a known key"),
        (lambda r: r.pop("alpha"), "rules.toml: alpha = None: expected a value (required)"),
        (lambda r: r.update(alpha=0.0), "rules.toml: alpha = 0.0: expected a number in (0, 1]"),
        (
            lambda r: r.update(adapt_period_s=-5),
            "rules.toml: adapt_period_s = -5: expected a number in (0,",
        ),
        (
            lambda r: r["rule"].__setitem__(3, dict(r["rule"][2])),
            "rules.toml: rule[3].number = 3: expected a rule number not used before",
        ),
        (
            lambda r: r["rule"][0].update(number=10),
            "rules.toml: rule[0].number = 10: expected a rule number of Table 3 (1 to 9)",
        ),
        (
            lambda r: r["rule"][6]["deltas"].update(s_max=100.0),
            "rules.toml: rule[6].deltas.s_max = 100.0: expected a magnitude of at most 70",
        ),
        (
            lambda r: r["rule"][0]["only_if"].update(
                b={"metric": "phi", "op": "<", "threshold": 1}
            ),
            None,  # accepted: a guard on another adjusted parameter
        ),
    ],
)
def test_bad_rules_give_one_line_with_file_and_key(mutate, message) -> None:
    if message is None:
        raw = _raw()
        mutate(raw)
        assert "b" in rules_from_dict(raw).rules[0].only_if
        return
    e = _bad(mutate)
    assert str(e).startswith(message), str(e)
    assert "\n" not in str(e)


def test_a_subset_of_rules_and_deltas_is_allowed() -> None:
    raw = _raw()
    raw["rule"] = [raw["rule"][2]]
    raw["rule"][0]["deltas"] = {"xi": -0.1}
    rs = rules_from_dict(raw)
    assert [r.number for r in rs.rules] == [3] and dict(rs.rules[0].deltas) == {"xi": -0.1}


def test_controller_from_rule_set_uses_its_constants() -> None:
    rs = rules_from_dict({**_raw(), "alpha": 0.5, "t_r_cap_s": 1.0, "max_shift_frac": 0.1})
    ctl = AdaptiveController.from_rule_set(rs)
    assert (ctl.alpha, ctl.t_r_cap_s, ctl.max_shift_frac) == (0.5, 1.0, 0.1)
    assert ctl.rules == rs.rules


# --- the scenario's [controller] rules ----------------------------------------------------------


def _scenario_with(tmp_path: Path, controller: str, mission: str = "") -> Path:
    text = PAPER.read_text(encoding="utf-8")
    assert "[controller]" not in text
    text = text.replace("[mission]", "[mission]\n" + mission, 1) if mission else text
    p = tmp_path / "sc.toml"
    p.write_text(text + "\n[controller]\n" + controller + "\n", encoding="utf-8")
    return p


def test_scenario_defaults_to_the_shipped_rules() -> None:
    sc = load_scenario(PAPER)
    assert sc.controller.rules == default_rules()
    assert sc.to_json()["controller"]["rules"] == default_rules().to_json()


def test_scenario_names_a_rules_file_relative_to_itself(tmp_path: Path) -> None:
    raw = _raw()
    raw["rule"][2]["deltas"]["xi"] = -0.4
    raw["adapt_period_s"] = 2.5
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text(rules_from_dict(raw).to_toml(), encoding="utf-8")
    sc = load_scenario(_scenario_with(tmp_path, 'rules = "sub/mine.toml"'))
    assert sc.controller.rules.rules[2].deltas["xi"] == -0.4
    assert sc.mission.adapt_period_s == 2.5 == sc.controller.rules.adapt_period_s
    assert sc.fingerprint() != load_scenario(PAPER).fingerprint()
    assert pickle.loads(pickle.dumps(sc)) == sc


def test_a_bad_rules_file_names_that_file(tmp_path: Path) -> None:
    raw = _raw()
    raw["rule"][2]["deltas"]["xi"] = 0.5
    bad = tmp_path / "rules.toml"
    bad.write_text(rules_from_dict(_raw()).to_toml().replace("xi = -0.25", "xi = 0.5"), "utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(_scenario_with(tmp_path, 'rules = "rules.toml"'))
    assert str(err.value).startswith(f"{bad}: rule[2].deltas.xi = 0.5: expected a negative")
    with pytest.raises(ScenarioError, match="an existing rules file"):
        load_scenario(_scenario_with(tmp_path, 'rules = "nope.toml"'))


@pytest.mark.parametrize(
    ("controller", "mission", "key"),
    [
        ('rules = "r.toml"\nalpha = 0.5', "", "controller.alpha"),
        ('rules = "r.toml"\nt_r_cap_s = 1.0', "", "controller.t_r_cap_s"),
        ('rules = "r.toml"', "adapt_period_s = 2.0", "mission.adapt_period_s"),
    ],
)
def test_naming_a_rules_file_and_a_shorthand_is_an_error(tmp_path, controller, mission, key):
    (tmp_path / "r.toml").write_text(default_rules().to_toml(), encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(_scenario_with(tmp_path, controller, mission))
    assert err.value.key == key and "names a rule set" in str(err.value)


def test_a_shorthand_equal_to_the_files_value_is_no_conflict(tmp_path: Path) -> None:
    (tmp_path / "r.toml").write_text(default_rules().to_toml(), encoding="utf-8")
    sc = load_scenario(
        _scenario_with(tmp_path, 'rules = "r.toml"\nalpha = 0.35', "adapt_period_s = 5")
    )
    assert sc.controller.rules == default_rules()


def test_scenario_json_round_trips_with_inline_rules(tmp_path: Path) -> None:
    from chaoswarm.mission.scenario import scenario_from_dict

    raw = _raw()
    raw["rule"][2]["deltas"]["xi"] = -0.4
    raw["adapt_period_s"] = 2.5
    (tmp_path / "mine.toml").write_text(rules_from_dict(raw).to_toml(), encoding="utf-8")
    sc = load_scenario(_scenario_with(tmp_path, 'rules = "mine.toml"'))
    back = scenario_from_dict(sc.to_json())
    assert back == sc and back.fingerprint() == sc.fingerprint()
    doc = sc.to_json()
    doc["controller"]["rules"]["rule"][2]["deltas"]["xi"] = 0.5
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(doc)
    assert err.value.key == "controller.rules.rule[2].deltas.xi"


def test_shorthands_change_the_default_rule_set() -> None:
    sc = load_scenario(
        PAPER, {"controller.alpha": 0.5, "controller.t_r_cap_s": 2, "mission.adapt_period_s": 4.0}
    )
    rs = sc.controller.rules
    assert (rs.alpha, rs.t_r_cap_s, rs.adapt_period_s) == (0.5, 2.0, 4.0)
    assert rs.rules == default_rules().rules
    assert (sc.controller.alpha, sc.controller.t_r_cap_s) == (0.5, 2.0)


def test_with_rules_keeps_t_adapt_consistent() -> None:
    sc = load_scenario(PAPER)
    rs = replace(default_rules(), adapt_period_s=2.0)
    v = sc.with_rules(rs)
    assert v.mission.adapt_period_s == 2.0 and v.controller.rules is rs
    with pytest.raises(ScenarioError, match=r"mission\.adapt_period_s"):
        replace(sc, controller=replace(sc.controller, rules=rs))


def test_rules_change_what_a_mission_does() -> None:
    from chaoswarm.mission.loop import run_mission

    sc = load_scenario(PAPER, {"mission.duration_s": 20.0})
    base = run_mission(sc, mode="adaptive")
    quiet = sc.with_rules(replace(default_rules(), rules=()))
    r = run_mission(quiet, mode="adaptive")
    assert not [e for e in r.events if e.kind == "rule"]
    assert [e for e in base.events if e.kind == "rule"]
    assert all(row == r.theta_series[0] for row in [{**x, "t_s": 0.0} for x in r.theta_series])


def test_default_rules_ship_in_the_package() -> None:
    # The file is package data: importable from anywhere, not read from the source tree.
    code = "from chaoswarm.algorithm.rules import default_rules; print(len(default_rules().rules))"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd="/", capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "9"
    assert isinstance(default_rules(), RuleSet)


def test_cli_exits_2_with_one_line_on_a_bad_rules_file(tmp_path: Path, capsys) -> None:
    from chaoswarm.app.cli import main

    (tmp_path / "rules.toml").write_text(
        default_rules().to_toml().replace("xi = -0.25", "xi = 0.5"), encoding="utf-8"
    )
    out = tmp_path / "out"
    rc = main(["run", str(_scenario_with(tmp_path, 'rules = "rules.toml"')), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "rules.toml: rule[2].deltas.xi = 0.5: expected a negative number" in err[0]
    assert not out.exists()
