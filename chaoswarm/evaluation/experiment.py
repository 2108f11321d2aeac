"""The paper's evaluation: N paired trials per mode, statistics, report and plots.

Trial i draws one territory (its random obstacles) and one launch from the trial seed
``trial_seed(scenario.seed, i)`` (a :class:`numpy.random.SeedSequence` of the scenario
seed and i), and every mode flies that same draw: the comparison is paired, as in the
paper. The trials are tasks for :func:`chaoswarm.evaluation.executor.run_tasks`, so they run on a
local process pool or a Dask cluster, each finished trial is saved atomically, and a
rerun resumes. Rows hold no wall-clock figures, so the tables are identical whatever
the executor and however often the run was interrupted.

Statistics (docs/statistics.md) are computed over the trials that finished in every
mode (the paired set). Zero-coverage runs are anomalies in the paper's sense: they are
counted, listed and kept unless ``drop_anomalies``; failed runs (the mission raised)
are counted and listed with their error, and have no metrics to keep.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import trial_seed
from chaoswarm.evaluation.executor import DEFAULT_EXECUTION, Execution
from chaoswarm.mission.scenario import Mode, PlantKind, Scenario

#: The per-trial metrics compared between modes (coverage metrics are fractions).
METRICS = ("coverage", "region_coverage", "distance_m", "energy_wh", "redundancy")
#: Extra per-trial figures of the physics plant, kept in the rows when present.
PHYSICS_METRICS = (
    "true_coverage",
    "claimed_coverage",
    "false_claimed",
    "crashes",
    "wind_estimate_error_mps",
    "track_error_deg",
    "min_separation_m",
)
SERIES_STEP_S = 1.0  #: coverage-vs-time samples kept per trial
#: trials.csv columns of result.json's ``time_to_coverage_s`` (level, column)
TIME_TO_COVERAGE = ((0.5, "time_to_coverage_50_s"), (0.8, "time_to_coverage_80_s"),
                    (0.9, "time_to_coverage_90_s"), (0.95, "time_to_coverage_95_s"))  # fmt: skip
#: Search-theory figures of a trial (docs/metrics.md); pod and the target ones only with [targets]
SEARCH_METRICS = (
    "coverage_factor",
    *(col for _, col in TIME_TO_COVERAGE),
    "pod",
    "targets_found",
    "targets_total",
    "time_to_first_detection_s",
    "mean_time_to_detection_s",
    "drones_returned",
    "depleted_in_air",
    "energy_left_wh",
    "mission_duration_s",
)
#: whole-mission figures of result.json (return to launch, docs/sar.md), copied as they are
RETURN_KEYS = ("mission_end", "drones_returned", "depleted_in_air", "energy_left_wh",
               "battery_reserve_wh")  # fmt: skip
#: those null when never reached (or nobody found): aggregated over the trials that reached them
NULLABLE_METRICS = (
    *(col for _, col in TIME_TO_COVERAGE),
    "time_to_first_detection_s",
    "mean_time_to_detection_s",
)

#: The paper's published Table 4 values (adaptive, non-adaptive), in the paper's units.
PAPER_TABLE4 = {
    "coverage_mean_pct": (38.63, 33.59),
    "coverage_median_pct": (39.53, 34.37),
    "coverage_cv_pct": (14.43, 17.87),
    "region_coverage_mean_pct": (55.96, 48.66),
    "distance_mean_m": (24434.0, 18892.0),
    "distance_cv_pct": (13.80, 9.76),
    "energy_mean_wh": (586.0, 453.2),
    "redundancy_mean_pct": (33.82, 32.15),
}
#: Table 5: trials per coverage bin (adaptive, non-adaptive).
PAPER_TABLE5 = {
    "0-10 %": (1, 1),
    "10-20 %": (1, 1),
    "20-30 %": (1, 7),
    "30-40 %": (27, 37),
    "40-50 %": (20, 4),
}
PAPER_WINS = (33, 50)  #: adaptive wins 33 of 50 paired trials, no ties


@dataclass(frozen=True, slots=True)
class TrialTask:
    """One (trial, mode, plant) mission."""

    scenario: Scenario
    trial: int
    mode: Mode
    plant: PlantKind
    seed: int
    tag_plant: bool = False  #: include the plant in the key (compare runs both plants in one store)

    @property
    def key(self) -> str:
        base = f"trial={self.trial}/mode={self.mode.value}"
        return f"plant={self.plant.value}/{base}" if self.tag_plant else base


def run_trial(task: TrialTask) -> dict[str, Any]:
    """Executor task: prepare trial ``task.trial``'s territory and launch, fly, return a flat row."""
    from chaoswarm.algorithm.analyser import static_profile
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.loop import run_mission

    setup = prepare(task.scenario, task.seed)
    r = run_mission(task.scenario, mode=task.mode, seed=task.seed, plant=task.plant, setup=setup)
    st = static_profile(setup.territory)
    counts = r.event_counts()
    row: dict[str, Any] = {
        "trial": task.trial,
        "mode": task.mode.value,
        "plant": task.plant.value,
        "seed": task.seed,
        "coverage": r.coverage,
        "region_coverage": r.region_coverage,
        "distance_m": r.distance_m,
        "energy_wh": r.energy_wh,
        "redundancy": r.redundancy,
        "rho_o": st.rho_o,
        "kappa": st.kappa,
        "gamma": st.gamma,
        "escapes": counts.get("escape", 0),
        "redirects": counts.get("redirect", 0),
        "rule_firings": counts.get("rule", 0),
    }
    for k in PHYSICS_METRICS:
        if k in r.extra:
            row[k] = float(r.extra[k])
    row.update(search_row(r.extra))
    row.update({k: r.extra[k] for k in RETURN_KEYS if k in r.extra})
    row["battery_wh"] = float(np.sum(setup.fleet.battery_wh))  # the fleet's, for energy left
    row["mission_duration_s"] = r.duration_s  # the real end (coverage or battery may end early)
    every = max(1, round(SERIES_STEP_S / task.scenario.mission.tick_s))
    row["coverage_series"] = " ".join(f"{c:.5f}" for c in r.coverage_series[::every])
    if "pod" in r.series:  # with [targets]: the found fraction on the same 1 s samples
        row["pod_series"] = " ".join(f"{c:.5f}" for c in np.asarray(r.series["pod"])[::every])
    return row


