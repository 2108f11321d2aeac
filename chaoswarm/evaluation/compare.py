"""Grid-only against physics: the same trials, seeds and territories on both plants, in both modes.

Every (plant, trial, mode) is one task of the experiment machinery
(:func:`chaoswarm.evaluation.experiment.run_trial`), so ``compare`` is parallel, resumable and
Dask-capable exactly like ``experiment``. Trial i uses ``trial_seed(scenario.seed, i)``
on both plants, hence the same territory draw and launch; what differs is only the
vehicle model under the engine.

For each mode and metric the report gives the grid and physics means side by side,
their difference (physics − grid) and a two-sided Mann–Whitney U test of the two
samples with its A12 (P(physics > grid)).

True coverage first: the first row of each mode is ``true_coverage`` (the grid's coverage,
where claimed = true, against the physics plant's true coverage, from the true positions);
``coverage`` is then labelled as the swarm's *claimed* coverage, and the physics plant's
falsely claimed share stands beside it (:func:`_true_coverage_first`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.executor import DEFAULT_EXECUTION, Execution
from chaoswarm.evaluation.experiment import (
    METRICS,
    PHYSICS_METRICS,
    ExperimentReport,
    _tasks,
    _with_task_fields,
    experiment_shape,
    run_trial,
    summarise,
    trial_seeds,
    validate_draws,
)
from chaoswarm.mission.scenario import Mode, PlantKind, Scenario

PLANTS = (PlantKind.GRID, PlantKind.PHYSICS)


@dataclass(frozen=True)
class CompareReport:
    scenario: str
    trials: int
    modes: tuple[str, ...]
    per_plant: dict[str, ExperimentReport]
    delta: dict[str, dict[str, dict[str, Any]]]  #: mode -> metric -> {grid, physics, delta, p, a12}
    run: dict[str, Any]
    energy_split: dict[str, Any] | None = None  #: :func:`energy_split`, when asked for

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {p: self.per_plant[p].per_mode for p in self.per_plant}
        out["delta"] = self.delta
        out["trials"] = self.trials
        out["scenario"] = self.scenario
        if self.energy_split is not None:
            out["energy_split"] = self.energy_split
        out["physics_extra"] = {
            m: {k: v for k, v in self._physics_means(m).items()} for m in self.modes
        }
        return out

    def _physics_means(self, mode: str) -> dict[str, float]:
        return self.per_plant["physics"].run.get("physics_means", {}).get(mode, {})


def _physics_vs_grid(p: NDArray[np.float64], g: NDArray[np.float64]) -> dict[str, Any]:
    """Means, their difference and the Mann-Whitney test of physics ``p`` against grid ``g``."""
    from chaoswarm.evaluation.stats import mann_whitney, vargha_delaney_a12

    mw = mann_whitney(p, g)
    return {
        "grid_mean": float(g.mean()),
        "physics_mean": float(p.mean()),
        "delta": float(p.mean() - g.mean()),
        "U": mw.U_min,
        "p": mw.p,
        "a12": vargha_delaney_a12(p, g),
    }


def _values(
    rows: list[dict[str, Any]], mode: str, plant: str, value: Callable[[dict[str, Any]], Any]
) -> NDArray[np.float64]:
    """``value(row)`` over the ok rows of ``mode`` on ``plant``; rows where it is None are skipped."""
    picked = (value(r) for r in rows if r.get("status") == "ok" and r["mode"] == mode
              and r["plant"] == plant)  # fmt: skip
    return np.array([v for v in picked if v is not None], dtype=float)


def _delta(
    rows: list[dict[str, Any]], modes: tuple[str, ...]
) -> dict[str, dict[str, dict[str, Any]]]:
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for m in modes:
        out[m] = {}
        for k in METRICS:
            g = _values(rows, m, "grid", lambda r, k=k: r[k])
            p = _values(rows, m, "physics", lambda r, k=k: r[k])
            if g.size and p.size:
                out[m][k] = _physics_vs_grid(p, g)
    return out


def _true_coverage_first(
    rows: list[dict[str, Any]], delta: dict[str, dict[str, dict[str, Any]]]
) -> dict[str, dict[str, dict[str, Any]]]:
    """``delta`` with a ``true_coverage`` row first in each mode (when the physics rows
    have it): grid coverage (claimed = true there) against the physics true coverage."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not any("true_coverage" in r for r in ok if r["plant"] == "physics"):
        return delta
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for m, block in delta.items():
        g = _values(rows, m, "grid", lambda r: r.get("true_coverage", r["coverage"]))
        p = _values(rows, m, "physics", lambda r: r.get("true_coverage"))
        out[m] = {"true_coverage": _physics_vs_grid(p, g), **block} if g.size and p.size else block
    return out


