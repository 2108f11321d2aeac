"""A resumable, crash-safe task runner for experiments, the GA, compare and sweeps.

A *task* is a frozen, picklable value with a stable, unique string ``key`` (for example
``"trial=3/mode=adaptive"``) that carries everything a top-level function
``fn(task) -> dict`` needs. ``fn`` must be deterministic given the task and return a
flat row of JSON scalars (``None``, ``bool``, ``int``, ``float``, ``str``; numpy scalars
are converted). :func:`run_tasks` runs the tasks not yet in a :class:`ResultStore`:

* ``jobs=1`` – in this process, no pool;
* ``jobs=N`` – a local :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (so a task that works here works on a fresh interpreter, and no
  thread of the parent is forked);
* ``scheduler="tcp://HOST:PORT"`` – an existing Dask cluster, through
  ``dask.distributed.Client``.

The executor adds no randomness, and rows come back in task order, so the table is the
same whichever executor ran it, and the same whether the run was interrupted or not.

Crash safety: each finished task is one small JSON file under ``DIR/.rows/``, written to
a temporary file, flushed, fsync'ed and renamed into place (:func:`os.replace` is
atomic), so a Ctrl-C or a SIGKILL leaves either the whole row or nothing; a rerun skips
the keys already there. ``DIR/manifest.json`` holds a fingerprint of the scenario or
configuration; opening the directory with a different fingerprint raises
:class:`StoreMismatchError` instead of mixing results of two experiments.

Failures: an exception raised by ``fn`` becomes a row with ``status="failed"`` and
``error="Type: message"`` (one line), and the other tasks go on; such rows are kept on
resume (``fn`` is deterministic, so it would fail again) unless ``retry_failed=True``.
Failures of the machinery itself (a worker process died, the task could not be pickled
or imported on a Dask worker) are not written as rows: :func:`run_tasks` raises
:class:`ExecutorError` after saving every row that did finish, so a rerun resumes.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import logging
import multiprocessing
import os
import pickle
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from chaoswarm.core.errors import ChaoswarmError, ScenarioError
from chaoswarm.core.files import atomic_write, write_json_atomic

logger = logging.getLogger(__name__)

#: Columns the runner owns; ``fn`` may not return them.
RESERVED_COLUMNS: tuple[str, str, str] = ("key", "status", "error")
STATUS_OK = "ok"
STATUS_FAILED = "failed"

_MANIFEST = "manifest.json"
_ROWS = ".rows"
_FORMAT = "chaoswarm.results/1"
_MAX_ERROR_CHARS = 400


class ExecutorError(ChaoswarmError, RuntimeError):
    """The runner itself could not run a task (not a failure of the task's function)."""


class WorkerLostError(ExecutorError):
    """A worker process died; rows finished before it are saved, so a rerun resumes."""


class StoreMismatchError(ChaoswarmError, ValueError):
    """A result directory belongs to a different scenario or configuration."""


@runtime_checkable
class Task(Protocol):
    """What :func:`run_tasks` needs from a task: a stable key. It must also pickle."""

    @property
    def key(self) -> str:
        """Unique, stable, one-line identifier, e.g. ``"trial=3/mode=adaptive"``."""
        ...


Row = dict[str, Any]


def fingerprint_of(config: Any) -> str:
    """SHA-256 hex digest of ``config`` as canonical JSON (sorted keys, no spaces).

    Use it for a store whose identity is more than one scenario, e.g.
    ``fingerprint_of({"scenario": sc.fingerprint(), "trials": 50})``.
    """
    text = json.dumps(config, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ------------------------------------------------------------------------ the store


class ResultStore:
    """Rows of finished tasks under ``directory``, one atomically written file per task.

    Parameters
    ----------
    directory
        Created if missing. Holds ``manifest.json`` and ``.rows/``; other files in it
        (plots, the CSV table) are left alone.
    fingerprint
        Identity of what produced the rows (e.g. ``Scenario.fingerprint()``). Opening a
        directory whose manifest has another fingerprint raises :class:`StoreMismatchError`.
    meta
        JSON-able description stored in the manifest for people; not compared.

    Notes
    -----
    One process writes a store at a time (the runner's parent process; workers only
    return rows). Two concurrent runs on one directory are not supported.
    """

    def __init__(
        self, directory: Path | str, fingerprint: str, *, meta: Mapping[str, Any] | None = None
    ) -> None:
        if not isinstance(fingerprint, str) or not fingerprint:
            raise ScenarioError("fingerprint", fingerprint, "a non-empty string")
        self._dir = Path(directory)
        self._fp = fingerprint
        self._rows_dir = self._dir / _ROWS
        self._open_manifest(dict(meta or {}))
        self._rows_dir.mkdir(exist_ok=True)
        # key -> (index in the task list of the run that wrote it, row)
        self._cache: dict[str, tuple[int, Row]] = {}
        self._load()

    @property
    def directory(self) -> Path:
        return self._dir

    @property
    def fingerprint(self) -> str:
        return self._fp

    def _open_manifest(self, meta: dict[str, Any]) -> None:
        path = self._dir / _MANIFEST
        if path.exists():
            try:
                found = json.loads(path.read_text(encoding="utf-8"))
                old = found["fingerprint"]
            except (OSError, ValueError, KeyError, TypeError) as e:
                raise StoreMismatchError(
                    f"{self._dir} has an unreadable {_MANIFEST} ({e}); use a new --out or delete it"
                ) from e
            if old != self._fp:
                raise StoreMismatchError(
                    f"{self._dir} was made by a different scenario (fingerprint {str(old)[:12]}… "
                    f"≠ {self._fp[:12]}…); use a new --out or delete it"
                )
            return
        if self._rows_dir.is_dir() and any(self._rows_dir.glob("*.json")):
            raise StoreMismatchError(
                f"{self._dir} has result rows but no {_MANIFEST}; use a new --out or delete it"
            )
        self._dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, {"format": _FORMAT, "fingerprint": self._fp, "meta": meta})

    def _load(self) -> None:
        for tmp in self._rows_dir.glob(".*.tmp"):  # a write cut short by a kill
            tmp.unlink(missing_ok=True)
        for path in sorted(self._rows_dir.glob("*.json")):
            try:
                rec = json.loads(path.read_text(encoding="utf-8"))
                key, index, row = rec["key"], int(rec["index"]), rec["row"]
            except (OSError, ValueError, KeyError, TypeError):
                # Only possible after a power loss despite fsync; the task simply reruns.
                logger.warning("ignoring unreadable result row %s; its task will rerun", path)
                continue
            if self._row_path(key) != path:
                logger.warning("ignoring misnamed result row %s", path)
                continue
            self._cache[key] = (index, row)

    def _row_path(self, key: str) -> Path:
        # Keys contain "/" and "="; a hash gives a safe, fixed-length file name.
        return self._rows_dir / (hashlib.sha256(key.encode("utf-8")).hexdigest()[:40] + ".json")

    def __len__(self) -> int:
        return len(self._cache)

    def __contains__(self, key: object) -> bool:
        return key in self._cache

    def done_keys(self, *, include_failed: bool = True) -> set[str]:
        """Keys with a stored row; with ``include_failed=False`` only successful ones."""
        return {
            k
            for k, (_, row) in self._cache.items()
            if include_failed or row.get("status") == STATUS_OK
        }

    def get(self, key: str) -> Row | None:
        """The stored row of ``key`` (a copy), or None."""
        hit = self._cache.get(key)
        return None if hit is None else dict(hit[1])

    def put(self, key: str, row: Mapping[str, Any], *, index: int, tb: str | None = None) -> None:
        """Store ``row`` for ``key`` atomically (replacing an older row of that key).

        ``row`` must already contain the reserved columns; ``index`` is the task's position
        in its run (used by :meth:`rows` when no order is given); ``tb`` is an optional
        traceback kept in the file for debugging, not in the table.
        """
        rec = {"key": key, "index": int(index), "row": dict(row), "traceback": tb}
        text = json.dumps(rec, allow_nan=True)  # NaN metrics are legal values in a row
        path = self._row_path(key)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=self._rows_dir)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())  # the data is on disk before the name points at it
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _fsync_dir(self._rows_dir)
        self._cache[key] = (int(index), json.loads(text)["row"])

    def rows(self, order: Sequence[str] | None = None) -> list[Row]:
        """Stored rows (copies).

        With ``order`` (task keys), the rows of those keys in that order, skipping keys
        without a row; without it, every row sorted by task index then key.
        """
        if order is not None:
            return [dict(self._cache[k][1]) for k in order if k in self._cache]
        items = sorted(self._cache.items(), key=lambda kv: (kv[1][0], kv[0]))
        return [dict(row) for _, (_, row) in items]

    def columns(self, order: Sequence[str] | None = None) -> list[str]:
        """The reserved columns, then every other column in order of first appearance."""
        cols = list(RESERVED_COLUMNS)
        seen = set(cols)
        for row in self.rows(order):
            for c in row:
                if c not in seen:
                    seen.add(c)
                    cols.append(c)
        return cols

    def write_table(
        self,
        path: Path | str,
        columns: Sequence[str] | None = None,
        *,
        order: Sequence[str] | None = None,
    ) -> Path:
        """Write the rows as a table, atomically, replacing an older table.

        Parameters
        ----------
        path
            ``*.csv`` (csv module, ``\\n`` line ends, missing/None cells empty, floats by
            ``repr``) or ``*.parquet`` (needs pyarrow).
        columns
            Columns in order; default :meth:`columns`. A row lacking a column leaves it empty.
        order
            Task keys in the wanted row order; default the stored task index order.
        """
        path = Path(path)
        rows = self.rows(order)
        cols = list(columns) if columns is not None else self.columns(order)
        if path.suffix == ".parquet":
            return _write_parquet(path, rows, cols)

        def write(tmp: Path) -> None:
            with tmp.open("w", encoding="utf-8", newline="") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(cols)
                for row in rows:
                    w.writerow(["" if row.get(c) is None else row[c] for c in cols])

        return atomic_write(path, write, overwrite=True)


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_parquet(path: Path, rows: list[Row], cols: list[str]) -> Path:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as e:
        raise ScenarioError(
            "table path", str(path), "a .csv path (pyarrow is not installed)"
        ) from e
    table = pa.table({c: [row.get(c) for row in rows] for c in cols})
    return atomic_write(path, lambda tmp: pq.write_table(table, tmp), overwrite=True)