def search_row(extra: dict[str, Any]) -> dict[str, Any]:
    """A trial's search-theory columns from result.json's figures (None where not reached)."""
    row: dict[str, Any] = {}
    if "coverage_factor" in extra:
        row["coverage_factor"] = float(extra["coverage_factor"])
    ttc = extra.get("time_to_coverage_s") or {}
    for level, col in TIME_TO_COVERAGE:
        if str(level) in ttc:
            row[col] = ttc[str(level)]
    if "targets_total" in extra:
        total, found = int(extra["targets_total"]), int(extra["targets_found"])
        row.update(
            targets_total=total,
            targets_found=found,
            pod=found / total if total else None,
            time_to_first_detection_s=extra["time_to_first_detection_s"],
            mean_time_to_detection_s=extra["mean_time_to_detection_s"],
        )
    return row


def search_metrics_in(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The :data:`SEARCH_METRICS` that any finished row holds, in that order."""
    ok = [r for r in rows if r.get("status", "ok") == "ok"]
    return [k for k in SEARCH_METRICS if any(k in r for r in ok)]


def search_summary(rows: Sequence[dict[str, Any]], metrics: Sequence[str]) -> dict[str, Any]:
    """``<k>_mean``, ``<k>_ci_lo``, ``<k>_ci_hi`` (95 % t-interval) of each metric over ``rows``.

    A null value (a level never reached, nobody found) is left out of the mean and counted:
    ``<k>_reached`` = the trials that reached it, of ``len(rows)``; the mean is over those.
    """
    from chaoswarm.evaluation.stats import mean_ci

    out: dict[str, Any] = {}
    for k in metrics:
        vals = [r.get(k) for r in rows]
        ci = mean_ci(np.array([math.nan if v is None else float(v) for v in vals], dtype=float))
        out[f"{k}_mean"], out[f"{k}_ci_lo"], out[f"{k}_ci_hi"] = ci.mean, ci.lo, ci.hi
        if k in NULLABLE_METRICS:
            out[f"{k}_reached"] = ci.n
    return out


@dataclass(frozen=True)
class ExperimentReport:
    """Summary of an experiment: statistics, anomalies and the paper's other views."""

    scenario: str
    trials: int
    modes: tuple[str, ...]
    plant: str
    per_mode: dict[str, dict[str, float | None]]
    tests: dict[str, dict[str, Any]]
    comparison: dict[str, Any]
    bins: dict[str, Any]
    record: dict[str, Any] | None
    large_deviations: list[dict[str, Any]]
    anomalies: dict[str, Any]
    run: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "trials": self.trials,
            "plant": self.plant,
            "modes": self.per_mode,
            "tests": self.tests,
            "bins": self.bins,
            "pairwise": self.record,
            "large_deviations": self.large_deviations,
            "anomalies": self.anomalies,
            "comparison": self.comparison,
            "run": self.run,
        }


