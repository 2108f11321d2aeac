"""The task runner: same rows in-process, on a local pool and on Dask; failures; resume
after a clean stop, a Ctrl-C and a SIGKILL; manifest refusal.

Run as a script (``python tests/test_executor.py DIR N``) it is the child that the
SIGKILL test kills mid-run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.files import csv_text
from chaoswarm.evaluation.executor import (
    Execution,
    ExecutorError,
    ResultStore,
    StoreMismatchError,
    WorkerLostError,
    fingerprint_of,
    run_tasks,
)

FP = fingerprint_of({"scenario": "toy", "trials": 12})
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True, slots=True)
class ToyTask:
    trial: int
    mode: str
    sleep_s: float = 0.01
    fail: bool = False
    interrupt: bool = False
    bad_row: bool = False
    die: bool = False

    @property
    def key(self) -> str:
        return f"trial={self.trial}/mode={self.mode}"


def toy_fn(task: ToyTask) -> dict:
    """Deterministic from the task: a seed -> a few numbers."""
    time.sleep(task.sleep_s)
    if task.fail:
        raise ValueError(f"boom in trial {task.trial}\nsecond line")
    if task.interrupt:
        raise KeyboardInterrupt
    if task.die:
        os._exit(3)  # a worker process crashing (segfault, OOM kill)
    rng = np.random.default_rng([task.trial, len(task.mode)])
    x = rng.normal(size=3)
    row = {
        "trial": task.trial,
        "mode": task.mode,
        "coverage": float(x[0]),
        "distance_m": np.float64(x[1] * 1e3),  # numpy scalars are converted
        "n_cells": np.int64(rng.integers(0, 100)),
        "ok_flag": bool(x[2] > 0),
    }
    if task.bad_row:
        row["trace"] = [1, 2, 3]
    return row


def make_tasks(n: int = 12, sleep_s: float = 0.01, fail: int | None = 7) -> list[ToyTask]:
    modes = ("adaptive", "fixed")
    return [
        ToyTask(trial=i // 2, mode=modes[i % 2], sleep_s=sleep_s, fail=i == fail) for i in range(n)
    ]


def table(store: ResultStore) -> bytes:
    """The store's rows as CSV: reserved columns, then the others by first appearance."""
    rows = store.rows()
    cols = ["key", "status", "error"]
    cols += [c for c in dict.fromkeys(k for r in rows for k in r) if c not in cols]
    return csv_text(rows, cols).encode()


def run(tmp: Path, name: str, tasks, **kw):
    store = ResultStore(tmp / name, FP)
    report = run_tasks(toy_fn, tasks, store=store, progress=False, **kw)
    return store, report, table(store)