# ------------------------------------------------------------------- running a task


def _scalar(col: str, v: Any) -> Any:
    if v is None or isinstance(v, bool | int | float | str):
        return v
    if isinstance(v, np.generic) and np.ndim(v) == 0:
        return v.item()
    raise TypeError(f"column {col!r} is a {type(v).__name__}; a row holds JSON scalars only")


def _error_line(e: BaseException) -> str:
    msg = " ".join(str(e).split())
    line = f"{type(e).__name__}: {msg}" if msg else type(e).__name__
    return line if len(line) <= _MAX_ERROR_CHARS else line[: _MAX_ERROR_CHARS - 1] + "…"


def _execute(fn: Callable[[Any], Mapping[str, Any]], task: Any) -> tuple[Row, str | None]:
    """Run ``fn(task)`` and turn the outcome into a stored row (runs in the worker).

    Exceptions of ``fn`` (and a malformed row) become a failed row; KeyboardInterrupt and
    other BaseExceptions pass through.
    """
    key = task.key
    try:
        out = fn(task)
        if not isinstance(out, Mapping):
            raise TypeError(f"fn returned a {type(out).__name__}, not a dict")
        clash = [c for c in RESERVED_COLUMNS if c in out]
        if clash:
            raise ValueError(f"fn returned reserved column(s) {clash}")
        row: Row = {"key": key, "status": STATUS_OK, "error": None}
        for col, v in out.items():
            if not isinstance(col, str):
                raise TypeError(f"column name {col!r} is not a string")
            row[col] = _scalar(col, v)
        return row, None
    except Exception as e:
        return {
            "key": key,
            "status": STATUS_FAILED,
            "error": _error_line(e),
        }, traceback.format_exc()