def _tasks(
    scenario: Scenario, trials: int, modes: tuple[Mode, ...], plants: tuple[PlantKind, ...]
) -> list[TrialTask]:
    return [
        TrialTask(scenario, i, m, p, trial_seed(scenario.seed, i), tag_plant=len(plants) > 1)
        for p in plants
        for i in range(trials)
        for m in modes
    ]


def validate_draws(scenario: Scenario, seeds: Sequence[int], where: str = "") -> None:
    """Prepare every trial's territory and launch once, so a bad draw fails before any run.

    Raises
    ------
    ScenarioError
        The first invalid draw, naming the scenario file, the key and the trial seed
        (``where`` is added to the message, e.g. the sweep point).
    """
    from chaoswarm.mission.draw import prepare

    for i, seed in enumerate(seeds):
        try:
            prepare(scenario, seed)
        except ScenarioError as e:
            raise ScenarioError(
                e.key,
                e.value,
                f"{e.allowed} (trial {i}, seed {seed}{where})",
                file=e.file or scenario.source,
            ) from None


def trial_seeds(scenario: Scenario, trials: int) -> list[int]:
    """The seed of trial i, ``trial_seed(scenario.seed, i)``, for i < ``trials``."""
    return [trial_seed(scenario.seed, i) for i in range(trials)]


def _paired_set(
    rows: list[dict[str, Any]], modes: tuple[str, ...], drop_anomalies: bool
) -> tuple[dict[tuple[int, str], dict[str, Any]], list[int], dict[str, Any]]:
    """Finished rows by (trial, mode), the trials finished in every mode, and the anomalies."""
    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [
        {"trial": r.get("trial"), "mode": r.get("mode"), "error": r.get("error")}
        for r in rows
        if r.get("status") != "ok"
    ]
    zero = [{"trial": r["trial"], "mode": r["mode"]} for r in ok if r["coverage"] == 0.0]
    by = {(r["trial"], r["mode"]): r for r in ok}
    common = sorted(t for t in {r["trial"] for r in ok} if all((t, m) in by for m in modes))
    if drop_anomalies:
        common = [t for t in common if all(by[(t, m)]["coverage"] > 0.0 for m in modes)]
    anomalies = {
        "failed": len(failed),
        "failed_runs": failed,
        "zero_coverage": len(zero),
        "zero_coverage_runs": zero,
        "dropped_from_statistics": bool(drop_anomalies),
        "paired_trials_used": len(common),
    }
    return by, common, anomalies