def run_compare(
    scenario: Scenario,
    *,
    trials: int,
    modes: tuple[Mode, ...] = (Mode.ADAPTIVE, Mode.FIXED),
    out_dir: Path,
    execution: Execution = DEFAULT_EXECUTION,
    plots: bool = True,
    force: bool = False,
    energy_split_trials: int = 0,
) -> CompareReport:
    """Run (or resume) the grid-vs-physics comparison in ``out_dir``.

    Checks and the shape rule are those of :func:`chaoswarm.evaluation.experiment.run_experiment`.
    ``energy_split_trials`` > 0: also split the energy gap of that many trials (the first
    mode) into its parts (:func:`energy_split`; five physics flights per trial, serial).
    """
    from chaoswarm.core.files import write_json_atomic, write_text_atomic
    from chaoswarm.evaluation.executor import ResultStore, fingerprint_of
    from chaoswarm.evaluation.experiment import write_outputs

    if trials < 1:
        raise ScenarioError("--trials", trials, "an integer >= 1")
    if len(set(modes)) != len(modes):
        raise ScenarioError("--modes", [m.value for m in modes], "distinct modes")
    execution.preflight()
    validate_draws(scenario, trial_seeds(scenario, trials))
    store = ResultStore(
        out_dir,
        fingerprint_of({"kind": "compare", "scenario": scenario.fingerprint()}),
        meta={"kind": "compare", "scenario": scenario.name, "source": scenario.source},
        shape=experiment_shape(trials, modes),
        force=force,
    )
    tasks = _tasks(scenario, trials, modes, PLANTS)
    run = execution.run(run_trial, tasks, store, desc=f"{scenario.name} grid vs physics")
    rows = _with_task_fields(run.rows, tasks)
    names = tuple(m.value for m in modes)
    per_plant: dict[str, ExperimentReport] = {}
    for plant in PLANTS:
        sub = [r for r in rows if r["plant"] == plant.value]
        rep = summarise(sub, names, scenario=scenario.name, plant=plant.value, trials=trials)
        extra = _physics_means(sub, names) if plant is PlantKind.PHYSICS else {}
        per_plant[plant.value] = ExperimentReport(
            **{**rep.__dict__, "run": {"physics_means": extra}}
        )
        write_outputs(out_dir / plant.value, sub, per_plant[plant.value], plots=plots)
    split = None
    if energy_split_trials > 0:
        split = energy_split(scenario, min(energy_split_trials, trials), modes[0])
    delta = _true_coverage_first(rows, _delta(rows, names))
    rep = CompareReport(scenario.name, trials, names, per_plant, delta, run.to_json(), split)
    write_json_atomic(out_dir / "compare.json", rep.to_json(), overwrite=True)
    write_text_atomic(out_dir / "compare.md", render_compare(rep), overwrite=True)
    if plots:
        from chaoswarm.evaluation.plots import compare_plot

        compare_plot(out_dir, rows, names)
    return rep


def render_compare(rep: CompareReport) -> str:
    out = [
        f"# Grid against physics: {rep.scenario}",
        "",
        f"{rep.trials} paired trials per mode and plant.",
        "",
    ]
    if any("true_coverage" in rep.delta[m] for m in rep.modes):
        out += [
            "**True coverage is the primary metric**: cells a drone really scanned, from the "
            "true positions. *Claimed coverage* is what the swarm believes from its reports "
            "(equal to the true one on the grid); the falsely claimed share (physics only) is "
            "the fraction of the claimed cells never truly scanned.",
            "",
        ]
    scale = {
        "true_coverage": 100,
        "coverage": 100,
        "region_coverage": 100,
        "redundancy": 100,
        "distance_m": 1,
        "energy_wh": 1,
    }
    unit = {
        "true_coverage": "%",
        "coverage": "%",
        "region_coverage": "%",
        "redundancy": "%",
        "distance_m": "m",
        "energy_wh": "Wh",
    }
    for m in rep.modes:
        out += [
            f"## {m}",
            "",
            "| metric | grid | physics | Δ (physics − grid) | p (MWU) | A12 |",
            "|---|---|---|---|---|---|",
        ]
        primary = "true_coverage" in rep.delta[m]
        label = {"true_coverage": "**true coverage**", "coverage": "claimed coverage"}
        for k, d in rep.delta[m].items():
            s = scale[k]
            name = label.get(k, k) if primary else k
            out.append(
                f"| {name} ({unit[k]}) | {s * d['grid_mean']:.2f} | {s * d['physics_mean']:.2f} | {s * d['delta']:+.2f} | {d['p']:.3g} | {d['a12']:.2f} |"
            )
        extra = rep.per_plant["physics"].run.get("physics_means", {}).get(m, {})
        if extra:
            out += ["", "Physics only: " + ", ".join(f"{k} {v:.3g}" for k, v in extra.items())]
        out.append("")
    if rep.energy_split is not None:
        out.append(render_energy_split(rep.energy_split))
    return "\n".join(out) + "\n"