# ------------------------------------------------------------------------ the report


@dataclass(frozen=True, slots=True)
class RunReport:
    """What :func:`run_tasks` did. ``rows`` are every task's stored row, in task order."""

    n_tasks: int
    n_skipped: int  #: already in the store before this run
    n_run: int
    n_ok: int  #: over all tasks, including skipped ones
    n_failed: int
    elapsed_s: float
    executor: str  #: "none", "inprocess", "pool" or "dask"
    workers: int
    rows: tuple[Row, ...] = field(repr=False)

    def failed(self) -> list[Row]:
        """The failed rows."""
        return [r for r in self.rows if r.get("status") == STATUS_FAILED]

    def to_json(self) -> dict[str, Any]:
        return {
            "n_tasks": self.n_tasks,
            "n_skipped": self.n_skipped,
            "n_run": self.n_run,
            "n_ok": self.n_ok,
            "n_failed": self.n_failed,
            "elapsed_s": self.elapsed_s,
            "executor": self.executor,
            "workers": self.workers,
            "failed": [{"key": r["key"], "error": r["error"]} for r in self.failed()],
        }


# ------------------------------------------------------------------------- run_tasks


def run_tasks(
    fn: Callable[[Any], Mapping[str, Any]],
    tasks: Iterable[Task],
    *,
    store: ResultStore,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    desc: str = "",
    retry_failed: bool = False,
) -> RunReport:
    """Run every task whose key is not yet in ``store``; return all rows in task order.

    Parameters
    ----------
    fn
        Top-level (importable, picklable) function ``fn(task) -> dict`` of JSON scalars,
        deterministic given the task.
    tasks
        Picklable values with unique one-line string keys.
    store
        Where finished rows go, each as soon as it finishes.
    jobs
        Local worker processes; default ``os.cpu_count()``; 1 runs in this process.
        Ignored when ``scheduler`` is given.
    scheduler
        Address of a running Dask scheduler, ``"tcp://HOST:PORT"`` (``"HOST:PORT"`` means
        tcp). The workers must have chaoswarm and ``fn``'s module importable.
    progress
        Show a tqdm bar on stderr (with ETA).
    desc
        Label of the bar.
    retry_failed
        Rerun tasks whose stored row is a failure.

    Raises
    ------
    ScenarioError
        Bad ``jobs``, duplicate or malformed task keys.
    ExecutorError
        ``fn`` or a task cannot be pickled, a worker died (:class:`WorkerLostError`), or
        the Dask scheduler cannot be reached. Finished rows are saved first.
    KeyboardInterrupt
        Re-raised after cancelling pending work; finished rows are saved, none is partial.
    """
    from tqdm import tqdm  # imported here: the CLI loads this module for every command

    t0 = time.perf_counter()
    tasks = list(tasks)
    keys = _check_keys(tasks)
    if scheduler is None:
        if jobs is None:
            jobs = os.cpu_count() or 1
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ScenarioError("jobs", jobs, "an integer >= 1")
    done = store.done_keys(include_failed=not retry_failed)
    todo = [(i, t) for i, t in enumerate(tasks) if t.key not in done]
    if todo:
        _check_picklable(fn, todo[0][1])

    bar = tqdm(
        total=len(tasks),
        initial=len(tasks) - len(todo),
        desc=desc or None,
        unit="task",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )

    def record(index: int, outcome: tuple[Row, str | None]) -> None:
        row, tb = outcome
        store.put(row["key"], row, index=index, tb=tb)
        if row["status"] == STATUS_FAILED:
            logger.warning("task %s failed: %s", row["key"], row["error"])
            logger.debug("task %s traceback:\n%s", row["key"], tb)
        bar.update(1)

    call = functools.partial(_execute, fn)
    executor, workers = "none", 0
    try:
        if not todo:
            pass
        elif scheduler is not None:
            executor = "dask"
            workers = _run_dask(call, todo, scheduler, record)
        elif jobs == 1:
            executor, workers = "inprocess", 1
            for i, t in todo:
                record(i, call(t))
        else:
            executor, workers = "pool", min(jobs, len(todo))
            _run_pool(call, todo, workers, record)
    finally:
        bar.close()

    rows = tuple(store.rows(keys))
    n_ok = sum(r.get("status") == STATUS_OK for r in rows)
    return RunReport(
        n_tasks=len(tasks),
        n_skipped=len(tasks) - len(todo),
        n_run=len(todo),
        n_ok=n_ok,
        n_failed=len(rows) - n_ok,
        elapsed_s=time.perf_counter() - t0,
        executor=executor,
        workers=workers,
        rows=rows,
    )


