"""The golden missions of issue #11 and how to fly them (shared by the recorder and the test)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"
SWEEP = SC / "ci" / "ci_sweep.toml"
GRID_MODES = ("adaptive", "fixed", "lawnmower", "random", "levy", "frontier")
#: keys that measure the wall clock, not the mission
WALL_KEYS = frozenset({"wall_time_s", "rtf"})


@dataclass(frozen=True)
class Case:
    scenario: str
    mode: str
    plant: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.scenario}:{self.mode}:{self.plant}:{self.seed}"


CASES = (
    *(Case("paper.toml", m, "grid", s) for m in GRID_MODES for s in range(3)),
    *(
        Case(f, "adaptive", "physics", s)
        for f in ("sitl_calm.toml", "sitl_wind.toml")
        for s in (0, 1)
    ),
)


def fly(case: Case) -> dict[str, Any]:
    """The mission's result.json without its wall-clock figures."""
    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.scenario import load_scenario

    sc = load_scenario(SC / case.scenario)
    res = run_mission(sc, mode=case.mode, plant=case.plant, seed=case.seed)
    out = res.deterministic_json()
    for k in WALL_KEYS:
        out.pop(k, None)
    return out


def sweep_tables(out_dir: Path) -> dict[str, list[dict[str, str]]]:
    """runs.csv and summary.csv of the CI sweep, run serially into ``out_dir``."""
    from chaoswarm.evaluation.executor import Execution
    from chaoswarm.evaluation.sweep import load_sweep, run_sweep

    run_sweep(load_sweep(SWEEP), out_dir=out_dir, execution=Execution(jobs=1), plots=False)
    tables = {}
    for name in ("runs.csv", "summary.csv"):
        with open(out_dir / name, newline="", encoding="utf-8") as f:
            tables[name] = list(csv.DictReader(f))
    return tables


def compare(a: Any, b: Any, path: str = "", rel: float = 1e-9) -> list[str]:
    """Every place where ``b`` differs from ``a`` (numbers to ``rel`` relative).

    A key only in ``b`` (a metric or column added since the recording) is no difference:
    results may grow, additively; a recorded key that is missing, or moved, is one.
    """
    diffs: list[str] = []
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(a):
            if k not in b:
                diffs.append(f"{path}{k}: only in recorded")
            else:
                diffs += compare(a[k], b[k], f"{path}{k}.", rel)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            diffs += compare(x, y, f"{path}{i}.", rel)
            if len(diffs) > 20:
                break
    elif isinstance(a, str) and isinstance(b, str):
        fa, fb = _num(a), _num(b)
        if fa is not None and fb is not None:
            diffs += compare(fa, fb, path, rel)
        elif a != b:
            diffs.append(f"{path}: {a!r} != {b!r}")
    elif isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        if a != b:
            diffs.append(f"{path}: {a!r} != {b!r}")
    elif isinstance(a, int | float) and isinstance(b, int | float):
        if abs(a - b) > rel * max(abs(a), abs(b)) and a != b:
            diffs.append(f"{path}: {a!r} != {b!r}")
    elif a != b:
        diffs.append(f"{path}: {a!r} != {b!r}")
    return diffs


def _num(s: str) -> float | None:
    try:
        return float(s)
    except ValueError:
        return None
