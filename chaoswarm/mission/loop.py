"""The mission loop: plant, analyser, controller and planner at their rates.

The loop below is the one place where the swarm-level rates meet:

* every tick (``mission.tick_s``): mark coverage from the reported positions, let the
  planner (the chaotic engine, or a baseline) turn the observation into commands, and
  step the plant by one tick;
* every ``T_adapt`` (``mission.adapt_period_s``, 5 s): the analyser's merged profile
  s(t) goes to the controller, which moves θ toward θ*;
* the analyser itself caches its slow metrics for Δt_slow (``mission.slow_period_s``).

The plant runs its own inner rates inside ``step`` (the physics plant: physics at
``physics_hz``, the autopilot at ``autopilot_hz``; see ``sim3d/plant.py``).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.params import Params
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.plant import Commands, Event, Observation, Plant, PlantFactory, Truth
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.mission.draw import MissionSetup, prepare
from chaoswarm.mission.homing import Homing
from chaoswarm.mission.result import DroneSummary, MissionArrays, MissionResult
from chaoswarm.mission.scenario import Mode, PlantKind, Scenario
from chaoswarm.mission.targets import SearchTally

if TYPE_CHECKING:  # the analyser and controller are imported lazily at run time
    from chaoswarm.algorithm.analyser import LocalAnalyser, TerritoryAnalyser
    from chaoswarm.algorithm.controller import Controller

log = logging.getLogger(__name__)
_Z = [f.name for f in dataclasses.fields(Params)].index("z_cells")


class Planner(Protocol):
    """Turns what the swarm measures into commands: the chaotic engine or a baseline."""

    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands: ...

    def drain_events(self) -> list[Event]: ...


@functools.cache  # the entry-point scan reads every installed distribution's metadata (~7 ms)
def load_plant_factory(kind: PlantKind) -> PlantFactory:
    """The plant constructor for ``kind``; physics comes by entry point, so pybullet stays unloaded here."""
    if kind is PlantKind.GRID:
        from chaoswarm.plants.grid import GridPlant

        return GridPlant.from_spec
    eps = entry_points(group="chaoswarm.plants", name=kind.value)
    if not eps:
        raise ScenarioError(
            "mission.plant",
            kind.value,
            "a plant whose package is installed (pip install -e . registers 'physics')",
        )
    cls = next(iter(eps)).load()
    return cls.from_spec


def make_planner(
    mode: Mode,
    setup: MissionSetup,
    grid: CoverageGrid,
    seed: int,
    *,
    safe_distance_inflation_m: float = 0.0,
) -> Planner:
    """The planner for ``mode``, with its own random stream."""
    if mode in (Mode.ADAPTIVE, Mode.FIXED, Mode.ADAPTIVE_LOCAL):
        from chaoswarm.algorithm.engine import ChaoticEngine

        return ChaoticEngine(
            grid,
            setup.fleet,
            setup.scenario.engine,
            rng_for(seed, Stream.ENGINE),
            setup.altitude_m,
            safe_distance_inflation_m=safe_distance_inflation_m,
        )
    from chaoswarm.algorithm.baselines import make_baseline

    return make_baseline(mode, setup.plant_spec(), grid, rng_for(seed, Stream.BASELINE))


@dataclass(frozen=True, slots=True)
class _Parts:
    """What one mission flies with: the grids, the plant and the three rates' actors."""

    mode: Mode
    kind: PlantKind
    seed: int
    setup: MissionSetup
    claimed: CoverageGrid  #: marked from reported positions (what the swarm knows)
    truth_grid: CoverageGrid | None  #: marked from true positions (None: the plant reports truth)
    plant: Plant
    analyser: TerritoryAnalyser
    controller: Controller
    planner: Planner
    nav_sigma_m: float
    local: LocalAnalyser | None  #: per-drone windows (mode adaptive_local), else None


