"""Geographic territories: GeoJSON in, a local metric frame, and the way back to WGS84.

A scenario's ``[territory] geojson = "area.geojson"`` names a GeoJSON file (RFC 7946, WGS84
longitude/latitude in degrees) holding one Polygon or one-part MultiPolygon (interior rings
are no-fly holes) and optional Point features with a ``radius_m`` property (circular
obstacles). :func:`load_geojson_territory` validates it and projects it to a local
azimuthal-equidistant frame centred on the area (east = +x, north = +y, metres), in which
the rest of chaoswarm works unchanged. :class:`LocalFrame` maps results back to WGS84.

Why azimuthal-equidistant (docs/gis.md): distances and bearings from the centre are exact,
and for an area under 50 km across every other distance is within a few parts per million,
far below a grid cell, with no UTM zone boundary to fall across. pyproj is imported lazily so
that loading a metric scenario costs nothing.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.errors import ScenarioError

log = logging.getLogger(__name__)

#: The widest territory accepted, m: beyond it a flat local frame stops being a good model.
MAX_EXTENT_M = 50_000.0
KEY = "territory.geojson"


def aeqd_crs(lat_deg: float, lon_deg: float) -> str:
    """The PROJ string of the local azimuthal-equidistant frame centred on (lat, lon), degrees."""
    return (
        f"+proj=aeqd +lat_0={lat_deg:.9f} +lon_0={lon_deg:.9f} +x_0=0 +y_0=0 "
        "+ellps=WGS84 +units=m +no_defs"
    )


def check_lat_lon(key: str, value: Any) -> tuple[float, float]:
    """``value`` as a finite (lat, lon) pair within ±90°, ±180°; raise ScenarioError."""
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not all(math.isfinite(v) for v in value)
        or not (-90.0 <= value[0] <= 90.0 and -180.0 <= value[1] <= 180.0)
    ):
        raise ScenarioError(
            key, value, "[lat, lon] in degrees, lat in [-90, 90], lon in [-180, 180]"
        )
    return float(value[0]), float(value[1])


class LocalFrame:
    """The local metric frame: azimuthal-equidistant on WGS84, centred on ``origin_lat_lon``.

    Parameters
    ----------
    origin_lat_lon
        (lat, lon) of the frame's (0, 0), degrees.
    """

    def __init__(self, origin_lat_lon: tuple[float, float]) -> None:
        from pyproj import CRS, Transformer

        self.origin_lat_lon = (float(origin_lat_lon[0]), float(origin_lat_lon[1]))
        self.crs = aeqd_crs(*self.origin_lat_lon)
        local = CRS.from_proj4(self.crs)
        # always_xy: pyproj then takes and returns (lon, lat), the GeoJSON order.
        self._fwd = Transformer.from_crs("EPSG:4326", local, always_xy=True)
        self._inv = Transformer.from_crs(local, "EPSG:4326", always_xy=True)

    def to_local(
        self, lon_deg: NDArray[np.float64], lat_deg: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(lon, lat) in degrees → (x east, y north) in metres; arrays of any equal shape."""
        x, y = self._fwd.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return np.asarray(x, float), np.asarray(y, float)

    def to_lonlat(
        self, x_m: NDArray[np.float64], y_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(x east, y north) in metres → (lon, lat) in degrees; arrays of any equal shape."""
        lon, lat = self._inv.transform(np.asarray(x_m, float), np.asarray(y_m, float))
        return np.asarray(lon, float), np.asarray(lat, float)

    def to_json(self) -> dict[str, Any]:
        """The additive ``geo`` block of result.json."""
        return {"origin_lat_lon": list(self.origin_lat_lon), "crs": self.crs}


@dataclass(frozen=True, slots=True)
class GeoTerritory:
    """A GeoJSON territory projected to the local frame (metres)."""

    outer_m: tuple[tuple[float, float], ...]
    holes_m: tuple[tuple[tuple[float, float], ...], ...]
    obstacles_m: tuple[tuple[float, float, float], ...]  #: (x, y, radius)
    launch_m: tuple[float, float] | None
    origin_lat_lon: tuple[float, float]
    notes: tuple[str, ...] = field(default=())  #: what was accepted but corrected (winding)


def _load(path: Path) -> Any:
    if not path.is_file():
        raise ScenarioError(
            KEY, str(path), "an existing GeoJSON file (path relative to the scenario)"
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ScenarioError(
            KEY, str(path), f"valid UTF-8 JSON ({str(e).splitlines()[0]})"
        ) from None


def _features(doc: Any) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """(where, geometry, properties) of each feature, from a FeatureCollection, Feature or geometry."""
    if not isinstance(doc, dict) or "type" not in doc:
        raise ScenarioError(KEY, type(doc).__name__, "a GeoJSON object with a 'type'")
    kind = doc["type"]
    if kind == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list):
            raise ScenarioError(f"{KEY}:features", feats, "an array of Features")
        out = []
        for i, f in enumerate(feats):
            if not isinstance(f, dict) or f.get("type") != "Feature":
                raise ScenarioError(f"{KEY}:features[{i}]", f, "a Feature")
            out.append((f"features[{i}]", f.get("geometry"), f.get("properties") or {}))
        return out
    if kind == "Feature":
        return [("feature", doc.get("geometry"), doc.get("properties") or {})]
    return [("geometry", doc, {})]


def _position(where: str, p: Any) -> tuple[float, float]:
    if (
        not isinstance(p, list)
        or len(p) not in (2, 3)
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
        or not all(math.isfinite(v) for v in p)
    ):
        raise ScenarioError(
            f"{KEY}:{where}", p, "a position [lon, lat] (or [lon, lat, alt]) of finite numbers"
        )
    lon, lat = float(p[0]), float(p[1])
    if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
        raise ScenarioError(
            f"{KEY}:{where}",
            p,
            "lon in [-180, 180] and lat in [-90, 90] (RFC 7946 order: lon first)",
        )
    return lon, lat


def _ring(where: str, ring: Any) -> NDArray[np.float64]:
    if not isinstance(ring, list) or len(ring) < 4:
        raise ScenarioError(f"{KEY}:{where}", ring, "a linear ring of at least 4 positions")
    pts = np.array([_position(f"{where}[{i}]", p) for i, p in enumerate(ring)])
    if not np.array_equal(pts[0], pts[-1]):
        raise ScenarioError(
            f"{KEY}:{where}",
            [list(pts[0]), list(pts[-1])],
            "a closed ring (last position equal to the first)",
        )
    return pts


def _signed_area(xy: NDArray[np.float64]) -> float:
    """Shoelace area of a closed ring; > 0 counter-clockwise."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def _split(
    doc: Any,
) -> tuple[tuple[str, Any, dict[str, Any]], list[tuple[str, tuple[float, float], dict[str, Any]]]]:
    """The one polygon (where, rings, properties) and the points (where, (lon, lat), properties)."""
    polys: list[tuple[str, Any, dict[str, Any]]] = []
    points: list[tuple[str, tuple[float, float], dict[str, Any]]] = []
    for where, geom, props in _features(doc):
        if not isinstance(geom, dict):
            raise ScenarioError(f"{KEY}:{where}.geometry", geom, "a Polygon, MultiPolygon or Point")
        if not isinstance(props, dict):
            raise ScenarioError(f"{KEY}:{where}.properties", props, "an object")
        gtype, coords = geom.get("type"), geom.get("coordinates")
        if gtype == "Polygon":
            polys.append((f"{where}.geometry.coordinates", coords, props))
        elif gtype == "MultiPolygon":
            if not isinstance(coords, list) or len(coords) != 1:
                n_parts = len(coords) if isinstance(coords, list) else coords
                raise ScenarioError(
                    f"{KEY}:{where}.geometry",
                    f"MultiPolygon of {n_parts} parts",
                    "a MultiPolygon of one part (the territory is one connected area)",
                )
            polys.append((f"{where}.geometry.coordinates[0]", coords[0], props))
        elif gtype == "Point":
            points.append((where, _position(f"{where}.geometry.coordinates", coords), props))
        else:
            raise ScenarioError(
                f"{KEY}:{where}.geometry.type", gtype, "Polygon, MultiPolygon or Point"
            )
    if len(polys) != 1:
        raise ScenarioError(
            KEY, f"{len(polys)} polygons", "exactly one Polygon or one-part MultiPolygon feature"
        )
    return polys[0], points