# -- the energy gap, split into its parts (issue #12) --------------------------------------
#: The parts of the grid-vs-physics energy gap, in the order they are removed.
ENERGY_PARTS = (
    "wind",
    "altitude_holding",
    "accelerations_turns",
    "launch",
    "steady_model",
    "remainder",
)
#: The steady replay's first this many seconds (launch, climb, spin-up) are the ``launch`` part.
LAUNCH_S = 10.0


def _replay_energy(
    scenario: Scenario, seed: int, log: list, mark: int = 0
) -> tuple[float, float, int]:
    """Fly ``log`` open loop on a fresh physics plant: (fleet energy Wh at the end, after
    ``mark`` ticks, drones lost)."""
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.loop import load_plant_factory

    plant = load_plant_factory(PlantKind.PHYSICS)(prepare(scenario, seed).plant_spec())
    try:
        obs = plant.observe()
        e_mark = float(np.sum(obs.energy_wh))
        for i, (commands, dt_s) in enumerate(log):
            obs = plant.step(commands, dt_s)
            if i + 1 == mark:
                e_mark = float(np.sum(obs.energy_wh))
        return float(np.sum(obs.energy_wh)), e_mark, int(np.sum(~obs.active))
    finally:
        plant.close()


def _steady_replay(
    calm: Scenario, seed: int, speeds: np.ndarray, z0: np.ndarray, dt: float, n_log: int
) -> tuple[float, float, int, int]:
    """Steady level flight: each drone toward the farthest corner of Ω's bounds (a long
    straight line clear of the geofence) at its mean speed, flown only as long as that line
    lasts. Returns the fleet energy, Wh, at the end and at :data:`LAUNCH_S`, the drones
    lost, and the ticks flown."""
    from chaoswarm.core.plant import Commands
    from chaoswarm.mission.draw import prepare

    setup = prepare(calm, seed)
    x0, y0, x1, y1 = setup.plant_spec().area.bounds_m
    corners = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]])
    start = setup.start_pos_m
    d = np.linalg.norm(corners[None, :, :] - start[:, None, :], axis=2)
    far = corners[np.argmax(d, axis=1)]
    heading = np.arctan2(far[:, 1] - start[:, 1], far[:, 0] - start[:, 0])
    mark = round(LAUNCH_S / dt)
    reach_s = float(np.min((d.max(axis=1) - 30.0) / np.maximum(speeds, 0.1)))
    n_steady = min(n_log, max(mark + round(5.0 / dt), round(reach_s / dt)))
    steady_cmd = Commands(heading, speeds, z0)
    e_steady, e_mark, lost = _replay_energy(calm, seed, [(steady_cmd, dt)] * n_steady, mark)
    return e_steady, e_mark, lost, n_steady


def _physics_means(rows: list[dict[str, Any]], names: tuple[str, ...]) -> dict[str, Any]:
    """Per mode, the mean of each physics-only metric over the trials that finished."""
    ok = [r for r in rows if r.get("status") == "ok"]
    return {
        m: {
            k: float(np.mean([r[k] for r in ok if r["mode"] == m and k in r]))
            for k in PHYSICS_METRICS
            if any(k in r for r in ok)
        }
        for m in names
    }