def _build(
    scenario: Scenario,
    mode: Mode | str | None,
    seed: int | None,
    plant: PlantKind | str | None,
    setup: MissionSetup | None,
    plant_factory: PlantFactory | None,
) -> _Parts:
    """Resolve the overrides and build grids, plant, analyser, controller and planner."""
    from chaoswarm.algorithm.analyser import LocalAnalyser, TerritoryAnalyser
    from chaoswarm.algorithm.controller import make_controller

    mode = Mode(mode) if mode is not None else scenario.mission.mode
    kind = PlantKind(plant) if plant is not None else scenario.mission.plant
    seed = scenario.seed if seed is None else int(seed)
    setup = setup or prepare(scenario, seed)
    mc = scenario.mission
    cell_m = scenario.territory.cell_size_m
    claimed = CoverageGrid(setup.territory, cell_m, setup.fleet.n)
    factory = plant_factory if plant_factory is not None else load_plant_factory(kind)
    plant_obj = factory(setup.plant_spec())
    # A plant that reports the truth needs one grid for both; otherwise keep ground truth apart.
    truth_grid = (
        None if plant_obj.observes_truth else CoverageGrid(setup.territory, cell_m, setup.fleet.n)
    )
    analyser = TerritoryAnalyser(setup.territory, claimed, slow_period_s=mc.slow_period_s)
    rs = scenario.controller.rules
    controller = make_controller(
        mode,
        scenario.params,
        alpha=rs.alpha,
        rules=rs.rules,
        t_r_cap_s=rs.t_r_cap_s,
        max_shift_frac=rs.max_shift_frac,
        n_drones=setup.fleet.n,
    )
    local = (
        LocalAnalyser(analyser, scenario.controller.local_window_m)
        if mode is Mode.ADAPTIVE_LOCAL
        else None
    )
    # The paper's remedy for positioning error: inflate SAFE_DISTANCE and z by 3σ of the nav solution.
    nav_sigma_m = float(plant_obj.nav_sigma_m)
    inflate_m = 3.0 * nav_sigma_m if mc.nav_uncertainty_inflation else 0.0
    planner = make_planner(mode, setup, claimed, seed, safe_distance_inflation_m=inflate_m)
    return _Parts(
        mode, kind, seed, setup, claimed, truth_grid, plant_obj, analyser, controller, planner,
        nav_sigma_m, local,
    )  # fmt: skip


class _Track:
    """Per-tick bookkeeping: the coverage series, the sampled true trajectory, distance flown.

    Parameters
    ----------
    n_ticks
        Ticks of the mission (the series have n_ticks + 1 samples).
    every
        Trajectory sample interval, ticks (the last tick is always sampled).
    radius_m
        (n,) footprint radii, metres (marking the ground-truth grid).
    truth_grid
        The ground-truth grid, or None where the plant reports the truth.
    start_xy_m
        (n, 2) true start positions, metres.
    search
        The swept area and the people to find, fed the same truth (None: not kept).
    """

    def __init__(
        self,
        n_ticks: int,
        every: int,
        radius_m: NDArray[np.float64],
        truth_grid: CoverageGrid | None,
        start_xy_m: NDArray[np.float64],
        search: SearchTally | None = None,
    ) -> None:
        self.search = search
        self.n_ticks = n_ticks
        self.every = every
        self.radius_m = radius_m
        self.truth_grid = truth_grid
        self.times = np.empty(n_ticks + 1)
        self.cov = np.empty(n_ticks + 1)
        self.true_cov = np.empty(n_ticks + 1)
        self.traj_t: list[float] = []
        self.traj: list[NDArray[np.float64]] = []
        self.dist = np.zeros(start_xy_m.shape[0])
        self._prev_xy = start_xy_m.copy()

    @classmethod
    def for_mission(cls, m: _Parts, truth: Truth) -> _Track:
        """The bookkeeping of mission ``m`` from its launch ``truth``, with its search tally."""
        mc = m.setup.scenario.mission
        start = truth.pos_m[:, :2]
        search = SearchTally.for_mission(m.setup, m.seed, m.claimed)
        radius = m.setup.fleet.scan_radius_m
        return cls(mc.n_ticks, mc.trajectory_every, radius, m.truth_grid, start, search)

    def record(self, k: int, t: float, truth: Truth, claimed: CoverageGrid) -> None:
        """Tick ``k`` at ``t`` s: mark the truth grid, sample the series, add the distance."""
        tg = self.truth_grid
        if tg is not None:
            tg.mark(truth.pos_m[:, :2], self.radius_m, truth.active)
        self.times[k] = t
        self.cov[k] = claimed.phi
        if tg is not None:
            self.true_cov[k] = tg.phi
        if k % self.every == 0 or k == self.n_ticks:
            self.traj_t.append(t)
            self.traj.append(truth.pos_m.copy())
        # sqrt(dx² + dy²): the same sum np.linalg.norm(axis=1) reduces, at a third of the calls
        d_xy = truth.pos_m[:, :2] - self._prev_xy
        d_xy *= d_xy
        step_m = np.sqrt(d_xy[:, 0] + d_xy[:, 1])
        self.dist += step_m
        self._prev_xy = truth.pos_m[:, :2].copy()
        if self.search is not None:  # people are found where the drones truly are
            self.search.record(k, t, truth, step_m)

    @property
    def true_coverage(self) -> NDArray[np.float64]:
        """(n_ticks + 1,) true coverage: the truth grid's, or the claimed where the plant reports truth."""
        return self.cov if self.truth_grid is None else self.true_cov

    def true_phi(self, k: int) -> float:
        """True coverage at tick ``k`` (the claimed one where the plant reports the truth)."""
        return float(self.cov[k] if self.truth_grid is None else self.true_cov[k])

    def truncate(self, k: int, truth: Truth) -> None:
        """End the series at tick ``k`` (the mission ended there, in ``truth``)."""
        if k < self.n_ticks:
            self.n_ticks = k
            self.times, self.cov, self.true_cov = (
                a[: k + 1] for a in (self.times, self.cov, self.true_cov)
            )
            if self.search is not None:
                self.search.truncate(k)
            if k % self.every:  # the last tick is always sampled
                self.traj_t.append(float(self.times[k]))
                self.traj.append(truth.pos_m.copy())