def _per_mode(
    values: dict[str, dict[str, np.ndarray]], n: int
) -> dict[str, dict[str, float | None]]:
    """Mean, median, CV, std, min and max of every metric, per mode."""
    from chaoswarm.evaluation.stats import describe

    per_mode: dict[str, dict[str, float | None]] = {}
    for m, by_metric in values.items():
        d: dict[str, float | None] = {"n": n}
        for k in METRICS:
            s = describe(by_metric[k])
            d.update(
                {
                    f"{k}_mean": s.mean,
                    f"{k}_median": s.median,
                    f"{k}_cv": s.cv_pct,
                    f"{k}_std": s.std,
                    f"{k}_min": s.min,
                    f"{k}_max": s.max,
                }
            )
        per_mode[m] = d
    return per_mode


def _tests(
    values: dict[str, dict[str, np.ndarray]], modes: tuple[str, ...], common: list[int]
) -> tuple[dict[str, dict[str, Any]], dict[str, Any], dict[str, Any] | None, list[dict[str, Any]]]:
    """Mann–Whitney per metric, the full comparison, the pairwise record and Table 6 rows."""
    from chaoswarm.evaluation.stats import compare_modes, large_deviations, pairwise_record

    if len(modes) < 2 or len(common) < 2:
        return {}, {}, None, []
    cmp = compare_modes(values, paired=True)
    keep = ("U", "U1", "U_min", "p", "a12", "cliffs_delta", "method")
    tests = {k: {f: dict(mc.test)[f] for f in keep} for k, mc in cmp.metrics.items()}
    a, b = values[modes[0]]["coverage"], values[modes[1]]["coverage"]
    labels = [f"#{t}" for t in common]
    devs = large_deviations(a, b, 0.10, labels, names=(modes[0], modes[1]))
    return tests, cmp.to_json(), pairwise_record(a, b).to_json(), [d.to_json() for d in devs]


def summarise(
    rows: list[dict[str, Any]],
    modes: tuple[str, ...],
    *,
    scenario: str,
    plant: str,
    trials: int,
    drop_anomalies: bool = False,
) -> ExperimentReport:
    """Statistics over the paired set of trials that finished in every mode."""
    from chaoswarm.evaluation.stats import coverage_bins

    by, common, anomalies = _paired_set(rows, modes, drop_anomalies)
    if not common:
        raise ScenarioError(
            "trials", trials, "at least one trial that finished in every mode (all runs failed?)"
        )
    values = {
        m: {k: np.array([by[(t, m)][k] for t in common], dtype=float) for k in METRICS}
        for m in modes
    }
    per_mode = _per_mode(values, len(common))
    search = search_metrics_in(rows)
    for m in modes:  # additive keys: C, POD, times to coverage and detection, with their CIs
        per_mode[m].update(search_summary([by[(t, m)] for t in common], search))
    tests, comparison, record, devs = _tests(values, modes, common)
    bins = {m: coverage_bins(np.clip(values[m]["coverage"], 0, 1)).to_json() for m in modes}
    return ExperimentReport(
        scenario, trials, modes, plant, per_mode, tests, comparison, bins, record, devs, anomalies
    )


def experiment_shape(trials: int, modes: Sequence[Mode]) -> dict[str, Any]:
    """What an experiment folder holds besides its fingerprint: it may grow in trials only."""
    return {"trials": trials, "modes": [m.value for m in modes]}


