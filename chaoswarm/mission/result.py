"""The mission result: a frozen value with a JSON summary and the arrays plots need."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.plant import Event

#: Keys of the ``--json`` summary that every plant provides (a contract).
SUMMARY_KEYS = (
    "coverage",
    "region_coverage",
    "distance_m",
    "energy_wh",
    "redundancy",
    "mode",
    "plant",
    "seed",
    "duration_s",
)


@dataclass(frozen=True, slots=True)
class DroneSummary:
    index: int
    model: str
    distance_m: float
    energy_wh: float
    active_at_end: bool
    escapes: int

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "model": self.model,
            "distance_m": float(self.distance_m),
            "energy_wh": float(self.energy_wh),
            "active_at_end": bool(self.active_at_end),
            "escapes": int(self.escapes),
        }


@dataclass(frozen=True, slots=True)
class MissionArrays:
    """The arrays the plots need: the grid at the end, the true trajectories and Ω's outline."""

    visits: NDArray[np.int32]  #: (ny, nx) scan-event count per cell (claimed)
    free: NDArray[np.bool_]  #: (ny, nx) cells inside Ω and outside obstacles
    grid_origin_m: NDArray[np.float64]  #: (2,) lower-left grid corner, metres
    cell_size_m: float  #: cell edge, metres
    trajectory_t_s: NDArray[np.float64]  #: (S,) sample times, s
    trajectory_m: NDArray[np.float64]  #: (S, n, 3) true positions, metres
    obstacles: tuple[tuple[float, float, float], ...]  #: (cx, cy, r), metres
    outline: tuple[tuple[tuple[float, float], ...], ...]  #: rings of Ω (outer first)
    #: (ny, nx) ground-truth scan events (plants whose reports differ from the truth)
    true_visits: NDArray[np.int32] | None = None


@dataclass(frozen=True)
class MissionResult:
    """Everything a mission produced.

    The JSON holds the summary, the series and the events; :attr:`arrays` feeds the plots.
    """

    scenario: str
    mode: str
    plant: str
    seed: int
    duration_s: float
    coverage: float  #: fraction of free cells scanned (claimed, as the swarm knows it)
    region_coverage: float
    distance_m: float
    energy_wh: float
    redundancy: float  #: redundant scan events / all scan events
    time_s: NDArray[np.float64]  #: (T,) sample times of the series
    coverage_series: NDArray[np.float64]  #: (T,)
    theta_series: list[dict[str, float]]  #: θ(t) at each controller call (ψ_max in degrees)
    events: tuple[Event, ...]
    drones: tuple[DroneSummary, ...]
    extra: dict[str, Any]  #: plant-specific figures (true_coverage, crashes, rtf, ...)
    wall_time_s: float
    arrays: MissionArrays  #: grid, trajectories and outline for the plots
    series: dict[str, NDArray[np.float64]] = field(default_factory=dict)  #: plant series for plots
    #: per-drone θ(t) rows {t_s, drone, θ…} (mode adaptive_local; empty in every other mode)
    theta_drones: list[dict[str, float]] = field(default_factory=list)

    def event_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for e in self.events:
            counts[e.kind] = counts.get(e.kind, 0) + 1
        return counts

    def summary(self) -> dict[str, Any]:
        """The ``--json`` summary: the contract keys plus plant extras and event counts."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "coverage": float(self.coverage),
            "region_coverage": float(self.region_coverage),
            "distance_m": float(self.distance_m),
            "energy_wh": float(self.energy_wh),
            "redundancy": float(self.redundancy),
            "mode": self.mode,
            "plant": self.plant,
            "seed": int(self.seed),
            "duration_s": float(self.duration_s),
            "events": self.event_counts(),
            "wall_time_s": float(self.wall_time_s),
        }
        out.update(self.extra)
        return out

    def to_json(self) -> dict[str, Any]:
        """Summary plus series, θ(t), per-drone figures and events (result.json)."""
        out = self.summary()
        out["series"] = {
            "t_s": [round(float(t), 6) for t in self.time_s],
            "coverage": [float(c) for c in self.coverage_series],
            **{k: [float(v) for v in a] for k, a in self.series.items()},
        }
        out["theta"] = self.theta_series
        if self.theta_drones:  # absent otherwise: the other modes' result.json is unchanged
            out["theta_drones"] = self.theta_drones
        out["drones"] = [d.to_json() for d in self.drones]
        out["event_log"] = [e.to_json() for e in self.events]
        return out

    def deterministic_json(self) -> dict[str, Any]:
        """:meth:`to_json` without wall-clock figures, for reproducibility checks."""
        out = self.to_json()
        for k in ("wall_time_s", "rtf"):
            out.pop(k, None)
        return out
