"""Per-trial mission set-up: the territory draw and the start positions.

Both come from their own random streams (``Stream.OBSTACLES``, ``Stream.START``) under
the trial seed, so every mode of a paired trial sees the same territory and the same
launch, whatever it does afterwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import CoverageGrid, Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.fleet import Fleet
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.plant import PhysicsStages, PlantSpec
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.mission.scenario import RandomObstacles, Scenario


@dataclass(frozen=True, slots=True)
class MissionSetup:
    """Everything a plant needs to start a mission; identical across modes of a trial."""

    scenario: Scenario
    seed: int
    territory: Territory
    fleet: Fleet
    start_pos_m: NDArray[np.float64]  #: (n, 2)
    start_heading_rad: NDArray[np.float64]  #: (n,)
    altitude_m: float

    def plant_spec(self) -> PlantSpec:
        """What a plant is built from: this draw and the scenario's plant sections."""
        sc = self.scenario
        return PlantSpec(
            seed=int(self.seed),
            area=self.territory,
            fleet=self.fleet,
            start_pos_m=self.start_pos_m,
            start_heading_rad=self.start_heading_rad,
            altitude_m=float(self.altitude_m),
            tick_s=float(sc.mission.tick_s),
            redirect_window_s=float(sc.params.t_r_s),
            stages=PhysicsStages(sc.physics, sc.wind, sc.gnss, sc.link, sc.autopilot),
            faults=sc.faults,
        )


def build_fleet(scenario: Scenario) -> Fleet:
    """Flatten the scenario's ``[[fleet]]`` groups, top speeds from the airframes."""
    from chaoswarm.core.airframes import load_airframe

    groups = list(scenario.fleet)  # each FleetConfig is a checked FleetGroup
    tops = {g.model: load_airframe(g.model).max_speed_mps for g in scenario.fleet}
    for i, g in enumerate(scenario.fleet):
        top = g.max_speed_mps if g.max_speed_mps is not None else tops[g.model]
        if g.cruise_speed_mps > top:
            raise ScenarioError(
                f"fleet[{i}].cruise_speed_mps",
                g.cruise_speed_mps,
                f"a speed <= the {g.model}'s top speed {top:g} m/s",
            )
    return Fleet.from_groups(groups, tops)


def draw_obstacles(
    territory: Territory, spec: RandomObstacles, rng: np.random.Generator
) -> Obstacles:
    """Draw ``spec.count`` non-overlapping discs inside Ω covering a random density.

    The density is uniform in ``spec.density``; the total area is split among the discs
    by a Dirichlet(2, …, 2) draw (no tiny slivers, no single giant); each disc is placed
    by rejection sampling so that it lies inside Ω, ``clearance_m`` away from the
    boundary and from the other discs. If a placement fails after many attempts, the
    whole draw is retried with a fresh density, and after that a clear error is raised.
    """
    poly = territory.polygon
    x0, y0, x1, y1 = territory.bounds_m
    if poly.buffer(-spec.clearance_m).is_empty:  # not even a point keeps that gap
        raise ScenarioError(
            "territory.random_obstacles.clearance_m",
            spec.clearance_m,
            "a gap that leaves room inside the territory",
        )
    for _ in range(50):
        density = rng.uniform(*spec.density)
        shares = rng.dirichlet(np.full(spec.count, 2.0))
        radii = np.sqrt(shares * density * territory.area_m2 / math.pi)
        radii = np.sort(radii)[::-1]  # place the big ones first
        centers: list[tuple[float, float]] = []
        ok = True
        for r in radii:
            inner = poly.buffer(-(r + spec.clearance_m))
            if inner.is_empty:
                ok = False
                break
            placed = False
            for _ in range(400):
                c = (rng.uniform(x0, x1), rng.uniform(y0, y1))
                if not shapely.contains_xy(inner, *c):
                    continue
                if all(
                    math.dist(c, cc) >= r + rr + spec.clearance_m
                    for cc, rr in zip(centers, radii, strict=False)
                ):
                    centers.append(c)
                    placed = True
                    break
            if not placed:
                ok = False
                break
        if ok:
            return Obstacles(
                np.array(centers, dtype=np.float64).reshape(-1, 2), radii.astype(np.float64)
            )
    raise ScenarioError(
        "territory.random_obstacles.density",
        list(spec.density),
        f"a density that {spec.count} discs can reach inside the territory",
    )


#: Launch slots keep this much room from obstacles and the boundary, so that a multirotor's
#: body (the Matrice spans ~1.3 m with props) never spawns touching a disc.
LAUNCH_CLEARANCE_M = 5.0


