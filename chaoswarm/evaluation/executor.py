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
:class:`StoreMismatchError` instead of mixing results of two experiments. The manifest
also keeps the run's *shape* (trials, modes): a store may grow (more trials resume) but
reopening it with a smaller or different shape is refused unless forced, so a finished
table is never silently replaced by a smaller one.

Dask fails loudly: :func:`preflight` refuses a malformed address at once, an unreachable
scheduler within seconds, and waits (saying so on the log) at most
``scheduler_timeout_s`` for a worker, all before the caller writes anything; during a
run, lost workers and the tasks the scheduler resubmits are logged, and a cluster left
without any worker for ``scheduler_timeout_s`` ends the run with :class:`ExecutorError`.

Failures: an exception raised by ``fn`` becomes a row with ``status="failed"`` and
``error="Type: message"`` (one line), and the other tasks go on; such rows are kept on
resume (``fn`` is deterministic, so it would fail again).
Failures of the machinery itself (a worker process died, the task could not be pickled
or imported on a Dask worker) are not written as rows: :func:`run_tasks` raises
:class:`ExecutorError` after saving every row that did finish, so a rerun resumes.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import multiprocessing
import os
import pickle
import re
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from chaoswarm.core.errors import ChaoswarmError, ScenarioError
from chaoswarm.core.files import write_json_atomic

logger = logging.getLogger(__name__)

#: Columns the runner owns; ``fn`` may not return them.
RESERVED_COLUMNS: tuple[str, str, str] = ("key", "status", "error")
STATUS_OK = "ok"
STATUS_FAILED = "failed"

_MANIFEST = "manifest.json"
_ROWS = ".rows"
_FORMAT = "chaoswarm.results/1"
_MAX_ERROR_CHARS = 400
#: How long a Dask cluster may have no worker before a run gives up, s (``--scheduler-timeout-s``).
DEFAULT_SCHEDULER_TIMEOUT_S = 60.0
#: How often the Dask run looks at the cluster's workers, s.
_WATCH_PERIOD_S = 1.0
#: How often "still waiting for a worker" is repeated, s.
_WAIT_NOTICE_S = 10.0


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
    shape
        What the rows of this run span besides the fingerprint, e.g. ``{"trials": 4,
        "modes": ["adaptive", "fixed"]}``, kept in the manifest. A store may only grow:
        reopening it with a shape that differs other than by larger integers (more
        trials) raises :class:`StoreMismatchError` unless ``force``.
    force
        Accept any shape (the outputs written from this run replace the old ones).

    Notes
    -----
    One process writes a store at a time (the runner's parent process; workers only
    return rows). Two concurrent runs on one directory are not supported.
    """

    def __init__(
        self,
        directory: Path | str,
        fingerprint: str,
        *,
        meta: Mapping[str, Any] | None = None,
        shape: Mapping[str, Any] | None = None,
        force: bool = False,
    ) -> None:
        if not isinstance(fingerprint, str) or not fingerprint:
            raise ScenarioError("fingerprint", fingerprint, "a non-empty string")
        self._dir = Path(directory)
        self._fp = fingerprint
        self._rows_dir = self._dir / _ROWS
        self._open_manifest(dict(meta or {}), None if shape is None else dict(shape), force)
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

    def _open_manifest(
        self, meta: dict[str, Any], shape: dict[str, Any] | None, force: bool
    ) -> None:
        path = self._dir / _MANIFEST
        record = {"format": _FORMAT, "fingerprint": self._fp, "meta": meta, "shape": shape}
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
            old_shape = found.get("shape")
            if shape is None or old_shape == shape:
                return
            why = None if old_shape is None or force else _shrinks(old_shape, shape)
            if why is not None:
                raise StoreMismatchError(
                    f"{self._dir} holds a finished result of another shape ({why}); it may only "
                    "grow: use another --out or --force to replace it"
                )
            write_json_atomic(path, record, overwrite=True)
            return
        if self._rows_dir.is_dir() and any(self._rows_dir.glob("*.json")):
            raise StoreMismatchError(
                f"{self._dir} has result rows but no {_MANIFEST}; use a new --out or delete it"
            )
        self._dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, record)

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


def _shrinks(old: Mapping[str, Any], new: Mapping[str, Any]) -> str | None:
    """Why ``new`` is not ``old`` grown (an integer may increase, nothing else may change)."""
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        grows = isinstance(a, int) and isinstance(b, int) and b >= a
        if a != b and not grows:
            return f"{k} {json.dumps(a)} → {json.dumps(b)}"
    return None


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
        """Every field but the rows, and the failed tasks' keys and errors."""
        counts = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "rows"}
        return counts | {"failed": [{"key": r["key"], "error": r["error"]} for r in self.failed()]}


