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
