"""Baseline planners fly through the same plant and metrics, and behave like their definitions."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from chaoswarm.algorithm.baselines import LevyWalk
from chaoswarm.algorithm.lawnmower import (
    LANE_MARGIN_M,
    LawnmowerStatic,
    assign_pieces,
    free_area,
    lane_intervals,
    split_tour,
)
from chaoswarm.algorithm.territory import CoverageGrid
from chaoswarm.core.config import DroneLoss
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import Mode, Scenario, load_scenario, scenario_from_dict
from chaoswarm.plants.grid import GridPlant

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fixed_map():
    s = load_scenario(ROOT / "scenarios" / "paper_fixed_obstacles.toml")
    return s.replace(mission=replace(s.mission, duration_s=30.0))


@pytest.mark.parametrize(
    "mode", [Mode.LAWNMOWER, Mode.LAWNMOWER_STATIC, Mode.RANDOM, Mode.LEVY, Mode.FRONTIER]
)
def test_baseline_flies_inside_free_space(fixed_map, mode: Mode) -> None:
    r = run_mission(fixed_map, mode=mode, seed=1)
    assert 0 < r.coverage <= 1
    setup = prepare(fixed_map, 1)
    xy = r.arrays.trajectory_m[:, :, :2].reshape(-1, 2)
    assert setup.territory.free_xy(xy[:, 0], xy[:, 1]).all()
    again = run_mission(fixed_map, mode=mode, seed=1)
    assert again.coverage == r.coverage and again.distance_m == r.distance_m


def test_lawnmower_beats_random_on_open_field(fixed_map) -> None:
    # A systematic sweep re-scans less than a random walk; on 30 s this shows in redundancy.
    lm = run_mission(fixed_map, mode=Mode.LAWNMOWER, seed=2)
    rw = run_mission(fixed_map, mode=Mode.RANDOM, seed=2)
    assert lm.redundancy < rw.redundancy


def test_frontier_heads_for_unscanned_space(fixed_map) -> None:
    r = run_mission(fixed_map, mode=Mode.FRONTIER, seed=3)
    assert r.redundancy < 0.5


def test_levy_leg_lengths_follow_power_law(fixed_map) -> None:
    setup = prepare(fixed_map, 0)
    grid = CoverageGrid(setup.territory, 10.0, setup.fleet.n)
    walk = LevyWalk(setup.plant_spec(), grid, rng_for(0, Stream.BASELINE))
    legs = walk._draw_lengths(200_000)
    assert legs.min() >= walk.l_min - 1e-9 and legs.max() <= walk.l_max + 1e-9
    # For μ = 2 truncated to [a, b]: P(L > x) = (1/x − 1/b) / (1/a − 1/b).
    a, b, x = walk.l_min, walk.l_max, 4 * walk.l_min
    expected = (1 / x - 1 / b) / (1 / a - 1 / b)
    assert np.mean(legs > x) == pytest.approx(expected, abs=0.005)


# --- the lawnmower: partition, ordering, transit, re-plan (docs/baselines.md) ------------------


def _field(**mission) -> Scenario:
    """A 400 m x 200 m open field, 10 m cells, drones with 40 m swaths (5 lanes, 400 m long)."""
    raw = {
        "name": "field",
        "seed": 0,
        "territory": {
            "outer": [[0.0, 0.0], [400.0, 0.0], [400.0, 200.0], [0.0, 200.0]],
            "cell_size_m": 10.0,
        },
        "mission": {"duration_s": 30.0, **mission},
        "fleet": [
            {
                "model": "matrice300",
                "count": 2,
                "cruise_speed_mps": 12.0,
                "scan_width_m": 40.0,
                "battery_wh": 593.0,
            }
        ],
    }
    return scenario_from_dict(raw)


def test_strips_cover_an_open_rectangle_exactly_once() -> None:
    area = prepare(_field(), 0).territory
    raw = lane_intervals(free_area(area, LANE_MARGIN_M), 40.0)
    # Lanes along the longer (x) side at y = 20, 60, ..., 180, each the whole 400 m width.
    assert [tuple(s.a) for s in raw] == [(0, 20), (400, 60), (0, 100), (400, 140), (0, 180)]
    assert sum(s.length_m for s in raw) == pytest.approx(400 * 200 / 40.0)  # area / swath
    # Every cell centre lies within half a swath of exactly one strip.
    cx, cy = (c.ravel() for c in np.meshgrid(np.arange(5.0, 400, 10), np.arange(5.0, 200, 10)))
    pts = shapely.points(cx, cy)
    hits = sum(shapely.dwithin(LineString([s.a, s.b]), pts, 20.0) for s in raw)
    assert np.all(hits == 1)
    # The flown strips stop half a swath short of each wall (the footprint reaches it).
    flown = [s.inset(20.0) for s in raw]
    assert sum(s.length_m for s in flown) == pytest.approx(5 * (400 - 40))


def test_lanes_run_along_the_longer_side_and_leave_no_gap() -> None:
    # 210 m is not a whole number of 40 m swaths: ceil(210/40) = 6 lanes 34 m apart, the outer
    # ones half a swath inside the edges, so nothing is left unscanned.
    free = shapely.box(0.0, 0.0, 210.0, 500.0)  # taller than wide: lanes run along y
    raw = lane_intervals(free, 40.0)
    xs = [s.a[0] for s in raw]
    assert xs == pytest.approx([20, 54, 88, 122, 156, 190])
    assert all(s.length_m == pytest.approx(500.0) for s in raw)


def test_pieces_and_transit_match_the_hand_computed_plan() -> None:
    # Flown strips: y = 20, 60, ..., 180 from x = 20 to 380 (360 m each), 1800 m in all, as one
    # serpentine tour. Two drones: two pieces of 900 m, the cut at x = 200 on the middle lane.
    strips = [s.inset(20.0) for s in lane_intervals(shapely.box(0, 0, 400, 200), 40.0)]
    pieces = split_tour(strips, 2)
    assert [sum(s.length_m for s in p) for p in pieces] == pytest.approx([900, 900])
    assert tuple(pieces[0][-1].b) == pytest.approx((200, 100))
    # Piece 0 runs (20, 20) -> (200, 100), piece 1 (200, 100) -> (380, 180). Drone 0 launches
    # top left at (10, 190), drone 1 bottom left at (10, 10). Nearest ends: drone 0 to piece 0
    # via (20, 20) 170.3 m, to piece 1 via (200, 100) 210.2 m; drone 1 to piece 0 14.1 m, to
    # piece 1 210.2 m. The assignment with the least total transit (224.4 m against 380.5 m)
    # gives drone 1 piece 0 from (20, 20) and drone 0 piece 1 from the cut at (200, 100).
    starts = np.array([[10.0, 190.0], [10.0, 10.0]])
    plan = assign_pieces(pieces, starts)
    first = [(200, 100), (20, 20)]
    transit = [math.hypot(190, 90), math.hypot(10, 10)]
    for i in range(2):
        assert tuple(plan[i][0].a) == pytest.approx(first[i])
        assert np.hypot(*(plan[i][0].a - starts[i])) == pytest.approx(transit[i])
        assert sum(s.length_m for s in plan[i]) == pytest.approx(900)
        # Consecutive strips are adjacent: each starts one swath (or 0 m at the cut) from the
        # end of the one before.
        gaps = [np.hypot(*(b.a - a.b)) for a, b in itertools.pairwise(plan[i])]
        assert all(g == pytest.approx(40.0) or g == pytest.approx(0.0) for g in gaps)
    # The planner flies the same plan: its first waypoint is the first strip's start.
    sc = _field()
    setup = prepare(sc, 0)
    spec = replace(setup.plant_spec(), start_pos_m=starts)
    lm = LawnmowerStatic(spec, CoverageGrid(setup.territory, 10.0, 2), rng_for(0, Stream.BASELINE))
    for i in range(2):
        assert tuple(lm.routes[i][0]) == pytest.approx(first[i])


@pytest.mark.parametrize("seed", range(6))
def test_lawnmower_routes_never_cross_an_obstacle(seed: int) -> None:
    # The paper's map draws 3 random discs per seed, some of them touching or nearly so.
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    setup = prepare(sc, seed)
    spec = setup.plant_spec()
    lm = LawnmowerStatic(spec, CoverageGrid(setup.territory, 10.0, 3), rng_for(0, Stream.BASELINE))
    ob = spec.area.obstacles
    assert len(ob)
    for i in range(3):
        pts = np.vstack([spec.start_pos_m[i], lm.routes[i]])
        path = LineString(pts)
        for c, r in zip(ob.center_m, ob.radius_m, strict=True):
            assert path.distance(Point(c)) > r, (seed, i, c, r)
        assert spec.area.polygon.covers(path)


class _LossPlant:
    """The grid plant with the scenario's drone losses: a lost drone turns inactive and silent.

    The grid plant ignores ``[[faults]]`` (the physics plant honours them); this wrapper does
    what the physics plant's DroneLoss does to the observation.
    """

    def __init__(self, spec) -> None:
        self.inner = GridPlant.from_spec(spec)
        self.loss = {f.drone: f.at_s for f in spec.faults if isinstance(f, DroneLoss)}

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def _masked(self, obs):
        off = np.array([obs.t_s >= self.loss.get(i, np.inf) - 1e-9 for i in range(len(obs.active))])
        return replace(obs, active=obs.active & ~off, reporting=obs.reporting & ~off)

    def observe(self):
        return self._masked(self.inner.observe())

    def step(self, commands, dt_s):
        return self._masked(self.inner.step(commands, dt_s))


@pytest.fixture(scope="module")
def loss_runs():
    # 3 drones on the field with one obstacle; drone 1 is lost at a third of the mission.
    sc = _field(duration_s=120.0, tick_s=0.2)
    raw_ob = {"center_m": [200.0, 100.0], "radius_m": 30.0}
    sc = scenario_from_dict(
        {
            "name": "field_loss",
            "seed": 4,
            "territory": {
                "outer": [[0.0, 0.0], [400.0, 0.0], [400.0, 200.0], [0.0, 200.0]],
                "cell_size_m": 10.0,
                "obstacles": [raw_ob],
            },
            "mission": {"duration_s": 120.0, "tick_s": 0.2},
            "fleet": [
                {
                    "model": "matrice300",
                    "count": 3,
                    "cruise_speed_mps": 12.0,
                    "scan_width_m": 40.0,
                    "battery_wh": 593.0,
                }
            ],
            "faults": [{"kind": "drone_loss", "drone": 1, "at_s": 40.0}],
        }
    )
    fly = {m: run_mission(sc, mode=m, plant_factory=_LossPlant) for m in LAWNMOWERS}
    calm = sc.replace(faults=())
    fly_calm = {m: run_mission(calm, mode=m) for m in LAWNMOWERS}
    return sc, fly, fly_calm


LAWNMOWERS = (Mode.LAWNMOWER, Mode.LAWNMOWER_STATIC)


def test_replan_after_a_drone_loss_covers_more_than_the_static_plan(loss_runs) -> None:
    sc, fly, _ = loss_runs
    lm, st = fly[Mode.LAWNMOWER], fly[Mode.LAWNMOWER_STATIC]
    assert not lm.drones[1].active_at_end and lm.drones[0].active_at_end
    assert lm.coverage > st.coverage + 0.05
    (ev,) = [e for e in lm.events if e.kind == "replan"]
    assert ev.t_s == pytest.approx(40.0)
    assert ev.detail["drones"] == [1] and ev.detail["strips"] >= 1
    assert set(ev.detail["to"]) <= {0, 2} and ev.detail["length_m"] > 0
    assert not [e for e in st.events if e.kind == "replan"]
    again = run_mission(sc, mode=Mode.LAWNMOWER, plant_factory=_LossPlant)
    assert again.coverage == lm.coverage and again.distance_m == lm.distance_m
    assert [e.to_json() for e in again.events] == [e.to_json() for e in lm.events]


def test_without_a_loss_static_and_replanning_lawnmowers_fly_alike(loss_runs) -> None:
    _, _, calm = loss_runs
    a, b = calm[Mode.LAWNMOWER], calm[Mode.LAWNMOWER_STATIC]
    assert a.coverage == b.coverage and a.distance_m == b.distance_m
    assert np.array_equal(a.arrays.trajectory_m, b.arrays.trajectory_m)
    assert a.coverage > 0.95  # 3 drones sweep the 8 ha field well within 120 s
