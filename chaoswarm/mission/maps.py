"""Random non-convex territories for tuning and judging the adaptive rules (issue #14).

Each map is a whole scenario: the fleet, mission and every other section of a base
scenario, with its ``[territory]`` replaced by a generated polygon (concavities,
corridors, slits, holes) and a fixed obstacle field. The territory families are chosen
so that the maps span both sides of the static thresholds the rules react to
(:data:`THRESHOLDS`: Rule 1 κ > 0.3, Rule 2 ρ_o > 0.1, Rule 3 γ < 0.5, Rule 8 δ < 0.7).

Map ``i`` of seed ``S`` is drawn from its own stream ``rng_for(S, Stream.MAPS, i)``, so it
does not depend on how many maps are asked for (``--count 5`` is the first five of
``--count 20``), and the same seed writes byte-identical files.

How a pattern is hit. Map ``i`` targets :data:`PATTERNS` ``[i % 12]``: a side of (κ, δ),
of γ and of ρ_o. Its family draws a shape, the analyser measures it, and the draw is
repeated (same stream) until every static metric is on its target side by at least
:data:`MARGIN`; the obstacles are then placed with the scenario's own
:func:`~chaoswarm.mission.draw.draw_obstacles` at a density on the target side. κ > 0.3
implies δ < 0.7 (|Ω| < 0.7·|hull| ≤ 0.7·|bbox|), so (κ, δ) has three feasible sides, not
four. The first two patterns already put one map on each side of all four thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import Polygon, box

from chaoswarm.algorithm.analyser import static_profile
from chaoswarm.algorithm.terrain_profile import StaticProfile
from chaoswarm.algorithm.territory import Territory
from chaoswarm.core.errors import ScenarioError
from chaoswarm.core.files import toml_key, toml_value
from chaoswarm.core.geometry import Obstacles
from chaoswarm.core.rng import Stream, rng_for
from chaoswarm.mission.scenario import RandomObstacles, scenario_from_dict

#: The static thresholds of Table 3 the maps straddle: metric -> (rule, op, threshold).
THRESHOLDS: dict[str, tuple[int, str, float]] = {
    "kappa": (1, ">", 0.3),
    "rho_o": (2, ">", 0.1),
    "gamma": (3, "<", 0.5),
    "delta": (8, "<", 0.7),
}
#: A generated map keeps at least this distance from each threshold (a map that sits on a
#: threshold says nothing about either side, and rounding could move it across).
MARGIN = 0.02
#: Obstacle densities on the low and high side of ρ_o = 0.1.
RHO_LOW = (0.0, 0.06)
RHO_HIGH = (0.14, 0.28)
#: Attempts per map before giving up (never reached in tests: each family hits its
#: pattern in a few draws).
MAX_ATTEMPTS = 200
#: Coordinates are written rounded to this, metres (short, exact decimal TOML).
ROUND_M = 0.1
#: Minimum width of any passage, metres: three 10 m cells, so the grid keeps it open.
MIN_PASSAGE_M = 30.0


@dataclass(frozen=True, slots=True)
class Pattern:
    """Target sides: κ high (then δ low), δ low, γ low, ρ_o high."""

    kappa_high: bool
    delta_low: bool
    gamma_low: bool
    rho_high: bool

    def wants(self) -> dict[str, bool]:
        """metric -> True when the rule's condition should hold on the map."""
        return {
            "kappa": self.kappa_high,
            "delta": self.delta_low,
            "gamma": self.gamma_low,
            "rho_o": self.rho_high,
        }


def _pattern(kd: str, gamma_low: bool, rho_high: bool) -> Pattern:
    return Pattern(kd == "hi-lo", kd != "lo-hi", gamma_low, rho_high)


#: Cycled by map index. The first two are opposite on every threshold.
PATTERNS: tuple[Pattern, ...] = (
    _pattern("lo-hi", False, False),
    _pattern("hi-lo", True, True),
    _pattern("lo-lo", True, False),
    _pattern("hi-lo", False, True),
    _pattern("lo-hi", True, True),
    _pattern("lo-lo", False, True),
    _pattern("hi-lo", True, False),
    _pattern("lo-hi", False, True),
    _pattern("hi-lo", False, False),
    _pattern("lo-lo", True, True),
    _pattern("lo-hi", True, False),
    _pattern("lo-lo", False, False),
)


def holds(metric: str, value: float) -> bool:
    """True when the rule condition on ``metric`` (:data:`THRESHOLDS`) holds at ``value``."""
    _, op, thr = THRESHOLDS[metric]
    return value > thr if op == ">" else value < thr


