"""Learning the rule magnitudes: an Optuna TPE search over the rule table (issue #14 item 3).

A candidate is a :class:`~chaoswarm.algorithm.rules.RuleSet` built from the default one
with (docs/adaptation.md)

* every delta's magnitude in [1 %, 30 %] of its Table 2 range, with the paper's sign
  (:func:`~chaoswarm.algorithm.rules.direction`): the search cannot flip a rule;
* every rule's threshold within ±30 % of the default (the paper's) threshold;
* α in [0.10, 0.90] and T_adapt in [2, 10] s by 0.5 s (Table 2's α = 0.35 and T_adapt = 5 s
  in the middle); the eq. (4) cap and the composition cap stay the default's.

The objective (``--objective``, :mod:`chaoswarm.evaluation.objectives`) is a mean paired
difference, adaptive against fixed, over the training maps and K paired trials each (trial
k of a map flies the seed ``trial_seed(map.seed, k)`` in both modes): true coverage at the
end (pp), time to 90 % true coverage (s, censored at duration_s) or POD at the end (pp),
always oriented so that the study maximises it. The fixed runs do not depend on the
rules: they are run once and cached. Every mission is one row of a
:class:`~chaoswarm.evaluation.executor.ResultStore` in ``DIR/runs`` keyed by the rules'
fingerprint, the map's fingerprint and k, so a mission is never flown twice.

The study lives in ``DIR/study.db`` (Optuna's SQLite storage). Trial 0 is the default
table (enqueued). A run counts COMPLETE trials toward the budget; trials left RUNNING by a
kill are marked FAIL and their parameters enqueued again, once, so no trial is lost or
repeated; a finished study adds nothing and gives the same answer.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from chaoswarm.algorithm.modes import Mode
from chaoswarm.algorithm.params import BOUNDS_BY_SYMBOL, SYMBOLS
from chaoswarm.algorithm.rules import RuleSet, default_rules, direction, rules_from_dict
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import trial_seed
from chaoswarm.evaluation.executor import (
    DEFAULT_EXECUTION,
    STATUS_OK,
    Execution,
    ResultStore,
    StoreMismatchError,
    fingerprint_of,
)
from chaoswarm.evaluation.judge import Judgement, judge
from chaoswarm.evaluation.objectives import OBJECTIVES, Objective, mission_row
from chaoswarm.evaluation.objectives import objective as _objective_of
from chaoswarm.mission.scenario import PlantKind, Scenario

log = logging.getLogger(__name__)

#: Modes whose rules the tuner learns.
RULE_MODES = ("adaptive", "adaptive_local")
#: Search ranges (docs/adaptation.md).
MAGNITUDE_FRAC = (0.01, 0.30)  #: of the parameter's Table 2 range
THRESHOLD_FRAC = 0.30  #: ± of the default threshold
ALPHA_RANGE = (0.10, 0.90)
ADAPT_PERIOD_RANGE_S = (2.0, 10.0, 0.5)  #: low, high, step
SPACE_VERSION = 1
STUDY_NAME = "tune-rules"
#: The config file of a tuning folder (its marker; chaoswarm.app.outdir).
CONFIG_FILE = "tune.json"
NINE = tuple(range(1, 10))


def check_objective(name: str) -> str:
    """``name`` if it is an objective the tuner computes, else one clear ScenarioError."""
    return _objective_of(name).name


def check_mode(name: str) -> Mode:
    """The rule-driven mode ``name`` (adaptive, or adaptive_local once it exists)."""
    known = {m.value for m in Mode}
    if name not in RULE_MODES or name not in known:
        ok = [m for m in RULE_MODES if m in known]
        raise ScenarioError("--mode", name, f"one of {', '.join(ok)}")
    return Mode(name)


# --- the search space ---------------------------------------------------------------------


def _range(sym: str) -> float:
    lo, hi = BOUNDS_BY_SYMBOL[sym]
    return float(hi - lo)


def space(base: RuleSet | None = None) -> dict[str, tuple[float, float]]:
    """Parameter name -> (low, high) of every searched value (config units).

    Names: ``r{n}.{symbol}`` (a magnitude, always > 0; the sign is the paper's),
    ``r{n}.threshold``, ``alpha``, ``adapt_period_s``.
    """
    base = base or default_rules()
    out: dict[str, tuple[float, float]] = {}
    sym_of = {name: sym for sym, name in SYMBOLS.items()}
    for r in base.rules:
        for name in r.deltas:
            sym = sym_of[name]
            out[f"r{r.number}.{sym}"] = (
                MAGNITUDE_FRAC[0] * _range(sym),
                MAGNITUDE_FRAC[1] * _range(sym),
            )
        t = float(r.condition.threshold)
        out[f"r{r.number}.threshold"] = (
            min(t * (1 - THRESHOLD_FRAC), t * (1 + THRESHOLD_FRAC)),
            max(t * (1 - THRESHOLD_FRAC), t * (1 + THRESHOLD_FRAC)),
        )
    out["alpha"] = ALPHA_RANGE
    out["adapt_period_s"] = ADAPT_PERIOD_RANGE_S[:2]
    return out


def params_of(rs: RuleSet) -> dict[str, float]:
    """The search parameters of ``rs`` (magnitudes, thresholds, α, T_adapt), config units."""
    raw = rs.to_json()
    out: dict[str, float] = {}
    for e in raw["rule"]:
        n = e["number"]
        for sym, v in e["deltas"].items():
            out[f"r{n}.{sym}"] = abs(float(v))
        out[f"r{n}.threshold"] = float(e["condition"]["threshold"])
    out["alpha"] = float(raw["alpha"])
    out["adapt_period_s"] = float(raw["adapt_period_s"])
    return out


def ruleset_from_params(params: Mapping[str, float], base: RuleSet | None = None) -> RuleSet:
    """The RuleSet of search parameters: magnitudes take the paper's sign (validated)."""
    base = base or default_rules()
    raw = base.to_json()
    for e in raw["rule"]:
        n = e["number"]
        for sym in list(e["deltas"]):
            key = f"r{n}.{sym}"
            if key in params:
                e["deltas"][sym] = direction(n, sym) * abs(float(params[key]))
        if f"r{n}.threshold" in params:
            e["condition"]["threshold"] = float(params[f"r{n}.threshold"])
    for k in ("alpha", "adapt_period_s"):
        if k in params:
            raw[k] = float(params[k])
    return rules_from_dict(raw)


def suggest(trial: Any, base: RuleSet | None = None) -> RuleSet:
    """Draw every parameter of :func:`space` from an Optuna trial; return the RuleSet."""
    params: dict[str, float] = {}
    for name, (lo, hi) in space(base).items():
        if name == "adapt_period_s":
            params[name] = trial.suggest_float(name, lo, hi, step=ADAPT_PERIOD_RANGE_S[2])
        else:
            params[name] = trial.suggest_float(name, lo, hi)
    return ruleset_from_params(params, base)


# --- missions -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MissionTask:
    """One mission of a map: ``rules`` None is the fixed mode."""

    scenario: Scenario
    map_key: str  #: the map scenario's fingerprint, shortened
    rules_key: str | None
    trial: int
    seed: int
    mode: Mode
    plant: PlantKind

    @property
    def key(self) -> str:
        who = "fixed" if self.rules_key is None else f"rules={self.rules_key}"
        return f"{who}/mode={self.mode.value}/map={self.map_key}/trial={self.trial}"


def run_mission_task(task: MissionTask) -> dict[str, Any]:
    """Executor task: fly one mission; the row holds every objective's fields
    (:func:`~chaoswarm.evaluation.objectives.mission_row`) and the rule firings."""
    from chaoswarm.mission.loop import run_mission

    r = run_mission(task.scenario, mode=task.mode, seed=task.seed, plant=task.plant)
    fired = {n: 0 for n in NINE}
    for e in r.events:
        if e.kind == "rule":
            n = int(e.detail.get("rule", 0))
            if n in fired:
                fired[n] += 1
    return {
        **mission_row(r, task.scenario.mission.duration_s),
        "claimed_coverage": float(r.coverage),
        **{f"fired_r{n}": c for n, c in fired.items()},
    }


def _map_key(sc: Scenario) -> str:
    return sc.fingerprint()[:16]


def _tasks(
    maps: Sequence[Scenario], k: int, rs: RuleSet | None, mode: Mode, plant: PlantKind
) -> list[MissionTask]:
    out = []
    for sc in maps:
        run_sc = sc if rs is None else sc.with_rules(rs)
        for i in range(k):
            out.append(
                MissionTask(
                    run_sc,
                    _map_key(sc),
                    None if rs is None else rs.fingerprint()[:16],
                    i,
                    trial_seed(sc.seed, i),
                    Mode.FIXED if rs is None else mode,
                    plant,
                )
            )
    return out


# --- the study ----------------------------------------------------------------------------


@dataclass(frozen=True)
class TuneResult:
    """What ``tune-rules`` reports: best table, train and held-out verdicts, the study."""

    objective: Objective
    best: RuleSet
    best_params: dict[str, float]
    best_value_pp: float
    best_trial: int
    default_value_pp: float | None
    train: Judgement
    train_default: Judgement
    heldout: Judgement | None
    heldout_default: Judgement | None
    firings: dict[str, dict[str, float]]  #: "train"/"heldout" -> rule -> mean firings per mission
    history: list[tuple[int, float]]  #: (trial number, objective pp) of COMPLETE trials
    importances: dict[str, float]
    trials: int
    failed: int
    added: int  #: trials completed by this run

    def to_json(self) -> dict[str, Any]:
        def short(j: Judgement | None) -> dict[str, Any] | None:
            if j is None:
                return None
            return {"delta_pp": j.delta_pp, "p": j.p, "a12": j.a12, "ci95_pp": [j.lo_pp, j.hi_pp]}

        gap = None if self.heldout is None else self.train.delta_pp - self.heldout.delta_pp
        return {
            "objective": self.objective.name,
            "unit": self.objective.unit,  #: of every delta_pp, ci95_pp, objective_pp and gap
            "best": {
                "trial": self.best_trial,
                "objective_pp": self.best_value_pp,
                "params": self.best_params,
                "fingerprint": self.best.fingerprint(),
            },
            "train": short(self.train),
            "heldout": short(self.heldout),
            "default": {
                "train": short(self.train_default),
                "heldout": short(self.heldout_default),
            },
            "overfit_gap_pp": gap,
            "trials": self.trials,
            "failed_trials": self.failed,
            "added": self.added,
        }


def _config(
    train: Sequence[Scenario], k: int, mode: Mode, plant: PlantKind, objective: str, seed: int
) -> dict[str, Any]:
    return {
        "kind": "tune-rules",
        "space": SPACE_VERSION,
        "train": [sc.fingerprint() for sc in train],
        "train_names": [sc.name for sc in train],
        "trials_per_map": k,
        "mode": mode.value,
        "plant": plant.value,
        "objective": objective,
        "seed": seed,
    }


def _open_config(out: Path, cfg: dict[str, Any]) -> None:
    from chaoswarm.core.files import write_json_atomic

    path = out / CONFIG_FILE
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise StoreMismatchError(f"{path} is unreadable ({e}); use another --out") from None
        if old != cfg:
            diff = sorted(k for k in set(old) | set(cfg) if old.get(k) != cfg.get(k))
            raise StoreMismatchError(
                f"{out} holds a tuning study of another set-up ({', '.join(diff)} differ); "
                "use another --out"
            )
        return
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, cfg)


