"""Onboard navigation (sim3d.navigation): fix errors, IMU propagation, baro noise, timeouts.

Real PyBullet: one drone hovering in a world (never stepped), so the truth is known.
"""

from __future__ import annotations

import numpy as np
import pytest

from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.config import GnssConfig, GnssPreset
from chaoswarm.core.rng import Stream, rng_for

pytestmark = pytest.mark.physics

nv = pytest.importorskip("sim3d.navigation")
from sim3d.multirotor import MultirotorSwarm  # noqa: E402
from sim3d.world import World  # noqa: E402


@pytest.fixture()
def swarm():  # type: ignore[no-untyped-def]
    world = World(240)
    af = load_airframe("matrice300")
    yield MultirotorSwarm(world, [af, af], np.array([[0.0, 0.0, 30.0], [10.0, 0.0, 30.0]]))
    world.close()


def test_step_at_is_the_first_physics_step_at_or_after() -> None:
    assert nv.step_at(0.0, 240) == 0
    assert nv.step_at(0.2, 240) == 48  # 0.2 * 240 = 48.000000000000004 is still step 48
    assert nv.step_at(0.201, 240) == 49
    assert nv.step_at(-1.0, 240) == 0


def test_timeout_is_two_and_a_half_fix_periods_but_at_least_half_a_second(swarm) -> None:  # type: ignore[no-untyped-def]
    slow = nv.gnss_params_from_config(GnssConfig(preset=GnssPreset.CONSUMER, rate_hz=1.0))
    fast = nv.gnss_params_from_config(GnssConfig(preset=GnssPreset.CONSUMER, rate_hz=10.0))
    perfect = nv.gnss_params_from_config(GnssConfig(preset=GnssPreset.PERFECT))
    assert nv.Navigation(slow, swarm, 240, 48, 0).timeout_s == pytest.approx(2.5)
    assert nv.Navigation(fast, swarm, 240, 48, 0).timeout_s == pytest.approx(0.5)
    nav = nv.Navigation(perfect, swarm, 240, 48, 0)
    assert nav.timeout_s == 0.5 and nav.every_ap and nav.period_s == pytest.approx(1 / 48)


def test_perfect_receiver_navigates_on_the_truth(swarm) -> None:  # type: ignore[no-untyped-def]
    perfect = GnssConfig(preset=GnssPreset.PERFECT)
    nav = nv.Navigation(nv.gnss_params_from_config(perfect), swarm, 240, 48, 0)
    nav.epoch(0)
    pos, vel = nav.horizontal(0)
    np.testing.assert_array_equal(pos, nav.truth.pos)
    np.testing.assert_array_equal(vel, nav.truth.vel)
    assert nav.next_fix_k == 5  # perfect: the next autopilot step (240 / 48 = 5)


def test_sigma_m_scales_the_preset_to_the_total_sigma() -> None:
    base = nv.gnss_params_from_config(GnssConfig(preset=GnssPreset.CONSUMER))
    p = nv.gnss_params_from_config(GnssConfig(preset=GnssPreset.CONSUMER, sigma_m=3.0))
    assert p.total_sigma_m == pytest.approx(3.0)
    assert p.sigma_m / p.bias_sigma_m == pytest.approx(base.sigma_m / base.bias_sigma_m)
    q = nv.gnss_params_from_config(GnssConfig(preset=GnssPreset.PERFECT, sigma_m=2.0))
    assert q.sigma_m == pytest.approx(1.0) and q.total_sigma_m == pytest.approx(2.0)


def test_batched_baro_noise_is_the_per_step_draws(swarm) -> None:  # type: ignore[no-untyped-def]
    """Two and a half blocks of the batched noise equal one (n,) draw per autopilot step."""
    nav = nv.Navigation(nv.gnss_params_from_config(GnssConfig()), swarm, 240, 48, 7)
    expect = rng_for(7, Stream.GNSS, 1)
    for _ in range(int(2.5 * 48)):
        want = nv.BARO_SIGMA_M * expect.standard_normal(2)
        assert np.array_equal(nav.baro_noise(), want)
