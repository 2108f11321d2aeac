"""The experiment runner: pairing, outputs, failures, resume and executors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import chaoswarm.evaluation.experiment as ex
from chaoswarm.app.cli import main
from chaoswarm.core.errors import ChaoswarmError
from chaoswarm.evaluation.executor import Execution
from chaoswarm.mission.scenario import Mode, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _small(tmp_path: Path, duration: float = 4.0, name: str = "small.toml") -> Path:
    text = (
        (ROOT / "scenarios" / "paper.toml")
        .read_text()
        .replace("duration_s = 60.0", f"duration_s = {duration}")
    )
    p = tmp_path / name
    p.write_text(text)
    return p


def test_trials_are_paired_and_outputs_complete(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen = _small(tmp_path)
    out = tmp_path / "exp"
    assert (
        main(["experiment", str(scen), "--trials", "4", "--jobs", "1", "--out", str(out), "--json"])
        == 0
    )
    js = json.loads(capsys.readouterr().out)
    assert js["trials"] == 4
    for m in ("adaptive", "fixed"):
        for k in (
            "coverage_mean",
            "coverage_median",
            "coverage_cv",
            "coverage_std",
            "coverage_min",
            "coverage_max",
        ):
            assert k in js["modes"][m]
    for k in ("U", "p", "a12"):
        assert k in js["tests"]["coverage"]
    rows = (out / "trials.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert header[:4] == ["trial", "mode", "plant", "seed"]
    assert len(rows) == 1 + 4 * 2
    recs = [dict(zip(header, r.split(","), strict=False)) for r in rows[1:]]
    for t in range(4):
        pair = [r for r in recs if r["trial"] == str(t)]
        assert {r["mode"] for r in pair} == {"adaptive", "fixed"}
        # Pairing: one territory draw and one seed per trial, whatever the mode.
        assert len({r["seed"] for r in pair}) == 1 and len({r["rho_o"] for r in pair}) == 1
        assert all(0.0 <= float(r["coverage"]) <= 1.0 for r in pair)
    assert len({r["rho_o"] for r in recs}) == 4, "each trial draws its own obstacles"
    for f in (
        "summary.json",
        "report.md",
        "coverage_series.csv",
        "metrics_box.png",
        "coverage_hist.png",
        "coverage_vs_time.png",
    ):
        assert (out / f).exists(), f
    report = (out / "report.md").read_text()
    assert "Table 4" in report and "38.63" in report and "Table 6" in report


def test_failed_trial_recorded_others_complete(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import chaoswarm.mission.loop as mission

    real = mission.run_mission

    def flaky(scenario, **kw):
        if kw.get("seed") == ex.trial_seed(scenario.seed, 1) and kw.get("mode") is Mode.FIXED:
            raise RuntimeError("simulated crash in trial 1")
        return real(scenario, **kw)

    monkeypatch.setattr(mission, "run_mission", flaky)
    s = load_scenario(_small(tmp_path))
    rep = ex.run_experiment(
        s, trials=3, out_dir=tmp_path / "e", execution=Execution(jobs=1), plots=False
    )
    assert rep.anomalies["failed"] == 1
    assert rep.anomalies["failed_runs"][0]["trial"] == 1
    assert "simulated crash" in rep.anomalies["failed_runs"][0]["error"]
    assert rep.anomalies["paired_trials_used"] == 2
    text = (tmp_path / "e" / "trials.csv").read_text()
    assert text.count("\n") == 1 + 6 and "failed" in text


def test_scenario_change_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = _small(tmp_path)
    out = tmp_path / "exp"
    assert (
        main(
            [
                "experiment",
                str(scen),
                "--trials",
                "1",
                "--jobs",
                "1",
                "--out",
                str(out),
                "--no-plots",
            ]
        )
        == 0
    )
    capsys.readouterr()
    other = _small(tmp_path, duration=5.0, name="other.toml")
    assert main(["experiment", str(other), "--trials", "1", "--jobs", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "different" in err


def test_bad_modes_rejected(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scen = _small(tmp_path)
    assert (
        main(
            [
                "experiment",
                str(scen),
                "--trials",
                "2",
                "--modes",
                "adaptive,bogus",
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )
    assert "--modes" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_resume_after_kill_gives_identical_table(tmp_path: Path) -> None:
    scen = _small(tmp_path, duration=6.0)
    cmd = [
        sys.executable,
        "-m",
        "chaoswarm",
        "experiment",
        str(scen),
        "--trials",
        "6",
        "--jobs",
        "1",
        "--no-plots",
    ]
    ref = tmp_path / "ref"
    subprocess.run([*cmd, "--out", str(ref)], check=True, capture_output=True, timeout=300)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [*cmd, "--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    rows_dir = killed / ".rows"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if rows_dir.exists() and len(list(rows_dir.glob("*.json"))) >= 3:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(rows_dir.glob("*.json")))
    assert 3 <= done < 12, f"kill landed after {done} rows"
    subprocess.run([*cmd, "--out", str(killed)], check=True, capture_output=True, timeout=300)
    assert (killed / "trials.csv").read_bytes() == (ref / "trials.csv").read_bytes()


def test_dask_equals_local(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    s = load_scenario(_small(tmp_path, duration=3.0))
    local = ex.run_experiment(
        s, trials=2, out_dir=tmp_path / "local", execution=Execution(jobs=1), plots=False
    )
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=":0"
    ) as cluster:
        dask = ex.run_experiment(
            s,
            trials=2,
            out_dir=tmp_path / "dask",
            execution=Execution(scheduler=cluster.scheduler_address),
            plots=False,
        )
    assert (tmp_path / "local" / "trials.csv").read_bytes() == (
        tmp_path / "dask" / "trials.csv"
    ).read_bytes()
    assert local.per_mode == dask.per_mode


def test_three_modes_get_kruskal_and_holm(tmp_path: Path) -> None:
    s = load_scenario(_small(tmp_path, duration=3.0))
    rep = ex.run_experiment(
        s,
        trials=3,
        modes=(Mode.ADAPTIVE, Mode.FIXED, Mode.RANDOM),
        out_dir=tmp_path / "e3",
        execution=Execution(jobs=1),
        plots=False,
    )
    cov = rep.comparison["metrics"]["coverage"]
    assert cov["kruskal"] is not None and len(cov["pairs"]) == 3


def test_store_mismatch_is_a_chaoswarm_error() -> None:
    from chaoswarm.evaluation.executor import StoreMismatchError

    assert issubclass(StoreMismatchError, ChaoswarmError)
