"""Geographic results out: tracks and coverage in WGS84 GeoJSON (RFC 7946) and KML."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod

from chaoswarm.app.gis import coverage_geojson, tracks_geojson, tracks_kml, write_gis
from chaoswarm.app.series import RunSeries
from chaoswarm.core.files import ResultExistsError
from chaoswarm.mission.geo import LocalFrame, aeqd_crs

ORIGIN = (-33.86, 151.21)  # southern and eastern hemisphere: a sign mistake shows
GEOD = Geod(ellps="WGS84")


def make_series(
    first_scan: np.ndarray,
    *,
    n_ticks: int = 11,
    physics: bool = False,
    cell: float = 10.0,
    origin_m: tuple[float, float] = (-1000.0, -800.0),
) -> RunSeries:
    """A hand-made run: 2 drones flying east along y = 0 and y = 50 at 10 m/s."""
    ny, nx = first_scan.shape
    t = np.arange(n_ticks) * 1.0
    pos = np.zeros((n_ticks, 2, 3), np.float32)
    pos[:, 0, 0] = pos[:, 1, 0] = 10.0 * t
    pos[:, 1, 1] = 50.0
    pos[:, :, 2] = 30.0
    x0, y0 = origin_m
    ring = np.array(
        [
            [x0, y0],
            [x0 + nx * cell, y0],
            [x0 + nx * cell, y0 + ny * cell],
            [x0, y0 + ny * cell],
            [x0, y0],
        ]
    )
    return RunSeries(
        meta={
            "scenario": "hand",
            "mode": "adaptive",
            "plant": "physics" if physics else "grid",
            "seed": 0,
            "tick_s": 1.0,
            "models": ["matrice300", "x500"],
            "trajectory_every": 1,
            "geo": {"origin_lat_lon": list(ORIGIN), "crs": aeqd_crs(*ORIGIN)},
        },
        t_s=t,
        pos_true=pos,
        heading_rad=np.zeros((n_ticks, 2), np.float32),
        active=np.ones((n_ticks, 2), bool),
        energy_wh=np.zeros((n_ticks, 2), np.float32),
        coverage=np.linspace(0, 0.5, n_ticks),
        first_scan=first_scan.astype(np.int32),
        free=np.ones((ny, nx), bool),
        grid_origin_m=np.array(origin_m),
        cell_size_m=cell,
        rings_xy=ring,
        ring_len=np.array([5]),
        obstacles=np.zeros((0, 3)),
        pos_reported=(pos[..., :2] + np.float32(1.5)) if physics else None,
        first_scan_true=np.where(first_scan >= 0, first_scan, -1).astype(np.int32)
        if physics
        else None,
    )


def _signed_area_deg(ring: list[list[float]]) -> float:
    a = np.array(ring)
    return 0.5 * float(np.sum(a[:-1, 0] * a[1:, 1] - a[1:, 0] * a[:-1, 1]))


def test_coverage_area_matches_hand_count_geodesically() -> None:
    """A 20 x 10 block (20 000 m²) with a 4 x 2 gap (800 m²) and an island of 3 cells (300 m²)."""
    fs = np.full((60, 80), -1)
    fs[10:20, 10:30] = 3
    fs[14:16, 18:22] = -1  # a hole in the block
    fs[40, 60:63] = 7  # a separate 3-cell strip
    s = make_series(fs)
    doc = coverage_geojson(s, LocalFrame(ORIGIN))
    claimed = doc["features"][0]
    assert (
        claimed["properties"]["coverage"] == "claimed"
        and claimed["properties"]["cells"] == 200 - 8 + 3
    )
    coords = claimed["geometry"]["coordinates"]
    assert len(coords) == 2  # two polygons; the block's has one interior ring
    assert sorted(len(p) for p in coords) == [1, 2]
    # measured on the ellipsoid, independently of the writer's own area
    total = 0.0
    for poly in coords:
        for i, ring in enumerate(poly):
            area, _ = GEOD.polygon_area_perimeter([p[0] for p in ring], [p[1] for p in ring])
            # RFC 7946: exterior counter-clockwise (positive), holes clockwise (negative)
            assert (area > 0) == (i == 0)
            assert (_signed_area_deg(ring) > 0) == (i == 0)
            total += area
    assert total == pytest.approx(20_000 - 800 + 300, rel=0.01)
    assert claimed["properties"]["area_m2"] == pytest.approx(19_500, rel=0.01)


def test_coverage_true_and_claimed_are_separate_features() -> None:
    fs = np.full((20, 20), -1)
    fs[5:10, 5:10] = 2
    s = make_series(fs, physics=True)
    s.first_scan_true[5:10, 5:7] = -1  # the truth saw 10 cells fewer than the swarm claims
    doc = coverage_geojson(s, LocalFrame(ORIGIN))
    by = {f["properties"]["coverage"]: f["properties"] for f in doc["features"]}
    assert by["claimed"]["cells"] == 25 and by["true"]["cells"] == 15
    assert by["true"]["area_m2"] == pytest.approx(1500, rel=0.01)


def test_tracks_are_lon_lat_linestrings_with_times_and_come_back_to_metres() -> None:
    s = make_series(np.full((10, 10), -1), physics=True)
    f = LocalFrame(ORIGIN)
    doc = tracks_geojson(s, f)
    feats = doc["features"]
    assert [(x["properties"]["track"], x["properties"]["drone"]) for x in feats] == [
        ("true", 0),
        ("true", 1),
        ("reported", 0),
        ("reported", 1),
    ]
    line = np.array(feats[1]["geometry"]["coordinates"])
    assert feats[1]["geometry"]["type"] == "LineString" and line.shape == (11, 2)
    assert np.all(np.abs(line[:, 0] - ORIGIN[1]) < 0.1) and np.all(
        np.abs(line[:, 1] - ORIGIN[0]) < 0.1
    )
    assert feats[1]["properties"]["t_s"] == [float(k) for k in range(11)]
    x, y = f.to_local(line[:, 0], line[:, 1])
    assert np.allclose(x, 10.0 * np.arange(11), atol=0.02) and np.allclose(y, 50.0, atol=0.02)
    rep = np.array(feats[3]["geometry"]["coordinates"])
    xr, yr = f.to_local(rep[:, 0], rep[:, 1])
    assert np.allclose(xr - x, 1.5, atol=0.02) and np.allclose(yr - y, 1.5, atol=0.02)
    # heading east: the longitude grows, the latitude stays
    assert np.all(np.diff(line[:, 0]) > 0) and np.ptp(line[:, 1]) < 1e-6
    _, _, d = GEOD.inv(line[0, 0], line[0, 1], line[-1, 0], line[-1, 1])
    assert d == pytest.approx(100.0, abs=0.05)
    assert math.isclose(feats[0]["geometry"]["coordinates"][0][1], ORIGIN[0], abs_tol=1e-6)


def test_kml_is_well_formed_with_one_placemark_per_track_and_the_territory() -> None:
    s = make_series(np.full((10, 10), -1), physics=True)
    root = ET.fromstring(tracks_kml(s, LocalFrame(ORIGIN)))
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = root.findall(".//k:Placemark", ns)
    assert [m.find("k:name", ns).text for m in marks] == [
        "territory",
        "drone 0 true",
        "drone 1 true",
        "drone 0 reported",
        "drone 1 reported",
    ]
    first = marks[1].find(".//k:coordinates", ns).text.split()[0].split(",")
    assert float(first[0]) == pytest.approx(ORIGIN[1], abs=1e-6)  # lon first, as in GeoJSON
    assert float(first[1]) == pytest.approx(ORIGIN[0], abs=1e-6)
    assert float(first[2]) == pytest.approx(30.0)


def test_write_gis_writes_three_files_never_overwrites_and_skips_without_origin(
    tmp_path: Path,
) -> None:
    s = make_series(np.full((10, 10), -1))
    paths = write_gis(tmp_path, s)
    assert sorted(p.name for p in paths) == ["coverage.geojson", "tracks.geojson", "tracks.kml"]
    assert json.loads((tmp_path / "tracks.geojson").read_text())["type"] == "FeatureCollection"
    with pytest.raises(ResultExistsError):
        write_gis(tmp_path, s)
    s.meta["geo"] = None
    assert write_gis(tmp_path / "other", s) == [] and not (tmp_path / "other").exists()
