"""chaoswarm tune-rules: search space, resume after SIGKILL, judgement, bad input."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import optuna
import pytest
from strip_maps import strip_map

from chaoswarm.algorithm.params import BOUNDS_BY_SYMBOL
from chaoswarm.algorithm.rules import PAPER_TABLE, default_rules, direction, load_rules
from chaoswarm.app.cli import main
from chaoswarm.evaluation.judge import judge
from chaoswarm.evaluation.tune import (
    MAGNITUDE_FRAC,
    params_of,
    ruleset_from_params,
    space,
    suggest,
)

ROOT = Path(__file__).parents[1]


def _tiny(tmp_path: Path, k: int) -> str:
    return strip_map(tmp_path, "tiny", k, "duration_s = 3.0\ntick_s = 0.1")


# --- the search space ---------------------------------------------------------------------


def test_default_table_is_inside_the_space_and_round_trips():
    sp, p = space(), params_of(default_rules())
    assert set(sp) == set(p)
    for k, v in p.items():
        lo, hi = sp[k]
        assert lo <= v <= hi, k
    assert ruleset_from_params(p).to_json() == default_rules().to_json()


def test_every_sampled_table_keeps_the_paper_signs():
    sp = space()
    rng = np.random.default_rng(0)
    for _ in range(50):
        params = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in sp.items()}
        params["adapt_period_s"] = 0.5 * round(2 * params["adapt_period_s"])
        rs = suggest(optuna.trial.FixedTrial(params))
        assert sorted(r.number for r in rs.rules) == sorted(PAPER_TABLE)
        for r in rs.rules:
            metric, op, signs = PAPER_TABLE[r.number]
            assert (r.condition.metric, r.condition.op) == (metric, op)
            t0 = next(q for q in default_rules().rules if q.number == r.number).condition.threshold
            assert 0.7 * t0 - 1e-12 <= r.condition.threshold <= 1.3 * t0 + 1e-12
            for name, v in r.deltas.items():
                assert math.copysign(1, v) == direction(r.number, name) == signs[name]
        for sym_key, (lo, hi) in sp.items():
            if sym_key.startswith("r") and not sym_key.endswith("threshold"):
                sym = sym_key.split(".", 1)[1]
                rng_ = BOUNDS_BY_SYMBOL[sym][1] - BOUNDS_BY_SYMBOL[sym][0]
                assert (lo, hi) == pytest.approx(
                    (MAGNITUDE_FRAC[0] * rng_, MAGNITUDE_FRAC[1] * rng_)
                )


# --- judgement ----------------------------------------------------------------------------


def test_judgement_on_a_hand_checked_case():
    pairs = {
        "a": [(0.5, 0.4), (0.6, 0.4), (0.7, 0.4)],
        "b": [(0.3, 0.3), (0.2, 0.4), (0.4, 0.3)],
    }
    j = judge(pairs)
    a, b = j.maps
    assert a.delta_pp == pytest.approx(20.0)
    assert b.delta_pp == pytest.approx(-10.0 / 3.0)
    assert j.delta_pp == pytest.approx((20.0 - 10.0 / 3.0) / 2.0)
    # t-interval over the two maps: t(0.975, 1) = 12.706, s = |20 + 3.33| / √2.
    half = 12.7062047 * (abs(20.0 + 10.0 / 3.0) / math.sqrt(2)) / math.sqrt(2)
    assert (j.lo_pp, j.hi_pp) == pytest.approx((j.delta_pp - half, j.delta_pp + half), rel=1e-6)
    # Map a: U1 = 9 of 9, fixed tied three times: σ² = 9/12·(7 − 24/30) = 4.65,
    # z = (4.5 − 0.5)/√4.65 = 1.8549, p = 2(1 − Φ(z)) = 0.0636.
    assert a.p == pytest.approx(0.06361, abs=2e-4)
    assert a.a12 == 1.0
    assert b.a12 == pytest.approx(3.5 / 9.0)
    assert j.a12 == pytest.approx((1.0 + 3.5 / 9.0) / 2.0)
    # Holm over two maps: the smaller p doubles, the larger is at least that.
    assert a.p_holm == pytest.approx(min(1.0, 2 * a.p))
    assert b.p_holm == pytest.approx(max(a.p_holm, b.p))
    # Wilcoxon of two map deltas of opposite sign: exact two-sided p = 1.
    assert j.p == 1.0
    assert j.n_pairs == 6 and j.wins == 0 and j.losses == 0


# --- resume after SIGKILL -----------------------------------------------------------------


def _states(db: Path) -> dict[str, int]:
    if not db.exists():
        return {}
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.1)
        try:
            rows = con.execute("select state, count(*) from trials group by state").fetchall()
        finally:
            con.close()
    except sqlite3.Error:
        return {}
    return {str(s): int(n) for s, n in rows}


def _study(out: Path):
    return optuna.load_study(study_name="tune-rules", storage=f"sqlite:///{out / 'study.db'}")


def test_resume_after_sigkill_completes_exactly_the_budget(tmp_path):
    maps = [_tiny(tmp_path, 1), _tiny(tmp_path, 2)]
    out = tmp_path / "study"
    argv = [*maps, "--budget", "4", "--trials-per-map", "2", "--jobs", "1", "--out", str(out)]
    argv.append("--no-plots")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "chaoswarm", "tune-rules", *argv, "--json"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    db = out / "study.db"
    deadline = time.monotonic() + 60
    killed_running = False
    while time.monotonic() < deadline and proc.poll() is None:
        s = _states(db)
        if s.get("COMPLETE", 0) >= 2 and s.get("RUNNING", 0) >= 1:
            proc.send_signal(signal.SIGKILL)
            killed_running = True
            break
        time.sleep(0.005)
    proc.wait(timeout=30)
    assert killed_running, proc.stderr.read().decode() if proc.stderr else ""
    s = _states(db)
    assert s.get("RUNNING", 0) >= 1 and s.get("COMPLETE", 0) < 4

    assert main(["tune-rules", *argv, "--json"]) == 0
    study = _study(out)
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    failed = [t for t in study.trials if t.state.name == "FAIL"]
    assert len(done) == 4
    assert not [t for t in study.trials if t.state.name in ("RUNNING", "WAITING")]
    keys = [json.dumps(t.params, sort_keys=True) for t in done]
    assert len(set(keys)) == 4  # no trial repeated
    n_params = len(space())
    for t in failed:  # each killed trial that had its table ran once more with the same one
        if len(t.params) == n_params:
            assert keys.count(json.dumps(t.params, sort_keys=True)) == 1
        else:  # killed while drawing: no mission flew, nothing to finish
            assert not t.user_attrs.get("rules_fingerprint")
    assert sum(bool(t.user_attrs.get("default")) for t in done) == 1
    assert (
        load_rules(out / "rules.toml").fingerprint()
        == ruleset_from_params(max(done, key=lambda t: (t.value, -t.number)).params).fingerprint()
    )
    summary = json.loads((out / "summary.json").read_text())

    # Complete: a re-run adds nothing and gives the same answer.
    assert main(["tune-rules", *argv, "--json"]) == 0
    again = json.loads((out / "summary.json").read_text())
    assert again["added"] == 0 and again["trials"] == 4
    assert {k: v for k, v in again.items() if k != "added"} == {
        k: v for k, v in summary.items() if k != "added"
    }
    assert len(_study(out).trials) == len(study.trials)


def test_a_different_setup_in_the_same_folder_is_refused(tmp_path, capsys):
    maps = [_tiny(tmp_path, 1)]
    out = tmp_path / "s"
    base = [
        "tune-rules",
        *maps,
        "--budget",
        "1",
        "--trials-per-map",
        "1",
        "--no-plots",
        "--jobs",
        "1",
    ]
    assert main([*base, "--out", str(out), "--json"]) == 0
    out_json = json.loads(capsys.readouterr().out)
    assert set(out_json) >= {"best", "train", "heldout", "trials"}
    assert out_json["heldout"] is None and out_json["trials"] == 1
    assert set(out_json["train"]) >= {"delta_pp", "p", "a12"}
    assert main([*base[:-2], "--trials-per-map", "2", "--out", str(out)]) == 2
    assert "another set-up" in capsys.readouterr().err


# --- bad input ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--objective", "time_to_90"], "mission.duration_s = 3.0"),
        (["--objective", "pod"], "targets.count = 0"),
        (["--objective", "nope"], "--objective"),
        (["--budget", "0"], "--budget"),
        (["--mode", "fixed"], "--mode"),
        (["--heldout", "no/such.toml"], "no/such.toml"),
    ],
)
def test_bad_input_exits_2_one_line_nothing_written(tmp_path, capsys, extra, needle):
    out = tmp_path / "out"
    argv = ["tune-rules", _tiny(tmp_path, 1), "--budget", "2", "--out", str(out), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert not out.exists()


def test_missing_training_file(tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(["tune-rules", str(tmp_path / "gone.toml"), "--budget", "1", "--out", str(out)]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gone.toml" in err
    assert not out.exists()
