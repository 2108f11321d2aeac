"""Geographic territories in: GeoJSON validated, projected to the local frame, errors exit 2."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod

from chaoswarm.app.cli import main
from chaoswarm.core.errors import ScenarioError
from chaoswarm.mission.geo import LocalFrame, aeqd_crs, load_geojson_territory
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
GEOD = Geod(ellps="WGS84")
ORIGIN = (46.5758, 7.9090)

SCENARIO = """
name = "g"
[territory]
geojson = "area.geojson"
cell_size_m = 10.0
{extra}
[mission]
duration_s = 2.0
[[fleet]]
model = "matrice300"
count = 2
cruise_speed_mps = 12.0
scan_width_m = 40.0
battery_wh = 593.0
"""


def lonlat_ring(xy: list[tuple[float, float]], origin=ORIGIN) -> list[list[float]]:
    """A closed lon/lat ring from local metres (counter-clockwise stays counter-clockwise)."""
    f = LocalFrame(origin)
    a = np.array(xy, dtype=float)
    lon, lat = f.to_lonlat(a[:, 0], a[:, 1])
    r = [[float(x), float(y)] for x, y in zip(lon, lat, strict=True)]
    return [*r, r[0]]


SQUARE = [(-500.0, -400.0), (500.0, -400.0), (500.0, 400.0), (-500.0, 400.0)]  # CCW
HOLE = [(-100.0, -100.0), (-100.0, 100.0), (100.0, 100.0), (100.0, -100.0)]  # CW


def polygon_doc(rings: list, props: dict | None = None, points: list | None = None) -> dict:
    feats = [
        {
            "type": "Feature",
            "properties": props or {},
            "geometry": {"type": "Polygon", "coordinates": rings},
        }
    ]
    for lon, lat, r in points or []:
        feats.append(
            {
                "type": "Feature",
                "properties": {"radius_m": r},
                "geometry": {"type": "Point", "coordinates": [lon, lat]},
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def write(tmp_path: Path, doc: dict | str, extra: str = "") -> Path:
    (tmp_path / "area.geojson").write_text(doc if isinstance(doc, str) else json.dumps(doc))
    p = tmp_path / "s.toml"
    p.write_text(SCENARIO.format(extra=extra))
    return p


def test_shipped_valley_loads_with_hole_obstacles_and_launch() -> None:
    sc = load_scenario(ROOT / "scenarios" / "sar_valley.toml")
    t = sc.territory
    assert t.geojson == "sar_valley.geojson"
    lat, lon = t.origin_lat_lon
    assert 46.5 < lat < 46.7 and 7.8 < lon < 8.0  # Lauterbrunnen
    assert len(t.holes) == 1 and len(t.obstacles) == 5
    xs, ys = np.array(t.outer).T
    # ~1.5 km across, ~2 km long, and centred on the frame's origin
    assert 1400 < np.ptp(xs) < 1600 and 1900 < np.ptp(ys) < 2200
    assert abs(xs.mean()) < 150 and abs(ys.mean()) < 150
    assert sc.mission.start_m is not None


def test_projection_is_centred_and_distances_hold(tmp_path: Path) -> None:
    g = load_geojson_territory(
        write(tmp_path, polygon_doc([lonlat_ring(SQUARE)])).parent / "area.geojson"
    )
    # the outer ring comes back to the metres it was made from (the centroid is the origin)
    assert np.allclose(np.array(g.outer_m), SQUARE, atol=0.05)
    f = LocalFrame(g.origin_lat_lon)
    lon, lat = f.to_lonlat(np.array([0.0, 1000.0]), np.array([0.0, 0.0]))
    assert lat[0] == pytest.approx(g.origin_lat_lon[0], abs=1e-9)
    _, _, d = GEOD.inv(lon[0], lat[0], lon[1], lat[1])
    assert d == pytest.approx(1000.0, abs=1e-6)  # exact from the centre: azimuthal-equidistant
    assert f.crs == aeqd_crs(*g.origin_lat_lon) and "+proj=aeqd" in f.crs


def test_track_round_trip_error_below_0_1_m_over_2_km() -> None:
    """A 2 km track off-centre, through WGS84 and back, keeps its geodesic length to < 0.1 m."""
    f = LocalFrame(ORIGIN)
    s = np.linspace(0.0, 2000.0, 201)
    x, y = 300.0 + s * math.cos(0.6), -800.0 + s * math.sin(0.6)
    lon, lat = f.to_lonlat(x, y)
    xb, yb = f.to_local(lon, lat)
    assert np.max(np.hypot(xb - x, yb - y)) < 1e-6
    seg = GEOD.line_lengths(lon, lat)
    assert abs(sum(seg) - 2000.0) < 0.1


def test_hole_obstacles_and_launch_are_projected(tmp_path: Path) -> None:
    f = LocalFrame(ORIGIN)
    ol, oa = f.to_lonlat(np.array([250.0]), np.array([-200.0]))
    ll, la = f.to_lonlat(np.array([-300.0]), np.array([-300.0]))
    doc = polygon_doc(
        [lonlat_ring(SQUARE), lonlat_ring(HOLE)],
        props={"launch_lat_lon": [float(la[0]), float(ll[0])]},
        points=[(float(ol[0]), float(oa[0]), 25.0)],
    )
    sc = load_scenario(write(tmp_path, doc))
    (cx, cy), r = sc.territory.obstacles[0].center_m, sc.territory.obstacles[0].radius_m
    assert (cx, cy) == pytest.approx((250.0, -200.0), abs=0.05) and r == 25.0
    assert np.allclose(np.array(sc.territory.holes[0]), HOLE, atol=0.05)
    assert sc.mission.start_m == pytest.approx((-300.0, -300.0), abs=0.05)


def test_clockwise_exterior_is_accepted_reversed_and_said(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    ccw = load_geojson_territory(
        write(tmp_path, polygon_doc([lonlat_ring(SQUARE)])).parent / "area.geojson"
    )
    write(tmp_path, polygon_doc([lonlat_ring(SQUARE[::-1])]))
    cw = load_geojson_territory(tmp_path / "area.geojson")
    assert ccw.notes == () and len(cw.notes) == 1 and "clockwise" in cw.notes[0]
    assert "reversed" in caplog.text
    area = lambda r: abs(
        sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(r, r[1:] + r[:1], strict=True)) / 2
    )
    assert (
        area(cw.outer_m)
        == pytest.approx(area(ccw.outer_m), rel=1e-9)
        == pytest.approx(800_000, rel=1e-4)
    )


def test_origin_lat_lon_places_a_metric_scenario_and_keeps_fingerprints() -> None:
    paper = load_scenario(ROOT / "scenarios" / "paper.toml")
    assert "origin_lat_lon" not in paper.to_json()["territory"]
    placed = load_scenario(
        ROOT / "scenarios" / "paper.toml", {"territory.origin_lat_lon": [46.5, 7.9]}
    )
    assert placed.territory.origin_lat_lon == (46.5, 7.9)
    assert placed.fingerprint() != paper.fingerprint()


def _far_square(km: float) -> list:
    h = km * 500.0
    return [lonlat_ring([(-h, -h), (h, -h), (h, h), (-h, h)])]


BAD = {
    "open_ring": (
        lambda: polygon_doc([lonlat_ring(SQUARE)[:-1]]),
        "territory.geojson:features[0].geometry.coordinates[0]",
    ),
    "self_intersection": (
        lambda: polygon_doc([lonlat_ring([(-500, -400), (500, 400), (500, -400), (-500, 400)])]),
        "territory.geojson:features[0].geometry.coordinates",
    ),
    "latitude_out_of_range": (
        lambda: polygon_doc([[[7.9, 46.5], [7.91, 46.5], [7.91, 95.0], [7.9, 46.5]]]),
        "territory.geojson:features[0].geometry.coordinates[0][2]",
    ),
    "too_large": (
        lambda: polygon_doc(_far_square(40.0)),
        "territory.geojson:features[0].geometry.coordinates",
    ),
    "point_without_radius": (
        lambda: polygon_doc([lonlat_ring(SQUARE)], points=[(7.909, 46.5758, None)]),
        "territory.geojson:features[1].properties.radius_m",
    ),
    "two_part_multipolygon": (
        lambda: {
            "type": "Feature",
            "properties": {},
            "geometry": {
                "type": "MultiPolygon",
                "coordinates": [[lonlat_ring(SQUARE)], [lonlat_ring(HOLE)]],
            },
        },
        "territory.geojson:feature.geometry",
    ),
    "not_json": (lambda: "{ nope", "territory.geojson"),
    "line_string": (
        lambda: {"type": "LineString", "coordinates": [[7.9, 46.5], [7.91, 46.5]]},
        "territory.geojson:geometry.geometry.type",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_geojson_is_a_scenario_error_naming_the_key(case: str, tmp_path: Path) -> None:
    make, key = BAD[case]
    with pytest.raises(ScenarioError) as ei:
        load_scenario(write(tmp_path, make()))
    assert ei.value.key == key
    assert ei.value.file == str(tmp_path / "s.toml")


@pytest.mark.parametrize("case", ["open_ring", "too_large", "self_intersection"])
def test_bad_geojson_exits_2_with_one_line(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, BAD[case][0]())
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--json"])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and "territory.geojson" in err[0]
    assert not (tmp_path / "out").exists()


def test_geojson_conflicts_and_bad_origin_are_errors(tmp_path: Path) -> None:
    doc = polygon_doc([lonlat_ring(SQUARE)])
    with pytest.raises(ScenarioError, match=r"territory\.outer"):
        load_scenario(write(tmp_path, doc, "outer = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]"))
    with pytest.raises(ScenarioError, match="origin_lat_lon"):
        load_scenario(write(tmp_path, doc, "origin_lat_lon = [91.0, 7.9]"))
    path = write(tmp_path, doc)
    with pytest.raises(ScenarioError, match=r"territory.geojson = .*nope.geojson"):
        load_scenario(path, {"territory.geojson": "nope.geojson"})