# ------------------------------------------------------------------------- run_tasks


def run_tasks(
    fn: Callable[[Any], Mapping[str, Any]],
    tasks: Iterable[Task],
    *,
    store: ResultStore,
    jobs: int | None = None,
    scheduler: str | None = None,
    scheduler_timeout_s: float = DEFAULT_SCHEDULER_TIMEOUT_S,
    progress: bool = True,
    desc: str = "",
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
        Address of a running Dask scheduler (see :func:`parse_scheduler`). The workers
        must have chaoswarm and ``fn``'s module importable.
    scheduler_timeout_s
        How long the cluster may have no worker (at the start or after losing them all)
        before the run gives up, s. Waiting is logged (``logging`` WARNING, on stderr in
        the CLI), as are lost workers and the tasks the scheduler resubmits.
    progress
        Show a tqdm bar on stderr (with ETA).
    desc
        Label of the bar.

    Raises
    ------
    ScenarioError
        Bad ``jobs`` or ``scheduler``, duplicate or malformed task keys.
    ExecutorError
        ``fn`` or a task cannot be pickled, a worker died (:class:`WorkerLostError`), the
        Dask scheduler cannot be reached or has no worker for ``scheduler_timeout_s``.
        Finished rows are saved first.
    KeyboardInterrupt
        Re-raised after cancelling pending work; finished rows are saved, none is partial.
    """
    t0 = time.perf_counter()
    tasks = list(tasks)
    keys = _check_keys(tasks)
    if scheduler is None:
        jobs = _check_jobs(os.cpu_count() or 1 if jobs is None else jobs)
    done = store.done_keys()
    todo = [(i, t) for i, t in enumerate(tasks) if t.key not in done]
    if todo:
        _check_picklable(fn, todo[0][1])
    executor, workers = _dispatch(
        functools.partial(_execute, fn),
        todo,
        store,
        jobs=jobs,
        scheduler=scheduler,
        timeout_s=scheduler_timeout_s,
        bar=_bar(len(tasks), len(tasks) - len(todo), desc, progress),
    )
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


@dataclass(frozen=True)
class Execution:
    """Where and how an evaluation's tasks run: the execution settings of :func:`run_tasks`.

    The experiment, compare, the sweep and the GA take one of these (the CLI builds it
    from ``--jobs``, ``--scheduler``, ``--scheduler-timeout-s`` and the terminal) and hand
    it on unchanged; this keeps that hand-over in one place. The default runs on every
    local core without a progress bar.
    """

    jobs: int | None = None  #: local worker processes (see :func:`run_tasks`)
    scheduler: str | None = None  #: Dask scheduler address, or None for local workers
    scheduler_timeout_s: float = DEFAULT_SCHEDULER_TIMEOUT_S  #: s without a worker
    progress: bool = False  #: tqdm bar on stderr

    def preflight(self) -> None:
        """:func:`preflight` of these settings, before anything is written."""
        preflight(jobs=self.jobs, scheduler=self.scheduler, timeout_s=self.scheduler_timeout_s)

    def run(
        self,
        fn: Callable[[Any], Mapping[str, Any]],
        tasks: Iterable[Task],
        store: ResultStore,
        desc: str = "",
    ) -> RunReport:
        """:func:`run_tasks` of ``fn`` over ``tasks`` into ``store`` with these settings."""
        return run_tasks(
            fn,
            tasks,
            store=store,
            jobs=self.jobs,
            scheduler=self.scheduler,
            scheduler_timeout_s=self.scheduler_timeout_s,
            progress=self.progress,
            desc=desc,
        )


#: Every local core, no progress bar: what the evaluation functions use when given nothing.
DEFAULT_EXECUTION = Execution()


def _bar(total: int, initial: int, desc: str, progress: bool) -> Any:
    from tqdm import tqdm  # imported here: the CLI loads this module for every command

    return tqdm(
        total=total,
        initial=initial,
        desc=desc or None,
        unit="task",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )


def _dispatch(
    call: Callable[[Any], tuple[Row, str | None]],
    todo: list[tuple[int, Any]],
    store: ResultStore,
    *,
    jobs: int | None,
    scheduler: str | None,
    timeout_s: float,
    bar: Any,
) -> tuple[str, int]:
    """Run ``todo`` on the chosen executor, storing each row as it comes; (executor, workers)."""

    def record(index: int, outcome: tuple[Row, str | None]) -> None:
        row, tb = outcome
        store.put(row["key"], row, index=index, tb=tb)
        if row["status"] == STATUS_FAILED:
            logger.warning("task %s failed: %s", row["key"], row["error"])
            logger.debug("task %s traceback:\n%s", row["key"], tb)
        bar.update(1)

    try:
        if not todo:
            return "none", 0
        if scheduler is not None:
            return "dask", _run_dask(call, todo, parse_scheduler(scheduler), timeout_s, record)
        if jobs == 1:
            for i, t in todo:
                record(i, call(t))
            return "inprocess", 1
        workers = min(int(jobs or 1), len(todo))
        _run_pool(call, todo, workers, record)
        return "pool", workers
    finally:
        bar.close()


def _check_jobs(jobs: Any) -> int:
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ScenarioError("--jobs", jobs, "an integer >= 1")
    return jobs


def _check_timeout(timeout_s: Any) -> float:
    ok = isinstance(timeout_s, int | float) and not isinstance(timeout_s, bool)
    if not ok or not math.isfinite(timeout_s) or timeout_s <= 0:
        raise ScenarioError("--scheduler-timeout-s", timeout_s, "a number of seconds > 0")
    return float(timeout_s)


#: Schemes of Dask's comms that a scheduler can listen on.
_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_HOST_PORT = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


def parse_scheduler(address: str) -> str:
    """The Dask scheduler address ``address`` in full (``"HOST:PORT"`` means tcp), or raise.

    Accepted: ``SCHEME://HOST:PORT`` with a scheme of Dask's comms (tcp, tls, ws, wss, ucx)
    and a port in 1–65535, or ``inproc://…`` (a scheduler in this process, for tests).

    Raises
    ------
    ScenarioError
        Anything else (``"not a url"``, ``"http://127.0.0.1:1"``), naming ``--scheduler``.
    """
    allowed = "a Dask scheduler address tcp://HOST:PORT (or tls://, ws://, wss://, ucx://)"
    text = address.strip() if isinstance(address, str) else ""
    if text.startswith("inproc://") and len(text) > len("inproc://"):
        return text
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    m = _HOST_PORT.fullmatch(rest)
    if scheme not in _SCHEMES or m is None or not 1 <= int(m[2]) <= 65535:
        raise ScenarioError("--scheduler", address, allowed)
    return f"{scheme}://{rest}"


def preflight(*, jobs: int | None, scheduler: str | None, timeout_s: float) -> None:
    """Check the executor settings before anything is written.

    ``jobs`` must be >= 1 (or None), ``timeout_s`` > 0, and a ``scheduler`` well formed,
    reachable within ``min(timeout_s, 10)`` s and with a worker within ``timeout_s``
    (waiting is logged); the connection is closed again.

    Raises
    ------
    ScenarioError
        A malformed ``jobs``, ``timeout_s`` or ``scheduler``.
    ExecutorError
        The scheduler cannot be reached, or no worker joined it within ``timeout_s``.
    """
    timeout_s = _check_timeout(timeout_s)
    if scheduler is None:
        if jobs is not None:
            _check_jobs(jobs)
        return
    address = parse_scheduler(scheduler)
    client = _connect(address, min(timeout_s, 10.0))
    try:
        _DaskWatch(client, address, timeout_s).wait()
    finally:
        client.close()


def _connect(address: str, timeout_s: float) -> Any:
    from distributed import Client

    try:
        return Client(address, timeout=f"{timeout_s:g}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise ExecutorError(
            f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s: {_error_line(e)}"
        ) from None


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


def _run_dask(call: Callable[[Any], Any], todo: list[tuple[int, Any]], address: str,
              timeout_s: float, record: Record) -> int:  # fmt: skip
    from distributed.scheduler import KilledWorker

    client = _connect(address, min(timeout_s, 10.0))
    futures: list[Any] = []
    try:
        watch = _DaskWatch(client, address, timeout_s, running=True)
        # pure=False: fresh keys, so a cluster never hands back a cached result of an
        # earlier run with the same task.
        futures = client.map(call, [t for _, t in todo], pure=False)
        index_of = {f.key: i for f, (i, _) in zip(futures, todo, strict=True)}
        watch.key_of = {f.key: t.key for f, (_, t) in zip(futures, todo, strict=True)}
        watch.pending = set(watch.key_of)
        for fut, result in _completed(client, futures, watch):
            if isinstance(result, KilledWorker):
                # Dask retried the task on several workers and each died: it is the culprit.
                k = watch.key_of[fut.key]
                result = ({"key": k, "status": STATUS_FAILED, "error": _error_line(result)}, None)
            elif isinstance(result, BaseException):  # fn's own errors are rows already
                raise ExecutorError(
                    f"task {watch.key_of[fut.key]!r} could not run on the Dask cluster: "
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
    return watch.most


def _completed(client: Any, futures: list[Any], watch: _DaskWatch) -> Iterator[tuple[Any, Any]]:
    """(future, result) as they finish, looking at the cluster's workers while waiting."""
    from distributed import as_completed

    # with_results: the result comes with the completion, no extra round trip per task.
    done = as_completed(futures, with_results=True, raise_errors=False, loop=client.loop)
    while not done.is_empty():
        batch = done.next_batch(block=False)
        if not batch:
            watch.poll()
            time.sleep(0.02)
            continue
        for fut, result in batch:
            watch.pending.discard(fut.key)
            yield fut, result


class _DaskWatch:
    """Says on the log when the cluster has no worker, loses one, or gets one back.

    Polled by the run at most every ``_WATCH_PERIOD_S``; raises :class:`ExecutorError`
    when no worker has been there for ``timeout_s``.
    """

    def __init__(
        self, client: Any, address: str, timeout_s: float, *, running: bool = False
    ) -> None:
        self.client, self.address, self.timeout_s = client, address, timeout_s
        self.running = running  #: rows may have been saved: say that a rerun resumes
        self.key_of: dict[Any, str] = {}
        self.pending: set[Any] = set()
        self.workers: set[str] = set()
        self.processing: dict[str, set[Any]] = {}
        self.empty_since: float | None = None
        self.next_poll = self.next_notice = 0.0
        self.most = 0
        self.poll(force=True)

    def wait(self) -> None:
        """Return once the cluster has a worker; raise after ``timeout_s`` without one."""
        while not self.workers:
            time.sleep(0.1)
            self.poll()

    def _look(self) -> set[str]:
        try:
            info = self.client.scheduler_info(n_workers=-1).get("workers", {})
            self.processing = {w: set(k) for w, k in self.client.processing().items()}
        except (OSError, TimeoutError) as e:
            raise ExecutorError(
                f"lost the Dask scheduler at {self.address}: {_error_line(e)}; "
                "finished rows are saved, rerun to resume"
            ) from None
        return set(info)

    def poll(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self.next_poll:
            return
        self.next_poll = now + _WATCH_PERIOD_S
        before = self.processing
        workers = self._look()
        for w in sorted(self.workers - workers):
            keys = sorted(
                self.key_of.get(k, str(k)) for k in before.get(w, ()) if k in self.pending
            )
            shown = (": " + ", ".join(keys[:5]) + (" …" if len(keys) > 5 else "")) if keys else ""
            logger.warning(
                "Dask worker %s was lost; the scheduler resubmits its %d unfinished task(s)%s",
                w, len(keys), shown,
            )  # fmt: skip
        self.workers = workers
        self.most = max(self.most, len(workers))
        self._check_empty(now)

    def _check_empty(self, now: float) -> None:
        if self.workers:
            if self.empty_since is not None:
                logger.warning("a Dask worker joined %s; running", self.address)
            self.empty_since = None
            return
        if self.empty_since is None:
            self.empty_since, self.next_notice = now, now + _WAIT_NOTICE_S
            logger.warning(
                "the Dask scheduler at %s has no worker; waiting up to %g s for one "
                "(--scheduler-timeout-s; start one with: dask worker %s)",
                self.address, self.timeout_s, self.address,
            )  # fmt: skip
        elif now - self.empty_since >= self.timeout_s:
            raise ExecutorError(
                f"no Dask worker at {self.address} for {self.timeout_s:g} s (--scheduler-timeout-s)"
                + ("; finished rows are saved, rerun to resume" if self.running else "")
            )
        elif now >= self.next_notice:
            self.next_notice = now + _WAIT_NOTICE_S
            logger.warning(
                "still no Dask worker at %s after %.0f s; waiting",
                self.address,
                now - self.empty_since,
            )