# --- shape families -------------------------------------------------------------------
# Each takes the map's generator and returns a polygon (holes allowed) in metres, about
# the paper's 530 m x 400 m in extent.

Shape = Callable[[np.random.Generator], Polygon]


def _size(rng: np.random.Generator) -> tuple[float, float]:
    return float(rng.uniform(420.0, 600.0)), float(rng.uniform(320.0, 460.0))


def _rectangle(rng: np.random.Generator) -> Polygon:
    w, h = _size(rng)
    return box(0.0, 0.0, w, h)


def _convex(rng: np.random.Generator) -> Polygon:
    """A quadrilateral or hexagon with one vertex per side of the box (κ = 0, δ ≈ 0.5–0.7)."""
    w, h = _size(rng)
    if rng.random() < 0.5:
        pts = [
            (rng.uniform(0.2, 0.8) * w, 0.0),
            (w, rng.uniform(0.2, 0.8) * h),
            (rng.uniform(0.2, 0.8) * w, h),
            (0.0, rng.uniform(0.2, 0.8) * h),
        ]
    else:  # a hexagon with deep corner cuts
        cx, _ = rng.uniform(0.25, 0.4, 2) * (w, h)
        pts = [(cx, 0.0), (w - cx, 0.0), (w, h / 2), (w - cx, h), (cx, h), (0.0, h / 2)]
    return Polygon(pts).convex_hull


def _slit(rng: np.random.Generator) -> Polygon:
    """A rectangle cut by one or two pairs of thin slits that leave a narrow gap (γ low)."""
    w, h = _size(rng)
    poly = box(0.0, 0.0, w, h)
    n = int(rng.integers(1, 3))
    xs = np.sort(rng.uniform(0.25, 0.75, n)) * w
    if n == 2 and xs[1] - xs[0] < 120.0:
        xs = xs[:1]
    for x in xs:
        t = rng.uniform(10.0, 20.0)  # slit thickness
        gap = rng.uniform(MIN_PASSAGE_M + 10.0, 110.0)
        y_gap = rng.uniform(0.3, 0.7) * h
        poly = poly.difference(box(x - t / 2, -1.0, x + t / 2, y_gap - gap / 2))
        poly = poly.difference(box(x - t / 2, y_gap + gap / 2, x + t / 2, h + 1.0))
    return poly


def _rotated(shape: Shape) -> Shape:
    def draw(rng: np.random.Generator) -> Polygon:
        return affinity.rotate(shape(rng), float(rng.uniform(30.0, 60.0)), origin="centroid")

    return draw


def _pocket(rng: np.random.Generator) -> Polygon:
    """A U, an L or a comb: deep, wide pockets (κ high, γ either side)."""
    w, h = _size(rng)
    kind = int(rng.integers(3))
    poly = box(0.0, 0.0, w, h)
    if kind == 0:  # U: one pocket from the top
        arm = rng.uniform(70.0, 160.0)
        base = rng.uniform(70.0, 170.0)
        poly = poly.difference(box(arm, base, w - arm, h + 1.0))
    elif kind == 1:  # L: one corner removed
        cw, ch = rng.uniform(0.5, 0.75) * w, rng.uniform(0.5, 0.75) * h
        poly = poly.difference(box(w - cw, h - ch, w + 1.0, h + 1.0))
    else:  # comb: two or three pockets from the top
        k = int(rng.integers(2, 4))
        base = rng.uniform(60.0, 160.0)
        pitch = w / k
        for j in range(k):
            pw = rng.uniform(0.45, 0.7) * pitch
            x = j * pitch + (pitch - pw) / 2 + (pitch - pw) / 2 * (1 if j == k - 1 else 0)
            poly = poly.difference(box(x, base, min(x + pw, w - MIN_PASSAGE_M), h + 1.0))
    return poly


def _dumbbell(rng: np.random.Generator) -> Polygon:
    """Two rooms, vertically offset, joined by a narrow corridor (κ high, γ low)."""
    w, h = _size(rng)
    rw1, rw2 = rng.uniform(0.28, 0.4, 2) * w
    rh1, rh2 = rng.uniform(0.45, 0.65, 2) * h
    room1 = box(0.0, 0.0, rw1, rh1)
    room2 = box(w - rw2, h - rh2, w, h)
    cw = rng.uniform(MIN_PASSAGE_M + 10.0, 80.0)
    ym = rng.uniform(max(0.0, h - rh2) + cw, rh1) if rh1 > h - rh2 + cw else rh1 - cw / 2
    # An L-shaped corridor when the rooms do not overlap in y: along y = ym, then up.
    xm = rng.uniform(rw1 + cw, w - rw2 - cw) if w - rw2 - rw1 > 2 * cw else (rw1 + w - rw2) / 2
    c1 = box(rw1 - 1.0, ym - cw / 2, xm + cw / 2, ym + cw / 2)
    c2 = box(xm - cw / 2, ym - cw / 2, xm + cw / 2, h - rh2 + 1.0)
    c3 = box(xm - cw / 2, h - rh2 + (rh2 - cw) * rng.uniform(0.0, 0.5) - cw / 2, w - rw2 + 1.0,
             h - rh2 + (rh2 - cw) * rng.uniform(0.0, 0.5) + cw / 2)  # fmt: skip
    return shapely.union_all([room1, room2, c1, c2, c3])


