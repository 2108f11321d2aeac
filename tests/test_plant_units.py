"""The physics plant's smaller units by hand: telemetry, faults, spawn and the tick log.

(The guards: tests/test_guards.py; navigation: tests/test_navigation.py.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from chaoswarm.core.config import DroneLoss, GnssDropout, LinkBlackout, LinkConfig
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.plant import Commands

pytestmark = pytest.mark.physics

faults = pytest.importorskip("sim3d.faults")
from chaoswarm.core.config import GnssPreset  # noqa: E402
from chaoswarm.core.rng import Stream, rng_for  # noqa: E402
from sim3d.gnss import GnssReceiver  # noqa: E402
from sim3d.gnss import preset as gnss_preset  # noqa: E402
from sim3d.guards import BoundarySegments  # noqa: E402
from sim3d.metrics import TickLog, TickSample, flight_metrics, series, window_stats  # noqa: E402
from sim3d.spawn import SPAWN_SEPARATION_M, spawn_apart, spawn_clear  # noqa: E402
from sim3d.telemetry import Telemetry  # noqa: E402

HZ = 240


def _telemetry(lc: LinkConfig, n: int = 2, relay: bool = False) -> Telemetry:
    return Telemetry(lc, n, HZ, 0.1, 0, np.zeros(n), 30.0, timeout_s=0.5, relay=relay)


# --- telemetry --------------------------------------------------------------------------
def test_an_ideal_link_delivers_the_command_at_the_next_step_it_is_due() -> None:
    """latency 0.1 s at 240 Hz = 24 steps: a command sent at step 0 is held from step 24."""
    tm = _telemetry(LinkConfig(latency_s=0.1, jitter_s=0.0, loss=0.0))
    alive = np.ones(2, dtype=bool)
    tm.uplink_send(0, Commands(np.array([0.5, 1.0]), np.array([8.0, 9.0]), np.full(2, 40.0)),
                   alive, alive)  # fmt: skip
    tm.uplink_receive(23, [None, None])
    assert tm.cmd_speed.tolist() == [0.0, 0.0]  # still the spawn command
    tm.uplink_receive(24, [None, None])
    assert tm.cmd_track.tolist() == [0.5, 1.0] and tm.cmd_speed.tolist() == [8.0, 9.0]
    assert tm.cmd_alt.tolist() == [40.0, 40.0] and tm.deliveries == [[24], [24]]
    # the fastest of flown (0) and in-flight commands (8, 9), capped at the top speed
    assert tm.fastest_speed(np.zeros(2), np.array([7.5, 20.0])).tolist() == [7.5, 9.0]


def test_a_report_with_a_stale_fix_says_no_fix() -> None:
    """Fix ages 0.2 s and 0.7 s against a 0.5 s timeout: only drone 0 reports."""
    tm = _telemetry(LinkConfig(latency_s=0.0, jitter_s=0.0, loss=0.0))
    pos = np.array([[10.0, 20.0, 30.0], [1.0, 2.0, 30.0]])
    vel = np.array([[3.0, 4.0, 0.0], [0.1, 0.0, 0.0]])
    k = HZ  # t = 1 s
    tm.downlink_send(k, pos, vel, np.array([0.8, 0.3]), np.ones(2, dtype=bool))
    arrived = tm.downlink_receive(k)
    assert arrived.tolist() == [True, False] and tm.n_no_fix == 1
    obs = tm.observation(1.0, arrived, np.ones(2, dtype=bool), np.zeros(2))
    assert obs.pos_m[0].tolist() == [10.0, 20.0] and obs.speed_mps[0] == 5.0
    assert obs.heading_rad[0] == pytest.approx(math.atan2(4.0, 3.0))
    assert obs.reporting.tolist() == [True, False]


def test_the_relay_carries_the_ground_stations_reports() -> None:
    tm = _telemetry(LinkConfig(latency_s=0.0, jitter_s=0.0, loss=0.0), relay=True)
    tm.rep_pos[:] = [[1.0, 2.0], [3.0, 4.0]]
    alive = np.ones(2, dtype=bool)
    tm.uplink_send(0, Commands(np.zeros(2), np.ones(2), np.full(2, 30.0)), alive, alive)
    views: list = [None, None]
    tm.uplink_receive(0, views)
    assert views[0] == ([0.0, 0.0], [[1.0, 2.0], [3.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]],
                        [True, True])  # fmt: skip
    assert views[1] is views[0]  # one snapshot per tick, shared


def test_bad_command_shapes_are_an_error() -> None:
    tm = _telemetry(LinkConfig())
    alive = np.ones(2, dtype=bool)
    with pytest.raises(ValueError, match="shape"):
        tm.uplink_send(0, Commands(np.zeros(3), np.zeros(3), np.zeros(3)), alive, alive)


# --- faults -----------------------------------------------------------------------------
def test_faults_are_scheduled_by_kind() -> None:
    """A loss at 0.1 s is physics step 24; the dropout and the blackout become timed events."""
    rx = GnssReceiver(gnss_preset(GnssPreset.PERFECT), 2, rng_for(0, Stream.GNSS))
    tm = _telemetry(LinkConfig(latency_s=0.0, jitter_s=0.0, loss=0.0))
    sched = faults.FaultSchedule(
        [LinkBlackout(3.0, 4.0), DroneLoss(1, 0.1), GnssDropout(0, 1.0, 2.0)], 2, HZ, rx, tm
    )
    assert sched.steps == {24: [1]}
    assert sched.next_k(0) == 24 and sched.next_k(24) == faults.NO_FAULT_K
    assert [(e.t_s, e.kind) for e in sched.pending] == [(1.0, "gnss_dropout"),
                                                        (3.0, "link_blackout")]  # fmt: skip
    assert [e.kind for e in sched.due(1.0)] == ["gnss_dropout"] and len(sched.pending) == 1
    assert tm.uplink[0].in_blackout(3 * HZ) and not tm.uplink[0].in_blackout(4 * HZ)


def test_a_fault_naming_a_missing_drone_is_a_clear_error() -> None:
    rx = GnssReceiver(gnss_preset(GnssPreset.PERFECT), 2, rng_for(0, Stream.GNSS))
    tm = _telemetry(LinkConfig())
    with pytest.raises(ScenarioError) as e:
        faults.FaultSchedule([DroneLoss(0, 1.0), GnssDropout(2, 1.0, 2.0)], 2, HZ, rx, tm)
    assert e.value.key == "faults[1].drone"


def test_fault_types_check_their_values() -> None:
    assert DroneLoss(0, 1.0).kind.value == "drone_loss"
    with pytest.raises(ScenarioError) as e:
        GnssDropout(0, 2.0, 1.0)
    assert e.value.key == "to_s"
    with pytest.raises(ScenarioError) as e:
        DroneLoss(-1, 1.0)
    assert e.value.key == "drone"
    with pytest.raises(ScenarioError) as e:
        LinkBlackout(-1.0, 1.0)
    assert e.value.key == "from_s"


# --- spawn ------------------------------------------------------------------------------
SQUARE = BoundarySegments.from_polygon(Polygon([(0, 0), (100, 0), (100, 100), (0, 100)]))


def test_two_drones_in_one_cell_are_moved_apart_across_the_heading() -> None:
    """Heading east (0 rad): 'across' is north, so the second drone moves 5 m north."""
    xy = np.array([[50.0, 50.0], [50.0, 50.0]])
    out = spawn_apart(xy, np.zeros(2), np.ones(2), SQUARE, Obstacles())
    assert out[0].tolist() == [50.0, 50.0]
    np.testing.assert_allclose(out[1], [50.0, 50.0 + SPAWN_SEPARATION_M], atol=1e-12)


def test_a_spawn_point_in_a_disc_moves_radially_out() -> None:
    """Disc r = 10 at (50, 50); a drone 4 m east of the centre, half span 1 m, goes to
    r + 1 + 1 (clearance) = 12 m east."""
    disc = Obstacles(np.array([[50.0, 50.0]]), np.array([10.0]))
    out = spawn_clear(np.array([[54.0, 50.0]]), np.ones(1), disc)
    np.testing.assert_allclose(out, [[62.0, 50.0]], atol=1e-12)


# --- the tick log -----------------------------------------------------------------------
def _sample(t: float, vx: float, alive: bool = True, report_err: float = 1.0) -> TickSample:
    one = np.ones(1)
    return TickSample(
        t=t, alive=np.array([alive]), vel=np.array([[vx, 0.0]]), z=30.0 * one,
        cmd_track=np.zeros(1), cmd_speed=np.array([vx]), wind_est=np.array([[1.0, 0.0]]),
        wind_true=np.array([[0.0, 0.0]]), reporting=np.array([True]),
        report_err=report_err * one,
    )  # fmt: skip


def test_the_tick_log_stacks_named_arrays() -> None:
    log = TickLog.of([_sample(0.0, 0.0), _sample(0.1, 5.0)])
    assert log.t.shape == (2,) and log.vel.shape == (2, 1, 2) and log.alive.dtype == bool
    assert log.cmd_speed[:, 0].tolist() == [0.0, 5.0]


def test_flight_metrics_by_hand() -> None:
    """Wind error |(1, 0) - 0| = 1 m/s over the second half; flying straight along the
    command: zero track error; report errors 1, 2, 3, 4 m: mean 2.5, p95 3.85."""
    samples = [_sample(0.5 * j, 5.0, report_err=float(j)) for j in range(1, 5)]
    m = flight_metrics(TickLog.of(samples), 2.0)
    assert m["wind_estimate_error_mps"] == pytest.approx(1.0)
    # the 2 s spawn transient leaves only the sample at t = 2 s
    assert m["track_error_all_deg"] == 0.0 and m["track_error_all_samples"] == 1
    assert m["report_error_m_mean"] == pytest.approx(2.5)
    assert m["report_error_m_p95"] == pytest.approx(3.85)  # 1 + 0.95 * 3
    assert m["reporting_fraction"] == 1.0
    s = series(TickLog.of(samples))
    assert s["altitude_m_mean"].tolist() == [30.0] * 4


def test_window_stats_count_missed_redirect_windows() -> None:
    """Ticks 0..1 s every 0.1 s; commands arrived at 0.05 s and 0.65 s (physics steps 12
    and 156); 0.3-s windows from 0.0 .. 0.7 s: those starting at 0.1 .. 0.3 s and 0.7 s
    miss (4 of 8); the longest gap between deliveries is 0.6 s."""
    log = TickLog.of([_sample(0.1 * j, 5.0) for j in range(11)])
    miss, windows, gap = window_stats(log, [[12, 156]], 1.0 / HZ, 0.3)
    assert (miss, windows) == (4, 8)
    assert gap == pytest.approx(0.6)
