"""GNSS receiver: noise and bias statistics, update rate, lag, dropouts, presets."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

import sim3d.gnss as gnss_mod
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.rng import Stream, rng_for
from sim3d.gnss import CEP_PER_SIGMA, GnssFix, GnssParams, GnssReceiver, TruthHistory, preset

STEP_S = 0.01  # the loop pushing truth, 100 Hz


def test_doctests() -> None:
    assert doctest.testmod(gnss_mod).failed == 0


def _run(
    params: GnssParams,
    n: int,
    duration_s: float,
    seed: int = 0,
    pos_fn=None,
    step_s: float = STEP_S,
    setup=None,
) -> list[GnssFix]:
    """Push a trajectory every step and measure every step; returns every GnssFix."""
    rx = GnssReceiver(params, n, rng_for(seed, Stream.GNSS))
    if setup is not None:
        setup(rx)
    out = []
    for k in range(round(duration_s / step_s) + 1):
        t = k * step_s
        pos, vel = pos_fn(t) if pos_fn is not None else (np.zeros((n, 3)), np.zeros((n, 3)))
        rx.push_truth(t, pos, vel)
        out.append(rx.measure(t))
    return out


def _new_fixes(fixes: list[GnssFix]) -> tuple[np.ndarray, np.ndarray]:
    """Stack the rows that are fresh: (pos (m, n, 3), vel) for the calls where every drone got one."""
    fresh = [f for f in fixes if f.new.all()]
    return np.stack([f.pos_m for f in fresh]), np.stack([f.vel_mps for f in fresh])


def _white_only(**kw) -> GnssParams:
    base = dict(
        rate_hz=10.0,
        lag_s=0.0,
        sigma_m=2.0,
        sigma_v_m=3.0,
        bias_sigma_m=0.0,
        bias_sigma_v_m=0.0,
        bias_tau_s=60.0,
        vel_sigma_mps=0.2,
        vel_sigma_v_mps=0.3,
    )
    base.update(kw)
    return GnssParams(**base)


def test_white_noise_sigma() -> None:
    pos, vel = _new_fixes(_run(_white_only(), n=200, duration_s=10.0))  # 101 x 200 fixes
    np.testing.assert_allclose(pos.std(axis=(0, 1)), [2.0, 2.0, 3.0], rtol=0.05)
    np.testing.assert_allclose(pos.mean(axis=(0, 1)), 0.0, atol=0.05)
    np.testing.assert_allclose(vel.std(axis=(0, 1)), [0.2, 0.2, 0.3], rtol=0.05)
    # White: consecutive fixes uncorrelated.
    x = pos[:, :, 0]
    assert abs((x[1:] * x[:-1]).mean() / (x**2).mean()) < 0.03


def test_bias_is_gauss_markov() -> None:
    tau_s = 1.0
    params = _white_only(
        sigma_m=0.0, sigma_v_m=0.0, bias_sigma_m=1.5, bias_sigma_v_m=1.5, bias_tau_s=tau_s
    )
    pos, _ = _new_fixes(_run(params, n=200, duration_s=20.0))  # fixes every 0.1 s
    b = pos.reshape(pos.shape[0], -1)  # (201, 600): every drone-axis is one bias series
    np.testing.assert_allclose(b.std(), 1.5, rtol=0.05)
    for lag in (1, 5, 10):  # Δt = 0.1, 0.5, 1.0 s
        rho = (b[lag:] * b[:-lag]).mean() / (b**2).mean()
        assert rho == pytest.approx(math.exp(-lag * 0.1 / tau_s), abs=0.03)


def test_fix_times_follow_the_rate() -> None:
    fixes = _run(preset("consumer"), n=2, duration_s=2.0)  # 5 Hz, measured at 100 Hz
    times = [f.t_s for f in fixes if f.new.all()]
    np.testing.assert_allclose(times, np.arange(0.0, 2.0 + 1e-9, 0.2), atol=1e-12)
    # Between fixes the last one is held, valid but not new.
    held = [f for f in fixes if not f.new.any()]
    assert all(f.valid.all() for f in held)
    assert np.array_equal(fixes[5].pos_m, fixes[0].pos_m)


def test_lag_reports_the_past_of_a_ramp() -> None:
    # x = 2 t, exact truth, 150 ms lag: the fix at t = 1.0 s reports x = 1.7 m.
    params = preset("perfect", rate_hz=5.0, lag_s=0.15)

    def ramp(t: float):
        return np.array([[2.0 * t, 0.0, 30.0]]), np.array([[2.0, 0.0, 0.0]])

    fixes = _run(params, n=1, duration_s=1.05, pos_fn=ramp)
    f = fixes[100]
    assert f.t_s == pytest.approx(1.0) and f.new[0]
    assert f.pos_m[0, 0] == pytest.approx(1.7, abs=1e-9)
    assert f.epoch_s[0] == pytest.approx(0.85)
    assert f.vel_mps[0, 0] == pytest.approx(2.0)
    # Held until the next epoch: at t = 1.04 it still says 1.7.
    assert fixes[104].pos_m[0, 0] == pytest.approx(1.7, abs=1e-9) and not fixes[104].new[0]


def test_lag_interpolates_between_pushes() -> None:
    rx = GnssReceiver(preset("perfect", lag_s=0.25), 1, rng_for(0, Stream.GNSS))
    for t in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5):
        rx.push_truth(t, [[10.0 * t, 0.0, 0.0]], [[10.0, 0.0, 0.0]])
    assert rx.measure(0.5).pos_m[0, 0] == pytest.approx(2.5)


def test_perfect_is_truth_at_every_call() -> None:
    rng = np.random.default_rng(5)
    traj = rng.normal(size=(50, 4, 3))

    def pos_fn(t: float):
        k = round(t / STEP_S)
        return traj[k], traj[k] * 0.5

    fixes = _run(preset("perfect"), n=4, duration_s=0.49, pos_fn=pos_fn)
    for k, f in enumerate(fixes):
        assert f.new.all() and f.valid.all()
        assert np.array_equal(f.pos_m, traj[k])
        assert np.array_equal(f.vel_mps, traj[k] * 0.5)


def test_random_dropouts_flagged_invalid() -> None:
    params = _white_only(dropout_prob=0.3)
    fixes = _run(params, n=100, duration_s=10.0)
    epochs = [f for f in fixes[::10]]  # one call per 10 Hz epoch
    lost = np.stack([~f.valid for f in epochs])
    assert lost.mean() == pytest.approx(0.3, abs=0.02)
    for f in epochs:
        assert np.isnan(f.pos_m[~f.valid]).all() and not f.new[~f.valid].any()
        assert np.isfinite(f.pos_m[f.valid]).all()


def test_scheduled_dropout_window() -> None:
    fixes = _run(
        preset("consumer"),
        n=3,
        duration_s=3.0,
        setup=lambda rx: rx.set_dropout(1, 1.0, 2.0),
    )
    for f in fixes:
        in_window = 1.0 <= f.t_s < 2.0
        assert f.valid[1] == (not in_window)
        assert f.valid[0] and f.valid[2]
    # The window does not shift anyone's errors: same seed without it, same fixes elsewhere.
    ref = _run(preset("consumer"), n=3, duration_s=3.0)
    for f, g in zip(fixes, ref, strict=True):
        assert np.array_equal(f.pos_m[[0, 2]], g.pos_m[[0, 2]])
        if f.valid[1]:
            assert np.array_equal(f.pos_m[1], g.pos_m[1])


def test_same_seed_same_fixes() -> None:
    a = _run(preset("consumer"), n=3, duration_s=1.0, seed=4)
    b = _run(preset("consumer"), n=3, duration_s=1.0, seed=4)
    c = _run(preset("consumer"), n=3, duration_s=1.0, seed=5)
    assert [f.to_json() for f in a] == [f.to_json() for f in b]
    assert not np.array_equal(a[-1].pos_m, c[-1].pos_m)


def test_first_measure_before_any_fix_and_before_truth() -> None:
    rx = GnssReceiver(preset("consumer"), 2, rng_for(0, Stream.GNSS))
    with pytest.raises(RuntimeError):
        rx.measure(0.0)
    rx.push_truth(0.1, np.zeros((2, 3)), np.zeros((2, 3)))
    f = rx.measure(0.1)  # epoch 0 at t = 0 is due at the first call
    assert f.new.all()
    g = rx.measure(0.15)
    assert not g.new.any() and g.valid.all()


def test_push_truth_rejects_time_reversal_and_bad_shapes() -> None:
    rx = GnssReceiver(preset("rtk"), 2, rng_for(0, Stream.GNSS))
    rx.push_truth(1.0, np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        rx.push_truth(0.5, np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        rx.push_truth(2.0, np.zeros((3, 3)), np.zeros((3, 3)))


# ---------------------------------------------------------------- presets


def test_consumer_preset_matches_its_cep() -> None:
    p = preset("consumer")
    assert abs(CEP_PER_SIGMA - 1.1774) < 1e-4
    assert p.total_sigma_m == pytest.approx(2.5 / 1.1774, rel=1e-4)  # 2.12 m per axis
    assert p.cep_m == pytest.approx(2.5)
    assert p.rate_hz == 5.0 and p.lag_s == 0.15
    assert p.total_sigma_v_m == pytest.approx(1.5 * p.total_sigma_m)


def test_consumer_total_error_over_a_run() -> None:
    # Many drones, one long-ish run: the per-axis error std is the stated total σ.
    pos, _ = _new_fixes(_run(preset("consumer"), n=1000, duration_s=2.0))
    np.testing.assert_allclose(pos[:, :, :2].std(), preset("consumer").total_sigma_m, rtol=0.05)
    radial = np.hypot(pos[:, :, 0], pos[:, :, 1])
    assert np.median(radial) == pytest.approx(2.5, rel=0.08)  # the CEP


def test_rtk_preset_is_centimetre_level() -> None:
    assert preset("rtk").total_sigma_m == pytest.approx(0.02)


def test_overrides() -> None:
    p = preset("consumer", sigma_m=1.0, rate_hz=10.0, lag_s=0.2, bias_tau_s=30.0)
    base = preset("consumer")
    assert (p.sigma_m, p.rate_hz, p.lag_s, p.bias_tau_s) == (1.0, 10.0, 0.2, 30.0)
    assert p.sigma_v_m == pytest.approx(base.sigma_v_m / base.sigma_m)  # ratio kept
    assert preset("consumer", sigma_m=1.0, sigma_v_m=7.0).sigma_v_m == 7.0


@pytest.mark.parametrize(
    ("name", "kw", "key"),
    [
        ("galileo", {}, "gnss.preset"),
        ("consumer", {"sigma": 1.0}, "gnss.sigma"),
        ("consumer", {"sigma_m": -1.0}, "gnss.sigma_m"),
        ("consumer", {"rate_hz": 0.0}, "gnss.rate_hz"),
        ("consumer", {"bias_tau_s": 0.0}, "gnss.bias_tau_s"),
        ("consumer", {"dropout_prob": 1.5}, "gnss.dropout_prob"),
    ],
)
def test_bad_presets_and_overrides(name: str, kw: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as e:
        preset(name, **kw)
    assert e.value.key == key


def test_bad_dropout_window() -> None:
    rx = GnssReceiver(preset("consumer"), 2, rng_for(0, Stream.GNSS))
    with pytest.raises(ScenarioError) as e:
        rx.set_dropout(2, 0.0, 1.0)
    assert e.value.key == "gnss.dropout.drone"
    with pytest.raises(ScenarioError):
        rx.set_dropout(0, 2.0, 1.0)


def test_params_to_json() -> None:
    assert preset("perfect").to_json()["rate_hz"] is None
    assert preset("perfect").to_json()["bias_tau_s"] is None  # inf is not JSON
    assert preset("consumer").to_json()["rate_hz"] == 5.0


def test_truth_history_interpolates_holds_and_forgets() -> None:
    """Linear between pushes, held beyond both ends, older than keep_s dropped (2 kept)."""
    h = TruthHistory(keep_s=1.0)
    for t in (0.0, 1.0, 2.0):
        h.push(t, np.full((2, 3), 10.0 * t), np.full((2, 3), -t))
    assert list(h.t) == [1.0, 2.0]  # t = 0 is more than 1 s behind the newest
    pos, vel = h.at(1.25)
    np.testing.assert_allclose(pos, 12.5)
    np.testing.assert_allclose(vel, -1.25)
    assert h.at(0.5)[0][0, 0] == 10.0 and h.at(9.0)[0][0, 0] == 20.0