def run_experiment(
    scenario: Scenario,
    *,
    trials: int,
    modes: tuple[Mode, ...] = (Mode.ADAPTIVE, Mode.FIXED),
    out_dir: Path,
    plant: PlantKind | None = None,
    execution: Execution = DEFAULT_EXECUTION,
    drop_anomalies: bool = False,
    plots: bool = True,
    force: bool = False,
) -> ExperimentReport:
    """Run (or resume) the experiment in ``out_dir``; write trials.csv, summary.json, report.md, plots.

    ``execution`` says where the trials run (:class:`~chaoswarm.evaluation.executor.Execution`).
    Every trial's draw and the execution settings are checked before anything is written.
    A folder holding a different shape (fewer trials, other modes) is refused unless
    ``force``; more trials of the same experiment resume it.
    """
    from chaoswarm.evaluation.executor import ResultStore, fingerprint_of

    if trials < 1:
        raise ScenarioError("--trials", trials, "an integer >= 1")
    if len(set(modes)) != len(modes):
        raise ScenarioError("--modes", [m.value for m in modes], "distinct modes")
    execution.preflight()
    plant = plant or scenario.mission.plant
    validate_draws(scenario, trial_seeds(scenario, trials))
    store = ResultStore(
        out_dir,
        fingerprint_of(
            {"kind": "experiment", "scenario": scenario.fingerprint(), "plant": plant.value}
        ),
        meta={"kind": "experiment", "scenario": scenario.name, "source": scenario.source},
        shape=experiment_shape(trials, modes),
        force=force,
    )
    tasks = _tasks(scenario, trials, modes, (plant,))
    run = execution.run(run_trial, tasks, store, desc=f"{scenario.name} trials")
    rows = _with_task_fields(run.rows, tasks)
    rep = summarise(
        rows,
        tuple(m.value for m in modes),
        scenario=scenario.name,
        plant=plant.value,
        trials=trials,
        drop_anomalies=drop_anomalies,
    )
    rep = ExperimentReport(**{**rep.__dict__, "run": run.to_json()})
    write_outputs(out_dir, rows, rep, plots=plots)
    return rep


def _with_task_fields(rows, tasks: list[TrialTask]) -> list[dict[str, Any]]:
    """Fill trial/mode/plant/seed into rows (failed rows carry only key, status and error)."""
    by_key = {t.key: t for t in tasks}
    out = []
    for r in rows:
        t = by_key[r["key"]]
        out.append(
            {**r, "trial": t.trial, "mode": t.mode.value, "plant": t.plant.value, "seed": t.seed}
        )
    return out


#: per-trial 1 s series kept out of trials.csv (they go to coverage_series.csv)
_SERIES_COLUMNS = ("coverage_series", "pod_series")


def write_outputs(
    out_dir: Path, rows: list[dict[str, Any]], rep: ExperimentReport, *, plots: bool = True
) -> None:
    """trials.csv (one row per trial and mode), coverage_series.csv, summary.json, report.md, PNGs."""
    from chaoswarm.core.files import csv_text, write_json_atomic, write_text_atomic

    table = [{k: v for k, v in r.items() if k not in _SERIES_COLUMNS} for r in rows]
    cols = ["trial", "mode", "plant", "seed", "status", *METRICS]
    extra = sorted({k for r in table for k in r} - set(cols) - {"key", "error"})
    cols += [*extra, "error"]
    write_text_atomic(out_dir / "trials.csv", csv_text(table, cols), overwrite=True)
    with_pod = any(r.get("pod_series") for r in rows)
    series = ["trial,mode,plant,t_s,coverage" + (",pod" if with_pod else "")]
    for r in rows:
        if r.get("status") == "ok" and r.get("coverage_series"):
            pod = r.get("pod_series", "").split()
            for j, c in enumerate(r["coverage_series"].split()):
                line = f"{r['trial']},{r['mode']},{r['plant']},{j * SERIES_STEP_S:g},{c}"
                series.append(line + (f",{pod[j] if j < len(pod) else ''}" if with_pod else ""))
    write_text_atomic(out_dir / "coverage_series.csv", "\n".join(series) + "\n", overwrite=True)
    write_json_atomic(out_dir / "summary.json", rep.to_json(), overwrite=True)
    write_text_atomic(out_dir / "report.md", render_report(rep), overwrite=True)
    if plots:
        from chaoswarm.evaluation.plots import experiment_plots

        experiment_plots(out_dir, rows, rep)


def _pct(v: float | None) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}"


