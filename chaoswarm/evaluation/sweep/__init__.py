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
  and every point's scenario content are inside it. Fewer trials or other modes than
  the folder holds are refused unless ``force`` (a result folder only grows).

Modules: :mod:`.spec` (the file and its points), :mod:`.run` (tasks, store, files),
:mod:`.table` (statistics), :mod:`.report` (report.md in words), :mod:`.plots` (PNGs).
"""

from __future__ import annotations

from chaoswarm.evaluation.stats import CI_LEVEL, MeanCI, mean_ci
from chaoswarm.evaluation.sweep.plots import sweep_plots
from chaoswarm.evaluation.sweep.report import _min_p, render_findings, render_report
from chaoswarm.evaluation.sweep.run import (
    SweepResult,
    SweepTask,
    run_sweep,
    run_sweep_task,
    runs_columns,
    sweep_fingerprint,
    sweep_tasks,
    write_outputs,
)
from chaoswarm.evaluation.sweep.spec import Axis, SweepPoint, SweepSpec, build_points, load_sweep
from chaoswarm.evaluation.sweep.table import (
    ALPHA,
    SUMMARY_METRICS,
    SUMMARY_PHYSICS_METRICS,
    Comparison,
    summarise_sweep,
)

__all__ = [
    "ALPHA",
    "CI_LEVEL",
    "SUMMARY_METRICS",
    "SUMMARY_PHYSICS_METRICS",
    "Axis",
    "Comparison",
    "MeanCI",
    "SweepPoint",
    "SweepResult",
    "SweepSpec",
    "SweepTask",
    "_min_p",
    "build_points",
    "load_sweep",
    "mean_ci",
    "render_findings",
    "render_report",
    "run_sweep",
    "run_sweep_task",
    "runs_columns",
    "summarise_sweep",
    "sweep_fingerprint",
    "sweep_plots",
    "sweep_tasks",
    "write_outputs",
]
