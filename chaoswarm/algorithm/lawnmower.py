"""The lawnmower baseline: boustrophedon strips over the free area, re-planned when a drone drops.

The plan (docs/baselines.md, "The lawnmower"):

1. **Strips.** Lanes run along the longer side of Ω's bounding box, one swath apart (the
   smallest scan width of the fleet, 2 × the scan radius, so any drone can fly any strip
   without a gap): ⌈H / swath⌉ lanes, evenly spaced, the outer ones half a swath inside the
   box (exactly one swath apart when H is a whole number of swaths). Each lane is clipped to
   the free area (Ω minus holes and obstacle discs grown by 2 m): every free interval is a
   *strip*, flown from half a swath inside each end (the footprint reaches the end).
2. **Tour and partition.** The strips form one serpentine tour (lane by lane, alternating
   direction, intervals in the direction of travel), so consecutive strips are adjacent.
   The tour is cut into one contiguous piece per drone of equal strip length (equal free
   area); a cut may split a strip.
3. **Ordering and assignment.** A piece is flown from whichever of its two ends is nearer
   the drone's launch point; pieces go to drones by the assignment that minimises the total
   launch-to-first-strip transit (Hungarian method, ``scipy.optimize.linear_sum_assignment``).
4. **Transit.** A straight leg is kept when it stays a turn radius (v / ω) inside the free
   area; otherwise (an obstacle, a hole or a concave boundary in the way) it follows the
   shortest 8-connected path on a half-cell lattice (:class:`TransitRouter`). A drone pressed
   on a wall re-routes to its next waypoint along the lattice.
5. **Re-plan** (``lawnmower`` only, not ``lawnmower_static``). When a drone turns inactive
   in the observation (lost, empty, returning home), its unflown strips (the rest of the
   strip it was on, from its last reported position, and every strip after it) go, one by
   one in its flight order, to the active drone with the least cost = its remaining route
   length + the transit from its route's end to the strip's nearer end; that drone appends
   the strip to its route. The re-plan is logged as an Event ``"replan"``.

A drone that has flown its whole route flies it back (as before the re-plan existed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Point

from chaoswarm.algorithm.baseline_base import WaypointFollower
from chaoswarm.algorithm.params import Params
from chaoswarm.core.geometry import Area
from chaoswarm.core.plant import Commands, Event, Observation

#: obstacle discs grow by this much before lanes are clipped to the free area, m
LANE_MARGIN_M = 2.0
#: obstacle discs grow by this much for the transit clearance test, m
TRANSIT_MARGIN_M = 0.5
_VIA, _START, _END = 0, 1, 2  # waypoint kinds: a transit point, a strip's start, its end


@dataclass(frozen=True, slots=True)
class Strip:
    """One straight sweep from ``a`` to ``b`` (each (2,), metres)."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]

    @property
    def length_m(self) -> float:
        return float(np.hypot(*(self.b - self.a)))

    def flipped(self) -> Strip:
        return Strip(self.b, self.a)

    def point_at(self, s_m: float) -> NDArray[np.float64]:
        """The point ``s_m`` metres from ``a`` toward ``b``."""
        L = self.length_m
        return self.a + (self.b - self.a) * (s_m / L if L > 0 else 0.0)

    def inset(self, d_m: float) -> Strip:
        """Both ends pulled in by ``d_m`` (a strip shorter than 2·d_m shrinks to its middle)."""
        d = min(d_m, 0.5 * self.length_m)
        return Strip(self.point_at(d), self.point_at(self.length_m - d))


def free_area(area: Area, margin_m: float) -> shapely.Geometry:
    """Ω minus its obstacle discs grown by ``margin_m`` (holes are already out of Ω)."""
    ob = area.obstacles
    discs = [
        Point(c).buffer(r + margin_m, quad_segs=8)
        for c, r in zip(ob.center_m, ob.radius_m, strict=True)
    ]
    return area.polygon.difference(shapely.union_all(discs)) if discs else area.polygon


