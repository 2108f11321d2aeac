"""Sweeps: overrides reach the scenario, bad grids fail up front, resume, Dask, statistics, words."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import chaoswarm.evaluation.sweep as sw
from chaoswarm.app.cli import main
from chaoswarm.core.rng import trial_seed
from chaoswarm.evaluation.executor import Execution

ROOT = Path(__file__).resolve().parents[1]


def _base(tmp_path: Path, duration: float = 4.0) -> Path:
    text = (
        (ROOT / "scenarios" / "paper.toml")
        .read_text()
        .replace("duration_s = 60.0", f"duration_s = {duration}")
    )
    p = tmp_path / "base.toml"
    p.write_text(text)
    return p


def _sweep(
    tmp_path: Path,
    grid: str,
    *,
    trials: int = 2,
    duration: float = 4.0,
    extra: str = "",
    name: str = "sw.toml",
) -> Path:
    _base(tmp_path, duration)
    p = tmp_path / name
    p.write_text(
        f'base = "base.toml"\ntrials = {trials}\nmodes = ["adaptive", "fixed"]\n{extra}\n[grid]\n{grid}\n'
    )
    return p


def _read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


# --- overrides, outputs, --json ------------------------------------------------------------------


def test_swept_values_reach_the_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _sweep(
        tmp_path, '"mission.duration_s" = [3.0, 5.0]\n"fleet.0.cruise_speed_mps" = [8.0, 16.0]'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--jobs", "1", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert set(js) == {"points", "runs", "failed", "summary"}
    assert (js["points"], js["runs"], js["failed"]) == (4, 4 * 2 * 2, 0)
    assert len(js["summary"]) == 4 * 2

    rows = _read_csv(out / "runs.csv")
    assert list(rows[0])[:4] == ["point", "mission.duration_s", "fleet.0.cruise_speed_mps", "trial"]
    assert len(rows) == 16 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        # 3 drones fly at cruise speed for the whole mission: the total path length is at most
        # 3 · v · T (the speed limit) and short of it only by the few ticks a drone spends
        # sliding along a wall, so both swept values visibly reach every run.
        v, t_s = float(r["fleet.0.cruise_speed_mps"]), float(r["mission.duration_s"])
        assert 0.97 * 3 * v * t_s <= float(r["distance_m"]) <= 3 * v * t_s * (1 + 1e-9)
    # Trial i has one seed and one territory draw at every point: points differ only by the grid.
    for t in ("0", "1"):
        same = [r for r in rows if r["trial"] == t]
        assert {r["seed"] for r in same} == {str(trial_seed(0, int(t)))}
        assert len({r["rho_o"] for r in same}) == 1
    assert rows[0]["rho_o"] != next(r for r in rows if r["trial"] == "1")["rho_o"]

    summary = _read_csv(out / "summary.csv")
    assert len(summary) == 8
    for r in js["summary"]:
        assert r["n"] == 2 and r["failed"] == 0
        for k in ("coverage", "region_coverage"):
            assert r[f"{k}_ci_lo"] <= r[f"{k}_mean"] <= r[f"{k}_ci_hi"]
        assert r["mwu_p"] is not None and 0.0 <= r["mwu_p"] <= 1.0
        assert r["wins"] + r["losses"] + r["ties"] == r["n_paired"] == 2
    for f in (
        "report.md",
        "heatmap_mission.duration_s__fleet.0.cruise_speed_mps.png",
        "curve_mission.duration_s.png",
        "curve_fleet.0.cruise_speed_mps.png",
    ):
        assert (out / f).stat().st_size > 0, f
    report = (out / "report.md").read_text()
    assert "## Where adaptation pays" in report and "no per-point difference can reach" in report

    # The same DIR with another grid is refused, one line, before anything runs.
    other = _sweep(
        tmp_path,
        '"mission.duration_s" = [3.0, 6.0]\n"fleet.0.cruise_speed_mps" = [8.0, 16.0]',
        name="other.toml",
    )
    before = sorted(p.name for p in (out / ".rows").iterdir())
    assert main(["sweep", str(other), "--out", str(out), "--jobs", "1", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different" in err[0]
    assert sorted(p.name for p in (out / ".rows").iterdir()) == before


def test_nested_grid_tables_are_dotted_paths(tmp_path: Path) -> None:
    a = sw.load_sweep(_sweep(tmp_path, '"link.latency_s" = [0.0, 0.5]', name="a.toml"))
    b = sw.load_sweep(_sweep(tmp_path, "link.latency_s = [0.0, 0.5]", name="b.toml"))
    assert a.axes == b.axes == (sw.Axis("link.latency_s", (0.0, 0.5)),)
    pts = sw.build_points(a)
    assert [p.scenario.link.latency_s for p in pts] == [0.0, 0.5]
    assert pts[0].scenario.seed == pts[1].scenario.seed  # the seed is never swept


def test_more_trials_resume_the_same_store(tmp_path: Path) -> None:
    """trials is outside the fingerprint: raising it reuses the finished runs."""
    spec = sw.load_sweep(_sweep(tmp_path, '"link.loss" = [0.0, 0.2]', trials=1, duration=3.0))
    first = sw.run_sweep(spec, out_dir=tmp_path / "o", execution=Execution(jobs=1), plots=False)
    assert first.run["n_run"] == 4
    more = sw.run_sweep(
        dataclasses.replace(spec, trials=2),
        out_dir=tmp_path / "o",
        execution=Execution(jobs=1),
        plots=False,
    )
    assert (more.run["n_skipped"], more.run["n_run"], more.runs) == (4, 4, 8)


# --- bad input, up front -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("grid", "named"),
    [
        ('"link.latncy_s" = [0.0, 0.1]', "link.latncy_s"),  # unknown key in a known table
        ('"lnk.latency_s" = [0.0]', "lnk.latency_s"),  # unknown table
        ('"link.latency_s" = [0.0, 0.1, -0.5]', "link.latency_s"),  # value rejected at point 2
        ('"fleet.4.count" = [1, 2]', "fleet.4.count"),  # no such fleet group
        ('"fleet.0.cruise_speed_mps" = [12.0, "fast"]', "fleet.0.cruise_speed_mps"),
        ('"params.b" = [2.0, 99.0]', "params.b"),  # outside Table 2
        ('"link.latency_s" = [0.1, 0.1]', "link.latency_s"),  # repeated value
        ('"link.latency_s" = []', "link.latency_s"),
    ],
)
def test_bad_grid_fails_up_front(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], grid: str, named: str
) -> None:
    spec = _sweep(tmp_path, f'"link.loss" = [0.0, 0.1]\n{grid}')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--jobs", "1"]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, lines
    assert named in lines[0] and "sw.toml" in lines[0]
    assert not out.exists(), "nothing may be written before every point is valid"
    assert cap.out == ""


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ('base = "base.toml"\ntrails = 2\n[grid]\n"link.loss" = [0.0]\n', "trails"),
        ('base = "base.toml"\ntrials = 0\n[grid]\n"link.loss" = [0.0]\n', "trials"),
        ('base = "nope.toml"\ntrials = 1\n[grid]\n"link.loss" = [0.0]\n', "base"),
        ('base = "base.toml"\ntrials = 1\nmodes = ["adaptive", "bogus"]\n[grid]\n"link.loss" = [0.0]\n', "modes"),
        ('base = "base.toml"\ntrials = 1\n[grid]\n"seed" = [1, 2]\n', "seed"),
        ('base = "base.toml"\ntrials = 1\n', "grid"),
    ],
)  # fmt: skip
def test_bad_sweep_file_rejected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, named: str
) -> None:
    _base(tmp_path)
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and named in lines[0] and "bad.toml" in lines[0]
    assert not out.exists()


# --- failures, resume, Dask ----------------------------------------------------------------------


def test_failing_run_is_recorded_and_the_sweep_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import chaoswarm.mission.loop as mission
    from chaoswarm.mission.scenario import Mode

    real = mission.run_mission

    def flaky(scenario, **kw):
        if (
            scenario.link.loss == 0.2
            and kw.get("mode") is Mode.FIXED
            and kw["seed"] == trial_seed(0, 1)
        ):
            raise RuntimeError("simulated crash")
        return real(scenario, **kw)

    monkeypatch.setattr(mission, "run_mission", flaky)
    spec = sw.load_sweep(_sweep(tmp_path, '"link.loss" = [0.0, 0.2]', trials=2, duration=3.0))
    res = sw.run_sweep(spec, out_dir=tmp_path / "o", execution=Execution(jobs=1), plots=False)
    assert (res.runs, res.failed) == (8, 1)
    rows = _read_csv(tmp_path / "o" / "runs.csv")
    bad = [r for r in rows if r["status"] == "failed"]
    assert len(bad) == 1 and "simulated crash" in bad[0]["error"]
    assert (bad[0]["point"], bad[0]["trial"], bad[0]["mode"], bad[0]["link.loss"]) == (
        "1",
        "1",
        "fixed",
        "0.2",
    )
    assert bad[0]["coverage"] == ""
    s = {(r["point"], r["mode"]): r for r in res.summary}
    assert (s[(1, "fixed")]["n"], s[(1, "fixed")]["failed"], s[(1, "adaptive")]["n"]) == (1, 1, 2)
    assert s[(1, "adaptive")]["n_paired"] == 1 and s[(1, "adaptive")]["mwu_p"] is None
    assert s[(0, "adaptive")]["n_paired"] == 2
    assert "1 run(s) failed" in (tmp_path / "o" / "report.md").read_text()


def test_resume_after_sigkill_gives_identical_runs_csv(tmp_path: Path) -> None:
    spec = _sweep(tmp_path, '"link.loss" = [0.0, 0.2]\n"mission.duration_s" = [5.0, 6.0]', trials=3)
    ref = tmp_path / "ref"
    assert main(["sweep", str(spec), "--out", str(ref), "--jobs", "1", "--no-plots"]) == 0
    total = 2 * 2 * 3 * 2
    cmd = [sys.executable, "-m", "chaoswarm", "sweep", str(spec), "--jobs", "1", "--no-plots"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [*cmd, "--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    rows_dir = killed / ".rows"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if rows_dir.exists() and len(list(rows_dir.glob("*.json"))) >= 3:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(rows_dir.glob("*.json")))
    assert 3 <= done < total, f"kill landed after {done} rows"
    assert not (killed / "runs.csv").exists()
    subprocess.run([*cmd, "--out", str(killed)], check=True, capture_output=True, timeout=300)
    assert len(list(rows_dir.glob("*.json"))) == total
    assert (killed / "runs.csv").read_bytes() == (ref / "runs.csv").read_bytes()
    assert (killed / "summary.csv").read_bytes() == (ref / "summary.csv").read_bytes()


def test_dask_gives_the_same_rows_as_the_local_pool(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    spec = sw.load_sweep(_sweep(tmp_path, '"gnss.sigma_m" = [0.0, 5.0]', trials=1, duration=3.0))
    local = sw.run_sweep(spec, out_dir=tmp_path / "local", execution=Execution(jobs=1), plots=False)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
    ) as cluster:
        dask = sw.run_sweep(
            spec,
            out_dir=tmp_path / "dask",
            execution=Execution(scheduler=cluster.scheduler_address),
            plots=False,
        )
    assert dask.run["executor"] == "dask"
    for f in ("runs.csv", "summary.csv"):
        assert (tmp_path / "local" / f).read_bytes() == (tmp_path / "dask" / f).read_bytes(), f
    assert local.summary == dask.summary


# --- statistics ----------------------------------------------------------------------------------


def test_mean_ci_by_hand() -> None:
    ci = sw.mean_ci([1.0, 2.0, 3.0])
    # s = 1, t_{0.975, 2} = 4.302653: half-width 4.302653 / √3 = 2.484138.
    assert (ci.n, ci.mean) == (3, 2.0)
    assert ci.lo == pytest.approx(2.0 - 2.484138, abs=1e-6)
    assert ci.hi == pytest.approx(2.0 + 2.484138, abs=1e-6)
    same = sw.mean_ci([0.3, 0.3, 0.3, 0.3])
    assert same.lo == same.mean == same.hi == pytest.approx(0.3)
    assert sw.mean_ci([0.5]) == sw.MeanCI(1, 0.5, None, None)
    assert sw.mean_ci([]) == sw.MeanCI(0, None, None, None)
    assert sw.mean_ci([1.0, math.nan, 3.0]).n == 2


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=30))
def test_mean_ci_contains_the_mean(xs: list[float]) -> None:
    ci = sw.mean_ci(xs)
    assert ci.lo <= ci.mean <= ci.hi
    assert ci.hi - ci.lo == pytest.approx(2 * (ci.mean - ci.lo), abs=1e-12)
    wider = sw.mean_ci(xs, level=0.99)
    assert wider.hi - wider.lo >= ci.hi - ci.lo - 1e-12


def test_smallest_possible_p_drives_the_small_n_caveat() -> None:
    assert sw._min_p(3) == pytest.approx(0.0809, abs=1e-3)  # 3 vs 3 can never reach 0.05
    assert sw._min_p(5) < 0.05


def _synthetic(tmp_path: Path, trials: int) -> tuple[sw.SweepSpec, tuple, list[dict]]:
    """Adaptive +10 pp at latency ≤ 0.1 s, no difference at 1 s; hand-made rows."""
    spec = sw.load_sweep(
        _sweep(
            tmp_path,
            '"link.latency_s" = [0.0, 0.1, 1.0]\n"gnss.sigma_m" = [0.0, 3.0]',
            trials=trials,
        )
    )
    points = sw.build_points(spec)
    rows = []
    for p in points:
        lat = p.value("link.latency_s")
        for t in range(trials):
            base = 0.30 + 0.01 * t
            gain = 0.10 if lat <= 0.1 else (0.005 if t % 2 else -0.005)
            for mode, cov in (("adaptive", base + gain), ("fixed", base)):
                rows.append(
                    {
                        "key": f"point={p.index}/trial={t}/mode={mode}",
                        "status": "ok",
                        "point": p.index,
                        **dict(p.values),
                        "trial": t,
                        "mode": mode,
                        "coverage": cov,
                        "region_coverage": cov,
                    }
                )
    return spec, points, rows


def test_report_says_where_adaptation_pays(tmp_path: Path) -> None:
    spec, points, rows = _synthetic(tmp_path, trials=8)
    text = sw.render_findings(spec, points, rows)
    line = next(x for x in text.splitlines() if x.startswith("- **link.latency_s**"))
    assert "link.latency_s ≤ 0.1 s adaptive beats fixed by 10.0 pp (p < 0.001)" in line
    assert "at link.latency_s = 1 s the difference is not significant (Δ = +0.00 pp, p = 1)" in line
    sigma = next(x for x in text.splitlines() if x.startswith("- **gnss.sigma_m**"))
    assert "every gnss.sigma_m tested" in sigma  # pooled over latency, the gain shows at every σ
    assert "beats fixed" in sigma
    assert "pays significantly (p < 0.05, uncorrected) at 4 of 6 tested points" in text
    assert "no per-point difference can reach" not in text
    summary = sw.summarise_sweep(rows, points, ("adaptive", "fixed"))
    at = {(r["point"], r["mode"]): r for r in summary}
    assert at[(0, "adaptive")]["delta_coverage"] == pytest.approx(0.10)
    # Identical paired differences: the CI of Δ has zero width.
    assert at[(0, "adaptive")]["delta_coverage_ci_lo"] == pytest.approx(0.10)
    assert at[(0, "adaptive")]["delta_coverage_ci_hi"] == pytest.approx(0.10)
    assert at[(0, "adaptive")]["wins"] == 8 and at[(0, "adaptive")]["a12"] > 0.7
    assert at[(4, "adaptive")]["mwu_p"] > 0.05
    assert at[(0, "adaptive")]["mwu_p_holm"] >= at[(0, "adaptive")]["mwu_p"]

    (tmp_path / "s").mkdir()
    small = sw.render_findings(*_synthetic(tmp_path / "s", trials=3))
    assert "With n = 3 per mode no per-point difference can reach p < 0.05" in small


# --- the shipped sweeps --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "points"), [("engine_sensitivity", 18), ("latency_gnss", 16), ("wind", 12)]
)
def test_shipped_sweeps_are_valid(name: str, points: int) -> None:
    path = ROOT / "scenarios" / "sweeps" / f"{name}.toml"
    base = path.parent / tomllib.loads(path.read_text())["base"]
    if not base.exists():
        pytest.skip(f"{base} is not there yet (another helper writes it)")
    spec = sw.load_sweep(path)
    assert spec.n_points == points
    pts = sw.build_points(spec)
    assert len(pts) == points
    assert len({p.scenario.fingerprint() for p in pts}) == points
    assert np.all([p.scenario.seed == pts[0].scenario.seed for p in pts])


def _physics_rows(tmp_path: Path) -> tuple[sw.SweepSpec, tuple, list[dict]]:
    """Physics-like rows: the swarm claims +10 pp for adaptive, but truly fixed is 5 pp
    better; GNSS σ raises false claims and crashes and lowers the closest approach."""
    spec = sw.load_sweep(_sweep(tmp_path, '"gnss.sigma_m" = [0.0, 6.0]', trials=6))
    points = sw.build_points(spec)
    rows = []
    for p in points:
        sig = p.value("gnss.sigma_m")
        for t in range(6):
            for mode, claim, true in (("adaptive", 0.45, 0.30), ("fixed", 0.35, 0.35)):
                rows.append(
                    {
                        "key": f"point={p.index}/trial={t}/mode={mode}",
                        "status": "ok",
                        "point": p.index,
                        **dict(p.values),
                        "trial": t,
                        "mode": mode,
                        "coverage": claim + 0.001 * t,
                        "region_coverage": claim,
                        "true_coverage": true + 0.001 * t,
                        "false_claimed": 0.02 + 0.01 * sig,
                        "crashes": 0.0 if sig == 0 else float(t % 2),
                        "min_separation_m": 9.0 - 0.5 * sig,
                        "track_error_deg": 0.5,
                        "energy_wh": 33.0 + 0.5 * sig,
                    }
                )
    return spec, points, rows


def test_physics_sweep_compares_true_coverage_first(tmp_path: Path) -> None:
    spec, points, rows = _physics_rows(tmp_path)
    summary = sw.summarise_sweep(rows, points, ("adaptive", "fixed"))
    at = {(r["point"], r["mode"]): r for r in summary}
    r = at[(1, "adaptive")]
    assert r["primary_metric"] == "true_coverage"
    assert r["delta_coverage"] == pytest.approx(-0.05)  # the truth, not the +10 pp claim
    assert r["true_coverage_mean"] == pytest.approx(0.3025)
    assert r["false_claimed_mean"] == pytest.approx(0.08)
    assert r["crashes_mean"] == pytest.approx(0.5)
    assert r["min_separation_m_mean"] == pytest.approx(6.0)
    text = sw.render_findings(spec, points, rows)
    assert "**true coverage**" in text and "claimed* coverage" in text
    assert "fixed beats adaptive by 5.0 pp" in text
    deg = text.split("## How the swarm degrades", 1)[1]
    line = next(
        x for x in deg.splitlines() if x.startswith("- **gnss.sigma_m** 0 → 6 m, `adaptive`")
    )
    assert "True coverage stays at 30.2%" in line
    assert "falsely claimed share of the claimed cells rises from 2.0 to 8.0%" in line
    assert "crashes per run rises from 0.00 to 0.50" in line
    assert "closest approach of two drones falls from 9.0 to 6.0 m" in line
    assert "steady track error stays at 0.50°" in line
    assert "energy rises from 33.0 to 36.0 Wh" in line
    report = sw.render_report(spec, points, rows, summary, text)
    assert "adaptive true cov. % (±95% CI)" in report and "adaptive false claimed %" in report


def test_grid_sweep_keeps_coverage_and_no_degradation_section(tmp_path: Path) -> None:
    spec, points, rows = _synthetic(tmp_path, trials=4)
    summary = sw.summarise_sweep(rows, points, ("adaptive", "fixed"))
    assert "primary_metric" not in summary[0] and "crashes_mean" not in summary[0]
    text = sw.render_findings(spec, points, rows)
    assert "How the swarm degrades" not in text and "true coverage" not in text


def test_a_physics_trial_row_carries_every_figure_the_degradation_report_reads() -> None:
    """The row of a real physics trial (the CI calm scenario, 15 s) has the columns that
    summary.csv and "How the swarm degrades" average: a column missing from the experiment's
    row list is silently absent from every physics sweep (min_separation_m was)."""
    pytest.importorskip("pybullet")
    from chaoswarm.evaluation.experiment import TrialTask, run_trial
    from chaoswarm.evaluation.sweep.table import SUMMARY_PHYSICS_METRICS
    from chaoswarm.mission.scenario import Mode, PlantKind, load_scenario

    sc = load_scenario(ROOT / "scenarios" / "ci" / "ci_physics_calm.toml")
    row = run_trial(TrialTask(sc, 0, Mode.ADAPTIVE, PlantKind.PHYSICS, sc.seed))
    for k in SUMMARY_PHYSICS_METRICS:
        assert k in row and math.isfinite(row[k]), k
    assert row["min_separation_m"] > 0