def run_mission(
    scenario: Scenario,
    *,
    mode: Mode | str | None = None,
    seed: int | None = None,
    plant: PlantKind | str | None = None,
    setup: MissionSetup | None = None,
    plant_factory: PlantFactory | None = None,
    on_tick: Callable[[int, int], None] | None = None,
) -> MissionResult:
    """Fly one mission and return its result.

    Parameters
    ----------
    scenario
        The validated scenario.
    mode, seed, plant
        Override the scenario's ``mission.mode``, ``seed`` and ``mission.plant``.
    setup
        A prepared territory draw and launch (experiments share one across modes);
        default: :func:`chaoswarm.mission.draw.prepare` for ``seed``.
    plant_factory
        Builds the plant from the draw's :class:`~chaoswarm.core.plant.PlantSpec`; default:
        the registered plant for ``plant`` (record and replay pass their own).
    on_tick
        Called as ``on_tick(k, n_ticks)`` after each tick (progress bars).
    """
    wall0 = time.perf_counter()
    m = _build(scenario, mode, seed, plant, setup, plant_factory)
    mc = scenario.mission
    radius = m.setup.fleet.scan_radius_m
    n_ticks = mc.n_ticks
    tick = mc.tick_s
    adapt_every = max(1, round(scenario.controller.rules.adapt_period_s / tick))
    events: list[Event] = []
    theta = scenario.params
    eng_src: Params | None = None  # the θ that eng_theta was inflated from
    eng_theta = theta
    plant_obj = m.plant
    try:
        obs = plant_obj.observe()
        last_pos = np.array(plant_obj.truth().pos_m[:, :2], dtype=np.float64)  # the launch
        track = _Track.for_mission(m, plant_obj.truth())
        homing = Homing.for_mission(
            mc, m.setup.fleet, m.claimed, obs, m.setup.altitude_m, m.nav_sigma_m
        )
        for k in range(n_ticks + 1):
            t = k * tick
            m.claimed.mark(obs.pos_m, radius, obs.active & obs.reporting)
            track.record(k, t, plant_obj.truth(), m.claimed)
            if homing.ended(obs, track.true_phi(k)) or k == n_ticks:
                track.truncate(k, plant_obj.truth())  # the real end: every series ends here
                break
            if k % adapt_every == 0:
                if m.local is None:
                    theta = m.controller.update(t, m.analyser.profile(t))
                else:  # adaptive_local: each drone's window, at its last known position
                    pos = np.asarray(obs.pos_m, dtype=np.float64)
                    ok = np.all(np.isfinite(pos), axis=1) & obs.reporting
                    last_pos[ok] = pos[ok]
                    theta = m.controller.update(t, m.local.profiles(last_pos))
            if theta is not eng_src:  # θ changes only on an adaptation: inflate it once then
                eng_src = theta
                eng_theta = _inflated(theta, scenario, m)
            cmds = m.planner.step(homing.planner_view(obs), eng_theta, tick)
            obs = plant_obj.step(homing.commands(obs, cmds), tick)
            events.extend(m.planner.drain_events())
            if on_tick is not None:
                on_tick(k + 1, n_ticks)
        events.extend(plant_obj.drain_events() + homing.drain_events())
        extra, series = _figures(m, track, homing, obs, events)
    finally:
        plant_obj.close()
    return _assemble(scenario, m, track, obs, events, extra, series, wall0)


def _figures(
    m: _Parts, track: _Track, homing: Homing, obs: Observation, events: list[Event]
) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
    """The mission's summary figures and per-tick series: the plant's, the return's, the search's."""
    extra: dict[str, Any] = dict(m.plant.extra_metrics())
    extra.update(homing.summary(obs, events))
    series = dict(m.plant.series())
    if m.truth_grid is not None:
        series["true_coverage"] = track.true_cov
    if track.search is not None:
        extra.update(track.search.metrics(track.times, track.true_coverage))
        series.update(track.search.series())
    return extra, series


