"""The onboard guards: obstacle guard, geofence and neighbour guard (collision prevention).

Each guard caps the commanded ground velocity's approach toward a hazard at the speed the
drone can still kill before its margin (:func:`braking_speed_mps`, :func:`cap_approach`),
keeping the tangential part (the slide along the hazard):

* :class:`ObstacleGuard`: the obstacle discs, seen by a range sensor (true geometry);
* :class:`Geofence`: Ω's outline and hole rings (:func:`geofence_velocity` on
  :class:`BoundarySegments`), on the navigation solution;
* :class:`NeighbourGuard`: the other drones as moving discs, from the relayed telemetry.

Each is *armed* once per mission tick only when some drone can reach its hazard during
the tick (a provable bound), and then applied at every autopilot step. The obstacle guard
scans the few (drone, disc) pairs a stopping-distance bound keeps (:func:`_stop_bound_m`)
in one compiled loop (:mod:`sim3d._guard_kernel`; it replaced a scan in Python floats,
which had bought ~11 % of ``bench/sitl_speed.py``'s mission over the dense form),
bit-identical to the dense numpy form, which stays as its fallback (two discs at once,
many pairs); the neighbour guard's scan is compiled the same way. The geofence runs one
compiled loop (:mod:`sim3d._fence_kernel`, bit-identical
to its numpy form :func:`_geofence_dense`, which stays as the reference and as the fallback
for a drone capped by two segments at once): the numpy form's ~40 small calls were ~7 % of
that mission.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import shapely
from numpy.typing import NDArray

from chaoswarm.core.airframes import Airframe
from chaoswarm.core.geometry import Obstacles

from ._fence_kernel import contains_kernel, distance_kernel, fence_kernel
from ._guard_kernel import hypot_matches_python, neighbour_kernel, obstacle_kernel

__all__ = [
    "GEOFENCE_MARGIN_M",
    "GUARD_BRAKE_FRACTION",
    "GUARD_MARGIN_M",
    "GUARD_REACTION_S",
    "NEIGHBOUR_MARGIN_M",
    "BoundarySegments",
    "CommandVelocity",
    "DroneBodies",
    "Geofence",
    "NeighbourGuard",
    "ObstacleGuard",
    "braking_speed_mps",
    "cap_approach",
    "geofence_velocity",
]

GUARD_MARGIN_M = 3.0  #: obstacle guard: keep this much air between the airframe and a disc
GUARD_REACTION_S = 0.6  #: guard: reaction time assumed before braking (velocity-loop lag)
GUARD_BRAKE_FRACTION = 0.5  #: guard: braking uses this share of g·tan(max_tilt)
GEOFENCE_MARGIN_M = 2.0  #: geofence: stop this far inside Ω (+ 3σ of the nav error)
GEOFENCE_RETURN_S = 2.0  #: geofence: inside the margin, pull back at (depth / this), ...
GEOFENCE_RETURN_MAX_MPS = 2.0  #: ... at most this fast
NEIGHBOUR_MARGIN_M = 3.0  #: neighbour guard: air kept between two airframes (+ 3√2 σ_nav)
NEIGHBOUR_ARM_SLACK_M = 5.0  #: neighbour guard arming: slack for telemetry age (+ 6√2 σ_nav)
NEIGHBOUR_STALE_S = 1.0  #: neighbour guard: arm every tick while a relayed report is older
#: Slack of the guards' skip test (:func:`_stop_bound_m`): relative, and m.
#: A (drone, hazard) pair farther than its stopping distance grown by this much provably
#: gets an exactly zero correction from the full computation (see :func:`_stop_bound_m`).
_SKIP_REL = 1e-9
_SKIP_ABS_M = 1e-6
#: Up to this many (drone, disc) pairs the obstacle guard scans them in plain Python
#: (~0.3 µs a pair); beyond, numpy's fixed ~15 µs of calls is the cheaper scan.
_SCALAR_PAIRS_MAX = 64
#: ``shapely.contains_xy`` minus its Python wrapper (argument juggling and a ``prepare``
#: call per call, ~3 µs of the ~4 µs at three drones); the wrapper's body is this ufunc.
_contains_xy = getattr(getattr(shapely, "lib", None), "contains_xy", shapely.contains_xy)
FloatArray = NDArray[np.float64]  #: a float64 array (the shapes are in each docstring)
#: (n,) track (rad) and speed (m/s) of a command, or the two (n, 2) of a velocity pair
TrackSpeed = tuple[FloatArray, FloatArray]
#: a float or an array of them (:func:`_stop_bound_m` serves both scans)
_F = TypeVar("_F", float, FloatArray)


@dataclass(frozen=True, slots=True, eq=False)
class BoundarySegments:
    """The straight segments of Ω's outline and hole rings, for the geofence.

    Precomputed once per territory: segment j runs from ``start_m[j]`` to
    ``start_m[j] + delta_m[j]``. Zero-length segments are dropped. Every vertex is the end
    of exactly one segment and the start of the next (the rings are closed), which
    :func:`geofence_velocity` uses to avoid counting a vertex twice. The polygon itself
    (prepared) answers the inside test.
    """

    start_m: FloatArray  #: (s, 2) segment start points, m
    delta_m: FloatArray  #: (s, 2) end − start, m
    len2_m2: FloatArray  #: (s,) squared lengths, m²
    polygon: Any  #: the shapely polygon (prepared), for :meth:`contains`
    #: contiguous (ax, ay, dx, dy, 1/len²), each (s,): the hot loop's operands
    _cols: tuple[FloatArray, ...] = field(init=False, repr=False, compare=False)
    #: (e, 4) every ring edge (x0, y0, x1, y1) as the rings give it, for the compiled
    #: inside test; None where shapely alone answers (an invalid polygon)
    _edges: FloatArray | None = field(init=False, repr=False, compare=False)
    _edge_margin_m: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a, d = self.start_m, self.delta_m
        cols = (a[:, 0], a[:, 1], d[:, 0], d[:, 1], 1.0 / self.len2_m2)
        object.__setattr__(self, "_cols", tuple(np.ascontiguousarray(c) for c in cols))
        edges = None
        if self.polygon.is_valid:  # the even-odd rule is shapely's answer on valid rings
            rings = [np.asarray(r.coords, dtype=np.float64)[:, :2] for r in self._rings()]
            edges = np.concatenate([np.hstack([r[:-1], r[1:]]) for r in rings])
        object.__setattr__(self, "_edges", edges)
        # far above the few-ulp round-off of a crossing's x, far below any real distance
        scale = max((float(np.abs(e).max()) for e in [a, d] if e.size), default=0.0)
        object.__setattr__(self, "_edge_margin_m", 1e-9 * (1.0 + scale))

    def _rings(self) -> tuple[Any, ...]:
        return (self.polygon.exterior, *self.polygon.interiors)

    @classmethod
    def from_polygon(cls, polygon: Any) -> BoundarySegments:
        """Segments of a shapely polygon's exterior and interior rings (holes)."""
        starts, deltas = [], []
        for ring in (polygon.exterior, *polygon.interiors):  # = _rings()
            xy = np.asarray(ring.coords, dtype=np.float64)[:, :2]  # closed: last == first
            d = np.diff(xy, axis=0)
            keep = np.hypot(d[:, 0], d[:, 1]) > 1e-9
            starts.append(xy[:-1][keep])
            deltas.append(d[keep])
        a = np.concatenate(starts).reshape(-1, 2)
        d = np.concatenate(deltas).reshape(-1, 2)
        shapely.prepare(polygon)
        return cls(a, d, np.einsum("sj,sj->s", d, d), polygon)

    def nearest(self, xy_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Nearest point of every segment to every position.

        Parameters
        ----------
        xy_m
            (n, 2) positions, m.

        Returns
        -------
        to_wall_m, t, dist_m
            (n, s, 2) vector from each position to its nearest point on each segment, m;
            (n, s) that point's parameter along the segment in [0, 1]; (n, s) distances, m.
        """
        wx, wy, t, dist = self._components(xy_m)
        return np.stack([wx, wy], axis=-1), t, dist

    def _components(
        self, xy_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`nearest` as (n, s) components wx, wy, t, dist (no (n, s, 2) temporaries)."""
        ax, ay, dx, dy, inv = self._cols
        rx = xy_m[:, 0:1] - ax
        ry = xy_m[:, 1:2] - ay
        t = rx * dx
        t += ry * dy
        t *= inv
        np.maximum(t, 0.0, out=t)  # = np.clip(t, 0, 1) without its dispatch overhead
        np.minimum(t, 1.0, out=t)
        wx = t * dx
        wx -= rx
        wy = t * dy
        wy -= ry
        return wx, wy, t, np.hypot(wx, wy)

    def distance_m(self, xy_m: FloatArray) -> FloatArray:
        """(n,) distance from each position to the nearest boundary point, m (one compiled
        loop, :func:`sim3d._fence_kernel.distance_kernel`: the operations of
        :meth:`nearest`, bit for bit)."""
        xy = np.ascontiguousarray(xy_m, dtype=np.float64).reshape(-1, 2)
        out = np.empty(xy.shape[0])
        distance_kernel(xy, *self._cols, out)
        return out

    def contains(self, xy_m: FloatArray) -> NDArray[np.bool_]:
        """(n,) whether each position is strictly inside Ω (in a hole or on the outline: not).

        ``shapely.contains_xy`` on the prepared polygon (its ufunc, called directly), or
        its answer by the compiled crossing number
        (:func:`sim3d._fence_kernel.contains_kernel`, a third of the ufunc's cost at a
        few drones) when that is certain: every point finite and farther than a nanometre
        per kilometre of coordinates from the outline (else shapely answers them all).
        """
        if self._edges is not None:
            xy = np.ascontiguousarray(xy_m, dtype=np.float64)
            out = np.empty(xy.shape[0], dtype=np.bool_)
            if contains_kernel(xy, self._edges, self._edge_margin_m, out):
                return out
        return _contains_xy(self.polygon, xy_m[:, 0], xy_m[:, 1])

    def outside_m(self, xy_m: FloatArray) -> FloatArray:
        """(n,) distance outside Ω, m (0 for a position inside)."""
        inside = self.contains(xy_m)
        out = np.zeros(inside.shape)
        if not inside.all():
            out[~inside] = self.distance_m(xy_m[~inside])
        return out


def braking_speed_mps(
    gap_m: FloatArray, brake_mps2: FloatArray | float, reaction_s: float
) -> FloatArray:
    """Largest approach speed that can still be killed within ``gap_m`` (0 for gap ≤ 0).

    d = v t_r + v² / (2 a)  ⇒  v = a (√(t_r² + 2 d / a) − t_r); shapes broadcast.
    """
    a = np.asarray(brake_mps2, dtype=np.float64)
    g = np.maximum(gap_m, 0.0)
    return a * (np.sqrt(reaction_s * reaction_s + 2.0 * g / a) - reaction_s)


def _braking_speed_f(gap_m: float, brake_mps2: float) -> float:
    """:func:`braking_speed_mps` of one pair in Python floats (its operations, in its order:
    the sparse scans' values are the dense form's bit for bit), t_r = :data:`GUARD_REACTION_S`."""
    tr2 = GUARD_REACTION_S * GUARD_REACTION_S
    return brake_mps2 * (math.sqrt(tr2 + 2.0 * max(gap_m, 0.0) / brake_mps2) - GUARD_REACTION_S)


def cap_approach(
    vel_cmd_mps: FloatArray,
    toward: FloatArray,
    v_allow_mps: FloatArray,
    vel_now_mps: FloatArray | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Remove from each command the approach speed toward each hazard beyond its limit.

    The component along ``toward`` above ``v_allow_mps`` is taken out; the rest of the
    command (the slide along the hazard) is kept. The corrections of several hazards
    are summed (exact for orthogonal ones, conservative otherwise).

    *Brake first*: the cascade shares its tilt between braking and the tangential part
    of a command, so a drone that already approaches faster than allowed (u > v_allow,
    from ``vel_now_mps``: after a turn of the engine's command, the velocity lags the
    command by ~0.5 s) brakes too softly if the command only asks for v_allow. The limit
    is then lowered to 2 v_allow − u (the velocity error doubled), so the braking share
    of the acceleration grows with the overspeed.

    Parameters
    ----------
    vel_cmd_mps
        (n, 2) commanded ground velocities, m/s.
    toward
        (n, m, 2) unit vectors from each drone toward each hazard.
    v_allow_mps
        (n, m) largest approach speed allowed toward each hazard, m/s (inf: no limit).
    vel_now_mps
        (n, 2) current velocities (None: the cap uses the command alone).

    Returns
    -------
    vel, hit
        (n, 2) velocities to fly; (n,) whether the command was changed.
    """
    return _cap_xy(vel_cmd_mps, toward[..., 0], toward[..., 1], v_allow_mps, vel_now_mps)


def _cap_xy(
    vel_cmd_mps: FloatArray,
    ux: FloatArray,
    uy: FloatArray,
    v_allow_mps: FloatArray,
    vel_now_mps: FloatArray | None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`cap_approach` on the (n, m) components of ``toward`` (the hot-loop form)."""
    if ux.shape[1] == 0:
        return vel_cmd_mps, np.zeros(ux.shape[0], dtype=bool)
    vx, vy = vel_cmd_mps[:, 0:1], vel_cmd_mps[:, 1:2]
    if vel_now_mps is not None:
        u = ux * vel_now_mps[:, 0:1]
        u += uy * vel_now_mps[:, 1:2]
        v_allow_mps = np.where(u > v_allow_mps, 2.0 * v_allow_mps - u, v_allow_mps)
    excess = ux * vx
    excess += uy * vy
    excess -= v_allow_mps
    np.maximum(excess, 0.0, out=excess)
    hit = excess.max(axis=1) > 0.0
    if not hit.any():
        return vel_cmd_mps, hit
    out = np.empty_like(vel_cmd_mps)
    out[:, 0] = vel_cmd_mps[:, 0] - np.einsum("nm,nm->n", excess, ux)
    out[:, 1] = vel_cmd_mps[:, 1] - np.einsum("nm,nm->n", excess, uy)
    return out, hit


def _heading_velocity(track: FloatArray, speed: FloatArray) -> FloatArray:
    """(n, 2) ground velocity speed · (cos track, sin track), m/s, without column_stack."""
    v = np.empty((track.shape[0], 2))
    np.cos(track, out=v[:, 0])
    np.sin(track, out=v[:, 1])
    v *= speed[:, None]
    return v


class CommandVelocity:
    """The ground velocity of one autopilot step's command, shared by the guards.

    The fence, the neighbour guard and the obstacle guard each need the (n, 2) velocity
    speed · (cos track, sin track) of the command they receive, and most steps each passes
    the command on unchanged (the same arrays): :meth:`of` computes it once per (track,
    speed) pair of arrays and hands the same (read-only by convention) array to the next
    guard. The plant :meth:`clear` s it at every autopilot step, before the guards run (its
    delivered-command arrays are rewritten in place between steps).
    """

    __slots__ = ("_speed", "_track", "_v")

    def __init__(self) -> None:
        self._track: FloatArray | None = None
        self._speed: FloatArray | None = None
        self._v: FloatArray = np.zeros((0, 2))

    def clear(self) -> None:
        """Forget the last command (a new autopilot step)."""
        self._track = self._speed = None

    def of(self, track: FloatArray, speed: FloatArray) -> FloatArray:
        """(n, 2) m/s: :func:`_heading_velocity` of ``track`` (rad), ``speed`` (m/s)."""
        if track is not self._track or speed is not self._speed:
            self._v = _heading_velocity(track, speed)
            self._track, self._speed = track, speed
        return self._v


def _stop_bound_m(fast_mps: _F, brake_mps2: _F, reaction_s: float) -> _F:
    """(n,) a conservative stopping distance f t_r + f² / (2 a) from speed ``fast_mps``, m.

    The skip test of the obstacle and neighbour guards: a hazard whose gap (distance left to its
    margin) exceeds this bound, with ``fast_mps`` ≥ both |commanded| and |current| speed,
    gets no correction. Why exactly none: the allowed approach speed
    :func:`braking_speed_mps` is the inverse of f ↦ f t_r + f² / (2 a), so at a gap
    beyond the stopping distance it exceeds f, and neither the brake-first rule
    (u ≤ |v_now| < v_allow) nor the cap (û · v_cmd ≤ |v_cmd| < v_allow) can bind. The
    slack (relative :data:`_SKIP_REL`, absolute :data:`_SKIP_ABS_M`) makes that hold in
    floating point too: it puts v_allow above f by ≳ 1e-9 f, orders of magnitude above
    the few-ulp round-off of the dot products and of the square root, so the full
    computation's ``max(excess, 0)`` is an exact 0 for every skipped pair (tested near
    the bound in tests/test_guards.py).
    """
    reach = fast_mps * reaction_s + fast_mps * fast_mps / (2.0 * brake_mps2)
    reach *= 1.0 + _SKIP_REL
    reach += _SKIP_ABS_M
    return reach


def _cap_pairs(
    drone: list[int],
    ux: list[float],
    uy: list[float],
    v_allow: list[float],
    vel_cmd: list[list[float]],
    vel_now: list[list[float]] | None,
) -> dict[int, tuple[float, float]] | None:
    """:func:`_cap_xy` on a sparse list of (drone, hazard) pairs, in plain Python floats.

    The guards skip the pairs their bound (:func:`_stop_bound_m`) proves
    inert; at three drones a handful of pairs remain, and scalar arithmetic on them costs
    a fraction of the two dozen numpy calls of the dense form. Every operation is the
    dense form's, in its order, on IEEE doubles, so the values are bit-identical.

    Parameters
    ----------
    drone
        (p,) drone index of each pair, non-decreasing (``np.nonzero`` order).
    ux, uy
        (p,) unit vector from the drone toward the hazard.
    v_allow
        (p,) largest approach speed allowed, m/s.
    vel_cmd, vel_now
        (n, ≥ 2) commanded and current velocities, m/s, as nested lists (``vel_now``
        None: the cap uses the command alone).

    Returns
    -------
    dict or None
        Drone → its capped (v_x, v_y), for the drones whose command changed; None when a
        drone needs two or more corrections (or a value is NaN). The dense form sums
        the corrections with ``np.einsum``, whose summation order (SIMD lanes, possibly
        fused multiply-adds) depends on the platform: one nonzero term is exact in any
        order, two or more are left to the dense form so the result stays identical.
    """
    corr: dict[int, tuple[float, float]] = {}
    for i, ex, ey, va in zip(drone, ux, uy, v_allow, strict=True):
        if vel_now is not None:  # brake first (see cap_approach)
            nx, ny = vel_now[i][0], vel_now[i][1]
            u = ex * nx + ey * ny
            if u > va:
                va = 2.0 * va - u
        vx, vy = vel_cmd[i][0], vel_cmd[i][1]
        excess = max(ex * vx + ey * vy - va, 0.0)
        if excess > 0.0:
            if i in corr:
                return None
            # + 0.0: the dense sum starts from +0.0, so a -0.0 product comes out +0.0 there
            corr[i] = (excess * ex + 0.0, excess * ey + 0.0)
        elif excess != 0.0:
            return None  # NaN: the dense form decides what it means
    return {i: (vel_cmd[i][0] - cx, vel_cmd[i][1] - cy) for i, (cx, cy) in corr.items()}


def _capped_track_speed(
    capped: dict[int, tuple[float, float]],
    track: FloatArray,
    speed: FloatArray,
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`_track_speed` for the drones in ``capped`` (drone → capped (v_x, v_y), m/s).

    Returns new (n,) track (rad) and speed (m/s) arrays and (n,) which drones changed.
    Per capped drone, numpy's hypot and arctan2 on scalars: the same loops as on arrays
    (not :mod:`math`'s, which round differently), minus the whole-fleet temporaries.
    """
    new_track, new_speed = track.copy(), speed.copy()
    hit = np.zeros(track.shape[0], dtype=bool)
    for i, (vx, vy) in capped.items():
        s = np.hypot(vx, vy)
        new_speed[i] = s
        if s > 1e-6:  # below 1 µm/s the direction is noise: keep the commanded track
            new_track[i] = np.arctan2(vy, vx)
        hit[i] = True
    return new_track, new_speed, hit


def _track_speed(
    v: FloatArray,
    hit: NDArray[np.bool_],
    track: FloatArray,
    speed: FloatArray,
) -> TrackSpeed:
    """(n,) track (rad) and speed (m/s) of the velocities ``v`` (n, 2) where ``hit``.

    A velocity below 1 µm/s keeps the commanded track (its direction is noise).
    """
    new_speed = np.hypot(v[:, 0], v[:, 1])
    new_track = np.where(new_speed > 1e-6, np.arctan2(v[:, 1], v[:, 0]), track)
    return np.where(hit, new_track, track), np.where(hit, new_speed, speed)


def geofence_velocity(
    xy_m: FloatArray,
    vel_mps: FloatArray,
    segments: BoundarySegments,
    margin_m: float,
    brake_mps2: FloatArray,
    *,
    reaction_s: float = 0.6,
    return_s: float = 2.0,
    return_max_mps: float = 2.0,
    vel_now_mps: FloatArray | None = None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Cap each drone's velocity toward Ω's boundary so that it can stop ``margin_m`` inside.

    Like the obstacle guard, per boundary segment: the component of the commanded
    ground velocity toward the segment's nearest point is limited to the braking speed
    of the distance left to the margin (:func:`braking_speed_mps`); the tangential part
    is kept, so the drone slides along the boundary (the grid plant's slide-along).
    Inside the margin band (or outside Ω) the limit turns negative, gap / ``return_s``
    (at most ``return_max_mps``): the command is pulled back toward the margin line.

    Choices: a drone inside Ω is held off every segment near it (a segment whose nearest
    point is its start vertex is skipped: the previous segment, which ends there, already
    holds that vertex); a drone outside Ω (an overshoot, or a nav error) is only pulled
    back across the nearest segment (the others' nearest points are no walls it can hit).

    Parameters
    ----------
    xy_m
        (n, 2) positions the fence believes (the navigation solution), m.
    vel_mps
        (n, 2) commanded ground velocities, m/s.
    segments
        Ω's boundary.
    margin_m
        Distance from the boundary at which the drone should be stopped, m.
    brake_mps2
        (n,) braking deceleration budget per drone, m/s².
    reaction_s, return_s, return_max_mps
        Reaction time before braking, s; time constant and speed cap of the pull-back.
    vel_now_mps
        (n, 2) current (navigation) velocities for :func:`cap_approach`'s brake-first
        rule; None: the command alone.

    Returns
    -------
    vel, hit
        (n, 2) velocities to fly, m/s; (n,) which drones' commands were changed.
    """
    a = np.asarray(brake_mps2, dtype=np.float64)
    if a.shape != xy_m.shape[:1]:  # broadcast_to costs ~10 µs a call even when it is a no-op
        a = np.ascontiguousarray(np.broadcast_to(a, xy_m.shape[:1]))
    inside = segments.contains(xy_m)
    xy = np.ascontiguousarray(xy_m, dtype=np.float64)
    vel = np.ascontiguousarray(vel_mps, dtype=np.float64)
    now = vel if vel_now_mps is None else np.ascontiguousarray(vel_now_mps, dtype=np.float64)
    out = np.empty_like(vel)
    hit = np.empty(xy.shape[0], dtype=np.bool_)
    all_in = bool(np.count_nonzero(inside) == inside.size)
    ax, ay, dx, dy, inv = segments._cols
    status = fence_kernel(
        xy, vel, now, vel_now_mps is not None, ax, ay, dx, dy, inv, inside, all_in,
        float(margin_m), a, float(reaction_s), float(return_s),
        -return_max_mps * return_s, out, hit,
    )  # fmt: skip
    if status == 0:
        return out, hit
    return _geofence_dense(
        xy_m, vel_mps, segments, margin_m, a, inside, reaction_s, return_s, return_max_mps,
        vel_now_mps,
    )  # fmt: skip


def _geofence_dense(
    xy_m: FloatArray,
    vel_mps: FloatArray,
    segments: BoundarySegments,
    margin_m: float,
    a: FloatArray,
    inside: NDArray[np.bool_],
    reaction_s: float,
    return_s: float,
    return_max_mps: float,
    vel_now_mps: FloatArray | None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """:func:`geofence_velocity` in numpy on (n, s) arrays: the reference the compiled
    kernel (:mod:`sim3d._fence_kernel`) equals bit for bit, and its fallback when a drone
    takes two corrections at once. ``a``: (n,) braking budgets; ``inside``: (n,) in Ω."""
    wx, wy, t, dist = segments._components(xy_m)
    inv = 1.0 / np.maximum(dist, 1e-9)
    ux, uy = wx * inv, wy * inv  # (n, s): inside -> toward the wall (outward)
    gap = dist - margin_m
    if not inside.all():
        out = ~inside
        near = np.argmin(dist[out], axis=1)
        ux[out], uy[out] = -ux[out], -uy[out]  # outside: away from the wall is further out
        g_out = np.full((int(out.sum()), dist.shape[1]), np.inf)
        g_out[np.arange(near.size), near] = -dist[out, near] - margin_m
        gap[out] = g_out
    vertex = t <= 0.0  # vertex held by the previous segment
    vertex &= inside[:, None]
    gap[vertex] = np.inf
    v_allow = braking_speed_mps(gap, a[:, None], reaction_s)
    pull = np.maximum(gap, -return_max_mps * return_s)  # np.clip, minus its overhead
    np.minimum(pull, 0.0, out=pull)
    pull /= return_s
    v_allow += pull  # the pull-back
    return _cap_xy(vel_mps, ux, uy, v_allow, vel_now_mps)


# -- the three guards, with their state ------------------------------------------------------
def _reach_m(v_mps: FloatArray, brake_mps2: FloatArray, dt_s: float) -> FloatArray:
    """Arming bound: distance flown at ``v_mps`` over a tick (1.25 v: the flown speed may
    overshoot the command a little) plus the stopping distance from it, m."""
    return v_mps * (1.25 * dt_s + GUARD_REACTION_S) + v_mps * v_mps / (2.0 * brake_mps2)


def brake_budget_mps2(max_tilt_rad: FloatArray) -> FloatArray:
    """(n,) the guards' braking budget :data:`GUARD_BRAKE_FRACTION` · g tan(tilt_max), m/s²."""
    from chaoswarm.core.airframes import G_MPS2

    return np.array([GUARD_BRAKE_FRACTION * G_MPS2 * math.tan(t) for t in max_tilt_rad])


@dataclass(frozen=True)
class DroneBodies:
    """What every guard knows of the drones it guards: their size and how hard they brake.

    Attributes
    ----------
    half_span_m
        (n,) distance from the centre to the farthest rotor tip, m.
    brake_mps2
        (n,) braking budget, m/s² (:func:`brake_budget_mps2`).
    """

    half_span_m: FloatArray
    brake_mps2: FloatArray

    @classmethod
    def of(cls, airframes: Sequence[Airframe]) -> DroneBodies:
        """The bodies of the (nominal) ``airframes``, one per drone."""
        half_span = [float(np.linalg.norm(af.rotor_pos_m, axis=1).max()) + af.rotor_radius_m
                     for af in airframes]  # fmt: skip
        brake = brake_budget_mps2(np.array([af.max_tilt_rad for af in airframes]))
        return cls(np.array(half_span), brake)

    @property
    def n(self) -> int:
        return int(np.asarray(self.brake_mps2).size)


class _Guard:
    """What the three onboard guards share: the drones' braking budgets, the per-drone
    count :attr:`hits` of the steps a guard changed the command, and the (track, speed)
    of a capped command."""

    def __init__(self, bodies: DroneBodies, enabled: bool) -> None:
        self.enabled = bool(enabled)  #: off: the guard never changes a command
        #: (n,) autopilot steps it changed a command
        self.hits = np.zeros(bodies.n, dtype=np.int64)
        self.armed = False  #: some drone may reach the hazard this tick
        self.brake_mps2 = np.asarray(bodies.brake_mps2, dtype=np.float64)  #: (n,) m/s²
        self._a_l = self.brake_mps2.tolist()  # as Python floats, for the scalar scans
        #: the command velocity shared with the other guards (None: computed per call)
        self.command_velocity: CommandVelocity | None = None

    def _velocity(self, track: FloatArray, speed: FloatArray) -> FloatArray:
        """(n, 2) ground velocity of the command (m/s), through :attr:`command_velocity`."""
        shared = self.command_velocity
        return _heading_velocity(track, speed) if shared is None else shared.of(track, speed)

    def _counted(
        self,
        v: FloatArray,
        hit: NDArray[np.bool_],
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """(n,) track, rad, and speed, m/s, of the capped velocities ``v`` (n, 2) where
        ``hit``, the command elsewhere; counts the ``hit`` drones."""
        if not hit.any():
            return track, speed
        self.hits += hit
        return _track_speed(v, hit, track, speed)

    def _counted_pairs(
        self,
        capped: dict[int, tuple[float, float]],
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """:meth:`_counted` for the sparse scan's ``capped`` {drone: (v_x, v_y)} m/s."""
        if not capped:
            return track, speed
        new_track, new_speed, hit = _capped_track_speed(capped, track, speed)
        self.hits += hit
        return new_track, new_speed


class ObstacleGuard(_Guard):
    """Onboard collision prevention against the obstacle discs (like PX4's).

    The engine steers clear of obstacles on the grid's terms (an instant turn; a blocked
    move slides along the wall); a real vehicle needs distance to turn and stop. The guard
    sees the obstacles with a range sensor (the true relative geometry) and limits the
    commanded ground velocity's component toward each disc to the speed it can still
    kill before the margin: d = v t_r + v² / (2 a) ⇒ v_allow = a (√(t_r² + 2 d / a) − t_r),
    d the distance from the airframe to the disc minus :data:`GUARD_MARGIN_M`, t_r =
    :data:`GUARD_REACTION_S`, a the braking budget. The tangential component is kept, so
    the drone slides around the disc, unless the drone already closes faster than allowed:
    then :func:`cap_approach` brakes first.

    Parameters
    ----------
    obstacles
        The discs: (m, 2) centres and (m,) radii, m.
    bodies
        The drones' half spans and braking budgets.
    enabled
        Off: :meth:`arm` never arms it.
    """

    def __init__(self, obstacles: Obstacles, bodies: DroneBodies, *, enabled: bool = True) -> None:
        super().__init__(bodies, enabled)
        self.center_m = np.asarray(obstacles.center_m, dtype=np.float64).reshape(-1, 2)
        self.cx = np.ascontiguousarray(self.center_m[:, 0])  # contiguous for the hot loop
        self.cy = np.ascontiguousarray(self.center_m[:, 1])
        self.radius_m = np.asarray(obstacles.radius_m, dtype=np.float64).reshape(-1)
        half_span = np.asarray(bodies.half_span_m, dtype=np.float64)
        #: (n, m) the disc as the airframe's centre sees it
        self.guard_r = self.radius_m[None, :] + half_span[:, None] + GUARD_MARGIN_M
        # the compiled scan's outputs, read into lists at once: allocated once
        self._out, self._capped = np.empty((bodies.n, 2)), np.empty(bodies.n, dtype=np.bool_)

    def arm(self, pos_m: FloatArray, v_mps: FloatArray, dt_s: float) -> None:
        """Arm for this tick only if some drone could reach a disc's guard zone.

        ``pos_m``: (n, 3) true positions, m; ``v_mps``: (n,) the fastest speed each drone
        can fly during the tick, m/s; drones farther than the distance flown at it plus
        the stopping distance from every disc need no check.
        """
        self.armed = False
        if not (self.enabled and self.radius_m.size):
            return
        rel = pos_m[:, None, :2] - self.center_m[None, :, :]
        gap = np.sqrt(np.einsum("nmj,nmj->nm", rel, rel)) - self.guard_r
        near = gap <= _reach_m(v_mps, self.brake_mps2, dt_s)[:, None]
        self.armed = np.count_nonzero(near) > 0  # = near.any(), a third of its cost

    def apply(
        self,
        pos_m: FloatArray,
        vel_m: FloatArray,
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """The (track, speed) to fly, (n,) rad and m/s; counts the drones it changed.

        ``pos_m``, ``vel_m``: (n, 3) true positions and velocities (the range sensor sees
        the closing speed too: brake first when already too fast).
        """
        if self.hits.size * self.radius_m.size <= _SCALAR_PAIRS_MAX:
            return self._apply_compiled(pos_m, vel_m, track, speed)
        drone, rx, ry, dist, gap = self._pairs(pos_m, vel_m, speed)
        if not drone:
            return track, speed
        v = self._velocity(track, speed)  # (n, 2)
        # The few pairs left, in Python floats: the full computation's operations and order.
        a_l = self._a_l
        ux, uy, v_allow = [], [], []
        for i, x, y, d, g in zip(drone, rx, ry, dist, gap, strict=True):
            inv = -1.0 / max(d, 1e-9)  # toward = drone -> disc centre
            ux.append(x * inv)
            uy.append(y * inv)
            v_allow.append(_braking_speed_f(g, a_l[i]))
        capped = _cap_pairs(drone, ux, uy, v_allow, v.tolist(), vel_m[:, :2].tolist())
        if capped is None:  # two discs capping one drone, or a NaN: the full computation
            return self.dense(pos_m, vel_m, v, track, speed)
        return self._counted_pairs(capped, track, speed)

    def _apply_compiled(
        self, pos: FloatArray, vel_now: FloatArray, track: FloatArray, speed: FloatArray
    ) -> TrackSpeed:
        """:meth:`apply` for a few (drone, disc) pairs: the sparse scan in one compiled loop
        (:func:`sim3d._guard_kernel.obstacle_kernel`; the bound of :meth:`_pairs` on the
        faster of |speed| and √(v_x² + v_y²), the cap of :func:`_cap_pairs`, bit for bit)."""
        v = self._velocity(track, speed)  # (n, 2)
        out, capped = self._out, self._capped
        status = obstacle_kernel(
            pos, vel_now, np.asarray(speed, dtype=np.float64), v, self.cx, self.cy,
            self.guard_r, self.brake_mps2, GUARD_REACTION_S, _SKIP_REL, _SKIP_ABS_M, out,
            capped,
        )  # fmt: skip
        if status == 0:
            return track, speed
        if status == 2:  # two discs capping one drone, or a NaN: the full computation
            return self.dense(pos, vel_now, v, track, speed)
        rows = out.tolist()
        hit = {i: (rows[i][0], rows[i][1]) for i in np.flatnonzero(capped).tolist()}
        return self._counted_pairs(hit, track, speed)

    def _pairs(
        self, pos: FloatArray, vel_now: FloatArray, speed: FloatArray
    ) -> tuple[list[int], list[float], list[float], list[float], list[float]]:
        """The (drone, disc) pairs the guard must evaluate, as lists (many pairs: a few
        take :meth:`_apply_compiled`).

        A pair is skipped when its gap exceeds the stopping distance from the faster of
        the commanded and the current speed (:func:`_stop_bound_m`: its cap is provably
        an exact 0). ``abs``: a negative commanded speed flies backwards at |speed|;
        ``fmax``: a NaN current velocity leaves the bound to the command, as it
        leaves the cap (the brake-first test is False for NaN). Returns (p,) drone index
        (non-decreasing); disc centre → drone, m; its length, m; the length minus the
        guard radius, m (the full computation's values).
        """
        rx, ry, dist, gap = self._geometry(pos)
        fast = np.fmax(np.abs(speed), np.hypot(vel_now[:, 0], vel_now[:, 1]))
        near = gap <= _stop_bound_m(fast, self.brake_mps2, GUARD_REACTION_S)[:, None]
        ii, jj = np.nonzero(near)
        pick = (rx[ii, jj], ry[ii, jj], dist[ii, jj], gap[ii, jj])
        return ii.tolist(), *(c.tolist() for c in pick)

    def _geometry(self, pos: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Every (drone, disc) pair at the (n, 3) positions ``pos``: (n, m) disc centre ->
        drone, x and y, m; its length, m; the length minus the guard radius, m."""
        rx = pos[:, 0:1] - self.cx
        ry = pos[:, 1:2] - self.cy
        dist = rx * rx
        dist += ry * ry
        np.sqrt(dist, out=dist)
        return rx, ry, dist, dist - self.guard_r

    def dense(
        self,
        pos: FloatArray,
        vel_now: FloatArray,
        v: FloatArray,
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """:meth:`apply`'s full computation, vectorised over every (drone, disc) pair.

        ``pos``, ``vel_now``: (n, 3) true positions and velocities; ``v``: (n, 2)
        commanded velocities, m/s; ``track``, ``speed``: (n,) the command. The reference
        the sparse path equals, and its fallback.
        """
        rx, ry, dist, gap = self._geometry(pos)
        v_allow = braking_speed_mps(gap, self.brake_mps2[:, None], GUARD_REACTION_S)
        inv = -1.0 / np.maximum(dist, 1e-9)  # toward = drone -> disc centre
        v, hit = _cap_xy(v, rx * inv, ry * inv, v_allow, vel_now[:, :2])
        return self._counted(v, hit, track, speed)


class Geofence(_Guard):
    """Onboard geofence (like PX4's): keep the commanded velocity from leaving Ω.

    The engine's look-ahead rejects headings whose ray leaves Ω, but it assumes the grid
    plant's instant turns; a physical drone at 12 m/s needs ~20 m to turn. The fence
    (:func:`geofence_velocity`) caps the velocity component toward each nearby boundary
    segment so the drone can stop :attr:`margin_m` inside, with the obstacle guard's
    braking budget and reaction time. It runs on the *navigation* position and velocity
    (a geofence has no sensor of the boundary), hence the margin's 3σ term. It also keeps
    the largest true excursion outside Ω (:attr:`max_outside_m`), at 48 Hz while armed
    and at the tick otherwise.

    Parameters
    ----------
    polygon
        Ω (shapely polygon, holes included).
    bodies
        The drones (the fence uses their braking budgets).
    nav_sigma_m
        Per-axis σ of the navigation position, m: the margin is
        :data:`GEOFENCE_MARGIN_M` + 3σ.
    enabled
        Off: the excursion is still measured, no command is changed.
    """

    def __init__(
        self, polygon: Any, bodies: DroneBodies, nav_sigma_m: float, *, enabled: bool = True
    ) -> None:
        super().__init__(bodies, enabled)
        self.segments = BoundarySegments.from_polygon(polygon)
        self.margin_m = GEOFENCE_MARGIN_M + 3.0 * nav_sigma_m  #: the fence's margin, m
        #: largest true excursion outside Ω per drone, m
        self.max_outside_m = np.zeros(bodies.n)

    def arm(self, nav_xy_m: FloatArray, v_mps: FloatArray, dt_s: float) -> None:
        """Arm (the fence and the 48 Hz excursion log) only if a drone can reach its margin.

        Same bound as :meth:`ObstacleGuard.arm` (``v_mps``: (n,) the fastest command of the
        tick), on ``nav_xy_m`` ((n, 2) the navigation position of the last autopilot
        step, m), plus a metre of slack for its change since; a drone inside the margin
        band or outside Ω always arms it.
        """
        gap = self.segments.distance_m(nav_xy_m) - self.margin_m
        reach = _reach_m(v_mps, self.brake_mps2, dt_s)
        near = (gap <= reach + 1.0) | ~self.segments.contains(nav_xy_m)
        self.armed = np.count_nonzero(near) > 0  # = near.any(), a third of its cost

    @property
    def near(self) -> bool:
        """:attr:`armed`: some drone may reach the margin this tick (the 48 Hz excursion log
        runs then too)."""
        return self.armed

    def note_outside(self, xy_m: FloatArray, counted: NDArray[np.bool_]) -> None:
        """Raise :attr:`max_outside_m` by the true excursions of the ``counted`` drones.

        ``xy_m``: (n, 2) true positions, m. All inside: every excursion is 0 and the
        (≥ 0) running max stays as it is.
        """
        inside = self.segments.contains(xy_m)
        if np.count_nonzero(inside) != inside.size:  # = not inside.all(), cheaper
            out = np.where(counted, self.segments.outside_m(xy_m), 0.0)
            np.maximum(self.max_outside_m, out, out=self.max_outside_m)

    def apply(
        self,
        xy: FloatArray,
        vel_now: FloatArray,
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """The (track, speed) to fly, (n,) rad and m/s; counts the drones it changed.

        ``xy``, ``vel_now``: (n, 2) navigation position, m, and velocity, m/s.
        """
        v = self._velocity(track, speed)
        v, hit = geofence_velocity(
            xy,
            v,
            self.segments,
            self.margin_m,
            self.brake_mps2,
            reaction_s=GUARD_REACTION_S,
            return_s=GEOFENCE_RETURN_S,
            return_max_mps=GEOFENCE_RETURN_MAX_MPS,
            vel_now_mps=vel_now,
        )
        return self._counted(v, hit, track, speed)


#: What a command packet relays of the swarm: each drone's newest report time (s), position
#: (x, y) (m), velocity (v_e, v_n) (m/s) and whether it is flying, as Python lists.
PeerView = tuple[list[float], list[list[float]], list[list[float]], list[bool]]


class _ViewTable:
    """The neighbour guard's views as arrays for its compiled scan: row i is drone i's view
    (report times ``t`` (n, n) s, positions ``q`` and velocities ``w`` (n, n, 2) m and m/s,
    ``live`` (n, n) bool; ``has`` (n,): a view has arrived). A view is copied in once, when
    a new one replaces the last (a snapshot is shared by a tick's packets and never
    changed)."""

    def __init__(self, n: int) -> None:
        self.t = np.zeros((n, n))
        self.q = np.zeros((n, n, 2))
        self.w = np.zeros((n, n, 2))
        self.live = np.zeros((n, n), dtype=np.bool_)
        self.has = np.zeros(n, dtype=np.bool_)
        self._seen: list[object] = [_UNSEEN] * n

    def synced(self, views: Sequence[PeerView | None]) -> _ViewTable:
        """The table holding ``views`` (one per drone)."""
        seen = self._seen
        for i, view in enumerate(views):
            if view is not seen[i]:
                seen[i] = view
                self.has[i] = view is not None
                if view is not None:
                    self.t[i], self.q[i], self.w[i], self.live[i] = view
        return self


_UNSEEN = object()  # no view copied yet (None is a view: "nothing received")


class NeighbourGuard(_Guard):
    """Onboard drone-drone collision prevention: each other drone is a moving disc.

    Drone i sees drone j where j's newest relayed report (position q_j and velocity w_j at
    report time t_j, :attr:`views`) puts it now, q_j + w_j (t − t_j), and itself at its
    navigation solution p_i, v_i. With u the unit vector from i toward j, the gap g =
    |q_j − p_i| − R_ij (R_ij = span_i/2 + span_j/2 + :data:`NEIGHBOUR_MARGIN_M` + 3√2
    σ_nav) and V = :func:`braking_speed_mps` (g, a_i, t_r), the *relative* approach is
    capped: (v_cmd − w_j) · u ≤ V, i.e. :func:`cap_approach` with the limit V + w_j · u on
    the drone's own velocity (brake first on v_i, which in the relative frame is the same
    rule). Each drone caps the whole relative approach, as if the other held its course:
    when both act, the pair brakes with twice the budget assumed, and the velocity loop's
    lag damps the overlap of their corrections.

    The pair scan runs compiled (:func:`sim3d._guard_kernel.neighbour_kernel` on the views
    copied into a table once each): the Python scan's operations in its order, with
    CPython's ``math.hypot`` reproduced (:func:`~sim3d._guard_kernel.py_hypot`); the Python
    scan (:meth:`_pairs`) stays as the reference and takes over for a subnormal
    coordinate, or everywhere on an interpreter whose ``math.hypot`` rounds otherwise
    (:func:`~sim3d._guard_kernel.hypot_matches_python`). A drone capped by two neighbours at once takes :func:`cap_approach` on
    the scanned pairs.

    Parameters
    ----------
    bodies
        The drones' half spans and braking budgets.
    nav_sigma_m
        Per-axis σ of the navigation position, m.
    enabled
        Off: never armed, and command packets relay nothing.
    """

    def __init__(self, bodies: DroneBodies, nav_sigma_m: float, *, enabled: bool = True) -> None:
        super().__init__(bodies, enabled)
        self.nav_sigma_m = float(nav_sigma_m)
        # (n, n) disc radius of drone j as drone i's centre sees it; both positions are nav
        # solutions, so 3σ of their difference (√2 σ per axis) is added.
        half_span = np.asarray(bodies.half_span_m, dtype=np.float64)
        r = (
            half_span[:, None]
            + half_span[None, :]
            + NEIGHBOUR_MARGIN_M
            + 3.0 * math.sqrt(2.0) * self.nav_sigma_m
        )
        self._r = r.tolist()
        self._radius = r
        #: per drone: the neighbour reports it last received, or None (replaced, never
        #: changed in place: the compiled scan copies each new one into its table once)
        self.views: list[PeerView | None] = [None] * bodies.n
        self._table = _ViewTable(bodies.n)
        n = bodies.n  # the compiled scan's outputs, read into lists at once: allocated once
        self._scan_out = (np.empty((n * n, 4)), np.empty((n, 2)), np.empty(n, dtype=np.bool_))
        self._compiled = hypot_matches_python()  # else the Python scan (another CPython)

    def arm(
        self,
        t_s: float,
        flying: list[int],
        v_mps: FloatArray,
        xy_m: FloatArray,
        dt_s: float,
    ) -> None:
        """Arm for this tick only if some pair of flying drones could meet.

        Bound, per pair: the sum of the fastest speeds each can fly during the tick
        (``v_mps``, (n,) m/s), for the whole tick, then its stopping distance with the
        smaller braking budget; the pair's true distance (``xy_m``: (n, 2) true positions,
        m) beyond its disc radius is compared with that plus :data:`NEIGHBOUR_ARM_SLACK_M`
        + 6√2 σ_nav (how far the onboard view can be from the truth). While some drone's
        relayed report of another is older than :data:`NEIGHBOUR_STALE_S` (lost packets,
        a GNSS dropout) it is armed anyway. ``flying``: indices of the flying drones.
        """
        self.armed = False
        if not self.enabled or len(flying) < 2:
            return
        for i in flying:
            view = self.views[i]
            if view is not None and any(
                t_s - view[0][j] > NEIGHBOUR_STALE_S and view[3][j] for j in flying if j != i
            ):
                self.armed = True
                return
        v_l, a_l, rr = v_mps.tolist(), self._a_l, self._r
        pos = xy_m.tolist()
        slack = NEIGHBOUR_ARM_SLACK_M + 6.0 * math.sqrt(2.0) * self.nav_sigma_m
        for ii, i in enumerate(flying):
            for j in flying[ii + 1 :]:
                w = v_l[i] + v_l[j]
                reach = w * (1.25 * dt_s + GUARD_REACTION_S) + w * w / (2.0 * min(a_l[i], a_l[j]))
                d = math.hypot(pos[i][0] - pos[j][0], pos[i][1] - pos[j][1])
                if d - max(rr[i][j], rr[j][i]) <= reach + slack:
                    self.armed = True
                    return

    def apply(
        self,
        t_s: float,
        flying: list[bool] | NDArray[np.bool_],
        nav_pos: FloatArray,
        nav_vel: FloatArray,
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """The (track, speed) to fly, (n,) rad and m/s; counts the drones it changed.

        ``t_s``: now, s; ``flying``: (n,) which drones fly (a bool array is taken as it is
        by the compiled scan, a list converted); ``nav_pos``/``nav_vel``: (n, ≥ 2)
        navigation solution, m and m/s; ``track``/``speed``: (n,) the command so far.
        """
        vel_cmd = self._velocity(track, speed)
        if not self._compiled:
            return self._apply_python(t_s, flying, nav_pos, nav_vel, vel_cmd, track, speed)
        tab = self._table.synced(self.views)
        pairs, out, hit = self._scan_out
        status, m, n_capped = neighbour_kernel(
            t_s, np.asarray(flying, dtype=np.bool_), tab.has, tab.t, tab.q, tab.w, tab.live,
            nav_pos, vel_cmd, nav_vel, self.brake_mps2, self._radius, GUARD_REACTION_S,
            _SKIP_REL, _SKIP_ABS_M, pairs, out, hit,
        )  # fmt: skip
        if status == 3:  # a subnormal distance or speed: the Python scan's math.hypot
            return self._apply_python(t_s, flying, nav_pos, nav_vel, vel_cmd, track, speed)
        if m == 0 or (status == 1 and n_capped == 0):  # nothing changed (most steps)
            return track, speed
        if status == 1:
            rows = out.tolist()
            capped = {i: (rows[i][0], rows[i][1]) for i, h in enumerate(hit.tolist()) if h}
            return self._counted_pairs(capped, track, speed)
        kept = pairs[:m].T
        drone = kept[0].astype(np.intp).tolist()
        return self._dense_cap(flying, nav_vel, vel_cmd, drone, *kept[1:].tolist(), track, speed)

    def _apply_python(
        self,
        t_s: float,
        flying: list[bool] | NDArray[np.bool_],
        nav_pos: FloatArray,
        nav_vel: FloatArray,
        vel_cmd: FloatArray,
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """:meth:`apply` in Python floats (the reference the compiled scan equals; taken
        for a subnormal coordinate, where :func:`~sim3d._guard_kernel.py_hypot` stops)."""
        vc, vn = vel_cmd.tolist(), nav_vel[:, :2].tolist()
        drone, ux, uy, v_allow = self._pairs(t_s, flying, nav_pos[:, :2].tolist(), vc, vn)
        if not drone:
            return track, speed
        capped = _cap_pairs(drone, ux, uy, v_allow, vc, vn)
        if capped is None:  # two neighbours capping one drone (or a NaN): the dense cap
            return self._dense_cap(flying, nav_vel, vel_cmd, drone, ux, uy, v_allow, track, speed)
        return self._counted_pairs(capped, track, speed)

    def _dense_cap(
        self,
        flying: list[bool] | NDArray[np.bool_],
        nav_vel: FloatArray,
        vel_cmd: FloatArray,
        drone: list[int],
        ux: list[float],
        uy: list[float],
        v_allow: list[float],
        track: FloatArray,
        speed: FloatArray,
    ) -> TrackSpeed:
        """:func:`cap_approach` on the scanned pairs (two neighbours capping one drone, or a
        NaN): (p,) drone, unit vector toward the neighbour, allowed approach speed, m/s."""
        n, m = len(flying), len(drone)
        toward = np.zeros((n, m, 2))
        allow = np.full((n, m), np.inf)
        cols = np.arange(m)
        toward[drone, cols, 0] = ux
        toward[drone, cols, 1] = uy
        allow[drone, cols] = v_allow
        v, hit = cap_approach(vel_cmd, toward, allow, nav_vel[:, :2])
        return self._counted(v, hit, track, speed)

    def _pairs(
        self,
        t: float,
        flying: list[bool] | NDArray[np.bool_],
        p: list[list[float]],
        vc: list[list[float]],
        vn: list[list[float]],
    ) -> tuple[list[int], list[float], list[float], list[float]]:
        """The (drone, neighbour) pairs that may bind: (p,) drone, unit vector toward the
        neighbour, and the limit on the drone's own approach speed, m/s.

        A pair is skipped when g exceeds the stopping distance from |v_i|max + |w_j|
        (:func:`_stop_bound_m`): then V + w_j · u > |v_i|max and the cap cannot bind.
        """
        a_l, views, hypot = self._a_l, self.views, math.hypot  # locals: a hot loop
        drone: list[int] = []
        ux: list[float] = []
        uy: list[float] = []
        v_allow: list[float] = []
        everyone = range(len(flying))
        for i in everyone:
            view = views[i]
            if not flying[i] or view is None:
                continue
            t_rep, q, w, live = view
            px, py = p[i]
            vci, vni = vc[i], vn[i]
            f = max(hypot(vci[0], vci[1]), hypot(vni[0], vni[1]))
            a_i, r_i = a_l[i], self._r[i]
            for j in everyone:
                if j == i or not live[j]:
                    continue
                age = t - t_rep[j]
                wx, wy = w[j]
                qj = q[j]
                rx = qj[0] + wx * age - px  # drone i -> where it believes drone j is
                ry = qj[1] + wy * age - py
                d = hypot(rx, ry)
                gap = d - r_i[j]
                if gap > _stop_bound_m(f + hypot(wx, wy), a_i, GUARD_REACTION_S):
                    continue
                inv = 1.0 / max(d, 1e-9)
                ex, ey = rx * inv, ry * inv
                va = _braking_speed_f(gap, a_i)
                drone.append(i)
                ux.append(ex)
                uy.append(ey)
                v_allow.append(va + ex * wx + ey * wy)  # relative cap on the own velocity
        return drone, ux, uy, v_allow