def _polygon_rings(
    where: str, rings_raw: Any, path: Path
) -> tuple[list[NDArray[np.float64]], list[str]]:
    """Validated lon/lat rings with the RFC 7946 winding, and notes on what was reversed."""
    from shapely.geometry import Polygon
    from shapely.validation import explain_validity

    if not isinstance(rings_raw, list) or not rings_raw:
        raise ScenarioError(f"{KEY}:{where}", rings_raw, "an array of linear rings (outer first)")
    rings = [_ring(f"{where}[{i}]", r) for i, r in enumerate(rings_raw)]
    lon_span = float(np.ptp(rings[0][:, 0]))
    if lon_span > 180.0:
        raise ScenarioError(
            f"{KEY}:{where}[0]",
            f"{lon_span:.1f} deg of longitude",
            "an area that does not cross the antimeridian",
        )
    notes: list[str] = []
    # RFC 7946 §3.1.6: exterior counter-clockwise, holes clockwise, but parsers SHOULD NOT
    # reject the other winding. We accept it, reverse the ring, and say so.
    for i, r in enumerate(rings):
        ccw = _signed_area(r) > 0
        if ccw != (i == 0):
            rings[i] = r[::-1].copy()
            notes.append(
                f"ring {i} of {where} was {'counter-' if ccw else ''}clockwise; reversed (RFC 7946 right-hand rule)"
            )
    for n in notes:
        log.warning("%s: %s", path, n)
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        raise ScenarioError(
            f"{KEY}:{where}", str(path), f"a simple, valid polygon ({explain_validity(poly)})"
        )
    return rings, notes