class _Lock:
    """One run per tuning folder: a second concurrent run would fail the first's trials."""

    def __init__(self, out: Path) -> None:
        self.path = out / ".lock"

    def __enter__(self) -> _Lock:
        self.fh = self.path.open("w")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            raise StoreMismatchError(
                f"{self.path.parent} is being tuned by another process; wait for it or use another --out"
            ) from None
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


def _objective_value(
    rows: Sequence[Mapping[str, Any]], fixed: Mapping[str, float], obj: Objective
) -> float | None:
    """Mean paired difference in the objective's unit, or None when a mission failed."""
    diffs = []
    for r in rows:
        if r.get("status") != STATUS_OK:
            return None
        diffs.append(obj.diff(obj.value(r), fixed[_pair_key(r["key"])]))
    return sum(diffs) / len(diffs)


def _pair_key(key: str) -> str:
    """``map=…/trial=…`` of a mission key (the fixed partner's key shares it)."""
    return key[key.index("/map=") + 1 :]


class Tuner:
    """One tuning folder: the study, the mission store and the executor settings."""

    def __init__(
        self,
        train: Sequence[Scenario],
        out_dir: Path,
        *,
        trials_per_map: int = 4,
        mode: Mode = Mode.ADAPTIVE,
        plant: PlantKind | None = None,
        objective: str | Objective = "coverage",
        seed: int = 0,
        execution: Execution = DEFAULT_EXECUTION,
        batch: int | None = None,
    ) -> None:
        self.obj = objective if isinstance(objective, Objective) else _objective_of(objective)
        if not train:
            raise ScenarioError("TRAIN", [], "at least one training map")
        for sc in train:  # before any work: a map that cannot give the objective
            self.obj.check(sc)
        if (
            isinstance(trials_per_map, bool)
            or not isinstance(trials_per_map, int)
            or trials_per_map < 1
        ):
            raise ScenarioError("--trials-per-map", trials_per_map, "an integer >= 1")
        keys = [_map_key(s) for s in train]
        if len(set(keys)) != len(keys):
            raise ScenarioError("TRAIN", [s.name for s in train], "distinct maps")
        self.train = list(train)
        self.out = Path(out_dir)
        self.k = trials_per_map
        self.mode = mode
        self.plant = plant or train[0].mission.plant
        self.seed = seed
        self.exec = execution
        jobs, local = execution.jobs, execution.scheduler is None
        workers = 1 if local and jobs == 1 else max(2, jobs or os.cpu_count() or 1)
        self.batch = batch or (1 if workers == 1 else 4 * workers)
        self.cfg = _config(self.train, self.k, mode, self.plant, self.obj.name, seed)

    # -- missions --------------------------------------------------------------------
    def _run(self, tasks: list[MissionTask], desc: str) -> list[dict[str, Any]]:
        return list(self.exec.run(run_mission_task, tasks, self.store, desc).rows)

    def _fixed(self, maps: Sequence[Scenario], k: int) -> dict[str, float]:
        rows = self._run(_tasks(maps, k, None, self.mode, self.plant), "fixed")
        bad = [r for r in rows if r.get("status") != STATUS_OK]
        if bad:
            raise ScenarioError(
                "fixed run", bad[0]["key"], f"a mission that flies ({bad[0].get('error')})"
            )
        return {_pair_key(r["key"]): self.obj.value(r) for r in rows}

    def _pairs(
        self, maps: Sequence[Scenario], k: int, rs: RuleSet
    ) -> tuple[dict[str, list[tuple[float, float]]], dict[str, float]]:
        fixed = self._fixed(maps, k)
        rows = self._run(_tasks(maps, k, rs, self.mode, self.plant), "judge")
        by_map: dict[str, list[tuple[float, float]]] = {s.name: [] for s in maps}
        name_of = {_map_key(s): s.name for s in maps}
        fired = {f"r{n}": 0.0 for n in NINE}
        for r in rows:
            if r.get("status") != STATUS_OK:
                raise ScenarioError("mission", r["key"], f"a mission that flies ({r.get('error')})")
            pk = _pair_key(r["key"])
            mk = pk.split("/")[0].removeprefix("map=")
            by_map[name_of[mk]].append((self.obj.value(r), fixed[pk]))
            for n in NINE:
                fired[f"r{n}"] += r[f"fired_r{n}"] / len(rows)
        return by_map, fired

    def judge(self, pairs: Mapping[str, Sequence[tuple[float, float]]]) -> Judgement:
        """:func:`~chaoswarm.evaluation.judge.judge` of paired values of this objective."""
        return judge(pairs, scale=self.obj.scale, higher_is_better=self.obj.higher_is_better)

    # -- the study -------------------------------------------------------------------
    def _study(self) -> Any:
        import numpy as np
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        storage = f"sqlite:///{self.out.resolve() / 'study.db'}"
        study = optuna.create_study(
            storage=storage, study_name=STUDY_NAME, direction="maximize", load_if_exists=True
        )
        # Seeded by the seed and the trials already there: a resumed run must not replay
        # the first run's random start-up draws (that would repeat trials).
        n = len(study.get_trials(deepcopy=False))
        sub = int(np.random.SeedSequence([self.seed, n]).generate_state(1)[0])
        study.sampler = optuna.samplers.TPESampler(
            seed=sub, constant_liar=True, n_startup_trials=10
        )
        return study

    @staticmethod
    def _recover(study: Any) -> int:
        """Trials left RUNNING by a kill: FAIL them and enqueue their parameters again."""
        from optuna.trial import TrialState

        n, full = 0, len(space())
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            params = {**dict(t.system_attrs.get("fixed_params", {})), **t.params}
            study.tell(t.number, state=TrialState.FAIL)
            # A trial killed before all its parameters were drawn never flew a mission:
            # nothing is lost, the sampler draws afresh. Else the same table runs again.
            if len(params) == full:
                attrs = {
                    "retry_of": t.number,
                    **({"default": True} if t.user_attrs.get("default") else {}),
                }
                study.enqueue_trial(params, user_attrs=attrs, skip_if_exists=False)
                n += 1
        if n:
            log.warning("%d trial(s) were left running by an interrupted run; enqueued again", n)
        return n

    def optimise(self, budget: int) -> tuple[Any, int]:
        """Run the study to ``budget`` COMPLETE trials; (study, trials added by this run)."""
        from optuna.trial import TrialState

        study = self._study()
        if not study.get_trials(deepcopy=False):
            study.enqueue_trial(params_of(default_rules()), user_attrs={"default": True})
        self._recover(study)
        fixed = self._fixed(self.train, self.k)
        added = failures = 0

        def complete() -> int:
            return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

        while (n_done := complete()) < budget:
            trials = [study.ask() for _ in range(min(self.batch, budget - n_done))]
            sets = [suggest(t) for t in trials]
            tasks = [
                t for rs in sets for t in _tasks(self.train, self.k, rs, self.mode, self.plant)
            ]
            by_key = {r["key"]: r for r in self._run(tasks, f"trials {n_done}+{len(trials)}")}
            for trial, rs in zip(trials, sets, strict=True):
                rows = [
                    by_key[t.key] for t in _tasks(self.train, self.k, rs, self.mode, self.plant)
                ]
                value = _objective_value(rows, fixed, self.obj)
                trial.set_user_attr("rules_fingerprint", rs.fingerprint())
                if value is None:
                    failures += 1
                    study.tell(trial, state=TrialState.FAIL)
                    continue
                for n in NINE:
                    trial.set_user_attr(
                        f"fired_r{n}", sum(r[f"fired_r{n}"] for r in rows) / len(rows)
                    )
                study.tell(trial, value)
                added += 1
            if failures > budget:
                raise ScenarioError(
                    "trials", failures, "rule tables whose missions fly (every mission failed?)"
                )
        return study, added

    def run(
        self, budget: int, heldout: Sequence[Scenario] = (), heldout_trials: int = 10
    ) -> TuneResult:
        """Optimise (or resume) and judge; everything is written under the folder."""
        from optuna.trial import TrialState

        if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
            raise ScenarioError("--budget", budget, "an integer >= 1")
        train_keys = {_map_key(s) for s in self.train}
        clash = [s.name for s in heldout if _map_key(s) in train_keys]
        if clash:
            raise ScenarioError("--heldout", clash, "maps the tuner never trains on")
        for sc in heldout:
            self.obj.check(sc)
        self.exec.preflight()
        from chaoswarm.evaluation.experiment import validate_draws

        for sc in [*self.train, *heldout]:
            validate_draws(sc, [trial_seed(sc.seed, i) for i in range(max(self.k, heldout_trials))])
        _open_config(self.out, self.cfg)
        with _Lock(self.out):
            self.store = ResultStore(
                self.out / "runs",
                fingerprint_of({"kind": "tune-rules-runs", "plant": self.plant.value}),
                meta={"kind": "tune-rules-runs"},
            )
            study, added = self.optimise(budget)
            done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            best_t = max(done, key=lambda t: (t.value, -t.number))
            best = ruleset_from_params(best_t.params)
            default_t = next((t for t in done if t.user_attrs.get("default")), None)
            train, f_train = self._pairs(self.train, self.k, best)
            train_default, _ = self._pairs(self.train, self.k, default_rules())
            ho = ho_default = None
            f_ho: dict[str, float] = {}
            if heldout:
                ho_pairs, f_ho = self._pairs(heldout, heldout_trials, best)
                ho_def_pairs, _ = self._pairs(heldout, heldout_trials, default_rules())
                ho, ho_default = self.judge(ho_pairs), self.judge(ho_def_pairs)
            result = TuneResult(
                objective=self.obj,
                best=best,
                best_params=dict(best_t.params),
                best_value_pp=float(best_t.value),
                best_trial=best_t.number,
                default_value_pp=None if default_t is None else float(default_t.value),
                train=self.judge(train),
                train_default=self.judge(train_default),
                heldout=ho,
                heldout_default=ho_default,
                firings={"train": f_train, "heldout": f_ho},
                history=[(t.number, float(t.value)) for t in sorted(done, key=lambda t: t.number)],
                importances=_importances(study),
                trials=len(done),
                failed=len(study.get_trials(deepcopy=False, states=(TrialState.FAIL,))),
                added=added,
            )
        return result