@pytest.fixture(scope="module")
def dask_address():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=":0",
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted in-process run of the 12 toy tasks."""
    tmp = tmp_path_factory.mktemp("ref")
    _, report, csv_bytes = run(tmp, "serial", make_tasks(), jobs=1)
    return report, csv_bytes


def test_serial_run_rows_and_failure(reference) -> None:
    report, csv_bytes = reference
    assert (report.n_tasks, report.n_run, report.n_skipped) == (12, 12, 0)
    assert (report.n_ok, report.n_failed, report.executor) == (11, 1, "inprocess")
    assert [r["key"] for r in report.rows] == [t.key for t in make_tasks()]
    failed = report.rows[7]
    assert failed["status"] == "failed"
    assert failed["error"] == "ValueError: boom in trial 3 second line"  # one line
    assert "coverage" not in failed
    ok = report.rows[0]
    assert ok["status"] == "ok" and ok["error"] is None
    assert isinstance(ok["n_cells"], int) and isinstance(ok["distance_m"], float)
    assert ok == {"key": "trial=0/mode=adaptive", "status": "ok", "error": None} | {
        k: v for k, v in toy_fn(make_tasks()[0]).items()
    }
    lines = csv_bytes.decode().splitlines()
    assert lines[0] == "key,status,error,trial,mode,coverage,distance_m,n_cells,ok_flag"
    assert len(lines) == 13
    assert lines[8].startswith("trial=3/mode=fixed,failed,ValueError: boom in trial 3")
    assert report.to_json()["failed"] == [{"key": "trial=3/mode=fixed", "error": failed["error"]}]


def test_pool_equals_serial(tmp_path, reference) -> None:
    _, report, csv_bytes = run(tmp_path, "pool", make_tasks(sleep_s=0.05), jobs=2)
    assert report.executor == "pool" and report.workers == 2
    assert csv_bytes == reference[1]
    assert report.rows == reference[0].rows


def test_dask_equals_serial(tmp_path, reference, dask_address) -> None:
    _, report, csv_bytes = run(tmp_path, "dask", make_tasks(sleep_s=0.05), scheduler=dask_address)
    assert report.executor == "dask" and report.workers == 2
    assert csv_bytes == reference[1]
    assert report.rows == reference[0].rows


def test_resume_after_half_run(tmp_path, reference) -> None:
    tasks = make_tasks()
    _, first, _ = run(tmp_path, "half", tasks[:5], jobs=1)
    assert first.n_run == 5
    _, second, csv_bytes = run(tmp_path, "half", tasks, jobs=1)
    assert (second.n_skipped, second.n_run) == (5, 7)
    assert csv_bytes == reference[1]
    assert len(list((tmp_path / "half" / ".rows").glob("*.json"))) == 12
    _, third, _ = run(tmp_path, "half", tasks, jobs=1)  # nothing left to do
    assert (third.n_run, third.executor) == (0, "none")


def test_failed_rows_are_kept_on_resume(tmp_path) -> None:
    tasks = make_tasks(4, fail=1)
    run(tmp_path, "retry", tasks, jobs=1)
    fixed = make_tasks(4, fail=None)
    _, kept, _ = run(tmp_path, "retry", fixed, jobs=1)
    assert kept.n_run == 0 and kept.n_failed == 1  # deterministic failure is kept


def test_ctrl_c_in_process_leaves_only_whole_rows(tmp_path, reference) -> None:
    tasks = make_tasks()
    stopped = [*tasks[:4], ToyTask(trial=2, mode="adaptive", interrupt=True), *tasks[5:]]
    store = ResultStore(tmp_path / "int", FP)
    with pytest.raises(KeyboardInterrupt):
        run_tasks(toy_fn, stopped, store=store, jobs=1, progress=False)
    assert len(store) == 4 and store.done_keys() == {t.key for t in tasks[:4]}
    _, report, csv_bytes = run(tmp_path, "int", tasks, jobs=1)
    assert report.n_skipped == 4 and csv_bytes == reference[1]


def test_ctrl_c_in_pool_cancels_and_resumes(tmp_path, reference) -> None:
    tasks = make_tasks(sleep_s=0.05)
    stopped = [*tasks[:3], ToyTask(trial=1, mode="fixed", interrupt=True), *tasks[4:]]
    store = ResultStore(tmp_path / "pint", FP)
    with pytest.raises(KeyboardInterrupt):
        run_tasks(toy_fn, stopped, store=store, jobs=2, progress=False)
    assert stopped[3].key not in store
    assert len(store) < 12
    assert not list((tmp_path / "pint" / ".rows").glob(".*.tmp"))
    _, report, csv_bytes = run(tmp_path, "pint", tasks, jobs=1)
    assert report.n_skipped == len(store) and csv_bytes == reference[1]


def test_dead_worker_raises_and_keeps_finished_rows(tmp_path, reference) -> None:
    tasks = make_tasks(6, fail=None)
    dying = [*tasks[:5], ToyTask(trial=2, mode="fixed", sleep_s=0.3, die=True)]
    store = ResultStore(tmp_path / "dead", FP)
    with pytest.raises(WorkerLostError, match="rerun to resume"):
        run_tasks(toy_fn, dying, store=store, jobs=2, progress=False)
    assert dying[5].key not in store
    assert store.done_keys() <= {t.key for t in tasks[:5]}
    rep = run_tasks(toy_fn, tasks, store=store, jobs=1, progress=False)
    assert rep.n_ok == 6 and list(rep.rows) == list(reference[0].rows[:6])


def test_progress_bar_on_stderr(tmp_path, capsys) -> None:
    store = ResultStore(tmp_path / "bar", FP)
    run_tasks(toy_fn, make_tasks(3, fail=None), store=store, jobs=1, desc="toy")
    err = capsys.readouterr().err
    assert "toy" in err and "3/3" in err
    run_tasks(toy_fn, make_tasks(4, fail=None), store=store, jobs=1, progress=False)
    assert capsys.readouterr().err == ""


def test_rows_in_chosen_order_as_csv(tmp_path) -> None:
    store = ResultStore(tmp_path / "cols", FP)
    tasks = make_tasks(4, fail=None)
    run_tasks(toy_fn, tasks, store=store, jobs=1, progress=False)
    rows = store.rows([tasks[2].key, tasks[0].key])
    assert (
        csv_text(rows, ["key", "trial", "missing"])
        == "key,trial,missing\ntrial=1/mode=adaptive,1,\ntrial=0/mode=adaptive,0,\n"
    )


def test_sigkill_mid_run_then_resume(tmp_path, reference) -> None:
    out = tmp_path / "killed"
    child = subprocess.Popen(
        [sys.executable, __file__, str(out), "12"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        rows_dir = out / ".rows"
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and child.poll() is None:
            if rows_dir.is_dir() and len(list(rows_dir.glob("*.json"))) >= 3:
                break
            time.sleep(0.02)
        assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=10)
        if child.stderr:
            child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    n_before = len(list((out / ".rows").glob("*.json")))
    assert 3 <= n_before < 12
    _, report, csv_bytes = run(tmp_path, "killed", make_tasks(), jobs=1)
    assert report.n_skipped == n_before
    assert csv_bytes == reference[1]
    keys = [r["key"] for r in report.rows]
    assert len(keys) == len(set(keys)) == 12


def test_manifest_mismatch_refused(tmp_path) -> None:
    ResultStore(tmp_path / "m", FP)
    assert json.loads((tmp_path / "m" / "manifest.json").read_text())["fingerprint"] == FP
    ResultStore(tmp_path / "m", FP)  # same fingerprint: fine
    with pytest.raises(
        StoreMismatchError, match=r"different scenario.*use a new --out or delete it"
    ):
        ResultStore(tmp_path / "m", fingerprint_of({"scenario": "other"}))


def test_rows_without_manifest_refused(tmp_path) -> None:
    d = tmp_path / "orphan"
    (d / ".rows").mkdir(parents=True)
    (d / ".rows" / "x.json").write_text("{}")
    with pytest.raises(StoreMismatchError, match="no manifest"):
        ResultStore(d, FP)


def test_stale_temp_files_and_torn_rows_are_ignored(tmp_path) -> None:
    store = ResultStore(tmp_path / "t", FP)
    run_tasks(toy_fn, make_tasks(2, fail=None), store=store, jobs=1, progress=False)
    rows = tmp_path / "t" / ".rows"
    (rows / ".abc.tmp").write_text('{"key": "trial=9')  # a write cut short by a kill
    torn = next(iter(sorted(rows.glob("*.json"))))
    torn.write_text('{"key": "trial=0/mo')  # cannot happen with rename, except power loss
    again = ResultStore(tmp_path / "t", FP)
    assert len(again) == 1
    assert not (rows / ".abc.tmp").exists()


def test_bad_rows_are_failures_not_crashes(tmp_path) -> None:
    tasks = [ToyTask(0, "adaptive", bad_row=True), ToyTask(1, "adaptive")]
    store = ResultStore(tmp_path / "bad", FP)
    rep = run_tasks(toy_fn, tasks, store=store, jobs=1, progress=False)
    assert rep.rows[0]["status"] == "failed"
    assert rep.rows[0]["error"].startswith("TypeError: column 'trace' is a list")
    assert rep.rows[1]["status"] == "ok"


def test_bad_arguments(tmp_path) -> None:
    store = ResultStore(tmp_path / "args", FP)
    dup = [ToyTask(0, "a"), ToyTask(0, "a")]
    with pytest.raises(ScenarioError, match="unique"):
        run_tasks(toy_fn, dup, store=store, jobs=1, progress=False)
    with pytest.raises(ScenarioError, match="jobs"):
        run_tasks(toy_fn, [ToyTask(0, "a")], store=store, jobs=0, progress=False)
    with pytest.raises(ExecutorError, match="pickle"):
        run_tasks(lambda t: {}, [ToyTask(0, "a")], store=store, jobs=1, progress=False)
    assert len(store) == 0


# --- Dask fails loudly ----------------------------------------------------------------------------


@pytest.fixture()
def empty_cluster():
    """A real Dask scheduler on 127.0.0.1 with no worker (in this process)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=0, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address=":0"
    )
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.mark.parametrize(
    "address", ["not a url", "http://127.0.0.1:1", "tcp://127.0.0.1", "tcp://h:0", ""]
)
def test_malformed_scheduler_is_refused_at_once(tmp_path, address) -> None:
    store = ResultStore(tmp_path / "bad", FP)
    t0 = time.monotonic()
    with pytest.raises(ScenarioError, match="--scheduler"):
        run_tasks(toy_fn, make_tasks(2), store=store, scheduler=address, progress=False)
    assert time.monotonic() - t0 < 1.0 and len(store) == 0


