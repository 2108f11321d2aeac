"""Search-theory metrics in experiments and sweeps: columns, CIs with nulls counted, plots."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import pytest

import chaoswarm.evaluation.experiment as ex
import chaoswarm.evaluation.sweep as sw
from chaoswarm.evaluation.executor import Execution
from chaoswarm.mission.scenario import Mode, load_scenario

SQUARE = """
name = "sq"
seed = 4
[territory]
outer = [[0.0, 0.0], [300.0, 0.0], [300.0, 300.0], [0.0, 300.0]]
cell_size_m = 10.0
[mission]
duration_s = {duration}
tick_s = 0.5
[[fleet]]
model = "matrice300"
count = 3
cruise_speed_mps = 12.0
scan_width_m = 40.0
battery_wh = 593.0
[targets]
count = {count}
"""


def _scenario(tmp_path: Path, duration: float = 60.0, count: int = 400) -> Path:
    p = tmp_path / "sq.toml"
    p.write_text(SQUARE.format(duration=duration, count=count))
    return p


def _csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def test_search_summary_counts_nulls_and_uses_the_t_interval():
    rows = [{"time_to_coverage_90_s": None}, {"time_to_coverage_90_s": 10.0},
            {"time_to_coverage_90_s": 20.0}]  # fmt: skip
    d = ex.search_summary(rows, ["time_to_coverage_90_s"])
    # mean of the two that reached it; half-width t_{0.975, 1} · s / √2 = 12.706 · 7.071 / 1.414
    assert d["time_to_coverage_90_s_mean"] == 15.0
    assert d["time_to_coverage_90_s_reached"] == 2
    assert d["time_to_coverage_90_s_ci_hi"] - 15.0 == pytest.approx(12.7062 * 5.0, rel=1e-4)
    none = ex.search_summary([{"pod": None}], ["pod"])
    assert none["pod_mean"] is None and "pod_reached" not in none


def test_search_row_from_result_figures():
    extra = {
        "coverage_factor": 0.8,
        "time_to_coverage_s": {"0.5": 12.0, "0.8": None, "0.9": None, "0.95": None},
        "targets_total": 40,
        "targets_found": 10,
        "time_to_first_detection_s": 0.0,
        "mean_time_to_detection_s": 7.5,
    }
    row = ex.search_row(extra)
    assert row["pod"] == 0.25 and row["time_to_coverage_50_s"] == 12.0
    assert row["time_to_coverage_80_s"] is None and row["coverage_factor"] == 0.8


def test_experiment_aggregates_search_metrics(tmp_path: Path):
    sc = load_scenario(_scenario(tmp_path))
    out = tmp_path / "exp"
    rep = ex.run_experiment(
        sc,
        trials=3,
        modes=(Mode.LAWNMOWER, Mode.RANDOM),
        out_dir=out,
        execution=Execution(jobs=1),
        plots=True,
    )
    rows = _csv(out / "trials.csv")
    for r in rows:
        c, pod = float(r["coverage_factor"]), float(r["pod"])
        assert c > 0.0 and 0.0 <= pod <= 1.0
        assert int(r["targets_total"]) == 400 and int(r["targets_found"]) == round(400 * pod)
        assert r["time_to_coverage_95_s"] == ""  # 60 s on 9 ha: never reached, an empty cell
    for m in ("lawnmower", "random"):
        d = rep.per_mode[m]
        assert d["time_to_coverage_95_s_reached"] == 0 and d["time_to_coverage_95_s_mean"] is None
        reached = [r["time_to_coverage_50_s"] for r in rows if r["mode"] == m]
        assert d["time_to_coverage_50_s_reached"] == sum(v != "" for v in reached)
        vals = [float(r["pod"]) for r in rows if r["mode"] == m]
        assert d["pod_mean"] == pytest.approx(sum(vals) / 3)
        assert d["pod_ci_lo"] <= d["pod_mean"] <= d["pod_ci_hi"]
    js = json.loads((out / "summary.json").read_text())
    assert (
        js["modes"]["lawnmower"]["coverage_factor_mean"]
        == rep.per_mode["lawnmower"]["coverage_factor_mean"]
    )
    report = (out / "report.md").read_text()
    assert "## Search-theory metrics" in report and "(0/3)" in report
    for f in ("pod_vs_c.png", "time_to_coverage.png", "metrics_box.png"):
        assert (out / f).stat().st_size > 1000, f
    # whole-mission columns: 60 s never reaches the reserve, nobody goes home
    assert {r["mission_end"] for r in rows} == {"duration"}
    assert all(r["drones_returned"] == "0" and r["depleted_in_air"] == "0" for r in rows)
    for r in rows:  # energy left = the fleet's battery less what the drones used
        left = float(r["battery_wh"]) - float(r["energy_wh"])
        assert float(r["energy_left_wh"]) == pytest.approx(left, rel=1e-9)
    assert "How the missions ended" in report
    # POD(t) beside the coverage in coverage_series.csv, ending at each trial's POD
    series = _csv(out / "coverage_series.csv")
    for r in rows:
        mine = [s for s in series if s["trial"] == r["trial"] and s["mode"] == r["mode"]]
        assert len(mine) == 61 and float(mine[0]["pod"]) <= float(mine[-1]["pod"])
        assert float(mine[-1]["pod"]) == pytest.approx(float(r["pod"]), abs=1e-5)


def test_sweep_summarises_search_metrics_with_and_without_people(tmp_path: Path):
    _scenario(tmp_path, duration=20.0, count=200)
    spec_p = tmp_path / "sw.toml"
    spec_p.write_text(
        'base = "sq.toml"\ntrials = 2\nmodes = ["adaptive", "fixed"]\n'
        '[grid]\n"targets.count" = [0, 200]\n'
    )
    spec = sw.load_sweep(spec_p)
    res = sw.run_sweep(spec, out_dir=tmp_path / "o", execution=Execution(jobs=1), plots=True)
    runs = _csv(tmp_path / "o" / "runs.csv")
    assert {r["pod"] for r in runs if r["targets.count"] == "0"} == {""}
    assert all(r["pod"] != "" for r in runs if r["targets.count"] == "200")
    by = {(r["point"], r["mode"]): r for r in res.summary}
    for m in ("adaptive", "fixed"):
        assert by[(0, m)]["pod_mean"] is None and by[(1, m)]["pod_mean"] is not None
        # the swept count does not move the flight: C is the same at both points
        assert by[(0, m)]["coverage_factor_mean"] == by[(1, m)]["coverage_factor_mean"]
        assert by[(1, m)]["time_to_coverage_90_s_reached"] == 0
    summ = _csv(tmp_path / "o" / "summary.csv")
    assert "coverage_factor_ci_lo" in summ[0] and "pod_mean" in summ[0]
    assert not math.isnan(float(summ[0]["coverage_factor_mean"]))
    report = (tmp_path / "o" / "report.md").read_text()
    assert "## Search-theory metrics" in report
    assert (tmp_path / "o" / "pod_vs_c.png").exists()
    assert (tmp_path / "o" / "time_to_coverage.png").exists()
