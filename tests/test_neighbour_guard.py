"""The onboard neighbour guard: drone-drone collision prevention on relayed telemetry.

Real PyBullet, two Matrice-class drones flown by direct commands (no engine), 8-10 s each:
head-on at 12 m/s from 80 m they collide without the guard and stop short with it (perfect
GNSS and an ideal link; consumer GNSS and a 0.1 s lossy link); flying parallel 30 m apart
the guard never acts and the flight is bit-identical to the flight without it. Plus the
scenario key: off by default, wired through ``from_spec``, a bad value is one clear line.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from chaoswarm.app.cli import main
from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.plant import Commands
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.scenario import load_scenario, scenario_from_dict

pytestmark = pytest.mark.physics

sp = pytest.importorskip("sim3d.plant")

SQUARE = [[0.0, 0.0], [530.0, 0.0], [530.0, 400.0], [0.0, 400.0]]
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
IDEAL: dict[str, Any] = {"gnss": "perfect", "link": {}}
CONSUMER: dict[str, Any] = {
    "gnss": "consumer",
    "link": {"latency_s": 0.1, "jitter_s": 0.02, "loss": 0.05},
}


def _raw(env: dict[str, Any], guard: bool | None = None) -> dict[str, Any]:
    raw: dict[str, Any] = {
        "name": "neighbour_guard",
        "seed": 3,
        "territory": {"outer": SQUARE, "cell_size_m": 10.0},
        "mission": {"duration_s": 10.0, "plant": "physics", "mode": "adaptive"},
        "fleet": [
            {
                "model": "matrice300",
                "count": 2,
                "cruise_speed_mps": 12.0,
                "scan_width_m": 40.0,
                "battery_wh": 593.0,
            }
        ],
        "physics": {
            "physics_hz": 240,
            "autopilot_hz": 48,
            "altitude_m": 30.0,
            "model_mismatch": 0.0,
        },
        "gnss": {"preset": env["gnss"]},
        "link": env["link"],
    }
    if guard is not None:
        raw["autopilot"] = {"neighbour_guard": guard}
    return raw


def _fly(
    env: dict[str, Any],
    start_xy: list[list[float]],
    heading_rad: list[float],
    guard: bool,
    s: float,
) -> tuple[float, dict[str, float], list[Any], np.ndarray]:
    """Fly both drones at 12 m/s on fixed headings; (min true distance, metrics, events, path)."""
    setup = prepare(scenario_from_dict(_raw(env)))
    setup = dataclasses.replace(
        setup,
        start_pos_m=np.array(start_xy, dtype=np.float64),
        start_heading_rad=np.array(heading_rad, dtype=np.float64),
    )
    plant = sp.PhysicsPlant(setup.plant_spec(), neighbour_guard=guard)
    cmd = Commands(np.array(heading_rad), np.full(2, 12.0), np.full(2, 30.0))
    d_min, path = math.inf, []
    try:
        for _ in range(round(s / 0.1)):
            plant.step(cmd, 0.1)
            pos = plant.truth().pos_m
            path.append(pos.copy())
            d_min = min(d_min, float(np.hypot(*(pos[0, :2] - pos[1, :2]))))
        return d_min, plant.extra_metrics(), plant.drain_events(), np.array(path)
    finally:
        plant.close()


@pytest.mark.parametrize("env", [IDEAL, CONSUMER], ids=["ideal", "consumer_gnss_lossy_link"])
def test_head_on_pair_collides_without_the_guard_and_not_with_it(env: dict[str, Any]) -> None:
    """80 m apart on one line, commanded at each other at 12 m/s (closing 24 m/s)."""
    start, hdg = [[200.0, 200.0], [280.0, 200.0]], [0.0, math.pi]
    _, m_off, ev_off, _ = _fly(env, start, hdg, guard=False, s=10.0)
    assert m_off["crashes"] == 2 and m_off["neighbour_guard_steps"] == 0
    assert {e.detail["reason"] for e in ev_off if e.kind == "crash"} == {"collision"}
    d_on, m_on, ev_on, _ = _fly(env, start, hdg, guard=True, s=10.0)
    assert m_on["crashes"] == 0 and not [e for e in ev_on if e.kind == "crash"]
    assert m_on["neighbour_guard_steps"] > 0
    # The disc the guard keeps: two half spans + the margin (+ 3√2 σ of the nav error,
    # 0 with perfect GNSS); the pair stops short of it (a metre of tolerance).
    af = load_airframe("matrice300")
    half_span = float(np.linalg.norm(af.rotor_pos_m, axis=1).max()) + af.rotor_radius_m
    assert d_on > 2 * half_span + sp.NEIGHBOUR_MARGIN_M - 1.0


@pytest.mark.parametrize("env", [IDEAL, CONSUMER], ids=["ideal", "consumer_gnss_lossy_link"])
def test_parallel_neighbour_30_m_away_is_not_slowed(env: dict[str, Any]) -> None:
    """Side by side 30 m apart, both east at 12 m/s: the guard never acts (no false
    positive), so the flight is bit-identical to the unguarded one and at full speed."""
    start, hdg = [[100.0, 180.0], [100.0, 210.0]], [0.0, 0.0]
    _, m_off, _, path_off = _fly(env, start, hdg, guard=False, s=8.0)
    d_on, m_on, _, path_on = _fly(env, start, hdg, guard=True, s=8.0)
    assert m_on["neighbour_guard_steps"] == 0 and m_on["crashes"] == m_off["crashes"] == 0
    assert np.array_equal(path_on, path_off)
    v_end = np.hypot(*(path_on[-1, :, :2] - path_on[-11, :, :2]).T) / 1.0  # last second, m/s
    assert np.all(v_end > 11.0)
    assert d_on > 29.0


def test_the_key_is_on_by_default_and_reaches_the_plant() -> None:
    sc = load_scenario(SCENARIOS / "sitl_calm.toml")
    assert sc.autopilot.neighbour_guard is True
    off = scenario_from_dict(_raw(IDEAL, guard=False))
    assert off.autopilot.neighbour_guard is False
    for scenario, want in ((sc, True), (off, False)):
        plant = sp.PhysicsPlant.from_spec(prepare(scenario).plant_spec())
        try:
            assert plant.neighbour_guard is want
        finally:
            plant.close()


def test_bad_neighbour_guard_value_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario(SCENARIOS / "sitl_calm.toml", {"autopilot.neighbour_guard": "yes"})
    assert e.value.key == "autopilot.neighbour_guard"
    msg = str(e.value)
    assert "\n" not in msg and "autopilot.neighbour_guard" in msg and "true or false" in msg
    text = (
        (SCENARIOS / "sitl_calm.toml")
        .read_text()
        .replace("crab_compensation = true", "crab_compensation = true\nneighbour_guard = 1")
    )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--json"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "autopilot.neighbour_guard" in lines[0] and str(path) in lines[0]
    assert not out.exists()
