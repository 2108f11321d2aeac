"""tune-rules objectives time_to_90 and pod: values, censoring, refusals, one CLI run each."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from strip_maps import strip_map

from chaoswarm.algorithm.rules import default_rules
from chaoswarm.app.cli import main
from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.executor import ResultStore, fingerprint_of
from chaoswarm.evaluation.judge import judge
from chaoswarm.evaluation.objectives import mission_row, objective, pod_at
from chaoswarm.evaluation.tune import Tuner, _objective_value
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario

TARGETS = '[targets]\ncount = 5\nplacement = "uniform"\ndetection = "definite"'


def _map(tmp_path: Path, k: int, *, duration=100.0, stop="stop_at_coverage = 0.95", people=True):
    mission = f"duration_s = {duration}\ntick_s = 0.5\n{stop}"
    return strip_map(tmp_path, "w", k, mission, TARGETS if people else "")


def _row(key: str, **kw) -> dict:
    return {"key": key, "status": "ok", "horizon_s": 600.0, **kw}


# --- values on hand-made rows -------------------------------------------------------------


def test_time_to_90_is_censored_at_the_horizon_and_oriented_fixed_minus_adaptive():
    t90 = objective("time_to_90")
    assert t90.value(_row("a", time_to_90_s=150.0)) == 150.0
    assert t90.value(_row("a", time_to_90_s=None)) == 600.0  # never reached: the horizon
    assert t90.diff(150.0, 600.0) == 450.0  # adaptive 450 s faster: positive
    # Two pairs: adaptive 100 s vs fixed 200 s (+100), adaptive censored vs fixed 300 s (-300).
    rows = [
        _row("rules=x/mode=adaptive/map=m/trial=0", time_to_90_s=100.0),
        _row("rules=x/mode=adaptive/map=m/trial=1", time_to_90_s=None),
    ]
    fixed = {"map=m/trial=0": 200.0, "map=m/trial=1": 300.0}
    assert _objective_value(rows, fixed, t90) == pytest.approx(-100.0)
    assert _objective_value([{**rows[0], "status": "failed"}], fixed, t90) is None


def test_pod_is_found_over_placed_in_percentage_points():
    pod = objective("pod")
    assert pod.value(_row("a", targets_found=15, targets_total=20)) == 0.75
    rows = [
        _row("rules=x/mode=adaptive/map=m/trial=0", targets_found=16, targets_total=20),
        _row("rules=x/mode=adaptive/map=m/trial=1", targets_found=10, targets_total=20),
    ]
    fixed = {"map=m/trial=0": 0.75, "map=m/trial=1": 0.60}
    # (0.80 - 0.75 + 0.50 - 0.60) / 2 = -0.025 -> -2.5 pp
    assert _objective_value(rows, fixed, pod) == pytest.approx(-2.5)
    assert pod_at(0.25).value(_row("a", **{"pod_at_0.25": 0.4})) == 0.4
    with pytest.raises(ScenarioError) as e:
        pod.value(_row("old", true_coverage=0.5))  # a row of before the objectives
    assert e.value.key == "mission row"


def test_judge_of_a_time_is_fixed_minus_adaptive_in_seconds_and_a12_flips():
    pairs = {"m": [(100.0, 200.0), (120.0, 220.0), (130.0, 230.0)]}
    j = judge(pairs, scale=1.0, higher_is_better=False)
    assert j.maps[0].delta_pp == pytest.approx(100.0)  # adaptive 100 s faster
    assert j.maps[0].a12 == 1.0  # every adaptive time below every fixed one
    assert j.maps[0].adaptive_mean == pytest.approx(350.0 / 3)  # the means stay in seconds
    up = judge(pairs, scale=1.0)
    assert up.maps[0].delta_pp == pytest.approx(-100.0) and up.maps[0].a12 == 0.0


def test_mission_row_matches_the_mission_result(tmp_path):
    sc = load_scenario(_map(tmp_path, 1, duration=120.0, stop=""))
    r = run_mission(sc, seed=3)
    row = mission_row(r, sc.mission.duration_s)
    assert row["time_to_90_s"] == r.extra["time_to_coverage_s"]["0.9"]
    assert row["targets_total"] == 5 and row["targets_found"] == r.extra["targets_found"]
    pod = np.asarray(r.series["pod"])
    assert r.time_s[24] == 12.0 and row["pod_at_0.1"] == pod[24]  # 0.1 × 120 s = tick 24
    assert row["pod_at_0.5"] == pod[120] and row["horizon_s"] == 120.0
    # A mission that stops early keeps its last POD at the later times.
    sc2 = load_scenario(_map(tmp_path, 2, duration=600.0))
    r2 = run_mission(sc2, seed=3)
    assert r2.duration_s < 300.0  # the 95 % stop came first
    assert mission_row(r2, 600.0)["pod_at_0.5"] == r2.series["pod"][-1]


# --- refusals -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "kw", "key", "needle"),
    [
        ("pod", {"people": False}, "targets.count", "count > 0"),
        ("time_to_90", {"stop": "stop_at_coverage = 0.8"}, "mission.stop_at_coverage", ">= 0.9"),
        # 1 drone, 12 m/s, strip 20 m + a 10 m cell: 360 m²/s; 80 free cells of 100 m²;
        # start disc π·20² = 1256.6 m²: (0.9·8000 − 1256.6) / 360 = 16.5 s.
        ("time_to_90", {"duration": 10.0}, "mission.duration_s", ">= 17 s"),
    ],
)
def test_a_map_that_cannot_give_the_objective_is_refused(tmp_path, name, kw, key, needle):
    f = _map(tmp_path, 0, **kw)
    with pytest.raises(ScenarioError) as e:
        Tuner([load_scenario(f)], tmp_path / "out", objective=name)
    assert e.value.key == key and needle in str(e.value) and f in str(e.value)
    Tuner([load_scenario(_map(tmp_path, 0, duration=20.0))], tmp_path / "o", objective=name)


def test_cli_refuses_a_bad_heldout_map_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    bad = _map(tmp_path, 2, people=False)
    argv = ["tune-rules", _map(tmp_path, 1), "--budget", "1", "--objective", "pod",
            "--heldout", bad, "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "targets.count = 0" in err and bad in err
    assert not out.exists()


# --- end to end ---------------------------------------------------------------------------


def _tune(tmp_path, out, objective_name, capsys):
    argv = ["tune-rules", _map(tmp_path, 1), _map(tmp_path, 2), "--budget", "2",
            "--trials-per-map", "2", "--heldout", _map(tmp_path, 3), "--heldout-trials", "2",
            "--objective", objective_name, "--jobs", "1", "--no-plots", "--out", str(out),
            "--json"]  # fmt: skip
    code = main(argv)
    return code, capsys.readouterr()


def _store_rows(out: Path) -> dict[str, dict]:
    store = ResultStore(out / "runs", fingerprint_of({"kind": "tune-rules-runs", "plant": "grid"}))
    return {r["key"]: r for r in store.rows()}


@pytest.mark.parametrize("name", ["time_to_90", "pod"])
def test_tune_rules_end_to_end(tmp_path, capsys, name):
    out = tmp_path / name
    code, cap = _tune(tmp_path, out, name, capsys)
    assert code == 0, cap.err
    res = json.loads(cap.out)
    assert res["objective"] == name and res["unit"] == ("s" if name == "time_to_90" else "pp")
    assert set(res["heldout"]) >= {"delta_pp", "p", "a12"} and res["trials"] == 2
    # The default table's training verdict, recomputed by hand from the stored rows.
    rows = _store_rows(out)
    fp = default_rules().fingerprint()[:16]
    diffs, censored = [], 0
    for k in (1, 2):
        mk = load_scenario(_map(tmp_path, k)).fingerprint()[:16]
        for i in range(2):
            a = rows[f"rules={fp}/mode=adaptive/map={mk}/trial={i}"]
            f = rows[f"fixed/mode=fixed/map={mk}/trial={i}"]
            if name == "time_to_90":
                t_a = a["horizon_s"] if a["time_to_90_s"] is None else a["time_to_90_s"]
                t_f = f["horizon_s"] if f["time_to_90_s"] is None else f["time_to_90_s"]
                diffs.append(t_f - t_a)
                censored += (a["time_to_90_s"] is None) + (f["time_to_90_s"] is None)
            else:
                diffs.append(100.0 * (a["targets_found"] - f["targets_found"]) / 5)
    assert res["default"]["train"]["delta_pp"] == pytest.approx(np.mean(diffs))
    if name == "time_to_90":
        assert 0 < censored < 8  # the censoring rule is exercised, and so are reached times
    report = (out / "report.md").read_text(encoding="utf-8")
    assert f"Objective `{name}`" in report
    # Resume with another objective: refused, one line, naming the objective.
    other = "pod" if name == "time_to_90" else "time_to_90"
    code, cap = _tune(tmp_path, out, other, capsys)
    assert code == 2 and "objective" in cap.err and cap.err.count("\n") == 1