def _check_keys(tasks: list[Any]) -> list[str]:
    keys: list[str] = []
    seen: set[str] = set()
    for i, t in enumerate(tasks):
        k = getattr(t, "key", None)
        if not isinstance(k, str) or not k or "\n" in k or "\r" in k:
            raise ScenarioError(f"tasks[{i}].key", k, "a non-empty one-line string")
        if k in seen:
            raise ScenarioError(f"tasks[{i}].key", k, "a key unique among the tasks")
        seen.add(k)
        keys.append(k)
    return keys


def _check_picklable(fn: Callable[..., Any], task: Any) -> None:
    # Checked for every executor, so code that runs with jobs=1 also runs in parallel.
    for what, obj in (("fn", fn), ("task", task)):
        try:
            pickle.dumps(obj)
        except Exception as e:
            raise ExecutorError(
                f"{what} cannot be pickled ({_error_line(e)}); fn must be a top-level "
                "function and tasks plain frozen values"
            ) from e


Record = Callable[[int, tuple[Row, "str | None"]], None]


def _run_pool(call: Callable[[Any], Any], todo: list[tuple[int, Any]], workers: int,
              record: Record) -> None:  # fmt: skip
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        index_of: dict[Future[Any], int] = {}
        key_of: dict[Future[Any], str] = {}
        for i, t in todo:
            fut = pool.submit(call, t)
            index_of[fut], key_of[fut] = i, t.key
        pending = set(index_of)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            # Store in task order within a batch; the table order never depends on it.
            for fut in sorted(finished, key=index_of.__getitem__):
                try:
                    outcome = fut.result()
                except BrokenProcessPool as e:
                    raise WorkerLostError(
                        f"a worker process died ({_error_line(e)}); finished rows are saved, "
                        "rerun to resume"
                    ) from e
                except Exception as e:  # fn's own errors are rows already: this is transport
                    raise ExecutorError(
                        f"task {key_of[fut]!r} could not run in a worker process: "
                        f"{_error_line(e)}; finished rows are saved"
                    ) from e
                record(index_of[fut], outcome)
    except BaseException:
        _abort_pool(pool)
        raise
    pool.shutdown(wait=True)


