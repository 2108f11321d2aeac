"""--rerun FILE.rrd: the recording's entities, and the missing-extra message."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.app.cli import main
from chaoswarm.app.replay_cmd import RERUN_MISSING, recording_factory
from chaoswarm.app.series import RunSeries, build_series
from chaoswarm.core.files import ResultExistsError
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import MissionConfig, load_scenario

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("rerun")


def _series(duration_s: float = 3.0) -> RunSeries:
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    sc = sc.replace(mission=MissionConfig(duration_s=duration_s))
    setup = prepare(sc, 0)
    factory, recs = recording_factory(sc.mission.plant)
    result = run_mission(sc, setup=setup, plant_factory=factory)
    return build_series(result, recs[0], setup, None)


def _entities(path: Path) -> dict[str, tuple[int, str]]:
    """entity path -> (rows, data columns) from ``rerun rrd print``."""
    exe = Path(sys.executable).parent / "rerun"
    exe = str(exe) if exe.exists() else shutil.which("rerun")
    assert exe, "the rerun CLI comes with rerun-sdk"
    out = subprocess.run(
        [exe, "rrd", "print", str(path)], capture_output=True, text=True, timeout=60, check=True
    ).stdout
    found: dict[str, tuple[int, str]] = {}
    for m in re.finditer(r"with (\d+) rows .*? - (/\S+) - data columns: \[(.*)\]", out):
        rows, ent, cols = int(m[1]), m[2], m[3]
        prev = found.get(ent, (0, ""))
        found[ent] = (prev[0] + rows, prev[1] + " " + cols)
    return found


def test_grid_run_logs_poses_tracks_obstacles_coverage_and_scalars(tmp_path: Path) -> None:
    from chaoswarm.app.rerun_log import COVERAGE_FRAMES, log_run

    s = _series(10.0)  # 101 ticks: more than the coverage frames
    log_run(s, tmp_path / "run.rrd")
    ents = _entities(tmp_path / "run.rrd")
    for i in range(s.n_drones):
        rows, cols = ents[f"/world/drones/{i}"]
        assert rows == s.n_ticks and "Transform3D:quaternion" in cols
        assert "Boxes3D" in ents[f"/world/drones/{i}/body"][1]
        assert "LineStrips3D" in ents[f"/world/tracks/{i}/true"][1]
    assert "Cylinders3D:radii" in ents["/world/obstacles"][1]
    assert ents["/world/coverage"][0] == COVERAGE_FRAMES
    assert "Mesh3D:albedo_texture_buffer" in ents["/world/coverage"][1]
    assert ents["/metrics/coverage"][0] == s.n_ticks
    assert "/world/wind" not in ents  # the grid plant has no wind
    with pytest.raises(ResultExistsError):
        log_run(s, tmp_path / "run.rrd")


def test_physics_series_adds_attitude_reported_tracks_wind_and_errors(tmp_path: Path) -> None:
    from chaoswarm.app.rerun_log import log_run

    s = _series()
    T, n = s.n_ticks, s.n_drones
    s.pos_reported = s.pos_true[..., :2] + np.float32(2.0)
    s.attitude_xyzw = np.tile(np.array([0, 0, 0, 1], np.float32), (T, n, 1))
    s.wind_true = np.tile([-8.0, 0.0], (T, 1))
    s.wind_est = s.wind_true + 0.5
    s.true_coverage = s.coverage * 0.9
    s.track_error_deg = np.full(T, 3.0)
    log_run(s, tmp_path / "p.rrd")
    ents = _entities(tmp_path / "p.rrd")
    assert ents["/world/wind"][0] == T and "Arrows3D:vectors" in ents["/world/wind"][1]
    assert all(f"/world/tracks/{i}/reported" in ents for i in range(n))
    for m in ("true_coverage", "wind_estimate_mps", "wind_estimate_error_mps", "track_error_deg"):
        assert ents[f"/metrics/{m}"][0] == T


def test_missing_extra_is_one_line_naming_it_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now raises ImportError
    out = tmp_path / "run"
    rc = main(
        [
            "run",
            str(ROOT / "scenarios" / "paper.toml"),
            "--out",
            str(out),
            "--rerun",
            str(tmp_path / "x.rrd"),
        ]
    )
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and err == [f"chaoswarm: {RERUN_MISSING}"] and "chaoswarm[viz]" in err[0]
    assert not out.exists() and not (tmp_path / "x.rrd").exists()
    out.mkdir()
    assert main(["replay", str(out), "--rerun", str(tmp_path / "x.rrd")]) == 2
    assert capsys.readouterr().err.strip() == f"chaoswarm: {RERUN_MISSING}"
