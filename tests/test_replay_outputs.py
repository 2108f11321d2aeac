"""What a run leaves for replays (series.npz) and the replays made from it (mp4, gif)."""

from __future__ import annotations

import json
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from chaoswarm.app.animate import MAX_VIDEO_S, frame_ticks, render
from chaoswarm.app.cli import main
from chaoswarm.app.replay_cmd import recording_factory
from chaoswarm.app.series import build_series, load_series, save_series
from chaoswarm.core.errors import ChaoswarmError
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import MissionConfig, PlantKind, load_scenario

ROOT = Path(__file__).resolve().parents[1]
VALLEY = ROOT / "scenarios" / "sar_valley.geojson"

GEO_RUN = f"""
name = "valley_short"
[territory]
geojson = "{VALLEY}"
cell_size_m = 10.0
[mission]
duration_s = 20.0
[[fleet]]
model = "matrice300"
count = 3
cruise_speed_mps = 12.0
scan_width_m = 40.0
battery_wh = 593.0
"""


def short(path: Path | str, duration_s: float, **overrides) -> object:
    sc = load_scenario(path, overrides or None)
    return sc.replace(mission=MissionConfig(**{**_mission_kw(sc), "duration_s": duration_s}))


def _mission_kw(sc) -> dict:
    m = sc.mission
    return {f: getattr(m, f) for f in m.__slots__}


def fly_recorded(sc):
    setup = prepare(sc, sc.seed)
    factory, recs = recording_factory(sc.mission.plant)
    result = run_mission(sc, setup=setup, plant_factory=factory)
    return result, recs[0], setup


@pytest.fixture(scope="module")
def geo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("geo")
    (d / "s.toml").write_text(GEO_RUN)
    rc = main(
        ["run", str(d / "s.toml"), "--out", str(d / "run"), "--no-plots", "-q", "--animate", "gif"]
    )
    assert rc == 0
    return d / "run"


def test_recorder_leaves_the_mission_unchanged() -> None:
    sc = short(ROOT / "scenarios" / "paper.toml", 10.0)
    plain = run_mission(sc).deterministic_json()
    recorded, rec, _ = fly_recorded(sc)
    assert recorded.deterministic_json() == plain
    assert len(rec.obs) == sc.mission.n_ticks + 1


def test_first_scan_ticks_reproduce_the_coverage_series() -> None:
    """Counting cells with first_scan <= k gives back φ(t) at every tick, not only the end."""
    sc = short(ROOT / "scenarios" / "paper.toml", 15.0)
    result, rec, setup = fly_recorded(sc)
    s = build_series(result, rec, setup, None)
    n_free = int(result.arrays.free.sum())
    counts = np.array([np.count_nonzero(s.coverage_at(k)) for k in range(s.n_ticks)])
    assert np.array_equal(counts, np.round(result.coverage_series * n_free).astype(int))
    assert np.array_equal(s.coverage_at(s.n_ticks - 1), result.arrays.visits > 0)
    assert s.first_scan.dtype == np.int32 and s.first_scan.min() == -1


def test_series_npz_round_trips_without_pickle(tmp_path: Path) -> None:
    sc = short(ROOT / "scenarios" / "paper.toml", 5.0)
    result, rec, setup = fly_recorded(sc)
    s = build_series(result, rec, setup, None)
    p = save_series(tmp_path / "series.npz", s)
    with np.load(p, allow_pickle=False) as z:  # raises on any object array
        assert all(z[k].dtype != object for k in z.files)
    back = load_series(p)
    assert back.meta == json.loads(json.dumps(s.meta))
    for k in ("t_s", "pos_true", "first_scan", "free", "rings_xy", "obstacles"):
        assert np.array_equal(getattr(back, k), getattr(s, k)), k
    assert back.pos_reported is None and back.attitude_xyzw is None  # the grid plant has none
    with pytest.raises(ChaoswarmError, match="exists"):
        save_series(p, s)
    (tmp_path / "bad.npz").write_bytes(b"not an npz")
    with pytest.raises(ChaoswarmError, match="not a readable"):
        load_series(tmp_path / "bad.npz")


def test_run_writes_series_geo_block_maps_and_gif(geo_run: Path) -> None:
    from PIL import Image

    res = json.loads((geo_run / "result.json").read_text())
    assert res["geo"]["crs"].startswith("+proj=aeqd") and len(res["geo"]["origin_lat_lon"]) == 2
    s = load_series(geo_run / "series.npz")
    assert s.meta["geo"] == res["geo"]
    tracks = json.loads((geo_run / "tracks.geojson").read_text())
    assert len(tracks["features"]) == 3  # the grid plant: true tracks only
    cov = json.loads((geo_run / "coverage.geojson").read_text())
    claimed = cov["features"][0]["properties"]
    assert claimed["fraction_of_free"] == pytest.approx(res["coverage"], abs=1e-12)
    assert claimed["area_m2"] == pytest.approx(claimed["cells"] * 100.0, rel=0.01)
    with Image.open(geo_run / "replay.gif") as im:
        # 20 s at ×4 is 5 s of video at 10 fps
        assert im.n_frames == 51 and im.size == (640, 480)


def test_replay_command_renders_again_and_never_overwrites(
    geo_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import imageio_ffmpeg

    assert main(["replay", str(geo_run), "--animate"]) == 0
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(geo_run / "replay.mp4"))
    assert frames == 76 and secs == pytest.approx(5.07, abs=0.1)  # 20 s at ×4, 15 fps
    capsys.readouterr()
    assert main(["replay", str(geo_run), "--animate", "gif"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "replay.gif exists" in err[0]
    assert main(["replay", str(geo_run), "--animate", "gif", "--force"]) == 0
    assert main(["replay", str(geo_run)]) == 2
    assert main(["replay", str(geo_run.parent), "--animate"]) == 2  # no series.npz there
    assert "no series" in capsys.readouterr().err


def test_run_refuses_an_existing_animation_before_flying(
    geo_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "replay.mp4").write_bytes(b"precious")
    (tmp_path / "s.toml").write_text(GEO_RUN)
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(out), "--animate", "-q"]) == 2
    assert (out / "replay.mp4").read_bytes() == b"precious" and not (out / "result.json").exists()