def _num(v: float | None, fmt: str = ",.1f") -> str:
    return "–" if v is None else format(v, fmt)


def render_report(rep: ExperimentReport) -> str:
    """report.md: tables shaped like the paper's Tables 4–6, with the published values beside ours."""
    modes = rep.modes
    out = [f"# Experiment: {rep.scenario}", ""]
    out.append(
        f"{rep.trials} trials per mode on the {rep.plant} plant; modes: {', '.join(modes)}. "
        f"Statistics over {rep.anomalies['paired_trials_used']} paired trials."
    )
    out.append("")
    if len(modes) >= 2:
        a, b = modes[0], modes[1]
        out += _table4(rep, a, b)
        out += _mwu_table(rep)
        out += _table5(rep, a, b)
        out += _record_and_table6(rep, a, b)
        out += ["## Does the paper's claim hold here?", "", _verdict(rep, a, b), ""]
    out += _anomalies(rep)
    if len(modes) >= 3 and rep.comparison:
        out += _kruskal(rep)
    out += _search_table(rep)
    return "\n".join(out) + "\n"


def _ci_cell(d: dict[str, Any], k: str, fmt: str, scale: float = 1.0) -> str:
    """``mean [lo, hi]`` of metric ``k`` (and ``(k/n)`` for a nullable one), or –."""
    m = d.get(f"{k}_mean")
    cell = "–" if m is None else format(scale * m, fmt)
    lo, hi = d.get(f"{k}_ci_lo"), d.get(f"{k}_ci_hi")
    if m is not None and lo is not None and hi is not None:
        cell += f" [{format(scale * lo, fmt)}, {format(scale * hi, fmt)}]"
    if f"{k}_reached" in d:
        cell += f" ({d[f'{k}_reached']}/{d['n']})"
    return cell


def _search_table(rep: ExperimentReport) -> list[str]:
    """The search-theory section: C, POD and times to coverage and detection, per mode."""
    first = rep.per_mode[rep.modes[0]]
    if "coverage_factor_mean" not in first:
        return []
    people = "pod_mean" in first
    out = [
        "",
        "## Search-theory metrics",
        "",
        "Mean [95% CI] over the paired trials. C = swept area / free area (overlaps count). "
        "A time is the mean over the trials that reached the level (k/n reached it).",
        "",
    ]
    hdr = ["mode", "C", *[f"time to {round(100 * lv)}% (s)" for lv, _ in TIME_TO_COVERAGE]]
    if people:
        hdr += ["POD (%)", "1 − e^(−C̄) (%)", "min(C̄, 1) (%)"]
        hdr += ["first detection (s)", "mean detection (s)"]
    out += ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for m in rep.modes:
        d = rep.per_mode[m]
        cells = [m, _ci_cell(d, "coverage_factor", ".2f")]
        cells += [_ci_cell(d, col, ".0f") for _, col in TIME_TO_COVERAGE]
        if people:
            c = d.get("coverage_factor_mean")
            koop = "–" if c is None else f"{100 * (1 - math.exp(-c)):.1f}"
            ideal = "–" if c is None else f"{100 * min(c, 1.0):.1f}"
            cells += [_ci_cell(d, "pod", ".1f", 100.0), koop, ideal]
            cells += [_ci_cell(d, k, ".0f") for k in NULLABLE_METRICS[-2:]]
        out.append("| " + " | ".join(cells) + " |")
    out += _return_table(rep)
    if people:
        out += ["", "Figures: `pod_vs_c.png` (POD against C beside 1 − e^(−C) and min(C, 1)), "
                "`time_to_coverage.png`."]  # fmt: skip
    else:
        out += ["", "Figure: `time_to_coverage.png`."]
    return out