def _check_extent(where: str, outer_m: NDArray[np.float64]) -> None:
    """Raise unless the longest vertex-to-vertex distance is within :data:`MAX_EXTENT_M`."""
    import shapely

    hull = np.asarray(shapely.convex_hull(shapely.multipoints(outer_m)).exterior.coords)
    diam = float(np.max(np.linalg.norm(hull[:, None, :] - hull[None, :, :], axis=2)))
    if diam > MAX_EXTENT_M:
        raise ScenarioError(
            f"{KEY}:{where}",
            f"{diam / 1000:.1f} km across",
            f"a polygon at most {MAX_EXTENT_M / 1000:g} km across",
        )


def _obstacles(points: list, frame: LocalFrame) -> tuple[tuple[float, float, float], ...]:
    out = []
    for where, (lon, lat), props in points:
        r = props.get("radius_m")
        if isinstance(r, bool) or not isinstance(r, int | float) or not math.isfinite(r) or r <= 0:
            raise ScenarioError(
                f"{KEY}:{where}.properties.radius_m",
                r,
                "a number > 0 (a Point is a circular obstacle)",
            )
        x, y = frame.to_local(np.array([lon]), np.array([lat]))
        out.append((float(x[0]), float(y[0]), float(r)))
    return tuple(out)


def load_geojson_territory(
    path: str | Path, origin_lat_lon: tuple[float, float] | None = None
) -> GeoTerritory:
    """Read, validate and project a GeoJSON territory.

    Parameters
    ----------
    path
        The GeoJSON file: one Polygon (or a MultiPolygon of one part) and Point obstacles
        with ``radius_m``; the polygon's ``launch_lat_lon`` property, if any, is the launch.
    origin_lat_lon
        Centre of the local frame, degrees; default: the centroid of the outer ring.

    Raises
    ------
    ScenarioError
        Unreadable file, wrong types, an open ring, coordinates outside ±90°/±180°, a
        self-intersecting polygon, an area wider than 50 km, a Point without ``radius_m``.
        A ring with the wrong winding is accepted, reversed, and said in ``notes``.
    """
    from shapely.geometry import Polygon

    path = Path(path)
    (where, rings_raw, props), points = _split(_load(path))
    rings, notes = _polygon_rings(where, rings_raw, path)
    if origin_lat_lon is None:
        c = Polygon(rings[0]).centroid  # of the outer ring, in degrees: good enough < 50 km
        origin_lat_lon = (round(c.y, 7), round(c.x, 7))
    frame = LocalFrame(origin_lat_lon)
    local = [np.column_stack(frame.to_local(r[:, 0], r[:, 1])) for r in rings]
    _check_extent(where, local[0])
    launch = None
    if "launch_lat_lon" in props:
        lat, lon = check_lat_lon(
            f"{KEY}:{where}.properties.launch_lat_lon", props["launch_lat_lon"]
        )
        x, y = frame.to_local(np.array([lon]), np.array([lat]))
        launch = (float(x[0]), float(y[0]))

    def as_ring(a: NDArray[np.float64]) -> tuple[tuple[float, float], ...]:
        return tuple((float(x), float(y)) for x, y in a[:-1])  # Territory closes rings itself

    return GeoTerritory(
        outer_m=as_ring(local[0]),
        holes_m=tuple(as_ring(h) for h in local[1:]),
        obstacles_m=_obstacles(points, frame),
        launch_m=launch,
        origin_lat_lon=frame.origin_lat_lon,
        notes=tuple(notes),
    )