def _abort_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel queued work and stop this pool's own workers now (Ctrl-C must be quick)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5.0)


def _run_dask(call: Callable[[Any], Any], todo: list[tuple[int, Any]], scheduler: str,
              record: Record) -> int:  # fmt: skip
    from distributed import Client, as_completed
    from distributed.scheduler import KilledWorker

    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    try:
        client = Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise ExecutorError(
            f"cannot reach the Dask scheduler at {address}: {_error_line(e)}"
        ) from e
    futures: list[Any] = []
    try:
        workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        # pure=False: fresh keys, so a cluster never hands back a cached result of an
        # earlier run with the same task.
        futures = client.map(call, [t for _, t in todo], pure=False)
        index_of = {f.key: i for f, (i, _) in zip(futures, todo, strict=True)}
        key_of = {f.key: t.key for f, (_, t) in zip(futures, todo, strict=True)}
        # with_results: the result comes with the completion, no extra round trip per task.
        done = as_completed(futures, with_results=True, raise_errors=False, loop=client.loop)
        for fut, result in done:
            if isinstance(result, KilledWorker):
                # Dask retried the task on several workers and each died: it is the culprit.
                k = key_of[fut.key]
                result = ({"key": k, "status": STATUS_FAILED, "error": _error_line(result)}, None)
            elif isinstance(result, BaseException):  # fn's own errors are rows already
                raise ExecutorError(
                    f"task {key_of[fut.key]!r} could not run on the Dask cluster: "
                    f"{_error_line(result)}; finished rows are saved"
                ) from result
            record(index_of[fut.key], result)
            fut.release()
    except BaseException:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()
    return workers