def _holes(rng: np.random.Generator) -> Polygon:
    """A rectangle with one to four rectangular no-fly zones (κ = hole fraction)."""
    w, h = _size(rng)
    poly = box(0.0, 0.0, w, h)
    k = int(rng.integers(1, 5))
    big = rng.random() < 0.5
    for _ in range(k):
        frac = rng.uniform(0.08, 0.2) if big else rng.uniform(0.02, 0.07)
        hw = math.sqrt(frac * w * h) * rng.uniform(0.6, 1.4)
        hh = frac * w * h / hw
        hw, hh = min(hw, w - 2 * MIN_PASSAGE_M - 10), min(hh, h - 2 * MIN_PASSAGE_M - 10)
        x = rng.uniform(MIN_PASSAGE_M, w - MIN_PASSAGE_M - hw)
        y = rng.uniform(MIN_PASSAGE_M, h - MIN_PASSAGE_M - hh)
        hole = box(x, y, x + hw, y + hh)
        # A hole keeps a passage's width from the boundary and the other holes.
        inner = box(0, 0, w, h).buffer(-MIN_PASSAGE_M, join_style="mitre")
        others = [Polygon(r) for r in poly.interiors]
        if inner.contains(hole) and all(
            hole.distance(o) >= MIN_PASSAGE_M for o in others
        ):  # else skip it
            poly = poly.difference(hole)
    return poly


#: Families by (κ, δ) side and γ side; the generator picks one of the list at random.
FAMILIES: dict[str, Shape] = {
    "rectangle": _rectangle,
    "holes": _holes,
    "slit": _slit,
    "convex": _convex,
    "rotated-slit": _rotated(_slit),
    "rotated-pocket": _rotated(_pocket),
    "pocket": _pocket,
    "dumbbell": _dumbbell,
}
_BY_PATTERN: dict[tuple[str, bool], tuple[str, ...]] = {
    ("lo-hi", False): ("rectangle", "holes"),
    ("lo-hi", True): ("slit", "holes"),
    ("lo-lo", False): ("convex",),
    ("lo-lo", True): ("rotated-slit",),
    ("hi-lo", False): ("pocket", "holes", "rotated-pocket"),
    ("hi-lo", True): ("dumbbell", "pocket", "holes"),
}


def _kd(p: Pattern) -> str:
    return "hi-lo" if p.kappa_high else ("lo-lo" if p.delta_low else "lo-hi")


# --- one map --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GeneratedMap:
    """One map: its territory table (TOML-ready), family, pattern and static profile."""

    index: int
    family: str
    pattern: Pattern
    outer: tuple[tuple[float, float], ...]
    holes: tuple[tuple[tuple[float, float], ...], ...]
    obstacles: tuple[tuple[float, float, float], ...]  #: (x_m, y_m, radius_m)
    profile: StaticProfile
    seed: int  #: the map scenario's seed (its trials derive from it)
    attempts: int

    @property
    def name(self) -> str:
        return f"map{self.index:03d}-{self.family}"

    def territory_table(self, cell_size_m: float) -> dict[str, Any]:
        """The ``[territory]`` table of the map's scenario."""
        t: dict[str, Any] = {"outer": [list(p) for p in self.outer], "cell_size_m": cell_size_m}
        if self.holes:
            t["holes"] = [[list(p) for p in h] for h in self.holes]
        if self.obstacles:
            t["obstacles"] = [{"center_m": [x, y], "radius_m": r} for x, y, r in self.obstacles]
        return t


def _ring(coords: Any) -> tuple[tuple[float, float], ...]:
    pts = [(_r(x), _r(y)) for x, y in list(coords)[:-1]]
    out = [p for i, p in enumerate(pts) if p != pts[i - 1]]  # rounding may merge neighbours
    return tuple(out)


def _r(v: float) -> float:
    return round(round(float(v) / ROUND_M) * ROUND_M, 1) + 0.0  # + 0.0: no "-0.0"