def test_parse_scheduler_accepts_dask_addresses() -> None:
    from chaoswarm.evaluation.executor import parse_scheduler

    assert parse_scheduler("127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    assert parse_scheduler("tls://sched.example:8786") == "tls://sched.example:8786"
    assert parse_scheduler("tcp://[::1]:8786") == "tcp://[::1]:8786"


def test_no_worker_gives_up_after_the_timeout(tmp_path, empty_cluster, caplog) -> None:
    from chaoswarm.evaluation.executor import preflight

    caplog.set_level("WARNING", logger="chaoswarm.evaluation.executor")
    t0 = time.monotonic()
    with pytest.raises(ExecutorError, match=r"no Dask worker .* for 1\.5 s"):
        preflight(jobs=None, scheduler=empty_cluster.scheduler_address, timeout_s=1.5)
    assert 1.5 <= time.monotonic() - t0 < 8.0
    assert "has no worker; waiting up to 1.5 s" in caplog.text
    store = ResultStore(tmp_path / "nw", FP)
    with pytest.raises(ExecutorError, match="finished rows are saved"):
        run_tasks(
            toy_fn,
            make_tasks(2),
            store=store,
            scheduler=empty_cluster.scheduler_address,
            scheduler_timeout_s=1.0,
            progress=False,
        )
    assert len(store) == 0


def test_cli_without_worker_exits_2_and_writes_nothing(tmp_path, empty_cluster, capsys) -> None:
    from test_cli_outputs import scenario_text

    from chaoswarm.app.cli import main

    sc = tmp_path / "s.toml"
    sc.write_text(scenario_text())
    out = tmp_path / "E"
    args = ["experiment", str(sc), "--trials", "1", "--out", str(out), "--json"]
    addr = empty_cluster.scheduler_address
    assert main([*args, "--scheduler", addr, "--scheduler-timeout-s", "1"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith("chaoswarm: no Dask worker at " + addr)
    assert not out.exists()


def test_cli_says_at_once_it_waits_then_runs_when_a_worker_joins(tmp_path, empty_cluster) -> None:
    from test_cli_outputs import scenario_text

    sc = tmp_path / "s.toml"
    sc.write_text(scenario_text())
    out = tmp_path / "E"
    cmd = [sys.executable, "-m", "chaoswarm.app.cli", "experiment", str(sc), "--trials", "1"]
    cmd += ["--out", str(out), "--json", "--scheduler", empty_cluster.scheduler_address]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        first = proc.stderr.readline()
        assert "has no worker; waiting up to 60 s" in first, first
        assert time.monotonic() - t0 < 15.0  # interpreter start-up and connection included
        empty_cluster.scale(1)  # a worker joins: the run goes on
        stdout, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert json.loads(stdout)["trials"] == 1 and (out / "trials.csv").is_file()


def test_lost_worker_is_reported_and_its_tasks_resubmitted(tmp_path, empty_cluster, caplog) -> None:
    """Two real worker processes; one is SIGKILLed mid-run; the other finishes the run."""
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip("the dask command is not installed beside this interpreter")
    addr = empty_cluster.scheduler_address
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT)])}

    def worker() -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            [str(dask), "worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    caplog.set_level("WARNING", logger="chaoswarm.evaluation.executor")
    first, second = worker(), None
    tasks = make_tasks(8, sleep_s=0.6, fail=None)
    store = ResultStore(tmp_path / "lost", FP)
    rows_dir = tmp_path / "lost" / ".rows"

    def kill_first_after_a_row() -> None:
        nonlocal second
        deadline = time.monotonic() + 60
        while not list(rows_dir.glob("*.json")) and time.monotonic() < deadline:
            time.sleep(0.05)
        second = worker()
        time.sleep(0.3)  # the first worker is mid-task
        first.send_signal(signal.SIGKILL)

    killer = threading.Thread(target=kill_first_after_a_row, daemon=True)
    killer.start()
    try:
        report = run_tasks(
            toy_fn, tasks, store=store, scheduler=addr, scheduler_timeout_s=60, progress=False
        )
    finally:
        killer.join(timeout=70)
        for p in (first, second):
            if p is not None:
                p.kill()
                p.wait(timeout=10)
    assert report.n_ok == 8 and report.executor == "dask"
    assert "was lost; the scheduler resubmits its" in caplog.text
    lost = [r.getMessage() for r in caplog.records if "was lost" in r.getMessage()]
    assert len(lost) == 1 and "trial=" in lost[0]  # names the task it was running


if __name__ == "__main__":  # the child of test_sigkill_mid_run_then_resume
    _out, _n = Path(sys.argv[1]), int(sys.argv[2])
    run_tasks(
        toy_fn,
        make_tasks(_n, sleep_s=0.15),
        store=ResultStore(_out, FP),
        jobs=1,
        progress=False,
    )


def test_execution_runs_as_run_tasks_with_its_settings(tmp_path: Path) -> None:
    """Execution.run is run_tasks with the four settings: the same rows, in-process."""
    tasks = make_tasks(6, sleep_s=0.0, fail=3)
    _, direct, want = run(tmp_path, "direct", tasks, jobs=1)
    ex = Execution(jobs=1, progress=False)
    ex.preflight()
    store = ResultStore(tmp_path / "bundled", FP)
    report = ex.run(toy_fn, tasks, store, desc="toy")
    assert table(store) == want
    assert (report.n_ok, report.n_failed, report.executor) == (5, 1, direct.executor)
    assert report.to_json()["failed"] == [
        {"key": tasks[3].key, "error": direct.failed()[0]["error"]}
    ]
    with pytest.raises(ScenarioError):
        Execution(jobs=0).preflight()
