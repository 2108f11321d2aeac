"""Parameter sweeps: a grid of scenario overrides, every point flown as a paired experiment.

A sweep file (TOML) names a base scenario and a ``[grid]`` of axes, each a dotted
scenario path with a list of values. The grid is the Cartesian product of the axes
(the first axis varies slowest). Every point runs every trial in every mode, and trial
``i`` uses ``trial_seed(scenario.seed, i)`` at every point, so points differ only by the
swept values and modes are paired by trial as in :mod:`chaoswarm.evaluation.experiment`.

Every point's scenario is built and validated before anything runs or is written: an
unknown path or a value the scenario rejects is a :class:`~chaoswarm.core.errors.ScenarioError`
naming the sweep file and the path. The runs are tasks for
:func:`chaoswarm.evaluation.executor.run_tasks` (local pool or Dask, resumable, failures recorded
as rows), keyed ``"point=3/trial=1/mode=adaptive"``; each task carries its point's
:class:`~chaoswarm.mission.scenario.Scenario` and is flown by :func:`chaoswarm.evaluation.experiment.run_trial`.

Outputs in ``DIR``: ``runs.csv``, ``summary.csv``, heatmaps and degradation curves
(PNG) and ``report.md``, which says in words where adaptation pays (docs/sweeps.md).

Choices (documented in docs/sweeps.md, tested in tests/test_sweep.py):

* Per-mode statistics at a point use every finished run of that mode; the
  adaptive-vs-fixed comparison uses the paired set (trials finished in both modes).
* The 95 % CI is the t-interval ``mean ± t_{0.975, n−1}·s/√n`` (empty when n < 2).
* Marginal views (heatmap cells, curve points, the report's per-axis sentences) pool
  the runs of every point that has those axis values, i.e. average over the other axes;
  the test there is Mann–Whitney on the pooled paired runs.
* ``trials`` and ``modes`` are outside the store fingerprint (rows are keyed by them),
  so a sweep can be extended with more trials and resume, as experiments do; the grid
  and every point's scenario content are inside it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import trial_seed
from chaoswarm.evaluation.experiment import METRICS, PHYSICS_METRICS, TrialTask, run_trial
from chaoswarm.mission.scenario import (
    Mode,
    PlantKind,
    Scenario,
    apply_overrides,
    build_dataclass,
    read_toml,
    scenario_from_dict,
)

logger = logging.getLogger(__name__)

#: Metrics summarised per point and mode (fractions); the physics ones only when present.
SUMMARY_METRICS = ("coverage", "region_coverage")
SUMMARY_PHYSICS_METRICS = ("true_coverage", "false_claimed")
ALPHA = 0.05  #: significance level of every verdict in report.md
CI_LEVEL = 0.95

#: Scenario keys a sweep may not put on an axis, and why.
_FORBIDDEN_AXES = {
    "seed": "a scenario path other than seed (trial seeds derive from it; set the sweep's seed)",
}
#: Unit shown after a value in report.md, by the suffix of the path's last part.
_UNITS = {
    "_s": " s",
    "_mps": " m/s",
    "_m": " m",
    "_deg": "°",
    "_deg_s": "°/s",
    "_hz": " Hz",
    "_wh": " Wh",
}


# --- the sweep file ------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _SweepFile:
    """The raw shape of a sweep file (validated by :func:`build_dataclass`)."""

    base: str
    trials: int
    grid: Any
    modes: tuple[Mode, ...] = (Mode.ADAPTIVE, Mode.FIXED)
    plant: PlantKind | None = None
    seed: int | None = None
    name: str | None = None
    description: str = ""


@dataclass(frozen=True, slots=True)
class Axis:
    """One swept scenario key: its dotted path and the values it takes, in file order."""

    path: str
    values: tuple[Any, ...]

    @property
    def numeric(self) -> bool:
        """True when every value is an int or float (not bool): the curves use a real x axis."""
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)

    def to_json(self) -> dict[str, Any]:
        return {"path": self.path, "values": list(self.values)}


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    source
        The sweep file.
    base
        The base scenario file, resolved relative to the sweep file.
    trials
        Paired trials per point and mode, >= 1.
    modes
        Distinct modes flown at every point.
    axes
        The grid axes, in file order (the first varies slowest).
    plant
        Overrides ``mission.plant`` of every point when given.
    seed
        Overrides the base scenario's ``seed`` when given.
    """

    source: str
    base: Path
    trials: int
    modes: tuple[Mode, ...]
    axes: tuple[Axis, ...]
    plant: PlantKind | None = None
    seed: int | None = None
    name: str = "sweep"
    description: str = ""

    @property
    def n_points(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(a.path for a in self.axes)

    def fixed_overrides(self) -> dict[str, Any]:
        """The overrides every point shares (``seed``, ``plant``)."""
        out: dict[str, Any] = {}
        if self.seed is not None:
            out["seed"] = self.seed
        if self.plant is not None:
            out["mission.plant"] = self.plant.value
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "base": str(self.base),
            "trials": self.trials,
            "modes": [m.value for m in self.modes],
            "plant": None if self.plant is None else self.plant.value,
            "seed": self.seed,
            "grid": [a.to_json() for a in self.axes],
        }