def _normalise(poly: Polygon) -> Polygon | None:
    """One polygon at the origin with rounded coordinates, or None (split or degenerate)."""
    poly = shapely.make_valid(poly)
    if poly.geom_type != "Polygon" or poly.area <= 0.0:
        return None
    poly = shapely.simplify(poly, 0.05)
    x0, y0, _, _ = poly.bounds
    poly = affinity.translate(poly, -x0, -y0)
    outer = _ring(poly.exterior.coords)
    holes = [_ring(r.coords) for r in poly.interiors]
    if len(outer) < 3 or any(len(h) < 3 for h in holes):
        return None
    out = Polygon(outer, holes)
    return out if out.is_valid and out.geom_type == "Polygon" else None


def _on_side(prof: StaticProfile, want: Mapping[str, bool], metrics: tuple[str, ...]) -> bool:
    for m in metrics:
        v = getattr(prof, m)
        thr = THRESHOLDS[m][2]
        if holds(m, v) != want[m] or abs(v - thr) < MARGIN:
            return False
    return True


def _place_obstacles(
    territory: Territory, rho_high: bool, rng: np.random.Generator
) -> Obstacles | None:
    lo, hi = RHO_HIGH if rho_high else RHO_LOW
    if not rho_high and rng.random() < 0.25:
        return Obstacles()  # some maps with no obstacle at all
    count = int(rng.integers(3, 11)) if rho_high else int(rng.integers(1, 5))
    density = float(rng.uniform(max(lo, 0.005), hi))
    spec = RandomObstacles(count=count, density=(density, density), clearance_m=10.0)
    from chaoswarm.mission.draw import draw_obstacles

    try:
        return draw_obstacles(territory, spec, rng)
    except ScenarioError:  # no room at this density in this shape: the caller redraws
        return None


def generate_map(seed: int, index: int) -> GeneratedMap:
    """Map ``index`` of ``seed``: a territory on the sides of :data:`PATTERNS` ``[index % 12]``.

    Raises
    ------
    ScenarioError
        No draw hit the pattern within :data:`MAX_ATTEMPTS` (a defect of a family).
    """
    pattern = PATTERNS[index % len(PATTERNS)]
    want = pattern.wants()
    rng = rng_for(seed, Stream.MAPS, index)
    names = _BY_PATTERN[(_kd(pattern), pattern.gamma_low)]
    for attempt in range(1, MAX_ATTEMPTS + 1):
        family = names[int(rng.integers(len(names)))]
        poly = _normalise(FAMILIES[family](rng))
        if poly is None:
            continue
        territory = Territory(
            np.asarray(poly.exterior.coords)[:-1],
            [np.asarray(r.coords)[:-1] for r in poly.interiors],
        )
        if not _on_side(static_profile(territory), want, ("kappa", "delta", "gamma")):
            continue
        obstacles = _place_obstacles(territory, pattern.rho_high, rng)
        if obstacles is None:
            continue
        obs = tuple(
            (_r(c[0]), _r(c[1]), _r(r))
            for c, r in zip(obstacles.center_m, obstacles.radius_m, strict=True)
        )
        final = Territory(
            np.asarray(poly.exterior.coords)[:-1],
            [np.asarray(r.coords)[:-1] for r in poly.interiors],
            Obstacles(
                np.array([o[:2] for o in obs], dtype=np.float64).reshape(-1, 2),
                np.array([o[2] for o in obs], dtype=np.float64),
            ),
        )
        prof = static_profile(final)
        if not _on_side(prof, want, tuple(THRESHOLDS)):
            continue
        return GeneratedMap(
            index=index,
            family=family,
            pattern=pattern,
            outer=_ring(poly.exterior.coords),
            holes=tuple(_ring(r.coords) for r in poly.interiors),
            obstacles=obs,
            profile=prof,
            seed=int(rng.integers(0, 2**31)),
            attempts=attempt,
        )
    raise ScenarioError(
        "maps", f"map {index} of seed {seed}", f"a draw on the sides {want} (family defect)"
    )


# --- scenarios and files --------------------------------------------------------------

#: The base when none is given: the fleet and mission of ``scenarios/paper.toml``.
PAPER_BASE: dict[str, Any] = {
    "name": "paper",
    "seed": 0,
    "territory": {"outer": [[0.0, 0.0], [530.0, 0.0], [530.0, 400.0], [0.0, 400.0]],
                  "cell_size_m": 10.0},
    "mission": {"duration_s": 60.0, "tick_s": 0.1, "mode": "adaptive", "plant": "grid"},
    "fleet": [{"model": "matrice300", "count": 3, "cruise_speed_mps": 12.0,
               "scan_width_m": 40.0, "battery_wh": 593.0}],
}  # fmt: skip