def judge_rules(
    maps: Sequence[Scenario],
    tables: Mapping[str, RuleSet],
    out_dir: Path,
    *,
    trials: int = 10,
    mode: Mode = Mode.ADAPTIVE,
    plant: PlantKind | None = None,
    objective: str | Objective = "coverage",
    execution: Execution = DEFAULT_EXECUTION,
) -> dict[str, tuple[Judgement, dict[str, float]]]:
    """Judge rule tables against fixed on ``maps`` (no study): name -> (verdict, firings).

    The missions are cached in ``out_dir/runs`` like a study's, so a rerun flies only
    what is missing; one set of missions serves every objective (each row holds them all).
    """
    t = Tuner(list(maps), out_dir, trials_per_map=trials, mode=mode, plant=plant,
              objective=objective, execution=execution)  # fmt: skip
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    with _Lock(Path(out_dir)):
        t.store = ResultStore(
            Path(out_dir) / "runs",
            fingerprint_of({"kind": "tune-rules-runs", "plant": t.plant.value}),
            meta={"kind": "tune-rules-runs"},
        )
        out = {}
        for name, rs in tables.items():
            pairs, fired = t._pairs(maps, trials, rs)
            out[name] = (t.judge(pairs), fired)
    return out


def _importances(study: Any) -> dict[str, float]:
    """fANOVA importances (seeded), or {} when the study is too small to say."""
    import optuna

    try:
        ev = optuna.importance.FanovaImportanceEvaluator(seed=0)
        return {
            k: float(v)
            for k, v in optuna.importance.get_param_importances(study, evaluator=ev).items()
        }
    except (RuntimeError, ValueError, ZeroDivisionError) as e:
        log.info("no parameter importances: %s", e)
        return {}


