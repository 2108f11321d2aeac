"""People to find and the search-theory metrics of a mission (docs/sar.md).

Two parts, both fed every tick with the TRUE drone positions (``plant.truth()``: on the
physics plant a person is found where the drone really was, not where it believed it was):

* :class:`TargetSearch`: the people of ``[targets]``, placed once per trial from the trial
  seed (``Stream.TARGETS``, index 0), so every mode of a paired trial looks for the same
  people; detection is ``definite`` (inside a footprint at a tick) or Koopman's
  inverse-cube law (``exponential``, sweep width W);
* :class:`SearchTally`: the swept area behind the coverage factor C, the POD(t) series, and
  the metrics that go into result.json (:meth:`SearchTally.metrics`).

:func:`time_to_coverage` is the pure helper that turns a coverage series into the first
time each level is reached.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.plant import Truth
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.mission.draw import MissionSetup
from chaoswarm.mission.scenario import DetectionLaw, TargetPlacement, TargetsConfig

#: Coverage levels of ``time_to_coverage_s`` (result.json keys are their ``str``).
COVERAGE_LEVELS = (0.5, 0.8, 0.9, 0.95)
#: placement "edges": within this many footprint radii (the fleet's widest) of the free area's edge
EDGE_BAND_RADII = 2.0
#: placement "clusters": this many Gaussian clusters ...
N_CLUSTERS = 3
#: ... each of standard deviation this fraction of √|Ω| per axis
CLUSTER_SIGMA_FRAC = 0.05
_BATCH = 4096  #: rejection-sampling batch
_PAIRS_PER_CHUNK = 1 << 20  #: (person, drone) pairs per detection step
_MAX_BATCHES = 2000


def time_to_coverage(
    times_s: NDArray[np.float64],
    coverage: NDArray[np.float64],
    levels: Sequence[float] = COVERAGE_LEVELS,
) -> dict[str, float | None]:
    """First time the coverage series reaches each level, or None when it never does.

    Parameters
    ----------
    times_s
        (T,) sample times, s, increasing.
    coverage
        (T,) coverage fraction at those times.
    levels
        Coverage fractions; the keys of the result are ``str(level)`` ("0.9").
    """
    t = np.asarray(times_s, dtype=np.float64)
    c = np.asarray(coverage, dtype=np.float64)
    out: dict[str, float | None] = {}
    for lv in levels:
        hit = np.flatnonzero(c >= lv)
        out[str(lv)] = float(t[hit[0]]) if hit.size else None
    return out


def edge_distance_m(territory: Territory, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k,) distance, metres, from free points (k, 2) to the nearest edge of the free area.

    The edge is Ω's boundary (outer ring and holes) or an obstacle's circle; for a point
    in the free area the nearest point of a circle part lying outside Ω is never nearer
    than Ω's boundary, so the minimum over both is the distance to the free area's edge.
    """
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    d = shapely.distance(territory.polygon.boundary, shapely.points(xy))
    ob = territory.obstacles
    for c, r in zip(ob.center_m, ob.radius_m, strict=True):
        d = np.minimum(d, np.abs(np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1]) - r))
    return np.asarray(d, dtype=np.float64)