def map_scenario_dict(base_raw: Mapping[str, Any], m: GeneratedMap) -> dict[str, Any]:
    """The base scenario's raw table with the map's name, seed and territory.

    The base's fleet, mission and other sections are kept; a launch point (``start_m``)
    is dropped, since it need not lie inside the new territory.
    """
    raw = {k: v for k, v in base_raw.items() if k not in ("name", "seed", "description")}
    cell = float(base_raw.get("territory", {}).get("cell_size_m", 10.0))
    mission = {k: v for k, v in dict(base_raw.get("mission", {})).items() if k != "start_m"}
    p = m.profile
    out: dict[str, Any] = {
        "name": m.name,
        "seed": m.seed,
        "description": (
            f"generated map {m.index} ({m.family}): kappa={p.kappa:.3f} rho_o={p.rho_o:.3f} "
            f"gamma={p.gamma:.3f} delta={p.delta:.3f}"
        ),
        **raw,
        "territory": m.territory_table(cell),
    }
    if mission:
        out["mission"] = mission
    elif "mission" in out:
        del out["mission"]
    return out


def to_toml(doc: Mapping[str, Any]) -> str:
    """A scenario table as TOML text (the subset scenarios use), deterministic.

    Scalars first, then ``[table]`` sections (nested as ``[a.b]``), then ``[[array]]``
    tables; lists of tables inside a section are written inline.
    """
    lines: list[str] = []
    _emit(doc, [], lines)
    return "\n".join(lines).strip() + "\n"


def _emit(table: Mapping[str, Any], path: list[str], lines: list[str]) -> None:
    scalars = {k: v for k, v in table.items() if not _is_table(v) and not _is_table_array(v)}
    if path and (scalars or not any(_is_table(v) for v in table.values())):
        lines += ["", f"[{'.'.join(path)}]"]
    lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in scalars.items()]
    for k, v in table.items():
        if _is_table(v):
            _emit(v, [*path, toml_key(k)], lines)
    for k, v in table.items():
        if _is_table_array(v):
            for item in v:
                lines += ["", f"[[{'.'.join([*path, toml_key(k)])}]]"]
                lines += [f"{toml_key(kk)} = {toml_value(vv)}" for kk, vv in item.items()]


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


#: Columns of maps.csv.
CSV_COLUMNS = (
    "file",
    "name",
    "family",
    "kappa",
    "rho_o",
    "gamma",
    "delta",
    "Q",
    "rule1_kappa",
    "rule2_rho_o",
    "rule3_gamma",
    "rule8_delta",
    "area_m2",
    "holes",
    "obstacles",
    "seed",
)


def csv_row(file: str, m: GeneratedMap) -> dict[str, Any]:
    """One maps.csv row: the static profile and which static rule conditions hold."""
    p = m.profile
    area = Polygon(m.outer, m.holes).area
    return {
        "file": file,
        "name": m.name,
        "family": m.family,
        **{k: round(float(getattr(p, k)), 6) for k in ("kappa", "rho_o", "gamma", "delta", "Q")},
        **{f"rule{THRESHOLDS[k][0]}_{k}": int(holds(k, getattr(p, k))) for k in THRESHOLDS},
        "area_m2": round(float(area), 1),
        "holes": len(m.holes),
        "obstacles": len(m.obstacles),
        "seed": m.seed,
    }


def generate_maps(
    base_raw: Mapping[str, Any], count: int, seed: int, *, base_source: str | None = None
) -> list[tuple[GeneratedMap, dict[str, Any]]]:
    """``count`` maps of ``seed`` and their scenario tables, each validated as a scenario.

    Raises
    ------
    ScenarioError
        ``count`` < 1, or a map's scenario fails validation (naming the map).
    """
    from chaoswarm.mission.draw import prepare

    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ScenarioError("--count", count, "an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError("--seed", seed, "an integer >= 0")
    out = []
    for i in range(count):
        m = generate_map(seed, i)
        doc = map_scenario_dict(base_raw, m)
        sc = scenario_from_dict(doc, source=f"{m.name} (from {base_source or 'base'})")
        prepare(sc, sc.seed)  # the launch and any random obstacles of the base draw
        out.append((m, doc))
    return out


__all__ = [
    "CSV_COLUMNS",
    "FAMILIES",
    "PAPER_BASE",
    "PATTERNS",
    "THRESHOLDS",
    "GeneratedMap",
    "Pattern",
    "csv_row",
    "generate_map",
    "generate_maps",
    "holds",
    "map_scenario_dict",
    "to_toml",
]