# --- outputs ------------------------------------------------------------------------------


def _fmt(v: float | None, f: str = ".2f") -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, f)


def _verdict_lines(title: str, j: Judgement | None, obj: Objective) -> list[str]:
    if j is None:
        return [f"**{title}**: no held-out maps given (--heldout).", ""]
    u = obj.unit
    per = "%" if u == "pp" else u  # the means: a percentage, or seconds
    lines = [
        f"**{title}**: Δ = {_fmt(j.delta_pp)} {u} (95 % CI {_fmt(j.lo_pp)} … {_fmt(j.hi_pp)}, "
        f"over {len(j.maps)} maps × paired trials, {j.n_pairs} pairs), Wilcoxon p = {_fmt(j.p, '.3g')}, "
        f"A12 = {_fmt(j.a12, '.3f')}; better on {j.wins}, worse on {j.losses} maps (Holm p < 0.05).",
        "",
        f"| map | n | adaptive {per} | fixed {per} | Δ {u} | p | p (Holm) | A12 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    k = 100.0 if u == "pp" else 1.0
    for m in j.maps:
        lines.append(
            f"| {m.name} | {m.n} | {k * m.adaptive_mean:.2f} | {k * m.fixed_mean:.2f} | "
            f"{m.delta_pp:+.2f} | {m.p:.3g} | {m.p_holm:.3g} | {m.a12:.3f} |"
        )
    return [*lines, ""]


def render_report(res: TuneResult) -> str:
    """report.md: the verdicts, the best table beside the default, history and importances."""
    d, b = params_of(default_rules()), params_of(res.best)
    o, u = res.objective, res.objective.unit
    lines = [
        "# tune-rules",
        "",
        f"{res.trials} complete trials ({res.failed} failed, {res.added} added by the last run); "
        f"best trial {res.best_trial}: objective {res.best_value_pp:+.3f} {u} "
        f"(default table, trial 0: {_fmt(res.default_value_pp, '+.3f')} {u}).",
        "",
        f"Objective `{o.name}`: {o.words}, {o.diff_words}, in {u} (larger is better for adaptive).",
        "",
        f"## Verdicts ({o.words}, {o.diff_words})",
        "",
        *_verdict_lines("Best, train maps", res.train, o),
        *_verdict_lines("Best, held-out maps", res.heldout, o),
        *_verdict_lines("Default, train maps", res.train_default, o),
        *_verdict_lines("Default, held-out maps", res.heldout_default, o),
    ]
    if res.heldout is not None:
        lines += [
            f"Overfitting (train − held-out Δ of the best table): "
            f"{res.train.delta_pp - res.heldout.delta_pp:+.2f} {u}.",
            "",
        ]
    lines += ["## Best table beside the default (config units)", "", "| parameter | default | best |",
              "|---|---|---|"]  # fmt: skip
    lines += [f"| {k} | {d[k]:.4g} | {b[k]:.4g} |" for k in d]
    lines += ["", "## Rule firings of the best table (per mission)", "", "| rule | train | held-out |",
              "|---|---|---|"]  # fmt: skip
    for n in NINE:
        tr = res.firings["train"].get(f"r{n}")
        ho = res.firings["heldout"].get(f"r{n}")
        lines.append(f"| {n} | {_fmt(tr)} | {_fmt(ho)} |")
    lines += ["", "## Parameter importances (fANOVA)", ""]
    if res.importances:
        lines += ["| parameter | importance |", "|---|---|"]
        lines += [f"| {k} | {v:.3f} |" for k, v in res.importances.items()]
    else:
        lines.append("(too few trials)")
    lines += ["", "## Optimisation history", "", f"| trial | objective {u} |", "|---|---|"]
    lines += [f"| {n} | {v:+.3f} |" for n, v in res.history]
    return "\n".join(lines) + "\n"


def write_outputs(out: Path, res: TuneResult, *, plots: bool = True) -> None:
    """rules.toml, report.md, summary.json, history.png and importances.png (derived files)."""
    from chaoswarm.core.files import write_json_atomic, write_text_atomic

    write_text_atomic(out / "rules.toml", res.best.to_toml(), overwrite=True)
    write_text_atomic(out / "report.md", render_report(res), overwrite=True)
    write_json_atomic(out / "summary.json", res.to_json(), overwrite=True)
    if plots:
        _plots(out, res)


def _plots(out: Path, res: TuneResult) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chaoswarm.core.files import save_figure_atomic

    fig, ax = plt.subplots(figsize=(6, 3.5))
    xs = [n for n, _ in res.history]
    ys = [v for _, v in res.history]
    best = [max(ys[: i + 1]) for i in range(len(ys))]
    ax.plot(xs, ys, ".", label="trial")
    ax.plot(xs, best, "-", label="best so far")
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{res.objective.name}: {res.objective.diff_words}, {res.objective.unit}")
    ax.legend()
    fig.tight_layout()
    save_figure_atomic(out / "history.png", fig, overwrite=True)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, max(2.5, 0.22 * len(res.importances))))
    items = list(res.importances.items())[::-1]
    ax.barh([k for k, _ in items], [v for _, v in items])
    ax.set_xlabel("fANOVA importance")
    fig.tight_layout()
    save_figure_atomic(out / "importances.png", fig, overwrite=True)
    plt.close(fig)


__all__ = [
    "OBJECTIVES",
    "MissionTask",
    "TuneResult",
    "Tuner",
    "check_mode",
    "check_objective",
    "judge_rules",
    "params_of",
    "render_report",
    "ruleset_from_params",
    "run_mission_task",
    "space",
    "suggest",
    "write_outputs",
]
