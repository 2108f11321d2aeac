"""Grid against physics: same trials and territories on both plants, side by side."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from chaoswarm.app.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.physics
def test_compare_same_trials_on_both_plants(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen = tmp_path / "c.toml"
    scen.write_text(
        (ROOT / "scenarios" / "sitl_wind.toml")
        .read_text()
        .replace("duration_s = 60.0", "duration_s = 6.0")
    )
    out = tmp_path / "cmp"
    assert (
        main(["compare", str(scen), "--trials", "2", "--jobs", "1", "--out", str(out), "--json"])
        == 0
    )
    js = json.loads(capsys.readouterr().out)
    assert set(js) >= {"grid", "physics", "delta"}
    for plant in ("grid", "physics"):
        for mode in ("adaptive", "fixed"):
            assert 0 < js[plant][mode]["coverage_mean"] <= 1
    for mode in ("adaptive", "fixed"):
        d = js["delta"][mode]["coverage"]
        assert d["delta"] == pytest.approx(d["physics_mean"] - d["grid_mean"])
        assert 0 <= d["p"] <= 1 and 0 <= d["a12"] <= 1
    # Same trial → same seed and territory draw on both plants.
    g = (out / "grid" / "trials.csv").read_text().splitlines()
    p = (out / "physics" / "trials.csv").read_text().splitlines()
    hg, hp = g[0].split(","), p[0].split(",")
    for rg, rp in zip(g[1:], p[1:], strict=True):
        a, b = (
            dict(zip(hg, rg.split(","), strict=False)),
            dict(zip(hp, rp.split(","), strict=False)),
        )
        assert (a["trial"], a["mode"], a["seed"], a["rho_o"]) == (
            b["trial"],
            b["mode"],
            b["seed"],
            b["rho_o"],
        )
    assert "true_coverage" in hp and "false_claimed" in hp
    assert (out / "coverage_vs_time.png").exists() and (out / "compare.md").exists()
    md = (out / "compare.md").read_text()
    assert "True coverage is the primary metric" in md
    assert md.index("| **true coverage** (%)") < md.index("| claimed coverage (%)")
    assert next(iter(js["delta"]["adaptive"])) == "true_coverage"


def test_energy_split_parts_sum_to_the_gap_and_the_steady_model_part_is_small() -> None:
    """One short trial of the SITL paper scenario (20 s): the parts add up to physics − grid,
    the 8 m/s wind costs energy, and steady level flight agrees with the grid's model."""
    from dataclasses import replace

    from chaoswarm.evaluation.compare import ENERGY_PARTS, energy_split
    from chaoswarm.mission.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "sitl_paper.toml")
    sc = sc.replace(mission=replace(sc.mission, duration_s=20.0))
    split = energy_split(sc, 1)
    parts = split["parts_wh"]
    assert tuple(parts) == ENERGY_PARTS
    assert sum(parts.values()) == pytest.approx(split["gap_wh"], abs=1e-9)
    assert parts["wind"] > 0.0
    assert abs(parts["steady_model"]) < 0.05 * split["grid_wh"]


def test_true_coverage_comes_first_and_claimed_is_labelled() -> None:
    """Hand-made rows: the physics swarm claims 50 % but truly covers 40 %; the grid 45 %."""
    from chaoswarm.evaluation import compare as cmp

    rows = []
    for t in range(4):
        rows.append({"status": "ok", "mode": "adaptive", "plant": "grid", "coverage": 0.45})
        rows.append(
            {"status": "ok", "mode": "adaptive", "plant": "physics", "coverage": 0.50,
             "true_coverage": 0.40 + 0.001 * t, "false_claimed": 0.2}
        )  # fmt: skip
    base = {"coverage": {"grid_mean": 0.45, "physics_mean": 0.5, "delta": 0.05, "U": 0.0,
                         "p": 0.02, "a12": 1.0}}  # fmt: skip
    delta = cmp._true_coverage_first(rows, {"adaptive": base})
    assert list(delta["adaptive"]) == ["true_coverage", "coverage"]
    tc = delta["adaptive"]["true_coverage"]
    assert tc["grid_mean"] == pytest.approx(0.45)
    assert tc["physics_mean"] == pytest.approx(0.4015)
    assert tc["delta"] == pytest.approx(-0.0485) and tc["a12"] == 0.0
    assert cmp._true_coverage_first(rows[::2], {"adaptive": base}) == {"adaptive": base}
