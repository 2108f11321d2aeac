"""What ``tune-rules`` maximises and judges: the objectives (docs/adaptation.md, "Objectives").

Every objective is a paired difference, adaptive against fixed, oriented so that larger
is better for adaptive, averaged over the maps and the K paired trials of each map:

* ``coverage``: true coverage at the mission's end, adaptive − fixed, percentage points;
* ``time_to_90``: time to 90 % true coverage, fixed − adaptive, seconds. A trial that
  never reaches 90 % counts as reaching it at the scenario's ``mission.duration_s``
  (right-censored at the horizon: the paired mean is then the difference of restricted
  mean times; a censored trial is never credited with less time than it flew);
* ``pod``: people found / people placed at the mission's end, adaptive − fixed,
  percentage points (the mission's end is its real end: a coverage stop or the batteries
  may end it before ``duration_s``; nobody is found after it).

:func:`pod_at` builds the POD at a fixed fraction of ``duration_s`` (the value at the
last sample at or before that time; after the mission's end, the final POD), for the
whole-mission judgement (results/adaptation/judge_whole.py); it is not a CLI objective.

A mission row (:func:`mission_row`) holds what every objective needs, so one cached
mission serves them all.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from chaoswarm.core.errors import ScenarioError
from chaoswarm.mission.result import MissionResult
from chaoswarm.mission.scenario import Scenario

#: The objectives of ``tune-rules --objective``.
OBJECTIVES = ("coverage", "time_to_90", "pod")
#: The coverage level of ``time_to_90``.
T90_LEVEL = 0.9
#: Fractions of duration_s at which a row keeps the POD (for :func:`pod_at`).
POD_AT_FRACS = (0.1, 0.25, 0.5)


def _pod_key(frac: float) -> str:
    return f"pod_at_{frac:g}"


def mission_row(r: MissionResult, duration_s: float) -> dict[str, Any]:
    """The objective fields of a mission's row (JSON-safe; None where not defined).

    ``true_coverage`` (fraction at the end), ``time_to_90_s`` (None: never reached),
    ``horizon_s`` (the scenario's duration_s, the censoring time), and with people
    ``targets_found``, ``targets_total`` and ``pod_at_{f}`` for f in :data:`POD_AT_FRACS`.
    """
    row: dict[str, Any] = {
        "true_coverage": float(r.extra.get("true_coverage", r.coverage)),  # grid: claim = truth
        "horizon_s": float(duration_s),
    }
    t90 = (r.extra.get("time_to_coverage_s") or {}).get(str(T90_LEVEL))
    row["time_to_90_s"] = None if t90 is None else float(t90)
    if "targets_total" in r.extra:
        row["targets_total"] = int(r.extra["targets_total"])
        row["targets_found"] = int(r.extra["targets_found"])
        pod = np.asarray(r.series.get("pod", ()), dtype=np.float64)
        t = np.asarray(r.time_s, dtype=np.float64)
        for f in POD_AT_FRACS:
            i = int(np.searchsorted(t, f * duration_s, side="right")) - 1
            row[_pod_key(f)] = float(pod[min(max(i, 0), pod.size - 1)]) if pod.size else 0.0
    return row


def _need(row: Mapping[str, Any], key: str, what: str) -> Any:
    if key not in row:
        raise ScenarioError(
            "mission row",
            row.get("key", "?"),
            f"a row with {key!r} ({what}; rows of an older chaoswarm: use another --out)",
        )
    return row[key]


@dataclass(frozen=True, slots=True)
class Objective:
    """One objective: how a mission row gives its value and how a pair is compared.

    ``value`` is in natural units (a fraction, or seconds); ``scale`` turns a difference of
    values into ``unit`` (100 for pp, 1 for s); ``higher_is_better`` orients the pair.
    """

    name: str
    unit: str
    scale: float
    higher_is_better: bool
    words: str  #: what is compared, for reports

    @property
    def diff_words(self) -> str:
        """How the paired difference is taken."""
        return "adaptive − fixed" if self.higher_is_better else "fixed − adaptive"

    def value(self, row: Mapping[str, Any]) -> float:
        """The objective's value of one mission row (the censoring rule applied)."""
        if self.name == "coverage":
            return float(row["true_coverage"])
        if self.name == "time_to_90":
            t = _need(row, "time_to_90_s", "time to 90 % true coverage")
            return float(row["horizon_s"]) if t is None else min(float(t), row["horizon_s"])
        if self.name == "pod":
            total = int(_need(row, "targets_total", "people placed"))
            return int(row["targets_found"]) / total if total else math.nan
        return float(_need(row, self.name, "POD at a fixed time"))  # pod_at_{f}

    def diff(self, adaptive: float, fixed: float) -> float:
        """The paired difference in ``unit``, positive when adaptive is better."""
        d = adaptive - fixed if self.higher_is_better else fixed - adaptive
        return self.scale * d

    def check(self, sc: Scenario) -> None:
        """Refuse a map on which this objective cannot be measured (one ScenarioError)."""
        file = sc.source or sc.name
        if self.name.startswith("pod") and sc.targets.count < 1:
            raise ScenarioError(
                "targets.count",
                sc.targets.count,
                f"a [targets] table with count > 0: --objective {self.name} counts the people found",
                file=file,
            )
        if self.name == "time_to_90":
            _check_t90(sc, file)


def _check_t90(sc: Scenario, file: str) -> None:
    m = sc.mission
    if m.stop_at_coverage is not None and m.stop_at_coverage < T90_LEVEL:
        raise ScenarioError(
            "mission.stop_at_coverage",
            m.stop_at_coverage,
            f">= {T90_LEVEL:g} or absent: --objective time_to_90 needs missions that can "
            f"reach {T90_LEVEL:.0%} true coverage",
            file=file,
        )
    from chaoswarm.algorithm.territory import CoverageGrid
    from chaoswarm.mission.draw import prepare

    # Necessary, not sufficient: even flying at top speed over new ground every second,
    # with each strip widened by a cell (cells count whole), the fleet must be able to
    # scan 90 % of the free cells within duration_s.
    setup = prepare(sc, sc.seed)
    cell = sc.territory.cell_size_m
    free_m2 = CoverageGrid(setup.territory, cell, setup.fleet.n).n_free * cell**2
    rate = sum(f.count * max(f.cruise_speed_mps, f.max_speed_mps or 0.0) * (f.scan_width_m + cell)
               for f in sc.fleet)  # fmt: skip
    start = sum(f.count * math.pi * (f.scan_width_m / 2 + cell) ** 2 for f in sc.fleet)
    need_s = (T90_LEVEL * free_m2 - start) / rate
    if m.duration_s < need_s:
        raise ScenarioError(
            "mission.duration_s",
            m.duration_s,
            f">= {need_s:.0f} s for --objective time_to_90: the fleet sweeps at most "
            f"{rate:.0f} m²/s and {T90_LEVEL:.0%} of the free area is {T90_LEVEL * free_m2:.0f} m²",
            file=file,
        )


_BY_NAME = {
    "coverage": Objective("coverage", "pp", 100.0, True, "true coverage at the mission's end"),
    "time_to_90": Objective(
        "time_to_90",
        "s",
        1.0,
        False,
        "time to 90 % true coverage (censored at duration_s)",
    ),
    "pod": Objective("pod", "pp", 100.0, True, "POD (people found / placed) at the mission's end"),
}


def objective(name: str) -> Objective:
    """The objective ``name`` of :data:`OBJECTIVES`, else one clear ScenarioError."""
    if name not in _BY_NAME:
        raise ScenarioError("--objective", name, f"one of {', '.join(OBJECTIVES)}")
    return _BY_NAME[name]


def pod_at(frac: float) -> Objective:
    """POD at ``frac`` × duration_s (``frac`` one of :data:`POD_AT_FRACS`), adaptive − fixed, pp."""
    if frac not in POD_AT_FRACS:
        raise ScenarioError("pod_at", frac, f"one of {POD_AT_FRACS}")
    return Objective(_pod_key(frac), "pp", 100.0, True, f"POD at {frac:g} × duration_s")


__all__ = [
    "OBJECTIVES",
    "POD_AT_FRACS",
    "T90_LEVEL",
    "Objective",
    "mission_row",
    "objective",
    "pod_at",
]
