"""Running a sweep: its tasks, the store, and the files it writes."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import trial_seed
from chaoswarm.evaluation.executor import DEFAULT_EXECUTION, Execution
from chaoswarm.evaluation.experiment import METRICS, PHYSICS_METRICS, TrialTask, run_trial
from chaoswarm.evaluation.sweep.report import render_findings, render_report
from chaoswarm.evaluation.sweep.spec import (
    SweepPoint,
    SweepSpec,
    _culprit,
    _norm_key,
    build_points,
)
from chaoswarm.evaluation.sweep.table import summarise_sweep
from chaoswarm.mission.scenario import apply_overrides, read_toml, scenario_from_dict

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
    execution: Execution = DEFAULT_EXECUTION,
    plots: bool = True,
    force: bool = False,
) -> SweepResult:
    """Build every point (failing before anything is written), run or resume, write the outputs.

    Parameters
    ----------
    spec
        From :func:`load_sweep`.
    out_dir
        Result directory (created only once every point is valid).
    execution
        Where the runs go (:class:`~chaoswarm.evaluation.executor.Execution`); checked
        before anything is written.
    plots
        Write the heatmaps and degradation curves.
    force
        Replace a folder holding fewer trials or other modes (else refused).
    """
    from chaoswarm.evaluation.executor import ResultStore
    from chaoswarm.evaluation.experiment import experiment_shape

    execution.preflight()
    points = build_points(spec)
    validate_point_draws(spec, points)
    tasks = sweep_tasks(spec, points)
    store = ResultStore(
        out_dir,
        sweep_fingerprint(spec, points),
        meta={"kind": "sweep", "sweep": spec.name, "source": spec.source},
        shape=experiment_shape(spec.trials, spec.modes),
        force=force,
    )
    run = execution.run(run_sweep_task, tasks, store, desc=f"{spec.name} sweep")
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


def validate_point_draws(spec: SweepSpec, points: Sequence[SweepPoint]) -> None:
    """Prepare every point's territory and launch for every trial seed, before anything runs.

    Raises
    ------
    ScenarioError
        The first invalid draw: naming the sweep file and the swept path when one axis is
        the culprit, else the base scenario file and its key; with the point and trial.
    """
    from chaoswarm.evaluation.experiment import trial_seeds, validate_draws

    for p in points:
        try:
            validate_draws(p.scenario, trial_seeds(p.scenario, spec.trials), f", point {p.index}")
        except ScenarioError as e:
            hit = _culprit(e.key, p.values)
            if hit is None:
                raise ScenarioError(
                    e.key, e.value, f"{e.allowed} of sweep {spec.source}", file=str(spec.base)
                ) from None
            where = f"{e.allowed}; {_norm_key(e.key)} of {spec.base.name}"
            raise ScenarioError(f'grid."{hit[0]}"', hit[1], where, file=spec.source) from None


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
    from chaoswarm.core.files import csv_text  # the same float formatting as trials.csv

    return csv_text([{**r, **{p: _cell(r.get(p)) for p in swept}} for r in rows], cols)


def runs_columns(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[str]:
    """runs.csv columns: point, swept paths, trial, mode, plant, seed, status, metrics, extras, error."""
    cols = ["point", *spec.paths, "trial", "mode", "plant", "seed", "status", *METRICS]
    phys = [k for k in PHYSICS_METRICS if any(k in r for r in rows)]
    cols += phys
    skip = {*cols, "key", "error", "coverage_series", "pod_series"}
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
    pngs: list[Path] = []
    if plots:
        from chaoswarm.evaluation.sweep.plots import sweep_plots

        pngs = sweep_plots(out_dir, spec, points, rows)
    write_text_atomic(
        out_dir / "report.md",
        render_report(spec, points, rows, summary, findings, [p.name for p in pngs]),
        overwrite=True,
    )