def _return_table(rep: ExperimentReport) -> list[str]:
    """Whole missions' end (return to launch): how long, drones home, energy left, per mode."""
    if "drones_returned_mean" not in rep.per_mode[rep.modes[0]]:
        return []
    out = ["", "How the missions ended (mean [95% CI]; docs/sar.md, Return to launch):", "",
           "| mode | mission duration (s) | drones home | depleted in air | energy left (Wh) |",
           "|---|---|---|---|---|"]  # fmt: skip
    for m in rep.modes:
        d = rep.per_mode[m]
        keys = ("mission_duration_s", "drones_returned", "depleted_in_air", "energy_left_wh")
        out.append(f"| {m} | " + " | ".join(_ci_cell(d, k, ".1f") for k in keys) + " |")
    return out


def _is_paper_pair(a: str, b: str) -> tuple[bool, bool]:
    """(the pair is the paper's adaptive/fixed, the pair is in the reverse order)."""
    paper = {"adaptive", "fixed"} == {a, b}
    return paper, paper and a == "fixed"


def _table4(rep: ExperimentReport, a: str, b: str) -> list[str]:
    A, B = rep.per_mode[a], rep.per_mode[b]
    paper, flip = _is_paper_pair(a, b)
    pv = lambda key, i: PAPER_TABLE4[key][1 - i if flip else i]
    out = [f"## Table 4 — primary metrics ({a} vs {b})", ""]
    hdr = f"| metric | {a} | {b} | Δ | p (MWU) | A12 |" + (
        " paper " + a + " | paper " + b + " |" if paper else ""
    )
    out += [hdr, "|" + "---|" * (hdr.count("|") - 1)]

    def row(label, ka, fa, key=None, test=None):
        t = rep.tests.get(test or "", {})
        va, vb = fa(A[ka]), fa(B[ka])
        try:
            d = fa(A[ka] - B[ka]) if A[ka] is not None and B[ka] is not None else "–"
        except TypeError:
            d = "–"
        s = f"| {label} | {va} | {vb} | {d} | {_num(t.get('p'), '.3g') if t else '–'} | {_num(t.get('a12'), '.2f') if t else '–'} |"
        if paper:
            s += f" {pv(key, 0):g} | {pv(key, 1):g} |" if key else " | |"
        out.append(s)

    row("Coverage (%) mean", "coverage_mean", _pct, "coverage_mean_pct", "coverage")
    row("Coverage (%) median", "coverage_median", _pct, "coverage_median_pct")
    row("Coverage CV %", "coverage_cv", lambda v: _num(v, ".2f"), "coverage_cv_pct")
    row(
        "Region coverage (%)",
        "region_coverage_mean",
        _pct,
        "region_coverage_mean_pct",
        "region_coverage",
    )
    row("Distance (m) mean", "distance_m_mean", _num, "distance_mean_m", "distance_m")
    row("Distance CV %", "distance_m_cv", lambda v: _num(v, ".2f"), "distance_cv_pct")
    row("Energy (Wh) mean", "energy_wh_mean", _num, "energy_mean_wh", "energy_wh")
    row("Redund. scan (%) mean", "redundancy_mean", _pct, "redundancy_mean_pct", "redundancy")
    out.append("")
    return out


def _mwu_table(rep: ExperimentReport) -> list[str]:
    out = [
        "### Mann–Whitney U (two-sided, asymptotic with tie correction)",
        "",
        "| metric | U1 | U = min(U1, U2) | p | A12 | Cliff's δ |",
        "|---|---|---|---|---|---|",
    ]
    for k, t in rep.tests.items():
        out.append(
            f"| {k} | {t['U1']:.1f} | {t['U_min']:.1f} | {t['p']:.3g} | {t['a12']:.3f} | {t['cliffs_delta']:.3f} |"
        )
    out.append("")
    return out