def lane_intervals(free: shapely.Geometry, swath_m: float) -> list[Strip]:
    """The free intervals of lanes ``swath_m`` apart, in serpentine tour order.

    Lanes run along the longer side of the bounding box of ``free``; ``ceil(H / swath)``
    lanes from half a swath above its lower edge to half a swath below its upper edge
    (exactly one swath apart when H is a multiple of it).
    """
    x0, y0, x1, y1 = free.bounds
    along_x = (x1 - x0) >= (y1 - y0)
    u0, u1, v0, v1 = (x0, x1, y0, y1) if along_x else (y0, y1, x0, x1)
    n = max(1, math.ceil((v1 - v0) / swath_m - 1e-9))
    vs = [0.5 * (v0 + v1)] if n == 1 else np.linspace(v0 + swath_m / 2, v1 - swath_m / 2, n)
    out: list[Strip] = []
    for k, v in enumerate(vs):
        ends = [(u0 - 1.0, v), (u1 + 1.0, v)]
        line = LineString(ends if along_x else [(y, x) for x, y in ends])
        cut = free.intersection(line)
        ivals = sorted(
            (min(c), max(c))
            for g in getattr(cut, "geoms", [cut])
            if isinstance(g, LineString) and not g.is_empty
            for c in [[p[0 if along_x else 1] for p in g.coords]]
        )
        if k % 2:
            ivals = [(b, a) for a, b in reversed(ivals)]
        for a, b in ivals:
            pa, pb = ((a, v), (b, v)) if along_x else ((v, a), (v, b))
            out.append(Strip(np.array(pa, float), np.array(pb, float)))
    return out


def split_tour(strips: list[Strip], n: int) -> list[list[Strip]]:
    """``n`` contiguous pieces of the tour with equal strip length (a cut may split a strip)."""
    pieces: list[list[Strip]] = [[] for _ in range(n)]
    quota = sum(s.length_m for s in strips) / n
    k, room = 0, quota
    for s in strips:
        while k < n - 1 and s.length_m > room + 1e-9:
            if room > 1e-9:
                cut = s.point_at(room)
                pieces[k].append(Strip(s.a, cut))
                s = Strip(cut, s.b)
            k, room = k + 1, quota
        pieces[k].append(s)
        room -= s.length_m
    return pieces