def place_targets(
    cfg: TargetsConfig, territory: Territory, band_m: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """(count, 2) positions, metres, of the people: in the free area, by ``cfg.placement``.

    ``band_m`` is the width of the "edges" band. Rejection sampling in batches; a placement
    that finds too few points (an edge band with no free area) raises ScenarioError.
    """
    x0, y0, x1, y1 = territory.bounds_m
    want = cfg.count
    got: list[NDArray[np.float64]] = []
    n = 0
    if cfg.placement is TargetPlacement.CLUSTERS:
        centres = _uniform_free(territory, N_CLUSTERS, rng)
        sigma = CLUSTER_SIGMA_FRAC * math.sqrt(territory.area_m2)
    for _ in range(_MAX_BATCHES):
        if n >= want:
            break
        if cfg.placement is TargetPlacement.CLUSTERS:
            k = rng.integers(N_CLUSTERS, size=_BATCH)
            xy = centres[k] + sigma * rng.standard_normal((_BATCH, 2))
        else:
            xy = np.column_stack([rng.uniform(x0, x1, _BATCH), rng.uniform(y0, y1, _BATCH)])
        ok = territory.free_xy(xy[:, 0], xy[:, 1])
        if cfg.placement is TargetPlacement.EDGES and ok.any():
            ok[ok] = edge_distance_m(territory, xy[ok]) <= band_m
        got.append(xy[ok])
        n += int(ok.sum())
    if n < want:
        raise ScenarioError(
            "targets.placement", cfg.placement.value, "a placement with room in the free area"
        )
    return np.concatenate(got)[:want]


def _uniform_free(territory: Territory, k: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """(k, 2) points uniform over the free area."""
    return place_targets(TargetsConfig(count=k), territory, 0.0, rng)


def koopman_coefficient(
    sweep_width_m: NDArray[np.float64], speed_mps: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Inverse-cube constant c = W² v / (8π), m³/s: the detection rate at range r is c / r³.

    Flown straight at v, a person at lateral range x then meets the hazard 2c / (v x²), so the
    lateral-range curve is p(x) = 1 − exp(−W² / (4π x²)), whose integral over x is W.
    """
    return np.asarray(sweep_width_m, dtype=np.float64) ** 2 * speed_mps / (8.0 * math.pi)


class TargetSearch:
    """The people of one mission and when each was first detected.

    Parameters
    ----------
    xy_m
        (k, 2) positions, metres.
    law
        Definite (inside a footprint of radius ``radius_m``) or exponential (inverse cube).
    radius_m
        (n,) footprint radii, metres (definite).
    rate_m3ps
        (n,) inverse-cube constants c, m³/s (:func:`koopman_coefficient`; exponential).
    threshold
        (k,) Exp(1) draws: a person is detected when the accumulated hazard reaches it.
    tick_s
        One scan per tick, s.
    """

    def __init__(
        self,
        xy_m: NDArray[np.float64],
        law: DetectionLaw,
        radius_m: NDArray[np.float64],
        rate_m3ps: NDArray[np.float64],
        threshold: NDArray[np.float64],
        tick_s: float,
    ) -> None:
        self.xy_m = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
        self.law = law
        self.radius_m = np.asarray(radius_m, dtype=np.float64)
        self.rate_m3ps = np.asarray(rate_m3ps, dtype=np.float64)
        self.threshold = np.asarray(threshold, dtype=np.float64)
        self.tick_s = float(tick_s)
        self.found_t_s = np.full(len(self.xy_m), np.nan)  #: (k,) first detection, s; NaN: not yet
        self.hazard = np.zeros(len(self.xy_m))  #: (k,) accumulated hazard (exponential)
        self._left = np.arange(len(self.xy_m))  # people not yet found
        self._order = np.argsort(self.xy_m[:, 0], kind="stable")  # people by x, for _near
        self._xs = self.xy_m[self._order, 0]
        self.n_found = 0

    @property
    def total(self) -> int:
        return len(self.xy_m)

    def scan(self, t_s: float, pos_xy_m: NDArray[np.float64], active: NDArray[np.bool_]) -> None:
        """One scan at ``t_s`` by the active drones at true positions (n, 2), metres."""
        act = np.asarray(active, dtype=bool)
        if self._left.size == 0 or not act.any():
            return
        p = np.asarray(pos_xy_m, dtype=np.float64)[act]
        idx = self._left if self.law is not DetectionLaw.DEFINITE else self._near(p, act)
        if idx.size == 0:
            return
        step = max(1, _PAIRS_PER_CHUNK // len(p))  # bound the (people, drones) arrays in memory
        hit = np.concatenate(
            [self._hits(idx[i : i + step], p, act) for i in range(0, idx.size, step)]
        )
        if hit.any():
            self.found_t_s[idx[hit]] = t_s
            self.n_found += int(hit.sum())
            self._left = self._left[np.isnan(self.found_t_s[self._left])]

    def _near(self, p: NDArray[np.float64], act: NDArray[np.bool_]) -> NDArray[np.intp]:
        """People not yet found within a footprint radius of a drone in x: the only ones a
        definite scan can find (a sorted-x window per drone, not every pair)."""
        r = self.radius_m[act]
        lo = np.searchsorted(self._xs, p[:, 0] - r, side="left")
        hi = np.searchsorted(self._xs, p[:, 0] + r, side="right")
        cand = np.unique(np.concatenate([self._order[a:b] for a, b in zip(lo, hi, strict=True)]))
        return cand[np.isnan(self.found_t_s[cand])]

    def _hits(
        self, idx: NDArray[np.intp], p: NDArray[np.float64], act: NDArray[np.bool_]
    ) -> NDArray[np.bool_]:
        """(m,) which of the people ``idx`` the active drones at ``p`` (n_active, 2) detect now."""
        d = self.xy_m[idx, None, :] - p[None, :, :]
        d2 = d[..., 0] ** 2 + d[..., 1] ** 2  # (m, n_active)
        if self.law is DetectionLaw.DEFINITE:
            return np.any(d2 <= self.radius_m[act] ** 2, axis=1)
        # per-scan probability 1 − exp(−c dt / r³); summed hazards against Exp(1) thresholds
        r3 = np.maximum(d2, 1e-12) ** 1.5
        self.hazard[idx] += np.sum(self.rate_m3ps[act] * self.tick_s / r3, axis=1)
        return self.hazard[idx] >= self.threshold[idx]


def make_target_search(setup: MissionSetup, seed: int) -> TargetSearch | None:
    """The people of trial ``seed`` under the scenario's ``[targets]``; None when count = 0.

    Placement comes from ``rng_for(seed, Stream.TARGETS, 0)``, the detection thresholds from
    ``rng_for(seed, Stream.TARGETS, 1)``: both are the same in every mode of a trial.
    """
    sc = setup.scenario
    cfg = sc.targets
    if cfg.count == 0:
        return None
    fleet = setup.fleet
    radius = fleet.scan_radius_m
    band = EDGE_BAND_RADII * float(np.max(radius))
    xy = place_targets(cfg, setup.territory, band, rng_for(seed, Stream.TARGETS, 0))
    width = fleet.scan_width_m if cfg.sweep_width_m is None else np.full(fleet.n, cfg.sweep_width_m)
    rate = koopman_coefficient(width, fleet.cruise_speed_mps)
    threshold = rng_for(seed, Stream.TARGETS, 1).exponential(1.0, cfg.count)
    return TargetSearch(xy, cfg.detection, radius, rate, threshold, sc.mission.tick_s)


class SearchTally:
    """Swept area (for C), POD(t) and the search-theory metrics of one mission.

    Parameters
    ----------
    n_ticks
        Ticks of the mission (the series have n_ticks + 1 samples).
    radius_m
        (n,) footprint radii, metres; a drone sweeps a strip 2 r wide.
    free_area_m2
        The free area C is relative to, m² (the grid's free cells × cell²).
    targets
        The people, or None.
    """

    def __init__(
        self,
        n_ticks: int,
        radius_m: NDArray[np.float64],
        free_area_m2: float,
        targets: TargetSearch | None = None,
    ) -> None:
        self.width_m = 2.0 * np.asarray(radius_m, dtype=np.float64)
        self.free_area_m2 = float(free_area_m2)
        self.targets = targets
        n = self.width_m.shape[0]
        #: (n,) distance each drone flew while active at both ends of a tick, m
        self.swept_path_m = np.zeros(n)
        self.pod = np.zeros(n_ticks + 1) if targets is not None else None
        #: C at each tick, kept only with people (the series it belongs to)
        self.c_series = np.zeros(n_ticks + 1) if targets is not None else None
        self._prev_active: NDArray[np.bool_] | None = None
        self._prev_all = False  # every drone active at the last tick

    @classmethod
    def for_mission(cls, setup: MissionSetup, seed: int, grid: CoverageGrid) -> SearchTally:
        """The tally of a mission of ``setup`` under trial ``seed`` (its people, if any).

        C is relative to the grid's free area (free cells × cell²), the denominator of φ.
        """
        n_ticks = setup.scenario.mission.n_ticks
        free_m2 = grid.n_free * grid.cell_size_m**2
        targets = make_target_search(setup, seed)
        return cls(n_ticks, setup.fleet.scan_radius_m, free_m2, targets)

    def record(self, k: int, t_s: float, truth: Truth, step_m: NDArray[np.float64]) -> None:
        """Tick ``k`` at ``t_s``: add the strip swept since the last tick, then scan for people.

        ``step_m`` (n,) is each drone's true distance since the last tick, m (the mission's
        track measures it once for both).
        """
        act = np.asarray(truth.active, dtype=bool)
        all_now = np.count_nonzero(act) == act.size
        if self._prev_active is not None:
            if all_now and self._prev_all:  # the usual tick: every drone sweeps
                self.swept_path_m += step_m
            else:  # only the drones active at both ends of the step
                self.swept_path_m += np.where(act & self._prev_active, step_m, 0.0)
        self._prev_active = act.copy()
        self._prev_all = all_now
        if self.targets is not None and self.pod is not None and self.c_series is not None:
            self.c_series[k] = self.coverage_factor
            self.targets.scan(t_s, truth.pos_m[:, :2], act)
            self.pod[k] = self.targets.n_found / max(self.targets.total, 1)

    def truncate(self, k: int) -> None:
        """End the per-tick series at tick ``k`` (the mission ended there)."""
        if self.c_series is not None:
            self.c_series = self.c_series[: k + 1]
        if self.pod is not None:
            self.pod = self.pod[: k + 1]

    @property
    def coverage_factor(self) -> float:
        """C = Σ_i (distance flown while active) × 2 r_i / free area (overlaps count: C may exceed 1)."""
        return float(self.swept_path_m @ self.width_m) / self.free_area_m2

    def metrics(
        self, times_s: NDArray[np.float64], true_coverage: NDArray[np.float64]
    ) -> dict[str, Any]:
        """result.json keys: ``time_to_coverage_s``, ``coverage_factor`` and, with people, the target keys."""
        out: dict[str, Any] = {
            "time_to_coverage_s": time_to_coverage(times_s, true_coverage),
            "coverage_factor": self.coverage_factor,
        }
        ts = self.targets
        if ts is not None:
            found = ts.found_t_s[np.isfinite(ts.found_t_s)]
            out.update(
                targets_total=ts.total,
                targets_found=int(found.size),
                time_to_first_detection_s=float(found.min()) if found.size else None,
                mean_time_to_detection_s=float(found.mean()) if found.size else None,
            )
        return out

    def series(self) -> dict[str, NDArray[np.float64]]:
        """With people, ``pod`` (found fraction) and ``coverage_factor`` (C) at each tick,
        each (n_ticks + 1,); empty without (result.json of such missions is unchanged)."""
        if self.pod is None or self.c_series is None:
            return {}
        return {"pod": self.pod, "coverage_factor": self.c_series}


__all__ = [
    "CLUSTER_SIGMA_FRAC",
    "COVERAGE_LEVELS",
    "EDGE_BAND_RADII",
    "N_CLUSTERS",
    "SearchTally",
    "TargetSearch",
    "edge_distance_m",
    "koopman_coefficient",
    "make_target_search",
    "place_targets",
    "time_to_coverage",
]