def _flatten_grid(table: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``{"link": {"latency_s": [..]}}`` and ``{"link.latency_s": [..]}`` both give one axis."""
    out: list[tuple[str, Any]] = []
    for k, v in table.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out += _flatten_grid(v, path)
        else:
            out.append((path, v))
    return out


def _check_value(key: str, v: Any) -> None:
    """Axis values are TOML scalars, arrays or inline tables of such; floats must be finite."""
    if isinstance(v, bool | int | str):
        return
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ScenarioError(key, v, "finite numbers")
        return
    if isinstance(v, list):
        for x in v:
            _check_value(key, x)
        return
    if isinstance(v, dict):
        for x in v.values():
            _check_value(key, x)
        return
    raise ScenarioError(key, v, "numbers, strings, booleans, arrays or inline tables")


def _parse_axes(grid: Any) -> tuple[Axis, ...]:
    if not isinstance(grid, dict) or not grid:
        raise ScenarioError(
            "grid", grid, 'a [grid] table of dotted scenario paths, e.g. "link.latency_s" = [0.0]'
        )
    axes: list[Axis] = []
    seen: set[str] = set()
    for path, values in _flatten_grid(grid):
        key = f'grid."{path}"'
        parts = path.split(".")
        if any(not p.strip() or p != p.strip() for p in parts):
            raise ScenarioError(key, values, "a dotted path of non-empty names")
        if path in _FORBIDDEN_AXES:
            raise ScenarioError(key, values, _FORBIDDEN_AXES[path])
        if path in seen:
            raise ScenarioError(key, values, "a path given once in [grid]")
        for other in seen:
            if path.startswith(other + ".") or other.startswith(path + "."):
                raise ScenarioError(key, values, f"a path that does not overlap {other!r}")
        seen.add(path)
        if not isinstance(values, list) or not values:
            raise ScenarioError(key, values, "a non-empty array of values")
        distinct: list[Any] = []
        for v in values:
            _check_value(key, v)
            if any(v == d for d in distinct):
                raise ScenarioError(
                    key, values, "distinct values (a repeated value repeats points)"
                )
            distinct.append(v)
        axes.append(Axis(path, tuple(values)))
    return tuple(axes)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (the scenarios of its points are not built yet).

    Raises
    ------
    ScenarioError
        Unknown key, bad value or malformed grid, naming the sweep file and the key.
    """
    src = str(path)
    raw = read_toml(path)
    try:
        f = build_dataclass(_SweepFile, raw, "")
        if f.trials < 1:
            raise ScenarioError("trials", f.trials, "an integer >= 1")
        if not f.modes:
            raise ScenarioError("modes", [], "at least one mode")
        if len(set(f.modes)) != len(f.modes):
            raise ScenarioError("modes", [m.value for m in f.modes], "distinct modes")
        if f.seed is not None and f.seed < 0:
            raise ScenarioError("seed", f.seed, "an integer >= 0")
        if f.name is not None and not f.name.strip():
            raise ScenarioError("name", f.name, "a non-empty string")
        if not f.base.strip():
            raise ScenarioError("base", f.base, "a scenario file path")
        axes = _parse_axes(f.grid)
        if f.plant is not None and "mission.plant" in {a.path for a in axes}:
            raise ScenarioError(
                "plant", f.plant.value, 'nothing when "mission.plant" is a grid axis'
            )
        base = Path(f.base)
        if not base.is_absolute():
            base = Path(path).parent / base
        if not base.is_file():
            raise ScenarioError("base", f.base, f"an existing scenario file (looked for {base})")
    except ScenarioError as e:
        raise (e if e.file else e.with_file(src)) from None
    return SweepSpec(
        source=src,
        base=base,
        trials=f.trials,
        modes=f.modes,
        axes=axes,
        plant=f.plant,
        seed=f.seed,
        name=f.name or Path(path).stem,
        description=f.description,
    )


# --- points --------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SweepPoint:
    """One grid point: its index, its swept values (path, value) in axis order, its scenario."""

    index: int
    values: tuple[tuple[str, Any], ...]
    scenario: Scenario = field(repr=False)

    def value(self, path: str) -> Any:
        return dict(self.values)[path]

    def label(self) -> str:
        """``"link.latency_s = 0.1, gnss.sigma_m = 1"``."""
        return ", ".join(f"{p} = {_fmt(v)}" for p, v in self.values)


def _norm_key(key: str) -> str:
    """``"fleet[0].cruise_speed_mps"`` -> ``"fleet.0.cruise_speed_mps"``."""
    return re.sub(r"\[(\d+)\]", r".\1", key)


def _culprit(err_key: str, values: tuple[tuple[str, Any], ...]) -> tuple[str, Any] | None:
    """The swept (path, value) a scenario error is about, or None if it is about none alone."""
    k = _norm_key(err_key)
    hits = [
        (p, v)
        for p, v in values
        if k == p or p.startswith(k + ".") or k.startswith(p + ".") or k.startswith(p + "[")
    ]
    return max(hits, key=lambda pv: len(pv[0])) if hits else None


def build_points(spec: SweepSpec) -> tuple[SweepPoint, ...]:
    """Build and validate the scenario of every grid point, before anything runs.

    Raises
    ------
    ScenarioError
        The base scenario is invalid (naming the base file), or a point's overrides are
        (naming the sweep file and the swept path, with the scenario's complaint).
    """
    raw = read_toml(spec.base)
    fixed = spec.fixed_overrides()
    base_src = str(spec.base)
    try:
        scenario_from_dict(apply_overrides(raw, fixed), source=base_src)
    except ScenarioError as e:
        raise ScenarioError(
            e.key, e.value, f"{e.allowed} (in the base scenario of {spec.source})", file=base_src
        ) from None
    points: list[SweepPoint] = []
    for i, combo in enumerate(itertools.product(*(a.values for a in spec.axes))):
        values = tuple(zip(spec.paths, combo, strict=True))
        try:
            sc = scenario_from_dict(
                apply_overrides(raw, {**fixed, **dict(values)}), source=base_src
            )
        except ScenarioError as e:
            where = f"{e.allowed} ({_norm_key(e.key)} of {spec.base.name}, point {i})"
            hit = _culprit(e.key, values)
            if hit is None:  # a combination is invalid, no single axis: name them all
                raise ScenarioError("grid", dict(values), where, file=spec.source) from None
            raise ScenarioError(f'grid."{hit[0]}"', hit[1], where, file=spec.source) from None
        points.append(SweepPoint(i, values, sc))
    return tuple(points)


# --- tasks ---------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SweepTask:
    """One (point, trial, mode) run: a :class:`TrialTask` on the point's scenario."""

    point: int
    values: tuple[tuple[str, Any], ...]
    trial: TrialTask

    @property
    def key(self) -> str:
        return f"point={self.point}/{self.trial.key}"


def run_sweep_task(task: SweepTask) -> dict[str, Any]:
    """Executor task: fly the trial with :func:`chaoswarm.evaluation.experiment.run_trial`.

    The swept values are not in the stored row (they may be arrays, and a row holds
    scalars); :func:`run_sweep` adds them from the task list.
    """
    return run_trial(task.trial)


def sweep_tasks(spec: SweepSpec, points: Sequence[SweepPoint]) -> list[SweepTask]:
    """Every point × trial × mode, in that nesting order. Seeds do not depend on the point."""
    return [
        SweepTask(
            p.index,
            p.values,
            TrialTask(p.scenario, i, m, p.scenario.mission.plant, trial_seed(p.scenario.seed, i)),
        )
        for p in points
        for i in range(spec.trials)
        for m in spec.modes
    ]


def sweep_fingerprint(spec: SweepSpec, points: Sequence[SweepPoint]) -> str:
    """Identity of a sweep's rows: the grid, the base scenario and every point's scenario."""
    from chaoswarm.evaluation.executor import fingerprint_of

    base = scenario_from_dict(
        apply_overrides(read_toml(spec.base), spec.fixed_overrides()), source=str(spec.base)
    )
    return fingerprint_of(
        {
            "kind": "sweep",
            "grid": [a.to_json() for a in spec.axes],
            "base": base.fingerprint(),
            "points": [p.scenario.fingerprint() for p in points],
        }
    )


# --- statistics ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MeanCI:
    """Mean and two-sided t-interval of a sample; ``lo``/``hi`` are None when n < 2."""

    n: int
    mean: float | None
    lo: float | None
    hi: float | None

    def to_json(self) -> dict[str, Any]:
        return {"n": self.n, "mean": self.mean, "lo": self.lo, "hi": self.hi}


def mean_ci(x: Sequence[float] | np.ndarray, level: float = CI_LEVEL) -> MeanCI:
    """Mean and ``level`` t-interval ``mean ± t_{(1+level)/2, n−1}·s/√n`` of ``x`` (shape (n,)).

    Non-finite values are left out (n counts the finite ones). With n = 0 the mean is
    None; with n = 1 the interval is None; identical values give a zero-width interval.
    """
    from scipy import stats as sps

    a = np.asarray(x, dtype=np.float64)
    a = a[np.isfinite(a)]
    n = int(a.size)
    if n == 0:
        return MeanCI(0, None, None, None)
    m = float(np.mean(a))
    if n < 2:
        return MeanCI(n, m, None, None)
    s = float(np.std(a, ddof=1))
    half = float(sps.t.ppf(0.5 + level / 2.0, n - 1)) * s / math.sqrt(n)
    return MeanCI(n, m, m - half, m + half)


@dataclass(frozen=True, slots=True)
class Comparison:
    """Adaptive vs fixed coverage over a set of paired runs (a point or a marginal cell)."""

    n: int  #: paired runs
    adaptive: float
    fixed: float
    delta: MeanCI  #: paired differences adaptive − fixed, fraction
    p: float | None  #: two-sided Mann–Whitney p; None when n < 2
    a12: float | None
    wins: int
    losses: int
    ties: int

    @property
    def verdict(self) -> str:
        """ "pays" / "hurts" (p < α and the mean difference's sign) or "ns"."""
        if self.p is None or self.p >= ALPHA or self.delta.mean in (None, 0.0):
            return "ns"
        return "pays" if self.delta.mean > 0 else "hurts"


def _compare(a: np.ndarray, f: np.ndarray) -> Comparison | None:
    from chaoswarm.evaluation.stats import mann_whitney, pairwise_record, vargha_delaney_a12

    if a.size == 0:
        return None
    rec = pairwise_record(a, f)
    tested = a.size >= 2
    return Comparison(
        n=int(a.size),
        adaptive=float(np.mean(a)),
        fixed=float(np.mean(f)),
        delta=mean_ci(a - f),
        p=mann_whitney(a, f).p if tested else None,
        a12=vargha_delaney_a12(a, f) if tested else None,
        wins=rec.wins,
        losses=rec.losses,
        ties=rec.ties,
    )


class _Table:
    """Finished rows indexed by point, mode and trial."""

    def __init__(self, rows: list[dict[str, Any]], points: Sequence[SweepPoint]) -> None:
        self.points = points
        self.ok: dict[int, dict[str, dict[int, dict[str, Any]]]] = {p.index: {} for p in points}
        self.failed: dict[tuple[int, str], int] = {}
        for r in rows:
            if r.get("status") == "ok":
                self.ok[r["point"]].setdefault(r["mode"], {})[r["trial"]] = r
            else:
                k = (r["point"], r["mode"])
                self.failed[k] = self.failed.get(k, 0) + 1

    def values(self, pts: Sequence[int], mode: str, metric: str) -> np.ndarray:
        out = [
            r[metric] if r.get(metric) is not None else math.nan
            for p in pts
            for r in self.ok[p].get(mode, {}).values()
        ]
        return np.asarray(out, dtype=np.float64)

    def paired(self, pts: Sequence[int], metric: str = "coverage") -> tuple[np.ndarray, np.ndarray]:
        a: list[float] = []
        f: list[float] = []
        for p in pts:
            ra, rf = self.ok[p].get("adaptive", {}), self.ok[p].get("fixed", {})
            for t in sorted(set(ra) & set(rf)):
                a.append(ra[t][metric])
                f.append(rf[t][metric])
        return np.asarray(a, dtype=np.float64), np.asarray(f, dtype=np.float64)

    def compare(self, pts: Sequence[int]) -> Comparison | None:
        return _compare(*self.paired(pts))


def _both(modes: Sequence[str]) -> bool:
    return "adaptive" in modes and "fixed" in modes


def summarise_sweep(
    rows: list[dict[str, Any]], points: Sequence[SweepPoint], modes: Sequence[str]
) -> list[dict[str, Any]]:
    """summary.csv as dicts: one per (point, mode), in point then mode order.

    Columns: ``point``, the swept paths, ``mode``, ``n`` (finished runs), ``failed``, then
    ``<metric>_mean``, ``<metric>_ci_lo``, ``<metric>_ci_hi`` for coverage and region
    coverage (and true_coverage / false_claimed when the rows have them), then the
    point's adaptive-vs-fixed block, the same on each of its rows: ``n_paired``,
    ``delta_coverage`` (+ ``_ci_lo``/``_ci_hi``; paired adaptive − fixed, fraction),
    ``mwu_p``, ``mwu_p_holm`` (Holm over the points), ``a12``, ``wins``, ``losses``, ``ties``.
    Empty (None) where undefined.
    """
    from chaoswarm.evaluation.stats import holm

    tab = _Table(rows, points)
    metrics = list(SUMMARY_METRICS) + [
        k for k in SUMMARY_PHYSICS_METRICS if any(k in r for r in rows if r.get("status") == "ok")
    ]
    cmp = {p.index: tab.compare([p.index]) for p in points} if _both(modes) else {}
    tested = [i for i, c in cmp.items() if c is not None and c.p is not None]
    adjusted = dict(zip(tested, holm([cmp[i].p for i in tested]), strict=True)) if tested else {}
    out: list[dict[str, Any]] = []
    for p in points:
        c = cmp.get(p.index)
        block: dict[str, Any] = {}
        if _both(modes):
            block = {
                "n_paired": 0 if c is None else c.n,
                "delta_coverage": None if c is None else c.delta.mean,
                "delta_coverage_ci_lo": None if c is None else c.delta.lo,
                "delta_coverage_ci_hi": None if c is None else c.delta.hi,
                "mwu_p": None if c is None else c.p,
                "mwu_p_holm": adjusted.get(p.index),
                "a12": None if c is None else c.a12,
                "wins": None if c is None else c.wins,
                "losses": None if c is None else c.losses,
                "ties": None if c is None else c.ties,
            }
        for m in modes:
            d: dict[str, Any] = {"point": p.index, **dict(p.values), "mode": m}
            d["n"] = len(tab.ok[p.index].get(m, {}))
            d["failed"] = tab.failed.get((p.index, m), 0)
            for k in metrics:
                ci = mean_ci(tab.values([p.index], m, k))
                d[f"{k}_mean"], d[f"{k}_ci_lo"], d[f"{k}_ci_hi"] = ci.mean, ci.lo, ci.hi
            d.update(block)
            out.append(d)
    return out


# --- running -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` produced. ``to_json`` is what ``--json`` prints."""

    spec: SweepSpec
    points: int
    runs: int
    failed: int
    summary: list[dict[str, Any]]
    findings: str  #: the "where adaptation pays" section of report.md
    run: dict[str, Any] = field(default_factory=dict)  #: the executor's RunReport.to_json()

    def to_json(self) -> dict[str, Any]:
        return {
            "points": self.points,
            "runs": self.runs,
            "failed": self.failed,
            "summary": [dict(r) for r in self.summary],
        }


def run_sweep(
    spec: SweepSpec,
    *,
    out_dir: Path,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    plots: bool = True,
) -> SweepResult:
    """Build every point (failing before anything is written), run or resume, write the outputs.

    Parameters
    ----------
    spec
        From :func:`load_sweep`.
    out_dir
        Result directory (created only once every point is valid).
    jobs, scheduler, progress
        As :func:`chaoswarm.evaluation.executor.run_tasks`.
    plots
        Write the heatmaps and degradation curves.
    """
    from chaoswarm.evaluation.executor import ResultStore, run_tasks

    if scheduler is None and jobs is not None and jobs < 1:
        raise ScenarioError("--jobs", jobs, "an integer >= 1")
    points = build_points(spec)
    tasks = sweep_tasks(spec, points)
    store = ResultStore(
        out_dir,
        sweep_fingerprint(spec, points),
        meta={"kind": "sweep", "sweep": spec.name, "source": spec.source},
    )
    run = run_tasks(
        run_sweep_task,
        tasks,
        store=store,
        jobs=jobs,
        scheduler=scheduler,
        progress=progress,
        desc=f"{spec.name} sweep",
    )
    rows = _with_task_fields(list(run.rows), tasks)
    modes = tuple(m.value for m in spec.modes)
    summary = summarise_sweep(rows, points, modes)
    findings = render_findings(spec, points, rows)
    write_outputs(out_dir, spec, points, rows, summary, findings, plots=plots)
    return SweepResult(
        spec=spec,
        points=len(points),
        runs=len(rows),
        failed=sum(r.get("status") != "ok" for r in rows),
        summary=summary,
        findings=findings,
        run=run.to_json(),
    )


def _with_task_fields(rows: list[dict[str, Any]], tasks: list[SweepTask]) -> list[dict[str, Any]]:
    """Add point, swept values, trial, mode, plant and seed (failed rows carry only key/status/error)."""
    by_key = {t.key: t for t in tasks}
    out = []
    for r in rows:
        t = by_key[r["key"]]
        out.append(
            {
                **r,
                "point": t.point,
                **dict(t.values),
                "trial": t.trial.trial,
                "mode": t.trial.mode.value,
                "plant": t.trial.plant.value,
                "seed": t.trial.seed,
            }
        )
    return out


# --- outputs -------------------------------------------------------------------------------------


def _cell(v: Any) -> Any:
    """A swept value as a CSV cell: arrays, tables and booleans as JSON."""
    return json.dumps(v) if isinstance(v, bool | list | dict) else v


def _csv(rows: list[dict[str, Any]], cols: list[str], swept: Sequence[str]) -> str:
    from chaoswarm.evaluation.experiment import (
        _csv as experiment_csv,  # the same float formatting as trials.csv
    )

    return experiment_csv([{**r, **{p: _cell(r.get(p)) for p in swept}} for r in rows], cols)


def runs_columns(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[str]:
    """runs.csv columns: point, swept paths, trial, mode, plant, seed, status, metrics, extras, error."""
    cols = ["point", *spec.paths, "trial", "mode", "plant", "seed", "status", *METRICS]
    phys = [k for k in PHYSICS_METRICS if any(k in r for r in rows)]
    cols += phys
    skip = {*cols, "key", "error", "coverage_series"}
    cols += sorted({k for r in rows for k in r} - skip)
    return [*cols, "error"]


def write_outputs(
    out_dir: Path,
    spec: SweepSpec,
    points: Sequence[SweepPoint],
    rows: list[dict[str, Any]],
    summary: list[dict[str, Any]],
    findings: str,
    *,
    plots: bool = True,
) -> None:
    """runs.csv, summary.csv, report.md and (with ``plots``) the heatmap and curve PNGs."""
    from chaoswarm.core.files import write_text_atomic

    out_dir = Path(out_dir)
    write_text_atomic(
        out_dir / "runs.csv", _csv(rows, runs_columns(spec, rows), spec.paths), overwrite=True
    )
    scols = list(summary[0]) if summary else ["point", *spec.paths, "mode"]
    write_text_atomic(out_dir / "summary.csv", _csv(summary, scols, spec.paths), overwrite=True)
    pngs = sweep_plots(out_dir, spec, points, rows) if plots else []
    write_text_atomic(
        out_dir / "report.md",
        render_report(spec, points, rows, summary, findings, [p.name for p in pngs]),
        overwrite=True,
    )


# --- words ---------------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, bool | list | dict):
        return json.dumps(v)
    return str(v)


def _unit(path: str) -> str:
    last = path.rsplit(".", 1)[-1]
    for suffix in sorted(_UNITS, key=len, reverse=True):
        if last.endswith(suffix):
            return _UNITS[suffix]
    return ""


def _pp(x: float | None, sign: str = "+") -> str:
    """A coverage fraction difference in percentage points; 2 decimals below 1 pp."""
    if x is None:
        return "–"
    return f"{100 * x:{sign}.{1 if abs(x) >= 0.01 else 2}f} pp"


def _p(p: float | None) -> str:
    return "–" if p is None else (f"{p:.2g}" if p >= 0.001 else "< 0.001")


def _order(axis: Axis) -> list[int]:
    """Value indices in ascending order for numeric axes, file order otherwise."""
    idx = list(range(len(axis.values)))
    return sorted(idx, key=lambda i: axis.values[i]) if axis.numeric else idx


def _points_with(points: Sequence[SweepPoint], path: str, value: Any) -> list[int]:
    return [p.index for p in points if p.value(path) == value]


def _range_text(axis: Axis, group: list[int], order: list[int]) -> str:
    """Words for a run of consecutive axis values: "≤ 0.1 s", "≥ 3 m", "0.3–1 s", "= 5 m/s"."""
    name = axis.path
    u = _unit(axis.path)
    vals = [_fmt(axis.values[i]) for i in group]
    if not axis.numeric:
        return f"{name} = {', '.join(vals)}"
    first, last = order.index(group[0]), order.index(group[-1])
    if len(group) == len(order):
        return f"every {name} tested ({vals[0]}–{vals[-1]}{u})"
    if len(group) == 1:
        return f"{name} = {vals[0]}{u}"
    if first == 0:
        return f"{name} ≤ {vals[-1]}{u}"
    if last == len(order) - 1:
        return f"{name} ≥ {vals[0]}{u}"
    return f"{name} {vals[0]}–{vals[-1]}{u}"


def _p_bound(ps: list[float]) -> str:
    """ "p = 0.003" for one p, "p ≤ 0.02" for the largest of several, "p < 0.001" below that."""
    top = max(ps)
    if top < 0.001:
        return "p < 0.001"
    return f"p {'=' if len(ps) == 1 else '≤'} {_p(top)}"


def _group_text(verdict: str, axis: Axis, group: list[int], cmps: dict[int, Comparison]) -> str:
    """The claim about a run of consecutive axis values that share a verdict."""
    cs = [cmps[i] for i in group]
    ds = [c.delta.mean for c in cs if c.delta.mean is not None]
    ps = [c.p for c in cs if c.p is not None]
    u = _unit(axis.path)
    if verdict in ("pays", "hurts"):
        sign = 1.0 if verdict == "pays" else -1.0
        mags = sorted(sign * d for d in ds)
        lo, hi = _pp(mags[0], ""), _pp(mags[-1], "")
        span = lo if lo == hi else f"{lo[:-3]}–{hi}"
        who = "adaptive beats fixed" if verdict == "pays" else "fixed beats adaptive"
        return f"{who} by {span} ({_p_bound(ps)})"

    def one(i: int) -> str:
        label = f"{_fmt(axis.values[i])}{u}: " if len(group) > 1 else ""
        return f"{label}Δ = {_pp(cmps[i].delta.mean)}, p = {_p(cmps[i].p)}"

    parts = "; ".join(one(i) for i in group)
    if not ps:
        return f"there are too few paired runs to test ({parts})"
    return f"the difference is not significant ({parts})"


def _axis_sentence(axis: Axis, tab: _Table, points: Sequence[SweepPoint]) -> str:
    order = _order(axis)
    cmps = {i: tab.compare(_points_with(points, axis.path, axis.values[i])) for i in order}
    groups: list[tuple[str, list[int]]] = []
    for i in order:
        c = cmps[i]
        v = "none" if c is None else c.verdict
        if groups and groups[-1][0] == v:
            groups[-1][1].append(i)
        else:
            groups.append((v, [i]))
    clauses = []
    for v, g in groups:
        where = _range_text(axis, g, order)
        if v == "none":
            clauses.append(f"at {where} no trial finished in both modes")
            continue
        clauses.append(f"at {where} {_group_text(v, axis, g, cmps)}")
    text = "; ".join(clauses)
    pooled = " (pooled over the other axes)" if len(points[0].values) > 1 else ""
    return f"- **{axis.path}**{pooled}: {text[0].upper() + text[1:]}."


def _min_p(n: int) -> float | None:
    """Smallest two-sided Mann–Whitney p possible with n vs n (complete separation)."""
    from chaoswarm.evaluation.stats import mann_whitney

    if n < 2:
        return None
    return mann_whitney(np.arange(n, 2 * n, dtype=float), np.arange(n, dtype=float)).p


def render_findings(
    spec: SweepSpec, points: Sequence[SweepPoint], rows: list[dict[str, Any]]
) -> str:
    """The "Where adaptation pays" section of report.md, in words, from the numbers."""
    from chaoswarm.evaluation.stats import holm

    modes = [m.value for m in spec.modes]
    tab = _Table(rows, points)
    out = ["## Where adaptation pays", ""]
    if not _both(modes):
        out.append(
            "This sweep does not fly both `adaptive` and `fixed`, so there is no comparison; "
            "see the per-point means below."
        )
        return "\n".join(out) + "\n"
    allp = [p.index for p in points]
    overall = tab.compare(allp)
    if overall is None:
        out.append("No trial finished in both modes at any point: nothing to compare.")
        return "\n".join(out) + "\n"
    sig = "significant" if overall.verdict != "ns" else "not significant"
    out.append(
        f"Over all {len(points)} points ({overall.n} paired runs), adaptive covers "
        f"{100 * overall.adaptive:.1f}% and fixed {100 * overall.fixed:.1f}% on average: "
        f"Δ = {_pp(overall.delta.mean)} (95% CI {_pp(overall.delta.lo)} to {_pp(overall.delta.hi)}), "
        f"Mann–Whitney p = {_p(overall.p)} ({sig} at α = {ALPHA:g}), A12 = "
        f"{'–' if overall.a12 is None else f'{overall.a12:.2f}'}; adaptive wins {overall.wins}, "
        f"loses {overall.losses} and ties {overall.ties} of the paired runs."
    )
    out.append("")
    if len(points) > 1:
        for axis in spec.axes:
            if len(axis.values) > 1:
                out.append(_axis_sentence(axis, tab, points))
        out.append("")
    per = {p.index: tab.compare([p.index]) for p in points}
    tested = [i for i, c in per.items() if c is not None and c.p is not None]
    if len(points) > 1 and tested:
        adj = dict(zip(tested, holm([per[i].p for i in tested]), strict=True))
        pays = [i for i in tested if per[i].verdict == "pays"]
        hurts = [i for i in tested if per[i].verdict == "hurts"]
        holm_pays = [i for i in pays if adj[i] < ALPHA]
        holm_hurts = [i for i in hurts if adj[i] < ALPHA]
        out.append(
            f"Point by point, adaptation pays significantly (p < {ALPHA:g}, uncorrected) at "
            f"{len(pays)} of {len(tested)} tested points and hurts at {len(hurts)}; after Holm "
            f"correction over the points, {len(holm_pays)} gain(s) and {len(holm_hurts)} loss(es) "
            f"remain. With {len(tested)} tests, about {ALPHA * len(tested):.1f} would reach "
            "p < 0.05 by chance alone."
        )
        with_d = [i for i in tested if per[i].delta.mean is not None]
        best = max(with_d, key=lambda i: per[i].delta.mean)
        worst = min(with_d, key=lambda i: per[i].delta.mean)
        out.append(
            f"Largest gain: point {best} ({points[best].label()}), {_pp(per[best].delta.mean)} "
            f"(p = {_p(per[best].p)}). Largest loss or smallest gain: point {worst} "
            f"({points[worst].label()}), {_pp(per[worst].delta.mean)} (p = {_p(per[worst].p)})."
        )
        out.append("")
    ns = sorted({c.n for c in per.values() if c is not None})
    if ns:
        n = ns[0]
        floor = _min_p(n)
        note = f"Each point has {'–'.join(map(str, (ns[0], ns[-1]))) if len(ns) > 1 else n} paired trial(s)."
        if floor is None:
            note += " That is too few for any per-point test."
        elif floor >= ALPHA:
            note += (
                f" With n = {n} per mode no per-point difference can reach p < {ALPHA:g} "
                f"(the smallest possible Mann–Whitney p is {floor:.3f}), so read the per-point "
                "differences as descriptive and rely on the pooled per-axis statements."
            )
        elif n < 10:
            note += (
                f" That is a small sample: a per-point test only detects large effects "
                f"(the smallest possible p is {floor:.2g}); per-point non-significance is "
                "weak evidence of no effect."
            )
        out.append(note)
        out.append("")
    failed = sum(r.get("status") != "ok" for r in rows)
    if failed:
        out.append(
            f"{failed} run(s) failed and are left out; each comparison uses only the trials "
            "that finished in both modes (see runs.csv, column error)."
        )
        out.append("")
    return "\n".join(out) + "\n"


def render_report(
    spec: SweepSpec,
    points: Sequence[SweepPoint],
    rows: list[dict[str, Any]],
    summary: list[dict[str, Any]],
    findings: str,
    pngs: Sequence[str] = (),
) -> str:
    """report.md: what was swept, the findings in words, the per-point table and the figures."""
    modes = [m.value for m in spec.modes]
    out = [f"# Sweep: {spec.name}", ""]
    if spec.description:
        out += [spec.description, ""]
    out.append(
        f"Base scenario `{spec.base.name}`; {len(points)} points × {spec.trials} trial(s) × "
        f"{len(modes)} mode(s) ({', '.join(modes)}) = {len(rows)} runs, "
        f"{sum(r.get('status') != 'ok' for r in rows)} failed. Trial i uses the same seed at "
        "every point, so points differ only by the swept values."
    )
    out.append("")
    out += ["| axis | values |", "|---|---|"]
    for a in spec.axes:
        out.append(f"| `{a.path}` | {', '.join(_fmt(v) for v in a.values)}{_unit(a.path)} |")
    out += ["", findings.rstrip(), ""]
    out += ["## Per point", ""]
    by = {(r["point"], r["mode"]): r for r in summary}

    def mean_pm(r: dict[str, Any] | None) -> str:
        if r is None or r.get("coverage_mean") is None:
            return "–"
        m, lo = r["coverage_mean"], r.get("coverage_ci_lo")
        return f"{100 * m:.1f}" + ("" if lo is None else f" ± {100 * (m - lo):.1f}")

    paths = list(spec.paths)
    hdr = ["point", *[f"`{p}`" for p in paths], *[f"{m} cov. % (±95% CI)" for m in modes]]
    if _both(modes):
        hdr += ["Δ (pp)", "p (MWU)", "p (Holm)", "A12", "W/L/T", "verdict"]
    out += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for p in points:
        cells = [str(p.index), *[_fmt(v) for _, v in p.values]]
        cells += [mean_pm(by.get((p.index, m))) for m in modes]
        if _both(modes):
            r = by[(p.index, modes[0])]
            d = r.get("delta_coverage")
            a12 = r.get("a12")
            pv = r.get("mwu_p")
            verdict = (
                "–"
                if pv is None
                else ("ns" if pv >= ALPHA else ("pays" if (d or 0) > 0 else "hurts"))
            )
            cells += [
                "–" if d is None else f"{100 * d:+.1f}",
                _p(pv),
                _p(r.get("mwu_p_holm")),
                "–" if a12 is None else f"{a12:.2f}",
                "–" if r.get("wins") is None else f"{r['wins']}/{r['losses']}/{r['ties']}",
                verdict,
            ]
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    if pngs:
        out += ["## Figures", ""]
        out += [f"- ![{n}]({n})" for n in pngs]
        out.append("")
        out.append(
            "Heatmaps: mean coverage over each pair of axes, averaged over the other axes; "
            "with both modes the third panel is adaptive − fixed (pp; red = adaptive better, "
            "* = pooled Mann–Whitney p < 0.05). Curves: mean coverage per axis value with the "
            "95% t-interval band; the lower panel is the paired difference with its band."
        )
        out.append("")
    fails = [r for r in rows if r.get("status") != "ok"]
    if fails:
        out += ["## Failed runs", ""]
        out += [
            f"- point {r['point']} trial {r['trial']} {r['mode']}: {r.get('error')}" for r in fails
        ]
        out.append("")
    return "\n".join(out) + "\n"


# --- plots ---------------------------------------------------------------------------------------


def _slug(path: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", path)


def sweep_plots(
    out_dir: Path, spec: SweepSpec, points: Sequence[SweepPoint], rows: list[dict[str, Any]]
) -> list[Path]:
    """heatmap_<a>__<b>.png per pair of axes, curve_<axis>.png per axis; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chaoswarm.core.files import save_figure_atomic
    from chaoswarm.evaluation.stats import mann_whitney

    out_dir = Path(out_dir)
    modes = [m.value for m in spec.modes]
    both = _both(modes)
    tab = _Table(rows, points)
    index_of = {
        p.index: tuple(a.values.index(v) for a, (_, v) in zip(spec.axes, p.values, strict=True))
        for p in points
    }
    written: list[Path] = []

    def pts_at(fix: dict[int, int]) -> list[int]:
        return [i for i, ix in index_of.items() if all(ix[k] == v for k, v in fix.items())]

    for ia, ib in itertools.combinations(range(len(spec.axes)), 2):
        A, B = spec.axes[ia], spec.axes[ib]
        shape = (len(A.values), len(B.values))
        means = {m: np.full(shape, np.nan) for m in modes}
        diff = np.full(shape, np.nan)
        star = np.zeros(shape, dtype=bool)
        for r, c in itertools.product(range(shape[0]), range(shape[1])):
            pts = pts_at({ia: r, ib: c})
            for m in modes:
                ci = mean_ci(tab.values(pts, m, "coverage"))
                means[m][r, c] = np.nan if ci.mean is None else ci.mean
            if both:
                a, f = tab.paired(pts)
                if a.size:
                    diff[r, c] = float(np.mean(a - f))
                    star[r, c] = a.size >= 2 and mann_whitney(a, f).p < ALPHA
        panels: list[tuple[str, np.ndarray, str]] = [(m, means[m], "mode") for m in modes]
        if both:
            panels.append(("adaptive − fixed", diff, "diff"))
        fig, axes = plt.subplots(
            1, len(panels), figsize=(3.6 * len(panels) + 0.6, 3.2 + 0.18 * shape[0]), squeeze=False
        )
        finite = [v for m in modes for v in means[m].ravel() if np.isfinite(v)]
        # The mode panels share one scale spanning their range, so small differences show.
        vmin = 100 * min(finite) if finite else 0.0
        vmax = 100 * max(finite) if finite else 1.0
        vmax = vmax if vmax > vmin else vmin + 1.0
        for ax, (title, mat, kind) in zip(axes[0], panels, strict=True):
            lim = vmax
            if kind == "diff":
                lim = 100 * np.nanmax(np.abs(mat)) if np.any(np.isfinite(mat)) else 1.0
                lim = lim or 1.0
                im = ax.imshow(100 * mat, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim)
                label = "Δ coverage (pp)"
            else:
                im = ax.imshow(100 * mat, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax)
                label = "mean coverage (%)"
            fig.colorbar(im, ax=ax, shrink=0.85, label=label)
            for r, c in itertools.product(range(shape[0]), range(shape[1])):
                if np.isfinite(mat[r, c]):
                    d = 1 if kind != "diff" or lim >= 1.0 else 2
                    txt = f"{100 * mat[r, c]:{'+' if kind == 'diff' else ''}.{d}f}"
                    if kind == "diff" and star[r, c]:
                        txt += "*"
                    v = 100 * mat[r, c]
                    dark = abs(v) > 0.6 * lim if kind == "diff" else v < vmin + 0.35 * (vmax - vmin)
                    ax.text(
                        c, r, txt, ha="center", va="center", fontsize=7, color="w" if dark else "k"
                    )
            ax.set_xticks(range(shape[1]), [_fmt(v) for v in B.values], fontsize=7)
            ax.set_yticks(range(shape[0]), [_fmt(v) for v in A.values], fontsize=7)
            ax.set_xlabel(B.path)
            ax.set_ylabel(A.path)
            ax.set_title(title, fontsize=9)
        fig.suptitle(f"{spec.name}: coverage over {A.path} × {B.path}", fontsize=10)
        fig.tight_layout()
        name = f"heatmap_{_slug(A.path)}__{_slug(B.path)}.png"
        written.append(save_figure_atomic(out_dir / name, fig, overwrite=True))
        plt.close(fig)

    for ia, A in enumerate(spec.axes):
        order = _order(A)
        xs = (
            np.array([A.values[i] for i in order], dtype=float)
            if A.numeric
            else np.arange(len(order))
        )
        nrows = 2 if both else 1
        fig, axes = plt.subplots(nrows, 1, figsize=(6.0, 3.2 * nrows), sharex=True, squeeze=False)
        ax = axes[0][0]
        for m in modes:
            cis = [mean_ci(tab.values(pts_at({ia: i}), m, "coverage")) for i in order]
            y = np.array([np.nan if c.mean is None else 100 * c.mean for c in cis])
            lo = np.array([np.nan if c.lo is None else 100 * c.lo for c in cis])
            hi = np.array([np.nan if c.hi is None else 100 * c.hi for c in cis])
            (line,) = ax.plot(xs, y, "o-", label=m)
            ax.fill_between(xs, lo, hi, alpha=0.2, color=line.get_color())
        ax.set_ylabel("mean coverage (%), 95% CI")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(
            f"{spec.name}: coverage vs {A.path} (averaged over the other axes)", fontsize=9
        )
        if both:
            ax2 = axes[1][0]
            cis = []
            for i in order:
                a, f = tab.paired(pts_at({ia: i}))
                cis.append(mean_ci(a - f))
            y = np.array([np.nan if c.mean is None else 100 * c.mean for c in cis])
            lo = np.array([np.nan if c.lo is None else 100 * c.lo for c in cis])
            hi = np.array([np.nan if c.hi is None else 100 * c.hi for c in cis])
            ax2.axhline(0.0, color="0.4", lw=0.8)
            ax2.plot(xs, y, "o-", color="C3", label="adaptive − fixed (paired)")
            ax2.fill_between(xs, lo, hi, alpha=0.2, color="C3")
            ax2.set_ylabel("Δ coverage (pp), 95% CI")
            ax2.grid(alpha=0.3)
            ax2.legend(fontsize=8)
        bottom = axes[-1][0]
        unit = _unit(A.path).strip()
        bottom.set_xlabel(f"{A.path} ({unit})" if unit else A.path)
        if not A.numeric:
            bottom.set_xticks(xs, [_fmt(A.values[i]) for i in order])
        fig.tight_layout()
        name = f"curve_{_slug(A.path)}.png"
        written.append(save_figure_atomic(out_dir / name, fig, overwrite=True))
        plt.close(fig)
    return written


# --- CLI -----------------------------------------------------------------------------------------


def _add_args(p: argparse.ArgumentParser) -> None:
    from chaoswarm.app.cli import _nonneg_int

    p.add_argument("sweep", help="sweep file (TOML): base scenario, trials, modes and [grid]")
    p.add_argument("--out", required=True, help="result directory (resumes if it exists)")
    p.add_argument(
        "--jobs", type=_nonneg_int("--jobs"), help="local worker processes (default: all cores)"
    )
    p.add_argument("--scheduler", help="tcp://HOST:PORT of a running Dask scheduler")
    p.add_argument("--no-plots", action="store_true", help="skip the heatmaps and curves")
    p.add_argument("--json", action="store_true", help="print points, runs, failed and summary")


def cmd_sweep(args: argparse.Namespace) -> int:
    spec = load_sweep(args.sweep)
    res = run_sweep(
        spec,
        out_dir=Path(args.out),
        jobs=args.jobs,
        scheduler=args.scheduler,
        progress=sys.stderr.isatty() and not args.json,
        plots=not args.no_plots,
    )
    if args.json:
        print(json.dumps(res.to_json(), allow_nan=False))
    else:
        sys.stdout.write(res.findings)
        print(
            f"{res.points} points, {res.runs} runs, {res.failed} failed; wrote {args.out}/runs.csv, "
            "summary.csv, report.md" + ("" if args.no_plots else " and plots")
        )
    return 0


def _register() -> None:
    from chaoswarm.app.cli import EXTRA_COMMANDS

    EXTRA_COMMANDS["sweep"] = (
        _add_args,
        cmd_sweep,
        "a grid of scenario overrides, each point a paired N-trial experiment",
    )


_register()
