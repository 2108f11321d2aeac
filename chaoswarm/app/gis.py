"""Geographic results: tracks and coverage as WGS84 GeoJSON (RFC 7946) and KML.

Written for a run whose territory has an origin on the globe (``territory.geojson`` or
``territory.origin_lat_lon``). Positions go back through the run's local
azimuthal-equidistant frame (:class:`chaoswarm.mission.geo.LocalFrame`); GeoJSON positions
are [lon, lat], polygons follow the right-hand rule (exterior counter-clockwise), and
areas are measured on the WGS84 ellipsoid with ``pyproj.Geod``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
from numpy.typing import NDArray

from chaoswarm.app.series import RunSeries
from chaoswarm.core.files import write_text_atomic
from chaoswarm.mission.geo import LocalFrame

#: Decimal places of degrees in the files: 1e-7° ≈ 1 cm.
DIGITS = 7


def _lonlat(frame: LocalFrame, xy: NDArray[np.float64]) -> list[list[float]]:
    lon, lat = frame.to_lonlat(xy[:, 0], xy[:, 1])
    return [
        [round(float(a), DIGITS), round(float(b), DIGITS)] for a, b in zip(lon, lat, strict=True)
    ]


def _samples(s: RunSeries, every: int | None) -> NDArray[np.intp]:
    """Tick indices kept in the track files: every ``trajectory_every`` tick and the last."""
    every = int(every or s.meta.get("trajectory_every", 10))
    idx = np.arange(0, s.n_ticks, every)
    return idx if idx[-1] == s.n_ticks - 1 else np.append(idx, s.n_ticks - 1)


def tracks_geojson(s: RunSeries, frame: LocalFrame, every: int | None = None) -> dict[str, Any]:
    """A FeatureCollection of one LineString per drone and track kind.

    Properties: ``drone``, ``model``, ``track`` ("true" or, on the physics plant,
    "reported") and ``t_s`` (mission time of each position, s).
    """
    idx = _samples(s, every)
    t = [round(float(v), 6) for v in s.t_s[idx]]
    tracks = [("true", s.pos_true[..., :2])]
    if s.pos_reported is not None:
        tracks.append(("reported", s.pos_reported))
    feats = []
    for kind, pos in tracks:
        for i in range(s.n_drones):
            feats.append(
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "LineString",
                        "coordinates": _lonlat(frame, np.asarray(pos[idx, i], dtype=np.float64)),
                    },
                    "properties": {
                        "drone": i,
                        "model": s.meta["models"][i],
                        "track": kind,
                        "t_s": t,
                    },
                }
            )
    return {"type": "FeatureCollection", "features": feats}


def scanned_union(mask: NDArray[np.bool_], origin_m: NDArray[np.float64], cell_m: float):
    """The union of the scanned cells (``mask`` (ny, nx)) as a shapely geometry, metres.

    Each row's runs of scanned cells become one rectangle, so the union sees a few hundred
    boxes instead of every cell.
    """
    import shapely

    boxes = []
    for iy in np.flatnonzero(mask.any(axis=1)):
        row = np.concatenate([[0], mask[iy].astype(np.int8), [0]])
        d = np.diff(row)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        y0 = origin_m[1] + iy * cell_m
        for a, b in zip(starts, ends, strict=True):
            boxes.append(
                shapely.box(origin_m[0] + a * cell_m, y0, origin_m[0] + b * cell_m, y0 + cell_m)
            )
    if not boxes:
        return shapely.Polygon()
    return shapely.union_all(boxes).buffer(0)


def _polygons_lonlat(geom: Any, frame: LocalFrame) -> list[list[list[list[float]]]]:
    """MultiPolygon coordinates in lon/lat with the RFC 7946 right-hand rule."""
    from shapely.geometry.polygon import orient

    parts = getattr(geom, "geoms", [geom])
    out = []
    for p in parts:
        if p.is_empty or p.geom_type != "Polygon":
            continue
        # The local frame keeps east and north as x and y, so orientation survives the map.
        p = orient(p, sign=1.0)
        out.append(
            [_lonlat(frame, np.asarray(p.exterior.coords))]
            + [_lonlat(frame, np.asarray(r.coords)) for r in p.interiors]
        )
    return out


def geodesic_area_m2(coords: list[list[list[list[float]]]]) -> float:
    """Area on the WGS84 ellipsoid of MultiPolygon lon/lat coordinates, m²."""
    from pyproj import Geod
    from shapely.geometry import MultiPolygon, Polygon

    if not coords:
        return 0.0
    mp = MultiPolygon([Polygon(p[0], p[1:]) for p in coords])
    area, _ = Geod(ellps="WGS84").geometry_area_perimeter(mp)
    return abs(float(area))


def coverage_geojson(s: RunSeries, frame: LocalFrame) -> dict[str, Any]:
    """A FeatureCollection of the claimed and the true scanned area as MultiPolygons.

    On the grid plant the truth is what the swarm reports, so both features coincide.
    """
    k_end = s.n_ticks - 1
    feats = []
    for kind, true in (("claimed", False), ("true", True)):
        mask = s.coverage_at(k_end, true=true)
        coords = _polygons_lonlat(scanned_union(mask, s.grid_origin_m, s.cell_size_m), frame)
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "MultiPolygon", "coordinates": coords},
                "properties": {
                    "coverage": kind,
                    "cells": int(mask.sum()),
                    "cell_size_m": s.cell_size_m,
                    "area_m2": round(geodesic_area_m2(coords), 1),
                    "fraction_of_free": float(mask.sum() / max(1, int(s.free.sum()))),
                },
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def tracks_kml(s: RunSeries, frame: LocalFrame, every: int | None = None) -> str:
    """A KML document: the territory and one LineString placemark per drone and track kind.

    Altitudes are above ground (``relativeToGround``), as the plants fly them.
    """
    idx = _samples(s, every)
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>',
        f"<name>{escape(str(s.meta['scenario']))} {escape(str(s.meta['mode']))} seed {s.meta['seed']}</name>",
        '<Style id="true"><LineStyle><color>ff0000ff</color><width>2</width></LineStyle></Style>',
        '<Style id="reported"><LineStyle><color>ffff8800</color><width>1</width></LineStyle></Style>',
        '<Style id="area"><LineStyle><color>ff000000</color></LineStyle><PolyStyle><fill>0</fill></PolyStyle></Style>',
    ]
    rings = [_lonlat(frame, r) for r in s.rings()]
    ring_xml = lambda r: " ".join(f"{a},{b},0" for a, b in r)
    parts.append(
        "<Placemark><name>territory</name><styleUrl>#area</styleUrl><Polygon>"
        f"<outerBoundaryIs><LinearRing><coordinates>{ring_xml(rings[0])}</coordinates></LinearRing></outerBoundaryIs>"
        + "".join(
            f"<innerBoundaryIs><LinearRing><coordinates>{ring_xml(r)}</coordinates></LinearRing></innerBoundaryIs>"
            for r in rings[1:]
        )
        + "</Polygon></Placemark>"
    )
    tracks = [("true", s.pos_true[..., :2])]
    if s.pos_reported is not None:
        tracks.append(("reported", s.pos_reported))
    for kind, pos in tracks:
        for i in range(s.n_drones):
            ll = _lonlat(frame, np.asarray(pos[idx, i], dtype=np.float64))
            z = s.pos_true[idx, i, 2]
            coords = " ".join(f"{a},{b},{float(h):.2f}" for (a, b), h in zip(ll, z, strict=True))
            parts.append(
                f"<Placemark><name>drone {i} {kind}</name><styleUrl>#{kind}</styleUrl>"
                f"<description>{escape(s.meta['models'][i])}; t = {s.t_s[idx[0]]:g}..{s.t_s[idx[-1]]:g} s</description>"
                "<LineString><altitudeMode>relativeToGround</altitudeMode>"
                f"<coordinates>{coords}</coordinates></LineString></Placemark>"
            )
    parts.append("</Document></kml>")
    return "\n".join(parts) + "\n"


def write_gis(out: Path, s: RunSeries, *, overwrite: bool = False) -> list[Path]:
    """Write tracks.geojson, coverage.geojson and tracks.kml into ``out``; [] without an origin."""
    geo = s.meta.get("geo")
    if not geo:
        return []
    frame = LocalFrame(tuple(geo["origin_lat_lon"]))
    out = Path(out)
    dump = lambda d: json.dumps(d, separators=(",", ":"), allow_nan=False) + "\n"
    return [
        write_text_atomic(
            out / "tracks.geojson", dump(tracks_geojson(s, frame)), overwrite=overwrite
        ),
        write_text_atomic(
            out / "coverage.geojson", dump(coverage_geojson(s, frame)), overwrite=overwrite
        ),
        write_text_atomic(out / "tracks.kml", tracks_kml(s, frame), overwrite=overwrite),
    ]


__all__ = [
    "coverage_geojson",
    "geodesic_area_m2",
    "scanned_union",
    "tracks_geojson",
    "tracks_kml",
    "write_gis",
]