def _launchable(
    territory: Territory, xy: NDArray[np.float64], clearance_m: float
) -> NDArray[np.bool_]:
    """(k,) True where a point (k, 2) is free with ``clearance_m`` to the boundary and every obstacle."""
    inner = territory.polygon.buffer(-clearance_m)
    ok = (
        shapely.contains_xy(inner, xy[:, 0], xy[:, 1])
        if not inner.is_empty
        else np.zeros(len(xy), bool)
    )
    ob = territory.obstacles
    for c, r in zip(ob.center_m, ob.radius_m, strict=True):
        ok &= np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1]) >= r + clearance_m
    return ok


def start_positions(
    grid: CoverageGrid,
    n: int,
    spacing_m: float,
    launch_m: tuple[float, float] | None,
    rng: np.random.Generator,
    clearance_m: float = LAUNCH_CLEARANCE_M,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Launch point (given, or a random launchable cell centre) with drones lined up ``spacing_m`` apart.

    A slot is launchable when it is free with ``clearance_m`` of room to the boundary and to
    every obstacle; a slot that is not moves to the nearest launchable cell centre (free cells
    if no cell has that much room). Returns positions (n, 2) and headings (n,), all drones
    facing one random direction.
    """
    fy, fx = np.nonzero(grid.free)
    free_xy = grid.cell_center(fy, fx)
    ok = _launchable(grid.territory, free_xy, clearance_m)
    cand = free_xy[ok] if ok.any() else free_xy
    if launch_m is None:
        launch = cand[rng.integers(len(cand))]
    else:
        launch = np.asarray(launch_m, dtype=np.float64)
        if not grid.territory.free_xy(launch[:1], launch[1:]).item():
            raise ScenarioError(
                "mission.start_m",
                list(launch_m),
                "a point inside the territory and outside obstacles",
            )
    heading = rng.uniform(-math.pi, math.pi)
    across = np.array([-math.sin(heading), math.cos(heading)])
    offsets = (np.arange(n) - (n - 1) / 2.0)[:, None] * spacing_m * across[None, :]
    pos = launch[None, :] + offsets
    good = (
        _launchable(grid.territory, pos, clearance_m)
        if ok.any()
        else grid.territory.free_xy(pos[:, 0], pos[:, 1])
    )
    # A slot that is not launchable moves to the nearest launchable cell that keeps
    # ``min_sep`` from every drone already placed: two drones never spawn on one spot.
    min_sep = max(LAUNCH_CLEARANCE_M, 0.5 * spacing_m)
    placed = [pos[i] for i in np.flatnonzero(good)]
    for i in np.flatnonzero(~good):
        d2 = np.sum((cand - pos[i]) ** 2, axis=1)
        for q in placed:
            d2[np.sum((cand - q) ** 2, axis=1) < min_sep**2] = np.inf
        k = int(np.argmin(d2))
        if not np.isfinite(d2[k]):  # no room left at that separation: nearest free candidate
            k = int(np.argmin(np.sum((cand - pos[i]) ** 2, axis=1)))
        pos[i] = cand[k]
        placed.append(pos[i])
    return pos, np.full(n, heading)


def prepare(scenario: Scenario, seed: int | None = None) -> MissionSetup:
    """Build the territory (with this trial's obstacles) and the launch for ``seed``."""
    seed = scenario.seed if seed is None else int(seed)
    tc = scenario.territory
    fixed = Obstacles(
        np.array([o.center_m for o in tc.obstacles], dtype=np.float64).reshape(-1, 2),
        np.array([o.radius_m for o in tc.obstacles], dtype=np.float64),
    )
    territory = Territory(tc.outer, tc.holes, fixed)
    if tc.random_obstacles is not None:
        drawn = draw_obstacles(territory, tc.random_obstacles, rng_for(seed, Stream.OBSTACLES))
        territory = territory.with_obstacles(
            Obstacles(
                np.vstack([fixed.center_m, drawn.center_m]),
                np.concatenate([fixed.radius_m, drawn.radius_m]),
            )
        )
    fleet = build_fleet(scenario)
    grid = CoverageGrid(territory, tc.cell_size_m, fleet.n)
    pos, heading = start_positions(
        grid,
        fleet.n,
        scenario.mission.start_spacing_m,
        scenario.mission.start_m,
        rng_for(seed, Stream.START),
    )
    return MissionSetup(scenario, seed, territory, fleet, pos, heading, scenario.physics.altitude_m)


__all__ = ["MissionSetup", "build_fleet", "draw_obstacles", "prepare", "start_positions"]
