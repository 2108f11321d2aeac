"""People to find and the search-theory metrics (issue #13; docs/sar.md).

The references are hand-derived: the inverse-cube lateral-range curve and its integral W,
the binomial sampling error of a found fraction, Koopman's random-search law 1 − e^(−C)
and the ideal parallel sweep min(C, 1).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.algorithm.territory import Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.plant import Truth
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import (
    DetectionLaw,
    TargetPlacement,
    TargetsConfig,
    scenario_from_dict,
)
from chaoswarm.mission.targets import (
    EDGE_BAND_RADII,
    SearchTally,
    TargetSearch,
    edge_distance_m,
    koopman_coefficient,
    make_target_search,
    place_targets,
    time_to_coverage,
)


def _square(side_m: float, **kw) -> dict:
    """A raw scenario: an open square, matrice300s with 40 m swaths at 12 m/s."""
    raw = {
        "name": "sq",
        "seed": kw.pop("seed", 3),
        "territory": {
            "outer": [[0.0, 0.0], [side_m, 0.0], [side_m, side_m], [0.0, side_m]],
            "cell_size_m": kw.pop("cell_size_m", 5.0),
        },
        "mission": {"duration_s": 60.0, "tick_s": 0.5, "mode": "adaptive"},
        "fleet": [
            {
                "model": "matrice300",
                "count": kw.pop("count", 3),
                "cruise_speed_mps": 12.0,
                "scan_width_m": 40.0,
                "battery_wh": 593.0,
            }
        ],
        "targets": {"count": 2000, "placement": "uniform", "detection": "definite"},
    }
    for sec in ("mission", "targets", "territory"):
        raw[sec].update(kw.pop(sec, {}))
    assert not kw
    return raw


# ---------------------------------------------------------------- helpers and detection laws


def test_time_to_coverage_first_sample_at_or_above_each_level():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    c = np.array([0.0, 0.5, 0.79, 0.9, 0.91])
    assert time_to_coverage(t, c) == {"0.5": 1.0, "0.8": 3.0, "0.9": 3.0, "0.95": None}


def _straight_pass(search: TargetSearch, half_len_m: float, v_mps: float, dt_s: float) -> None:
    """One drone flying the y axis from −half_len to +half_len at v, a scan every dt."""
    for k, y in enumerate(np.arange(-half_len_m, half_len_m + 1e-9, v_mps * dt_s)):
        search.scan(k * dt_s, np.array([[0.0, y]]), np.array([True]))


def test_inverse_cube_lateral_range_curve_integrates_to_the_sweep_width():
    # People at along-track 0 and lateral ranges x on a fine lattice over [−X, X]; one pass.
    w, v, dt = 40.0, 12.0, 0.2
    x_max, half_len = 10 * w, 20 * w
    # a fine lattice where p(x) varies, a coarser one in the far tail (weights dx per person)
    edges = np.concatenate([np.arange(0.0, 2 * w, 0.01), np.arange(2 * w, x_max + 1e-9, 0.1)])
    mid, dx = (edges[1:] + edges[:-1]) / 2, np.diff(edges)
    x, dxs = np.concatenate([-mid, mid]), np.concatenate([dx, dx])
    rng = np.random.default_rng(7)
    search = TargetSearch(
        np.column_stack([x, np.zeros_like(x)]),
        DetectionLaw.EXPONENTIAL,
        np.array([w / 2]),
        koopman_coefficient(np.array([w]), np.array([v])),
        rng.exponential(1.0, x.size),
        dt,
    )
    _straight_pass(search, half_len, v, dt)
    w_hat = float(np.sum(dxs[np.isfinite(search.found_t_s)]))
    # Hand-derived: the hazard of a pass of length 2L at lateral range x is
    # (W²/4πx²)·L/√(x²+L²), so p_L(x) = 1 − exp(−that); its integral over all x is W as L → ∞.
    p_l = lambda x: 1 - np.exp(-(w * w / (4 * math.pi * x * x)) * half_len / np.hypot(x, half_len))
    xf = np.linspace(1e-6, x_max, 400_001)
    expected = 2 * np.trapezoid(p_l(xf), xf)
    pj = p_l(x)
    sd = math.sqrt(np.sum(dxs**2 * pj * (1 - pj)))  # a Bernoulli per person, weight dx
    assert abs(w_hat - expected) <= 4 * sd, (w_hat, expected, sd)
    # The window and the finite pass leave out the far tails, < 2W/(4π·10)·… ≈ 1.6 % of W.
    assert 0.97 * w < expected < w
    assert abs(w_hat - w) <= 0.03 * w + 4 * sd


def test_definite_detection_is_the_footprint():
    r, v, dt = 20.0, 12.0, 0.1
    x = np.array([-20.5, -19.5, 0.0, 10.0, 19.5, 20.5, 35.0])
    search = TargetSearch(
        np.column_stack([x, np.zeros_like(x)]),
        DetectionLaw.DEFINITE,
        np.array([r]),
        np.zeros(1),
        np.ones(x.size),
        dt,
    )
    _straight_pass(search, 100.0, v, dt)
    assert np.isfinite(search.found_t_s).tolist() == [False, True, True, True, True, False, False]
    # found at the first scan within r: y = −100 + 1.2 k reaches −√(r² − x²)
    k0 = math.ceil((100.0 - 20.0) / 1.2 - 1e-9)
    assert search.found_t_s[2] == pytest.approx(k0 * dt)


def test_inactive_drones_neither_detect_nor_sweep():
    tally = SearchTally(
        3,
        np.array([20.0, 20.0]),
        1.0e4,
        TargetSearch(
            np.array([[0.0, 0.0]]),
            DetectionLaw.DEFINITE,
            np.array([20.0, 20.0]),
            np.zeros(2),
            np.ones(1),
            1.0,
        ),
    )
    act = np.array([False, True])
    for k in range(4):
        pos = np.array([[0.0, 10.0 * k, 30.0], [500.0, 10.0 * k, 30.0]])
        step = np.full(2, 10.0 if k else 0.0)  # the track's distance since the last tick
        tally.record(k, float(k), Truth(pos, np.zeros((2, 3)), act), step)
    # only drone 1 sweeps: 3 steps of 10 m × 40 m over 10⁴ m²; it never comes near the person
    assert tally.coverage_factor == pytest.approx(3 * 10 * 40 / 1.0e4)
    assert tally.pod is not None and tally.pod.tolist() == [0.0, 0.0, 0.0, 0.0]


# ---------------------------------------------------------------- placement


def _obstructed() -> Territory:
    return Territory(
        [(0.0, 0.0), (400.0, 0.0), (400.0, 300.0), (0.0, 300.0)],
        [[(300.0, 200.0), (350.0, 200.0), (350.0, 250.0), (300.0, 250.0)]],
        Obstacles(np.array([[120.0, 120.0], [250.0, 80.0]]), np.array([40.0, 25.0])),
    )


@pytest.mark.parametrize("placement", list(TargetPlacement))
def test_targets_lie_in_the_free_area(placement):
    t = _obstructed()
    cfg = TargetsConfig(count=3000, placement=placement)
    xy = place_targets(cfg, t, 40.0, np.random.default_rng(1))
    assert xy.shape == (3000, 2)
    assert t.free_xy(xy[:, 0], xy[:, 1]).all()
    if placement is TargetPlacement.EDGES:
        assert edge_distance_m(t, xy).max() <= 40.0
        # and they fill the band: some lie deep in it, some along the obstacles and the hole
        assert edge_distance_m(t, xy).min() < 1.0
        d_ob = np.hypot(xy[:, 0] - 120.0, xy[:, 1] - 120.0) - 40.0
        assert np.count_nonzero(d_ob <= 40.0) > 100
    if placement is TargetPlacement.UNIFORM:
        # a uniform draw reaches the middle of the free area, far from every edge
        assert edge_distance_m(t, xy).max() > 50.0
    # occupied 20 m cells: uniform fills nearly all ~290 touched by the free area; 3 clusters of
    # σ = 0.05·√|Ω| = 17 m keep 99 % of their people within 3σ: 3·π·(52 m)²/(20 m)² ≈ 64 cells
    cells = len({(int(x // 20), int(y // 20)) for x, y in xy})
    if placement is TargetPlacement.CLUSTERS:
        assert cells < 100, cells
    elif placement is TargetPlacement.UNIFORM:
        assert cells > 200, cells


def test_edge_distance_hand_values():
    t = _obstructed()
    pts = np.array([[10.0, 150.0], [170.0, 120.0], [200.0, 295.0], [325.0, 190.0]])
    # to the left edge 10; to the disc (120, 120, r 40): 50 − 40; to the top 5; to the hole 10
    assert edge_distance_m(t, pts) == pytest.approx([10.0, 10.0, 5.0, 10.0])


def test_same_seed_same_people_and_detections_every_mode_the_same_people():
    sc = scenario_from_dict(_square(300.0, mission={"duration_s": 30.0}))
    a = make_target_search(prepare(sc, 5), 5)
    b = make_target_search(prepare(sc, 5), 5)
    c = make_target_search(prepare(sc, 6), 6)
    assert a is not None and b is not None and c is not None
    assert np.array_equal(a.xy_m, b.xy_m) and np.array_equal(a.threshold, b.threshold)
    assert not np.array_equal(a.xy_m, c.xy_m)
    r1 = run_mission(sc, mode="random", seed=5)
    r2 = run_mission(sc, mode="random", seed=5)
    assert r1.series["pod"].tolist() == r2.series["pod"].tolist()
    assert {k: r1.extra[k] for k in r1.extra} == {k: r2.extra[k] for k in r2.extra}


def test_targets_table_round_trips_through_the_scenario_json():
    raw = _square(300.0, targets={"placement": "clusters", "detection": "exponential",
                                  "sweep_width_m": 55.0})  # fmt: skip
    sc = scenario_from_dict(raw)
    assert sc.targets == TargetsConfig(
        2000, TargetPlacement.CLUSTERS, DetectionLaw.EXPONENTIAL, 55.0
    )
    assert scenario_from_dict(sc.to_json()) == sc
    assert sc.fingerprint() != scenario_from_dict({**raw, "targets": {"count": 0}}).fingerprint()


@pytest.mark.parametrize("law", list(DetectionLaw))
def test_detection_in_chunks_and_windows_equals_every_pair(monkeypatch, law):
    import chaoswarm.mission.targets as tg

    def run():
        rng = np.random.default_rng(3)
        xy = rng.uniform(-100, 100, (500, 2))
        s = TargetSearch(xy, law, np.array([20.0, 25.0, 15.0]),
                         koopman_coefficient(np.full(3, 40.0), np.full(3, 12.0)),
                         rng.exponential(1.0, 500), 0.5)  # fmt: skip
        for k in range(40):
            pos = np.column_stack([np.full(3, -100.0 + 5 * k), [-30.0, 0.0, 30.0]])
            s.scan(0.5 * k, pos + rng.normal(0, 10, (3, 2)), np.array([True, k < 20, True]))
        return s.found_t_s

    once = run()
    monkeypatch.setattr(tg, "_PAIRS_PER_CHUNK", 7)
    # every pair, no x-window: the brute-force reference
    monkeypatch.setattr(TargetSearch, "_near", lambda self, p, act: self._left)
    assert np.array_equal(run(), once, equal_nan=True)
    assert 50 < np.count_nonzero(np.isfinite(once)) < 500


def test_no_targets_no_target_keys_and_same_fingerprint():
    raw = _square(300.0)
    del raw["targets"]
    sc = scenario_from_dict(raw)
    assert "targets" not in sc.to_json()
    zero = scenario_from_dict({**raw, "targets": {"count": 0}})
    assert zero.fingerprint() == sc.fingerprint()
    r = run_mission(sc, mode="lawnmower")
    assert "targets_total" not in r.extra and "pod" not in r.series
    assert set(r.extra["time_to_coverage_s"]) == {"0.5", "0.8", "0.9", "0.95"}
    assert r.extra["coverage_factor"] > 0


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"count": -1}, "targets.count"),
        ({"count": 10, "placement": "corners"}, "targets.placement"),
        ({"count": 10, "detection": "maybe"}, "targets.detection"),
        ({"count": 10, "detection": "exponential", "sweep_width_m": 0.0}, "targets.sweep_width_m"),
        ({"count": 10, "sweep_width_m": 30.0}, "targets.sweep_width_m"),  # definite has none
        ({"count": 10, "colour": "red"}, "targets.colour"),
    ],
)
def test_bad_targets_table_is_rejected(table, key):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_square(300.0, targets=table))
    assert e.value.key == key


def test_bad_targets_key_exits_2_with_one_line(tmp_path: Path, capsys) -> None:
    from chaoswarm.app.cli import main

    text = """
