"""Grid plant: limits, boundary and obstacle handling, energy and battery, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike

from chaoswarm.algorithm.territory import Territory
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.fleet import Fleet, FleetGroup
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.plant import Commands, Plant
from chaoswarm.plants.energy import PowerModel
from chaoswarm.plants.grid import GridPlant

SQUARE = [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]
M300 = PowerModel.from_airframe(load_airframe("matrice300"))


def fleet(
    n: int, *, battery_wh: float = 593.0, turn_deg_s: float = 90.0, vmax: float = 23.0
) -> Fleet:
    g = FleetGroup("matrice300", n, 10.0, 20.0, battery_wh, vmax, turn_deg_s)
    return Fleet.from_groups([g], {"matrice300": 23.0})


def plant(
    pos: list[list[float]],
    heading: list[float],
    *,
    territory: Territory | None = None,
    **kw: float,
) -> GridPlant:
    f = fleet(len(pos), **kw)
    return GridPlant(
        territory or Territory(SQUARE), f, np.array(pos), np.array(heading), 30.0, [M300] * f.n
    )


def cmd(heading: ArrayLike, speed: ArrayLike) -> Commands:
    h = np.asarray(heading, dtype=float)
    return Commands(h, np.asarray(speed, dtype=float), np.full(h.shape, 30.0))


def test_is_a_plant() -> None:
    g = plant([[50, 50]], [0.0])
    assert isinstance(g, Plant)
    assert g.name == "grid"
    assert g.n_drones == 1


def test_speed_is_clipped_to_the_fleet_limit() -> None:
    g = plant([[10, 50], [10, 40], [10, 30]], [0.0, 0.0, 0.0], vmax=12.0)
    o = g.step(cmd([0.0, 0.0, 0.0], [100.0, 5.0, -3.0]), 0.5)
    np.testing.assert_allclose(o.speed_mps, [12.0, 5.0, 0.0])
    np.testing.assert_allclose(o.pos_m[:, 0], [16.0, 12.5, 10.0])
    np.testing.assert_allclose(g.distance_m, [6.0, 2.5, 0.0])


def test_turn_rate_limit_and_shortest_arc() -> None:
    # 90 °/s, dt 0.1 s: at most 9° per step.
    g = plant([[50, 50], [50, 20]], [0.0, math.radians(170.0)])
    o = g.step(cmd([math.pi / 2, math.radians(-170.0)], [0.0, 0.0]), 0.1)
    # Drone 0 turns CCW by 9°; drone 1 takes the 20° arc through ±180°, CCW as well.
    np.testing.assert_allclose(o.heading_rad[0], math.radians(9.0))
    np.testing.assert_allclose(o.heading_rad[1], math.radians(179.0))
    o = g.step(cmd([math.pi / 2, math.radians(-170.0)], [0.0, 0.0]), 0.1)
    np.testing.assert_allclose(o.heading_rad[1], math.radians(-172.0))
    for _ in range(20):
        o = g.step(cmd([math.pi / 2, math.radians(-170.0)], [0.0, 0.0]), 0.1)
    np.testing.assert_allclose(o.heading_rad, [math.pi / 2, math.radians(-170.0)])


@settings(max_examples=25, deadline=None)
@given(
    h0=st.floats(-math.pi, math.pi),
    h1=st.floats(-math.pi, math.pi),
    rate=st.floats(5.0, 360.0),
    dt=st.floats(0.01, 1.0),
)
def test_turn_never_exceeds_rate(h0: float, h1: float, rate: float, dt: float) -> None:
    g = plant([[50, 50]], [h0], turn_deg_s=rate)
    o = g.step(cmd([h1], [0.0]), dt)
    turned = abs((o.heading_rad[0] - h0 + math.pi) % (2 * math.pi) - math.pi)
    want = abs((h1 - h0 + math.pi) % (2 * math.pi) - math.pi)
    assert turned <= math.radians(rate) * dt + 1e-9
    assert turned == pytest.approx(min(want, math.radians(rate) * dt), abs=1e-9)


def test_drone_aimed_at_the_wall_stays_inside() -> None:
    g = plant([[90, 50]], [0.0])
    for _ in range(50):
        o = g.step(cmd([0.0], [23.0]), 0.5)
        assert 0.0 < o.pos_m[0, 0] < 100.0
    # Every 11.5 m step from x = 90 would cross the wall at x = 100 and there is no y
    # component to slide along, so the drone stays put (a stall on every step).
    assert o.pos_m[0, 0] == 90.0
    assert g.contacts[0] == g.stalls[0] > 0
    assert o.speed_mps[0] == 0.0


def test_oblique_wall_hit_slides_along_the_wall() -> None:
    # 45° toward the east wall: once the diagonal move is blocked it slides north.
    g = plant([[95, 10]], [math.pi / 4])
    for _ in range(10):
        o = g.step(cmd([math.pi / 4], [10.0]), 0.5)
    x, y = o.pos_m[0]
    # x stops short of the wall, y keeps the full northward component of every step.
    assert 95.0 < x < 100.0
    assert y == pytest.approx(10.0 + 10 * 5.0 * math.sin(math.pi / 4))
    assert g.contacts[0] > 0 and g.stalls[0] == 0


def test_drone_aimed_at_an_obstacle_never_enters_it() -> None:
    obs = Obstacles(np.array([[50.0, 50.0]]), np.array([8.0]))
    t = Territory(SQUARE, obstacles=obs)
    g = plant([[20, 50], [50, 20]], [0.0, math.pi / 2], territory=t)
    for _ in range(40):
        o = g.step(cmd([0.0, math.pi / 2], [23.0, 7.0]), 0.3)
        d = np.hypot(o.pos_m[:, 0] - 50.0, o.pos_m[:, 1] - 50.0)
        assert np.all(d > 8.0)
    assert np.all(g.contacts > 0)


def test_long_step_does_not_tunnel_through_a_thin_hole() -> None:
    # A 0.2 m thick no-fly wall across x in [49.9, 50.1]; one step is 11.5 m long.
    hole = [[49.9, 20.0], [50.1, 20.0], [50.1, 80.0], [49.9, 80.0]]
    t = Territory(SQUARE, holes=[hole])
    g = plant([[45, 50]], [0.0], territory=t)
    for _ in range(5):
        o = g.step(cmd([0.0], [23.0]), 0.5)
    assert o.pos_m[0, 0] < 49.9
    # The same step at a thin obstacle: the segment test also applies to circles.
    t2 = Territory(SQUARE, obstacles=Obstacles(np.array([[50.0, 50.0]]), np.array([0.3])))
    g2 = plant([[45, 50]], [0.0], territory=t2)
    for _ in range(5):
        o = g2.step(cmd([0.0], [23.0]), 0.5)
    assert o.pos_m[0, 0] < 50.0


L_SHAPE = [[0, 0], [60, 0], [60, 30], [30, 30], [30, 60], [0, 60]]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_random_commands_never_leave_free_space(seed: int) -> None:
    rng = np.random.default_rng(seed)
    obs = Obstacles(np.array([[15.0, 15.0], [45.0, 12.0]]), np.array([5.0, 3.0]))
    t = Territory(L_SHAPE, holes=[[[5, 40], [10, 40], [10, 45], [5, 45]]], obstacles=obs)
    pos = np.array([[2.0, 2.0], [25.0, 25.0], [55.0, 25.0], [5.0, 55.0]])
    f = fleet(4, turn_deg_s=180.0)
    g = GridPlant(t, f, pos, rng.uniform(-np.pi, np.pi, 4), 30.0, {"matrice300": M300})
    for _ in range(60):
        o = g.step(cmd(rng.uniform(-np.pi, np.pi, 4), rng.uniform(0, 30, 4)), 0.4)
        assert np.all(t.free_xy(o.pos_m[:, 0], o.pos_m[:, 1]))


def test_hover_energy_is_power_times_time() -> None:
    g = plant([[50, 50]], [0.0])
    for _ in range(100):
        g.step(cmd([0.0], [0.0]), 0.5)
    expected_wh = M300.hover_power_w * 50.0 / 3600.0
    assert g.energy_wh[0] == pytest.approx(expected_wh, rel=1e-12)
    assert g.observe().energy_wh[0] == pytest.approx(expected_wh, rel=1e-12)


def test_cruise_energy_is_power_times_time() -> None:
    g = plant([[5, 50]], [0.0])
    for _ in range(80):  # 40 s at 2 m/s = 80 m, inside the square
        g.step(cmd([0.0], [2.0]), 0.5)
    assert g.energy_wh[0] == pytest.approx(float(M300.power_w(2.0)) * 40.0 / 3600.0, rel=1e-12)
    assert g.distance_m[0] == pytest.approx(80.0)


def test_battery_empty_landing_and_event() -> None:
    # 2 Wh at 10 m/s: t_empty = 2 * 3600 / P(10) (≈ 15 s at ≈ 476 W).
    p_w = float(M300.power_w(10.0))
    t_empty = 2.0 * 3600.0 / p_w
    long_strip = Territory([[0.0, 0.0], [1000.0, 0.0], [1000.0, 100.0], [0.0, 100.0]])
    g = plant([[5, 50], [5, 60]], [0.0, 0.0], battery_wh=2.0, territory=long_strip)
    o = None
    for _ in range(40):
        o = g.step(cmd([0.0, 0.0], [10.0, 0.0]), 0.5)
    assert o is not None
    assert not o.active.any() and not o.reporting.any()
    np.testing.assert_array_equal(o.speed_mps, 0.0)
    np.testing.assert_allclose(o.energy_wh, 2.0)
    ev = {d: t for t, d in g.battery_events}
    assert ev[0] == pytest.approx(t_empty, rel=1e-9)
    assert ev[1] == pytest.approx(2.0 * 3600.0 / M300.hover_power_w, rel=1e-9)
    # Drone 0 flew exactly until the battery ran out.
    assert g.distance_m[0] == pytest.approx(10.0 * t_empty, rel=1e-9)
    tr = g.truth()
    np.testing.assert_array_equal(tr.pos_m[:, 2], 0.0)  # landed
    np.testing.assert_array_equal(tr.vel_mps, 0.0)
    assert g.extra_metrics()["battery_empty"] == 2.0
    # A landed drone no longer moves or uses energy.
    before = o.pos_m.copy()
    o2 = g.step(cmd([1.0, 1.0], [10.0, 10.0]), 0.5)
    np.testing.assert_array_equal(o2.pos_m, before)
    np.testing.assert_allclose(o2.energy_wh, 2.0)
    assert len(g.battery_events) == 2


def test_truth_altitude_and_velocity() -> None:
    g = plant([[10, 10]], [0.0])
    g.step(cmd([0.0], [4.0]), 0.5)
    tr = g.truth()
    np.testing.assert_allclose(tr.pos_m[0], [12.0, 10.0, 30.0])
    np.testing.assert_allclose(tr.vel_mps[0], [4.0, 0.0, 0.0])


def test_same_inputs_same_outputs() -> None:
    def run() -> tuple[np.ndarray, ...]:
        rng = np.random.default_rng(7)
        t = Territory(L_SHAPE, obstacles=Obstacles(np.array([[15.0, 15.0]]), np.array([5.0])))
        g = GridPlant(
            t, fleet(3), np.array([[2.0, 2.0], [25.0, 25.0], [5.0, 55.0]]), np.zeros(3), 30.0
        )
        for _ in range(50):
            o = g.step(cmd(rng.uniform(-np.pi, np.pi, 3), rng.uniform(0, 25, 3)), 0.3)
        return o.pos_m, o.heading_rad, o.energy_wh, g.contacts, g.distance_m

    for a, b in zip(run(), run(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_power_models_by_name_or_per_drone_agree() -> None:
    f = fleet(2)
    pos, hd = np.array([[10.0, 10.0], [20.0, 20.0]]), np.zeros(2)
    a = GridPlant(Territory(SQUARE), f, pos, hd, 30.0, [M300, M300])
    b = GridPlant(Territory(SQUARE), f, pos, hd, 30.0, {"matrice300": M300})
    c = GridPlant(Territory(SQUARE), f, pos, hd, 30.0)  # built from the airframe
    for g in (a, b, c):
        g.step(cmd([0.3, 0.3], [8.0, 3.0]), 1.0)
    np.testing.assert_array_equal(a.energy_wh, b.energy_wh)
    np.testing.assert_allclose(a.energy_wh, c.energy_wh, rtol=1e-12)


def test_observation_is_a_copy() -> None:
    g = plant([[10, 10]], [0.0])
    o = g.observe()
    o.pos_m[0, 0] = 99.0
    assert g.observe().pos_m[0, 0] == 10.0


@pytest.mark.parametrize(
    ("pos", "key"),
    [
        ([[150.0, 50.0]], "fleet.start_pos_m[0]"),
        ([[50.0, 50.0]], "fleet.start_pos_m[0]"),  # inside the obstacle
    ],
)
def test_start_outside_free_space_is_rejected(pos: list[list[float]], key: str) -> None:
    t = Territory(SQUARE, obstacles=Obstacles(np.array([[50.0, 50.0]]), np.array([5.0])))
    with pytest.raises(ScenarioError) as e:
        GridPlant(t, fleet(1), np.array(pos), np.zeros(1), 30.0, [M300])
    assert e.value.key == key


def test_missing_power_model_for_a_model_is_rejected() -> None:
    with pytest.raises(ScenarioError) as e:
        GridPlant(
            Territory(SQUARE), fleet(1), np.array([[5.0, 5.0]]), np.zeros(1), 30.0, {"x500": M300}
        )
    assert e.value.key == "fleet.model"


def test_bad_dt_is_rejected() -> None:
    g = plant([[10, 10]], [0.0])
    with pytest.raises(ValueError):
        g.step(cmd([0.0], [1.0]), 0.0)


def test_from_spec_uses_the_spec() -> None:
    from types import SimpleNamespace

    setup = SimpleNamespace(
        area=Territory(SQUARE),
        fleet=fleet(2),
        start_pos_m=np.array([[10.0, 10.0], [20.0, 30.0]]),
        start_heading_rad=np.array([0.5, -0.5]),
        altitude_m=40.0,
        faults=(),
    )
    g = GridPlant.from_spec(setup)  # type: ignore[arg-type]
    np.testing.assert_array_equal(g.observe().pos_m, setup.start_pos_m)
    np.testing.assert_allclose(g.truth().pos_m[:, 2], 40.0)
    assert g.power_models[0].name == "matrice300"


def test_drain_events_reports_each_landing_once() -> None:
    g = plant([[50, 50]], [0.0], battery_wh=0.05)
    for _ in range(10):
        g.step(cmd([0.0], [0.0]), 0.5)
    ev = g.drain_events()
    assert [(e.kind, e.drone) for e in ev] == [("battery_empty", 0)]
    assert ev[0].t_s == pytest.approx(0.05 * 3600.0 / M300.hover_power_w)
    assert g.drain_events() == []


# -- faults -----------------------------------------------------------------------------
def _faulty(faults) -> GridPlant:
    f = fleet(3)
    pos, head = np.array([[10.0, 20.0], [10.0, 50.0], [10.0, 80.0]]), np.zeros(3)
    return GridPlant(Territory(SQUARE), f, pos, head, 30.0, [M300] * 3, faults=faults)


def test_drone_loss_switches_the_drone_off_at_its_time() -> None:
    from chaoswarm.core.config import DroneLoss

    g = _faulty([DroneLoss(drone=1, at_s=2.0)])
    for _ in range(8):  # 8 × 0.5 s at 5 m/s east: the loss falls on the step starting at 2 s
        o = g.step(cmd([0.0] * 3, [5.0] * 3), 0.5)
    assert o.active.tolist() == [True, False, True] and o.reporting.tolist() == [True, False, True]
    np.testing.assert_allclose(o.pos_m[:, 0], [30.0, 20.0, 30.0])  # lost after 4 steps of 2.5 m
    e_lost = g.energy_wh[1]
    g.step(cmd([0.0] * 3, [5.0] * 3), 0.5)
    assert g.energy_wh[1] == e_lost  # switched off: no more energy, no battery-empty landing
    ev = g.drain_events()
    assert [(e.kind, e.drone, e.t_s) for e in ev] == [("drone_loss", 1, 2.0)]


def test_link_blackout_and_gnss_dropout_silence_reports_in_their_window() -> None:
    from chaoswarm.core.config import GnssDropout, LinkBlackout

    g = _faulty([LinkBlackout(from_s=1.0, to_s=2.0), GnssDropout(drone=2, from_s=3.0, to_s=4.0)])
    seen = []
    for _ in range(10):
        o = g.step(cmd([0.0] * 3, [5.0] * 3), 0.5)
        seen.append((o.t_s, o.reporting.tolist()))
    rep = dict(seen)
    assert rep[0.5] == rep[2.0] == rep[4.0] == [True, True, True]
    assert rep[1.0] == rep[1.5] == [False, False, False]
    assert rep[3.0] == rep[3.5] == [True, True, False]
    assert o.active.all()  # the drones fly on
    kinds = sorted((e.kind, e.drone) for e in g.drain_events())
    assert kinds == [("gnss_dropout", 2), ("link_blackout", None)]


def test_a_fault_naming_a_missing_drone_is_refused() -> None:
    from chaoswarm.core.config import DroneLoss

    with pytest.raises(ScenarioError, match=r"faults\[0\]\.drone.*0\.\.2"):
        _faulty([DroneLoss(drone=3, at_s=1.0)])


def test_a_scenario_drone_loss_happens_on_the_grid_too() -> None:
    from pathlib import Path

    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.scenario import load_scenario

    sc = load_scenario(Path(__file__).parents[1] / "scenarios/ci/ci_drone_loss.toml")
    r = run_mission(sc, plant="grid", mode="lawnmower")
    assert [(e.drone, e.t_s) for e in r.events if e.kind == "drone_loss"] == [(1, 5.0)]
    assert [d.active_at_end for d in r.drones] == [True, False, True]
    assert any(e.kind == "replan" for e in r.events)  # the lawnmower re-plans the lost strips