def _ends(piece: list[Strip]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return piece[0].a, piece[-1].b


def assign_pieces(pieces: list[list[Strip]], starts_m: NDArray[np.float64]) -> list[list[Strip]]:
    """Each drone's piece, oriented to start at the end nearer its launch ((n, 2) metres).

    Pieces go to drones by the assignment minimising the total transit to the first strip.
    """
    n = len(starts_m)
    cost = np.zeros((n, len(pieces)))
    for k, piece in enumerate(pieces):
        if piece:
            a, b = _ends(piece)
            cost[:, k] = np.minimum(
                np.linalg.norm(starts_m - a, axis=1), np.linalg.norm(starts_m - b, axis=1)
            )
    rows, cols = linear_sum_assignment(cost)
    out: list[list[Strip]] = [[] for _ in range(n)]
    for i, k in zip(rows, cols, strict=True):
        piece = pieces[k]
        if piece:
            a, b = _ends(piece)
            if np.linalg.norm(starts_m[i] - b) < np.linalg.norm(starts_m[i] - a):
                piece = [s.flipped() for s in reversed(piece)]
        out[i] = list(piece)
    return out


class TransitRouter:
    """Legs between strips that keep clear of obstacles, holes and a concave boundary.

    A straight leg is kept when it stays ``sight_m`` inside the free area (a drone turning
    onto it at its rate limit swings out by about its turn radius); otherwise the leg follows
    the shortest path on a lattice of half the coverage cell, whose points keep half a lattice
    diagonal of clearance (an edge between two points then stays free, and a gap a point-mass
    drone fits through on the grid plant is a gap the router finds), shortened by jumping from
    each kept point to the farthest point in clear sight.

    Parameters
    ----------
    area
        Ω with its obstacles.
    cell_size_m
        The coverage grid's cell, m (the lattice spacing is half of it).
    sight_m
        Clearance a straight leg keeps, m.
    """

    def __init__(self, area: Area, cell_size_m: float, sight_m: float) -> None:
        free = free_area(area, TRANSIT_MARGIN_M)
        self.sight_region = free.buffer(-max(sight_m - TRANSIT_MARGIN_M, 0.0))
        shapely.prepare(self.sight_region)
        x0, y0, x1, y1 = area.bounds_m
        c = 0.5 * cell_size_m
        xs, ys = np.arange(x0 + c / 2, x1, c), np.arange(y0 + c / 2, y1, c)
        gx, gy = np.meshgrid(xs, ys)
        inner = free.buffer(-c / math.sqrt(2.0))
        ok = shapely.contains_xy(inner, gx, gy) if not inner.is_empty else np.zeros_like(gx, bool)
        self.nodes = np.stack([gx[ok], gy[ok]], axis=1)
        ids = np.full(gx.shape, -1)
        ids[ok] = np.arange(int(ok.sum()))
        rows, cols, w = [], [], []
        ny, nx = gx.shape
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = ids[: ny - dy, max(0, -dx) : nx - max(0, dx)]
            b = ids[dy:, max(0, dx) : nx + min(0, dx)]
            keep = (a >= 0) & (b >= 0)
            rows.append(a[keep])
            cols.append(b[keep])
            w.append(np.full(int(keep.sum()), c * math.hypot(dx, dy)))
        m = len(self.nodes)
        r, cc, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        g = csr_matrix((ww, (r, cc)), shape=(m, m))
        self.graph = (g + g.T).tocsr()  # both directions once, not converted on every search
        self.tree = cKDTree(self.nodes) if m else None

    def nearest_node(self, p: NDArray[np.float64]) -> int:
        """Index of the lattice point nearest ``p`` (-1 on a lattice with no point)."""
        if self.tree is None:
            return -1
        # The tree's few nearest, then the lowest index among the exactly nearest (a lane end
        # is often equidistant from four lattice points: the choice must not depend on the tree).
        _, cand = self.tree.query(p, k=min(8, len(self.nodes)))
        cand = np.sort(np.atleast_1d(cand))
        return int(cand[np.argmin(np.linalg.norm(self.nodes[cand] - p, axis=1))])

    def clear(self, p: NDArray[np.float64], q: NDArray[np.float64]) -> bool:
        """True when the straight leg p → q keeps ``sight_m`` of clearance."""
        if np.allclose(p, q):
            return bool(shapely.covers(self.sight_region, Point(p)))
        return bool(self.sight_region.covers(LineString([p, q])))

    def via(
        self, p: NDArray[np.float64], q: NDArray[np.float64], *, force: bool = False
    ) -> list[NDArray[np.float64]]:
        """Transit points strictly between ``p`` and ``q``.

        [] when the straight leg is clear (unless ``force``: a drone pressed on a wall goes
        by the lattice point nearest it first) or when the lattice does not join them.
        """
        if (not force and self.clear(p, q)) or len(self.nodes) == 0:
            return []
        src, dst = self.nearest_node(p), self.nearest_node(q)
        pred = self._tree_to(src, dst, 3.0 * float(np.hypot(*(q - p))) + 50.0)
        if dst != src and pred[dst] < 0:
            return []  # not connected: fly straight, the plant slides along the wall
        path = [dst]
        while path[-1] != src:
            path.append(int(pred[path[-1]]))
        nodes = list(self.nodes[path[::-1]])
        if force:
            return [nodes[0], *self._pulled([*nodes, q])[1:-1]]
        return self._pulled([p, *nodes, q])[1:-1]

    def _tree_to(self, src: int, dst: int, limit_m: float) -> NDArray[np.int32]:
        """Shortest-path predecessors from ``src``, searched out to ``limit_m`` first (fast),
        the whole lattice when ``dst`` lies farther."""
        _, pred = dijkstra(self.graph, indices=src, return_predecessors=True, limit=limit_m)
        if dst != src and pred[dst] < 0:
            _, pred = dijkstra(self.graph, indices=src, return_predecessors=True)
        return pred

    def _pulled(self, pts: list[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
        """The path shortened: from each kept point, jump to the farthest point in clear sight."""
        out, i = [pts[0]], 0
        arr = np.asarray(pts)
        while i < len(pts) - 1:
            lines = shapely.linestrings(
                np.stack([np.broadcast_to(arr[i], arr[i + 1 :].shape), arr[i + 1 :]], axis=1)
            )
            seen = np.flatnonzero(shapely.covers(self.sight_region, lines))
            i = i + 1 + (int(seen[-1]) if len(seen) else 0)
            out.append(pts[i])
        return out


def _path_length(p: NDArray[np.float64], pts: NDArray[np.float64]) -> float:
    """Length of the polyline p → pts[0] → pts[1] → ..., m."""
    if len(pts) == 0:
        return 0.0
    legs = np.diff(np.vstack([p, pts]), axis=0)
    return float(np.hypot(legs[:, 0], legs[:, 1]).sum())


class LawnmowerStatic(WaypointFollower):
    """Boustrophedon pieces of one serpentine tour, one per drone; never re-planned."""

    replans: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        sp = self.setup
        n = sp.fleet.n
        self.swath_m = float(np.min(sp.fleet.scan_width_m))
        # A straight transit keeps a turn radius v/ω of clearance (half a cell at least).
        turn_m = float(np.max(sp.fleet.cruise_speed_mps / sp.fleet.max_turn_rate_radps))
        self.router = TransitRouter(sp.area, self.grid.cell_size_m, max(turn_m, self.reach_m))
        raw = lane_intervals(free_area(sp.area, LANE_MARGIN_M), self.swath_m)
        self.strips = [s.inset(self.swath_m / 2) for s in raw]
        self.plans = assign_pieces(split_tour(self.strips, n), sp.start_pos_m)
        self.wp_strip: list[NDArray[np.int_]] = [np.zeros(0, int) for _ in range(n)]
        self.wp_kind: list[NDArray[np.int_]] = [np.zeros(0, int) for _ in range(n)]
        self.done = np.zeros(n, bool)
        self.was_active = np.ones(n, bool)
        self.seen_m = sp.start_pos_m.astype(float).copy()
        for i in range(n):
            self._append(i, sp.start_pos_m[i], self.plans[i], first=0)

    def _append(self, i: int, frm: NDArray[np.float64], strips: list[Strip], first: int) -> None:
        """Add ``strips`` (indices ``first``... in ``plans[i]``) to drone i's route from ``frm``."""
        pts, ks, kinds = [], [], []
        for k, s in enumerate(strips, start=first):
            via = self.router.via(frm, s.a)
            pts += [*via, s.a, s.b]
            ks += [k] * (len(via) + 2)
            kinds += [_VIA] * len(via) + [_START, _END]
            frm = s.b
        if pts:
            self.routes[i] = np.vstack([self.routes[i], np.asarray(pts)])
            self.wp_strip[i] = np.concatenate([self.wp_strip[i], ks])
            self.wp_kind[i] = np.concatenate([self.wp_kind[i], kinds])

    def _route_done(self, i: int, obs: Observation) -> None:
        self.done[i] = True
        super()._route_done(i, obs)

    def unflown(self, i: int) -> list[Strip]:
        """Drone i's strips not yet flown: the rest of its current strip, then the ones after."""
        if self.done[i]:
            return []
        j, kinds, ks = int(self.idx[i]), self.wp_kind[i], self.wp_strip[i]
        out = [self.plans[i][int(ks[m])] for m in range(j, len(kinds)) if kinds[m] == _END]
        if out and kinds[j] == _END:  # on the strip: fly on from its last reported position
            s = out[0]
            d = s.b - s.a
            t = float(np.clip(np.dot(self.seen_m[i] - s.a, d) / max(np.dot(d, d), 1e-12), 0, 1))
            out[0] = Strip(s.a + t * d, s.b)
        return out

    def remaining_m(self, i: int) -> float:
        """Length of drone i's route still to fly from its last reported position, m."""
        if self.done[i]:
            return 0.0
        return _path_length(self.seen_m[i], self.routes[i][int(self.idx[i]) :])

    def _unblock(self, i: int, pos: NDArray[np.float64]) -> None:
        """Drone i is pressed on a wall: reach its next waypoint along the lattice instead."""
        j = int(self.idx[i])
        if j >= len(self.routes[i]):
            return
        via = self.router.via(pos, self.routes[i][j], force=True)
        if not via or (len(via) == 1 and np.hypot(*(via[0] - pos)) < 1.0):
            return
        k = len(via)
        self.routes[i] = np.insert(self.routes[i], j, np.asarray(via), axis=0)
        self.wp_strip[i] = np.insert(self.wp_strip[i], j, [self.wp_strip[i][j]] * k)
        self.wp_kind[i] = np.insert(self.wp_kind[i], j, [_VIA] * k)

    def step(self, obs: Observation, theta: Params, dt_s: float) -> Commands:
        ok = obs.active & obs.reporting & np.all(np.isfinite(obs.pos_m), axis=1)
        # A stale report (GNSS dropout, lost link) looks like a drone that did not move.
        for i in np.flatnonzero(self._blocked(obs, dt_s) & ok & ~self.done):
            self._unblock(int(i), obs.pos_m[i])
        self.seen_m[ok] = obs.pos_m[ok]
        lost = np.flatnonzero(self.was_active & ~obs.active)
        self.was_active &= obs.active
        if len(lost) and self.replans:
            self._replan(obs.t_s, [int(i) for i in lost], np.flatnonzero(obs.active))
        self._follow(obs, dt_s)
        return self._commands(obs)

    def _replan(self, t_s: float, lost: list[int], alive: NDArray[np.int_]) -> None:
        """Give the lost drones' unflown strips, one by one, to the cheapest active drone."""
        orphans = [s for i in lost for s in self.unflown(i)]
        for i in lost:
            self.done[i] = True  # its strips are handed over: never hand them over twice
        if not orphans or len(alive) == 0:
            return
        cost = {int(j): self.remaining_m(j) for j in alive}
        tail = {int(j): self._tail(j) for j in alive}
        given: dict[int, list[Strip]] = {int(j): [] for j in alive}
        for s in orphans:
            far = {j: min(np.hypot(*(s.a - tail[j])), np.hypot(*(s.b - tail[j]))) for j in cost}
            j = min(cost, key=lambda j: (cost[j] + far[j], j))
            if np.hypot(*(s.b - tail[j])) < np.hypot(*(s.a - tail[j])):
                s = s.flipped()
            given[j].append(s)
            cost[j] += far[j] + s.length_m
            tail[j] = s.b
        for j, strips in given.items():
            if strips:
                self._hand_over(j, strips)
        self._events.append(
            Event(
                t_s,
                "replan",
                None,
                {
                    "drones": lost,
                    "strips": len(orphans),
                    "to": sorted(j for j, s in given.items() if s),
                    "length_m": round(sum(s.length_m for s in orphans), 6),
                },
            )
        )

    def _tail(self, j: int) -> NDArray[np.float64]:
        """Where drone j's route ends (its last reported position once it has none left)."""
        return self.seen_m[j] if self.done[j] or not len(self.routes[j]) else self.routes[j][-1]

    def _hand_over(self, j: int, strips: list[Strip]) -> None:
        """Append ``strips`` to drone j's route (a drone that had finished starts afresh)."""
        if self.done[j] or not len(self.routes[j]):
            self.routes[j] = np.zeros((0, 2))
            self.wp_strip[j] = np.zeros(0, int)
            self.wp_kind[j] = np.zeros(0, int)
            self.idx[j] = 0
            self.done[j] = False
            frm = self.seen_m[j]
        else:
            frm = self.routes[j][-1]
        first = len(self.plans[j])
        self.plans[j] = [*self.plans[j], *strips]
        self._append(j, frm, strips, first)


class Lawnmower(LawnmowerStatic):
    """:class:`LawnmowerStatic` that re-plans a lost or returning drone's unflown strips."""

    replans: bool = True