def test_a_60_s_mission_renders_within_15_s(tmp_path: Path) -> None:
    """The bound is on CPU seconds (this process and its ffmpeg): on a machine shared with
    other jobs the wall time measures the neighbours too (docs/benchmarks.md has both)."""
    sc = short(ROOT / "scenarios" / "paper.toml", 60.0)
    result, rec, setup = fly_recorded(sc)
    st = render(build_series(result, rec, setup, None), tmp_path / "replay.mp4")
    assert st.video_s == pytest.approx(15.0, abs=0.1) and st.speedup == 4.0
    assert st.cpu_s <= 15.0, f"render took {st.cpu_s:.1f} CPU s ({st.wall_s:.1f} s wall)"


def test_a_30_min_mission_is_compressed_to_60_s_of_video() -> None:
    sc = short(ROOT / "scenarios" / "paper.toml", 2.0)
    result, rec, setup = fly_recorded(sc)
    s = build_series(result, rec, setup, None)
    s.t_s = np.arange(18001) * 0.1  # frame timing only depends on the clock
    ticks, speedup = frame_ticks(s, 15.0)
    assert speedup == 30.0 and len(ticks) / 15.0 <= MAX_VIDEO_S + 1 / 15
    assert (
        ticks[0] == 0 and ticks[-1] == 18000 and np.all(np.diff(ticks) == 20)
    )  # 2 s of mission a frame


@pytest.mark.physics
def test_physics_run_keeps_reported_tracks_attitude_and_wind(tmp_path: Path) -> None:
    sc = short(
        ROOT / "scenarios" / "sitl_wind.toml", 3.0, **{"territory.origin_lat_lon": [46.57, 7.9]}
    )
    assert sc.mission.plant is PlantKind.PHYSICS
    result, rec, setup = fly_recorded(sc)
    s = build_series(result, rec, setup, {"origin_lat_lon": [46.57, 7.9], "crs": "x"})
    T, n = s.n_ticks, s.n_drones
    assert s.pos_reported.shape == (T, n, 2) and s.attitude_xyzw.shape == (T, n, 4)
    assert np.allclose(np.linalg.norm(s.attitude_xyzw, axis=2), 1.0, atol=1e-4)
    assert s.wind_true.shape == (T, 2) and np.linalg.norm(s.wind_true[-1]) > 0.5
    # reported positions differ from the truth (GNSS noise, latency), but not by much
    err = np.linalg.norm(s.pos_reported - s.pos_true[..., :2], axis=2)
    assert 0.0 < np.median(err) < 20.0
    assert s.first_scan_true is not None
    st = render(s, tmp_path / "replay.gif", "gif")
    assert st.frames == 8  # 3 s at ×4 is 0.75 s at 10 fps


def test_version_comes_from_the_installed_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"chaoswarm {version('chaoswarm')}"


def test_origin_lat_lon_puts_a_metric_run_on_the_map(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "paper_fixed_obstacles.toml").read_text()
    text = text.replace("[territory]", "[territory]\norigin_lat_lon = [-33.86, 151.21]", 1)
    text = text.replace("duration_s = 60.0", "duration_s = 3.0")
    (tmp_path / "s.toml").write_text(text)
    assert (
        main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "r"), "--no-plots", "-q"])
        == 0
    )
    res = json.loads((tmp_path / "r" / "result.json").read_text())
    assert res["geo"]["origin_lat_lon"] == [-33.86, 151.21] and "geojson" not in res["geo"]
    tracks = json.loads((tmp_path / "r" / "tracks.geojson").read_text())
    # the paper map spans (0..530, 0..400) m east and north of the origin
    for f in tracks["features"]:
        lon, lat = np.array(f["geometry"]["coordinates"]).T
        assert np.all((lon >= 151.21) & (lon < 151.22)) and np.all(
            (lat >= -33.86) & (lat < -33.855)
        )


def test_plant_wrapper_delegates_every_plant_member() -> None:
    """PlantWrapper answers each Plant property and method with the inner plant's own."""
    from types import SimpleNamespace

    from chaoswarm.mission.replay import PlantWrapper, RecordingPlant

    calls: list[str] = []

    def method(name: str):
        return lambda *a: calls.append(name) or (name, a)

    inner = SimpleNamespace(
        name="toy",
        n_drones=3,
        observes_truth=True,
        nav_sigma_m=0.5,
        **{m: method(m) for m in ("observe", "step", "truth", "drain_events")},
        **{m: method(m) for m in ("extra_metrics", "series", "close")},
    )
    w = PlantWrapper(inner)
    assert (w.name, w.n_drones, w.observes_truth, w.nav_sigma_m) == ("toy", 3, True, 0.5)
    assert w.step("cmds", 0.25) == ("step", ("cmds", 0.25))
    for m in ("observe", "truth", "drain_events", "extra_metrics", "series", "close"):
        getattr(w, m)()
    assert calls == ["step", "observe", "truth", "drain_events", "extra_metrics", "series", "close"]
    rec = RecordingPlant(inner)
    rec.step("a", 0.1)
    rec.step("b", 0.2)
    assert rec.log == [("a", 0.1), ("b", 0.2)] and rec.truth() == ("truth", ())