def energy_split(scenario: Scenario, trials: int, mode: Mode = Mode.ADAPTIVE) -> dict[str, Any]:
    """Split the physics − grid energy gap of the first ``trials`` trials into its parts.

    Per trial: the physics mission is recorded (:func:`chaoswarm.mission.replay.record_mission`)
    and its commands replayed open loop with one effect removed at a time, cumulatively:
    ``wind`` (the same commands in still air), ``altitude_holding`` (and every altitude
    command held at the first one), ``accelerations_turns`` (and each drone at its
    mean commanded speed, flying straight toward the farthest corner of Ω's bounds for as
    long as that line lasts, its power after :data:`LAUNCH_S` extrapolated to the mission's
    time: steady level flight), ``launch`` (that steady replay's first :data:`LAUNCH_S` s,
    launch, climb and spin-up, against the grid model over the same time),
    ``steady_model`` (the rest of the steady flight against the grid's power model at the
    same speed and time) and
    ``remainder`` (the grid model at the mean speed against the grid run's own energy: the
    grid's speed profile). The parts sum to physics − grid. Fleet energies, Wh, means over
    the trials; ``lost`` counts drones that left a replay (a steady straight line may meet
    an obstacle, which lowers that replay's energy).
    """
    from dataclasses import replace as dc_replace

    from chaoswarm.core.airframes import load_airframe
    from chaoswarm.core.config import WindConfig
    from chaoswarm.core.plant import Commands
    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.replay import record_mission
    from chaoswarm.plants.energy import PowerModel

    parts: dict[str, list[float]] = {k: [] for k in ENERGY_PARTS}
    totals: dict[str, list[float]] = {"physics": [], "grid": []}
    lost = 0
    models = [
        PowerModel.from_airframe(load_airframe(f.model))
        for f in scenario.fleet
        for _ in range(f.count)
    ]
    for seed in trial_seeds(scenario, trials):
        phys_sc = scenario.replace(
            seed=seed, mission=dc_replace(scenario.mission, plant=PlantKind.PHYSICS, mode=mode)
        )
        result, log = record_mission(phys_sc)
        grid = run_mission(phys_sc, plant=PlantKind.GRID)
        calm = phys_sc.replace(wind=WindConfig())
        e_phys = float(result.energy_wh)
        e_calm, _, l1 = _replay_energy(calm, seed, log)
        z0 = log[0][0].altitude_m
        level = [(Commands(c.heading_rad, c.speed_mps, z0), dt) for c, dt in log]
        e_level, _, l2 = _replay_energy(calm, seed, level)
        speeds = np.mean([c.speed_mps for c, _ in log], axis=0)
        dt = log[0][1]
        mark = round(LAUNCH_S / dt)
        e_steady, e_mark, l3, n_steady = _steady_replay(calm, seed, speeds, z0, dt, len(log))
        t_total = sum(t for _, t in log)
        p_steady = (e_steady - e_mark) * 3600.0 / ((n_steady - mark) * dt)  # W, after launch
        p_model = float(sum(m.power_w(v) for m, v in zip(models, speeds, strict=True)))
        e_model = p_model * t_total / 3600.0
        launch = e_mark - p_model * mark * dt / 3600.0
        e_steady_full = e_mark + p_steady * (t_total - mark * dt) / 3600.0
        e_grid = float(grid.energy_wh)
        lost += l1 + l2 + l3
        for k, v in zip(
            ENERGY_PARTS,
            (e_phys - e_calm, e_calm - e_level, e_level - e_steady_full, launch,
             e_steady_full - e_model - launch, e_model - e_grid),
            strict=True,
        ):  # fmt: skip
            parts[k].append(v)
        totals["physics"].append(e_phys)
        totals["grid"].append(e_grid)
    return {
        "trials": trials,
        "mode": mode.value,
        "physics_wh": float(np.mean(totals["physics"])),
        "grid_wh": float(np.mean(totals["grid"])),
        "gap_wh": float(np.mean(totals["physics"]) - np.mean(totals["grid"])),
        "parts_wh": {k: float(np.mean(v)) for k, v in parts.items()},
        "lost_in_replays": lost,
    }


def render_energy_split(split: dict[str, Any]) -> str:
    """The energy split as a Markdown section."""
    out = [
        f"## Energy gap, split ({split['mode']}, first {split['trials']} trials)",
        "",
        f"physics {split['physics_wh']:.2f} Wh − grid {split['grid_wh']:.2f} Wh = "
        f"{split['gap_wh']:+.2f} Wh (fleet, mean per trial)",
        "",
        "| part | Wh |",
        "|---|---|",
    ]
    out += [f"| {k} | {v:+.2f} |" for k, v in split["parts_wh"].items()]
    out += ["", f"Drones lost in the replays: {split['lost_in_replays']}", ""]
    return "\n".join(out)