def _table5(rep: ExperimentReport, a: str, b: str) -> list[str]:
    paper, flip = _is_paper_pair(a, b)
    out = [
        "## Table 5 — coverage distribution",
        "",
        f"| coverage | {a} | {b} |" + (" paper " + a + " | paper " + b + " |" if paper else ""),
        "|---|---|---|" + ("---|---|" if paper else ""),
    ]
    ba, bb = rep.bins[a]["bins"], rep.bins[b]["bins"]
    for lab in ba:
        if ba[lab] == 0 and bb[lab] == 0 and lab not in PAPER_TABLE5:
            continue
        s = f"| {lab} | {ba[lab]} | {bb[lab]} |"
        if paper:
            p5 = PAPER_TABLE5.get(lab)
            s += f" {p5[1 if flip else 0]} | {p5[0 if flip else 1]} |" if p5 else " 0 | 0 |"
        out.append(s)
    out.append("")
    return out


def _record_and_table6(rep: ExperimentReport, a: str, b: str) -> list[str]:
    paper, _ = _is_paper_pair(a, b)
    out: list[str] = []
    if rep.record:
        r = rep.record
        out += [
            "## Pairwise record",
            "",
            f"{a} wins {r['wins']} of {r['n']} paired trials, loses {r['losses']}, ties {r['ties']}"
            + (
                f" (paper: adaptive wins {PAPER_WINS[0]} of {PAPER_WINS[1]}, no ties)."
                if paper
                else "."
            ),
            "",
        ]
    out += ["## Table 6 — runs with |Δ coverage| > 10 pp", ""]
    if rep.large_deviations:
        out += [f"| run | {a} (%) | {b} (%) | Δ (pp) | winner |", "|---|---|---|---|---|"]
        for d in rep.large_deviations:
            out.append(
                f"| {d['label']} | {100 * d['a']:.2f} | {100 * d['b']:.2f} | {100 * d['delta']:+.2f} | {d['winner']} |"
            )
    else:
        out.append("None.")
    out.append("")
    return out


def _anomalies(rep: ExperimentReport) -> list[str]:
    an = rep.anomalies
    out = [
        "## Anomalies",
        "",
        f"- failed runs: {an['failed']}",
        f"- zero-coverage runs: {an['zero_coverage']}"
        + (
            " (dropped from the statistics)"
            if an["dropped_from_statistics"]
            else " (kept in the statistics)"
        ),
    ]
    for f in an["failed_runs"]:
        out.append(f"  - trial {f['trial']} {f['mode']}: {f['error']}")
    for z in an["zero_coverage_runs"]:
        out.append(f"  - zero coverage: trial {z['trial']} {z['mode']}")
    return out


def _kruskal(rep: ExperimentReport) -> list[str]:
    out = ["", "## Three or more modes: Kruskal–Wallis, then Holm-corrected pairs", ""]
    for k, m in rep.comparison["metrics"].items():
        kw = m.get("kruskal")
        if kw:
            out.append(f"- {k}: H = {kw['H']:.2f}, p = {kw['p']:.3g}")
        for p in m.get("pairs") or []:
            out.append(
                f"  - {p['a']} vs {p['b']}: p = {p['p']:.3g}, Holm p = {p['p_holm']:.3g}, A12 = {p['a12']:.2f}"
            )
    return out


def _verdict(rep: ExperimentReport, a: str, b: str) -> str:
    t = rep.tests.get("coverage")
    if not t:
        return "Too few trials to test."
    ma, mb = rep.per_mode[a]["coverage_mean"], rep.per_mode[b]["coverage_mean"]
    rel = 100 * (ma - mb) / mb if mb else float("nan")
    sig = t["p"] < 0.05
    text = (
        f"Mean coverage {100 * ma:.2f}% ({a}) vs {100 * mb:.2f}% ({b}): {rel:+.1f}% relative "
        f"(paper: +15.0%), p = {t['p']:.3g} ({'significant' if sig else 'not significant'} at α = 0.05), "
        f"A12 = {t['a12']:.2f}."
    )
    ca, cb = rep.per_mode[a]["coverage_cv"], rep.per_mode[b]["coverage_cv"]
    if ca is not None and cb is not None:
        text += f" Coverage CV {ca:.1f}% vs {cb:.1f}% (paper: 14.4% vs 17.9%)."
    return text