name = "t"
[territory]
outer = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]
[mission]
duration_s = 2.0
[[fleet]]
model = "matrice300"
count = 2
cruise_speed_mps = 12.0
scan_width_m = 40.0
battery_wh = 593.0
[targets]
count = 5
placement = "corners"
"""
    path = tmp_path / "s.toml"
    path.write_text(text)
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--json"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert str(path) in lines[0] and "targets.placement" in lines[0] and "edges" in lines[0]
    assert not out.exists()


# ---------------------------------------------------------------- consistency with coverage


@pytest.mark.parametrize("mode", ["adaptive", "lawnmower", "random"])
def test_found_fraction_matches_true_coverage(mode):
    # Given the swept region S, each of N uniform people is found with probability |S|/|Ω|:
    # the found fraction is Binomial(N, φ)/N, σ = √(φ(1 − φ)/N); 4σ, plus the grid's
    # cell-centre discretisation of S (2.5 m cells against a 20 m radius: < 1 point).
    n = 4000
    sc = scenario_from_dict(
        _square(300.0, cell_size_m=2.5, targets={"count": n}, mission={"duration_s": 40.0})
    )
    r = run_mission(sc, mode=mode, seed=2)
    phi = r.coverage  # the grid plant reports the truth: claimed coverage is true coverage
    found = r.extra["targets_found"] / r.extra["targets_total"]
    assert 0.2 < phi < 0.9  # a mid-mission fraction, where a mismatch would show
    sigma = math.sqrt(phi * (1 - phi) / n)
    assert abs(found - phi) <= 4 * sigma + 0.01, (found, phi, sigma)
    assert r.series["pod"][-1] == pytest.approx(found)
    t_found = r.extra["mean_time_to_detection_s"]
    assert 0.0 <= r.extra["time_to_first_detection_s"] <= t_found <= 40.0


class _MisreportingPlant:
    """A grid plant whose reports are 150 m east of the truth (the swarm believes it elsewhere)."""

    observes_truth = False
    nav_sigma_m = 0.0

    def __init__(self, inner) -> None:
        self._inner = inner

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def _shift(self, obs):
        return dataclasses.replace(obs, pos_m=obs.pos_m + np.array([150.0, 0.0]))

    def observe(self):
        return self._shift(self._inner.observe())

    def step(self, commands, dt_s):
        return self._shift(self._inner.step(commands, dt_s))


def test_people_are_found_where_the_drones_truly_are():
    from chaoswarm.plants.grid import GridPlant

    n = 4000
    sc = scenario_from_dict(
        _square(300.0, cell_size_m=2.5, targets={"count": n}, mission={"duration_s": 40.0})
    )
    r = run_mission(
        sc,
        mode="lawnmower",
        seed=2,
        plant_factory=lambda s: _MisreportingPlant(GridPlant.from_spec(s)),
    )
    true_phi, claimed = r.extra["true_coverage"], r.extra["claimed_coverage"]
    found = r.extra["targets_found"] / n
    sigma = math.sqrt(true_phi * (1 - true_phi) / n)
    assert abs(found - true_phi) <= 4 * sigma + 0.01
    assert abs(claimed - true_phi) > 0.05  # the claim differs, and the people follow the truth
    assert r.extra["time_to_coverage_s"] == time_to_coverage(r.time_s, r.series["true_coverage"])


# ---------------------------------------------------------------- search-theory anchors


def _c_pod(mode: str, side_m: float, n_people: int, duration_s: float, seed: int, **kw):
    sc = scenario_from_dict(
        _square(
            side_m,
            count=kw.pop("count", 3),
            cell_size_m=10.0,
            targets={"count": n_people},
            mission={"duration_s": duration_s, "mode": mode, **kw},
        )
    )
    r = run_mission(sc, seed=seed)
    return r.series["coverage_factor"], r.series["pod"]


def test_lawnmower_follows_the_ideal_parallel_sweep():
    # One drone on a 1 km square, from a corner: 25 lanes 1 km long, 40 m turns between them
    # (3.8 % of the track, counted in C but sweeping nothing new). 5 points, plus 3σ of the
    # binomial sampling of n people, σ = √(p(1 − p)/n) ≤ 0.35 points.
    n = 20_000
    c, pod = _c_pod("lawnmower", 1000.0, n, 2200.0, 0, count=1, start_m=[25.0, 25.0])
    assert c[-1] > 1.0 and pod[-1] > 0.95
    ideal = np.minimum(c, 1.0)
    gap = np.abs(pod - ideal)
    sigma = np.sqrt(ideal * (1 - ideal) / n)
    assert np.all(gap <= 0.05 + 3 * sigma), (gap.max(), c[np.argmax(gap)])


RANDOM_SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def random_runs():
    return [_c_pod("random", 400.0, 3000, 300.0, s) for s in RANDOM_SEEDS]


def test_random_walk_never_beats_random_search(random_runs):
    # Koopman's law assumes track pieces scattered independently; a walk re-sweeps its own
    # track at every turn, so it can lag 1 − e^(−C) but not lead it beyond sampling (3σ)
    # and the three launch discs 3πr²/|Ω| (found at t = 0, before any distance enters C).
    launch = 3 * math.pi * 20.0**2 / 400.0**2
    for c, pod in random_runs:
        koop = 1 - np.exp(-c)
        sigma = np.sqrt(np.maximum(koop * (1 - koop), 1e-4) / 3000)
        assert np.all(pod <= koop + launch + 3 * sigma)


@pytest.mark.xfail(
    strict=True,
    reason="measured (docs/sar.md): the random walk (5 s legs of 60 m = 1.5 swaths, three "
    "drones launched 20 m apart) lags 1 − e^(−C) by 17-43 points; at C = 1 its POD is "
    "29-42 % against 63 %: it re-sweeps its own track and is no random search (even a "
    "billiard with random bounces stays 7-11 points under the curve; docs/sar.md)",
)
def test_random_walk_near_random_search(random_runs):
    # The fair tolerance: the lawnmower's 5 points, plus 3σ sampling of 3000 people.
    for c, pod in random_runs:
        koop = 1 - np.exp(-c)
        assert np.abs(pod - koop).max() <= 0.05 + 3 * math.sqrt(0.25 / 3000) + 3 * math.pi * 0.0025


def test_random_billiard_follows_random_search():
    # Koopman's law, 1 − e^(−C), for the searcher that can fly it: `random_search` (a random
    # heading kept until the free area ends ahead). 1 km square (25 swaths across), 3 drones,
    # C → 2. The lawnmower's 5 points, plus 3σ sampling of 5000 people (2.1 points) and the
    # three launch discs found at t = 0 (3π 20² / 1 km², 0.4 points); measured 2.1-6.4.
    tol = 0.05 + 3 * math.sqrt(0.25 / 5000) + 3 * math.pi * 20.0**2 / 1000.0**2
    for seed in RANDOM_SEEDS:
        c, pod = _c_pod("random_search", 1000.0, 5000, 1400.0, seed, tick_s=0.5)
        assert c[-1] > 1.9
        assert np.abs(pod - (1 - np.exp(-c))).max() <= tol


def test_edges_band_is_two_scan_radii():
    sc = scenario_from_dict(_square(300.0, targets={"count": 500, "placement": "edges"}))
    setup = prepare(sc, 4)
    ts = make_target_search(setup, 4)
    assert ts is not None
    band = EDGE_BAND_RADII * float(setup.fleet.scan_radius_m.max())
    assert band == 40.0
    assert edge_distance_m(setup.territory, ts.xy_m).max() <= band


@pytest.mark.physics
def test_physics_plant_finds_people_from_the_true_positions():
    # The SITL plant with consumer GNSS: the loop keeps a truth grid apart from the claimed one,
    # and the people follow the truth. 8 s of flight; 3 000 uniform people; 4σ binomial + 1 pt.
    from chaoswarm.mission.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    sc = load_scenario(
        root / "scenarios" / "ci" / "ci_physics_calm.toml",
        {"mission.duration_s": 8.0, "targets.count": 3000, "gnss.preset": "consumer"},
    )
    r = run_mission(sc)
    true_phi = r.extra["true_coverage"]
    found = r.extra["targets_found"] / 3000
    sigma = math.sqrt(true_phi * (1 - true_phi) / 3000)
    assert abs(found - true_phi) <= 4 * sigma + 0.01, (found, true_phi)
    assert r.extra["coverage_factor"] > 0 and len(r.series["pod"]) == len(r.time_s)
    assert r.extra["time_to_coverage_s"] == time_to_coverage(r.time_s, r.series["true_coverage"])