def _inflated(theta: Params, scenario: Scenario, m: _Parts) -> Params:
    """θ for the planner: z grows by 3σ of the nav solution (in cells) when asked to."""
    if scenario.mission.nav_uncertainty_inflation and m.nav_sigma_m > 0:
        if not isinstance(theta, Params):  # per-drone θ (DroneParams)
            from chaoswarm.algorithm.engine.drone_params import DroneParams

            v = theta.values.copy()
            v[:, _Z] += 3 * m.nav_sigma_m / m.claimed.cell_size_m
            return DroneParams(v)
        return dataclasses.replace(
            theta, z_cells=theta.z_cells + 3 * m.nav_sigma_m / m.claimed.cell_size_m
        )
    return theta


def _assemble(
    scenario: Scenario,
    m: _Parts,
    track: _Track,
    obs: Observation,
    events: list[Event],
    extra: dict[str, Any],
    series: dict[str, NDArray[np.float64]],
    wall0: float,
) -> MissionResult:
    """The mission result from the final state: events sorted, per-drone figures, arrays."""
    mc = scenario.mission
    claimed, truth_grid, fleet = m.claimed, m.truth_grid, m.setup.fleet
    for f in m.controller.firings:
        events.append(Event(f.t_s, "rule", f.drone, {"rule": f.rule, "name": f.name}))
    events.sort(key=lambda e: (e.t_s, e.kind, -1 if e.drone is None else e.drone))
    if truth_grid is not None:
        false_claimed = int(np.count_nonzero(claimed.scanned & ~truth_grid.scanned))
        extra.update(
            true_coverage=truth_grid.phi,
            claimed_coverage=claimed.phi,
            false_claimed=false_claimed / claimed.n_free,
        )
    energy = obs.energy_wh
    escapes = np.zeros(fleet.n, dtype=int)
    for e in events:
        if e.kind == "escape" and e.drone is not None:
            escapes[e.drone] += 1
    dist = track.dist
    drones = tuple(
        DroneSummary(
            i,
            fleet.model[i],
            float(dist[i]),
            float(energy[i]),
            bool(obs.active[i]),
            int(escapes[i]),
        )
        for i in range(fleet.n)
    )
    return MissionResult(
        scenario=scenario.name,
        mode=m.mode.value,
        plant=m.kind.value,
        seed=m.seed,
        duration_s=float(track.times[-1]),  # the real end (duration, coverage, battery)
        coverage=claimed.phi,
        region_coverage=claimed.region_coverage(mc.region_cells, mc.region_threshold),
        distance_m=float(dist.sum()),
        energy_wh=float(np.sum(energy)),
        redundancy=claimed.rho_r,
        time_s=track.times,
        coverage_series=track.cov,
        theta_series=[{"t_s": float(t), **p.to_json()} for t, p in m.controller.history],
        theta_drones=_theta_drones(m),
        events=tuple(events),
        drones=drones,
        extra=extra,
        wall_time_s=time.perf_counter() - wall0,
        arrays=_arrays(m, track),
        series=series,
    )


def _theta_drones(m: _Parts) -> list[dict[str, float]]:
    """Per-drone θ(t) rows ``{t_s, drone, θ…}`` (mode adaptive_local; empty otherwise)."""
    per = getattr(m.controller, "drone_history", None)
    if per is None:
        return []
    return [
        {"t_s": float(t), "drone": i, **p.to_json()} for i, hist in enumerate(per) for t, p in hist
    ]


def _arrays(m: _Parts, track: _Track) -> MissionArrays:
    """The plotting arrays: final grids, the sampled true trajectory, Ω's outline and obstacles."""
    claimed, truth_grid = m.claimed, m.truth_grid
    ob = m.setup.territory.obstacles
    poly = m.setup.territory.polygon
    return MissionArrays(
        visits=claimed.visits.copy(),
        free=claimed.free.copy(),
        grid_origin_m=claimed.origin_m.copy(),
        cell_size_m=claimed.cell_size_m,
        trajectory_t_s=np.array(track.traj_t),
        trajectory_m=np.array(track.traj),
        obstacles=tuple(
            (float(c[0]), float(c[1]), float(r))
            for c, r in zip(ob.center_m, ob.radius_m, strict=True)
        ),
        outline=(
            tuple(map(tuple, np.asarray(poly.exterior.coords))),
            *(tuple(map(tuple, np.asarray(r.coords))) for r in poly.interiors),
        ),
        true_visits=None if truth_grid is None else truth_grid.visits.copy(),
    )