def resolve_geo_tables(
    territory: dict[str, Any], mission: dict[str, Any], source: str | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Raw ``[territory]``/``[mission]`` tables with a ``geojson`` key filled from the file.

    ``outer``, ``holes`` and ``obstacles`` come from the file (projected, metres);
    ``origin_lat_lon`` becomes the frame's centre; the polygon's ``launch_lat_lon`` sets
    ``mission.start_m``. Tables without ``geojson`` come back unchanged.
    """
    if not isinstance(territory, dict) or "geojson" not in territory:
        return territory, mission
    gj = territory["geojson"]
    if not isinstance(gj, str) or not gj:
        raise ScenarioError(KEY, gj, "a path to a GeoJSON file, relative to the scenario file")
    for k in ("outer", "holes"):
        if k in territory:
            raise ScenarioError(
                f"territory.{k}", territory[k], "no value: territory.geojson gives the polygon"
            )
    origin = None
    if territory.get("origin_lat_lon") is not None:
        origin = check_lat_lon("territory.origin_lat_lon", territory["origin_lat_lon"])
    base = Path(source).parent if source else Path()
    geo = load_geojson_territory(base / gj, origin)
    t = dict(territory)
    t["outer"] = [list(p) for p in geo.outer_m]
    t["holes"] = [[list(p) for p in h] for h in geo.holes_m]
    t["obstacles"] = [{"center_m": [x, y], "radius_m": r} for x, y, r in geo.obstacles_m] + list(
        territory.get("obstacles", [])
    )
    t["origin_lat_lon"] = list(geo.origin_lat_lon)
    m = dict(mission) if isinstance(mission, dict) else mission
    if geo.launch_m is not None and isinstance(m, dict):
        if "start_m" in m:
            raise ScenarioError(
                "mission.start_m",
                m["start_m"],
                "no value: the GeoJSON polygon's launch_lat_lon gives the launch",
            )
        m["start_m"] = list(geo.launch_m)
    return t, m


__all__ = [
    "MAX_EXTENT_M",
    "GeoTerritory",
    "LocalFrame",
    "aeqd_crs",
    "check_lat_lon",
    "load_geojson_territory",
    "resolve_geo_tables",
]
