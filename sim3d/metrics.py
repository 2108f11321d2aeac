"""The physics plant's per-tick log and the figures and series computed from it.

:class:`TickSample` is what the plant records at every tick boundary; :class:`TickLog`
stacks the samples into named arrays. :func:`track_errors`, :func:`window_stats`,
:func:`flight_metrics` and :func:`series` read the log.

Track error: the angle between the ground track the autopilot is flying (the delivered
command after the guards) and the true ground track, *counted* while flying, faster than
:data:`TRACK_MIN_SPEED_MPS` commanded and flown, after :data:`TRACK_TRANSIENT_S`; in
*steady flight* also the command held within :data:`TRACK_HELD_DEG` for
:data:`TRACK_HELD_S` and the true acceleration below :data:`TRACK_STEADY_ACCEL_MPS2`
(the bias the wind leaves, which is what crab compensation is for).

Closest approach (``min_separation_m``): the smallest true 3-D distance between the
centres of two flying drones at any tick boundary (:func:`min_pair_distance`; sampled at
the mission tick, so between two ticks a pair closing at v can come up to v·tick/2 closer).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "TRACK_MIN_SPEED_MPS",
    "TRACK_TRANSIENT_S",
    "TickLog",
    "TickLogBook",
    "TickSample",
    "TrackErrors",
    "flight_metrics",
    "min_pair_distance",
    "series",
    "track_errors",
    "window_stats",
]

TRACK_MIN_SPEED_MPS = 1.0  #: track error counts drones faster than this (commanded and true)
TRACK_TRANSIENT_S = 2.0  #: track error skips the spawn transient (drones start at rest)
TRACK_HELD_DEG = 2.0  #: steady flight: the command stayed within a band this wide ...
TRACK_HELD_S = 1.0  #: ... for this long, and ...
TRACK_STEADY_ACCEL_MPS2 = 0.5  #: ... the true horizontal acceleration is below this


@dataclass(frozen=True, slots=True)
class TickSample:
    """One tick boundary's record (n drones)."""

    t: float  #: mission time, s
    alive: NDArray[np.bool_]  #: (n,) flying
    vel: NDArray[np.float64]  #: (n, 2) true horizontal velocity, m/s
    z: NDArray[np.float64]  #: (n,) true altitude, m
    cmd_track: NDArray[np.float64]  #: (n,) ground track flown (after the guards), rad
    cmd_speed: NDArray[np.float64]  #: (n,) ground speed flown (after the guards), m/s
    wind_est: NDArray[np.float64]  #: (n, 2) onboard wind estimate, m/s
    wind_true: NDArray[np.float64]  #: (n, 2) wind at the drones, m/s
    reporting: NDArray[np.bool_]  #: (n,) a usable report reached the ground this tick
    report_err: NDArray[np.float64]  #: (n,) |reported − true| position, m
    min_sep: float = math.inf  #: smallest true distance between two flying drones, m


@dataclass(frozen=True, slots=True)
class TickLog:
    """The samples of a mission stacked: each field of :class:`TickSample` with a leading
    (T,) tick axis (``t``: (T,); ``vel``: (T, n, 2); ...)."""

    t: NDArray[np.float64]
    alive: NDArray[np.bool_]
    vel: NDArray[np.float64]
    z: NDArray[np.float64]
    cmd_track: NDArray[np.float64]
    cmd_speed: NDArray[np.float64]
    wind_est: NDArray[np.float64]
    wind_true: NDArray[np.float64]
    reporting: NDArray[np.bool_]
    report_err: NDArray[np.float64]
    min_sep: NDArray[np.float64]  #: (T,) inf where fewer than two drones flew

    @classmethod
    def of(cls, samples: Sequence[TickSample]) -> TickLog:
        """Stack ``samples`` (at least one)."""
        return cls(
            **{f.name: np.asarray([getattr(s, f.name) for s in samples]) for f in fields(cls)}
        )


@functools.lru_cache(maxsize=64)
def _pairs(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The (i, j), i < j, index pairs of n drones (``np.triu_indices(n, 1)``, built once)."""
    return np.triu_indices(n, 1)


def min_pair_distance(pos_m: NDArray[np.float64], flying: NDArray[np.bool_]) -> float:
    """Smallest distance between two flying drones, m (inf if fewer than two fly).

    Parameters
    ----------
    pos_m
        (n, 3) true positions, m.
    flying
        (n,) bool, which drones count.
    """
    pts = np.asarray(pos_m, dtype=np.float64)[np.asarray(flying, dtype=bool)]
    if pts.shape[0] < 2:
        return math.inf
    if pts.shape[0] <= 4:  # a few drones: the same sums in Python floats (no numpy calls)
        xyz = pts.tolist()
        best = math.inf
        for i, (xi, yi, zi) in enumerate(xyz):
            for xj, yj, zj in xyz[i + 1 :]:
                dx, dy, dz = xi - xj, yi - yj, zi - zj
                # add.reduce of a row of three: (dx² + dy²) + dz², in that order
                d2 = dx * dx + dy * dy + dz * dz
                if d2 != d2:
                    return math.nan  # as np.min: a NaN wins
                if d2 < best:
                    best = d2
        return math.sqrt(best)
    if pts.shape[0] <= 64:  # small fleets: all pairs at once
        ii, jj = _pairs(pts.shape[0])
        d = pts[ii] - pts[jj]
        d *= d
        # √ is monotone and correctly rounded: √(min d²) is the smallest of the √(d²)
        return math.sqrt(float(np.add.reduce(d, axis=1).min()))
    dist, _ = cKDTree(pts).query(pts, k=2)  # nearest other drone of each, O(n log n)
    return float(dist[:, 1].min())


def track_errors(
    log: TickLog,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
    """(T, n) track error (deg, signed from the command to the true track), the samples
    counted, and the steady-flight subset (see the module docstring)."""
    t, vel, cmd = log.t, log.vel, log.cmd_track
    c, s = np.cos(cmd), np.sin(cmd)
    # signed angle from the command to the true track: atan2(ĉ × v, ĉ · v)
    err = np.degrees(
        np.arctan2(c * vel[..., 1] - s * vel[..., 0], c * vel[..., 0] + s * vel[..., 1])
    )
    v_h = np.hypot(vel[..., 0], vel[..., 1])
    sel = log.alive & (v_h > TRACK_MIN_SPEED_MPS) & (log.cmd_speed > TRACK_MIN_SPEED_MPS)
    sel &= (t >= TRACK_TRANSIENT_S - 1e-9)[:, None]
    held = np.zeros_like(sel)
    ref = cmd[0].copy()
    since = np.full(cmd.shape[1], t[0])
    half_band = 0.5 * math.radians(TRACK_HELD_DEG)
    for j in range(t.size):  # the band's reference moves when the command leaves it
        moved = np.abs(np.angle(np.exp(1j * (cmd[j] - ref)))) > half_band
        ref[moved] = cmd[j, moved]
        since[moved] = t[j]
        held[j] = t[j] - since >= TRACK_HELD_S - 1e-9
    dv = np.diff(vel, axis=0, prepend=vel[:1])
    dt = np.diff(t, prepend=t[0] - 1.0)[:, None]
    accel = np.hypot(dv[..., 0], dv[..., 1]) / np.maximum(dt, 1e-9)
    return err, sel, sel & held & (accel < TRACK_STEADY_ACCEL_MPS2)


def window_stats(
    log: TickLog, deliveries: Sequence[Sequence[int]], dt_s: float, window_s: float
) -> tuple[int, int, float]:
    """(missed windows, windows, longest gap in s) of command delivery per live drone.

    A window starts at every tick boundary t at which the drone is flying and ends
    ``window_s`` later, inside the mission and with the drone still flying; it is missed
    when no command packet reached the drone in [t, t + window_s). ``deliveries``: per
    drone, the physics steps (of ``dt_s`` s) at which a command arrived.
    """
    t, alive = log.t, log.alive  # (T,), (T, n)
    t_end = float(t[-1]) if t.size else 0.0
    miss = windows = 0
    max_gap = 0.0
    for i, steps in enumerate(deliveries):
        d = np.asarray(steps, dtype=np.float64) * dt_s
        live_t = t[alive[:, i]]
        if live_t.size == 0:
            continue
        last_live = float(live_t[-1])
        starts = live_t[live_t + window_s <= min(t_end, last_live) + 1e-9]
        if starts.size:
            lo = np.searchsorted(d, starts - 1e-9, side="left")
            hi = np.searchsorted(d, starts + window_s - 1e-9, side="left")
            miss += int(np.count_nonzero(hi == lo))
            windows += int(starts.size)
        edges = np.concatenate([[float(live_t[0])], d[d <= last_live], [last_live]])
        if edges.size > 1:
            max_gap = max(max_gap, float(np.max(np.diff(edges))))
    return miss, windows, max_gap


def _rms(a: NDArray[np.float64]) -> float:
    return math.sqrt(float(np.mean(a * a))) if a.size else 0.0


#: :func:`track_errors`' (error, counted, steady) of a log, for callers that need it twice
TrackErrors = tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]


class TickLogBook:
    """The per-tick samples of a mission, stacked into a :class:`TickLog` (with its
    :func:`track_errors`) once per number of samples: the mission's figures and series
    both need them at the end."""

    def __init__(self) -> None:
        self.samples: list[TickSample] = []
        self._stacked: tuple[int, TickLog, TrackErrors] | None = None

    def append(self, sample: TickSample) -> None:
        """Add the sample of one tick boundary."""
        self.samples.append(sample)

    def stacked(self) -> tuple[TickLog, TrackErrors]:
        """The samples so far as a log (at least one), and its track errors."""
        n = len(self.samples)
        if self._stacked is None or self._stacked[0] != n:
            log = TickLog.of(self.samples)
            self._stacked = (n, log, track_errors(log))
        return self._stacked[1], self._stacked[2]


def flight_metrics(
    log: TickLog, t_end_s: float, errors: TrackErrors | None = None
) -> dict[str, float]:
    """Figures of the log: wind estimate error, track errors, reports against the truth.

    ``wind_estimate_error_mps``: RMS |ŵ − w| at the flying drones over the second half of
    the mission; ``track_error_deg`` (steady flight) and ``track_error_all_deg`` (every
    counted sample) with their sample counts; ``reporting_fraction`` (reporting ticks /
    flying ticks) and ``report_error_m_mean`` / ``_p95`` at the reporting ticks;
    ``min_separation_m``, the closest approach of two flying drones over the mission, with
    ``min_separation_samples`` (ticks with at least two flying). A figure with no sample is
    0 (its count says so). ``errors``: ``track_errors(log)`` if the caller has it already.
    """
    err, sel, steady = track_errors(log) if errors is None else errors
    # Wind estimate against the wind the physics applied at each flying drone.
    half = (log.t >= 0.5 * t_end_s - 1e-9)[:, None] & log.alive
    d = log.wind_est - log.wind_true
    wind_err = math.sqrt(float(np.mean(np.sum(d * d, axis=2)[half]))) if half.any() else 0.0
    # What the swarm believes against the truth, at the ticks a drone reported.
    rep = log.reporting & log.alive
    rep_err = log.report_err[rep]
    n_alive = int(log.alive.sum())
    sep = log.min_sep
    n_sep = int(np.isfinite(sep).sum())
    return {
        "wind_estimate_error_mps": float(wind_err),
        "track_error_deg": _rms(err[steady]),
        "track_error_samples": int(steady.sum()),
        "track_error_all_deg": _rms(err[sel]),
        "track_error_all_samples": int(sel.sum()),
        "reporting_fraction": float(rep.sum() / n_alive) if n_alive else 0.0,
        "report_error_m_mean": float(rep_err.mean()) if rep_err.size else 0.0,
        "report_error_m_p95": float(np.percentile(rep_err, 95)) if rep_err.size else 0.0,
        "min_separation_m": float(sep[np.isfinite(sep)].min()) if n_sep else 0.0,
        "min_separation_samples": n_sep,
    }


def series(log: TickLog, errors: TrackErrors | None = None) -> dict[str, NDArray[np.float64]]:
    """Per-tick series for plots: means over the flying drones (0 when none flies) of the
    altitude and the winds, and the RMS track error of the counted samples (``errors``:
    ``track_errors(log)`` if the caller has it already)."""
    err, sel, _ = track_errors(log) if errors is None else errors
    alive = log.alive
    n_alive = alive.sum(axis=1)
    live = n_alive > 0

    def mean(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.where(live, np.sum(np.where(alive, a, 0.0), axis=1) / np.maximum(n_alive, 1), 0.0)

    n_sel = sel.sum(axis=1)
    track = np.sqrt(np.sum(np.where(sel, err * err, 0.0), axis=1) / np.maximum(n_sel, 1))
    return {
        "altitude_m_mean": mean(log.z),
        "track_error_deg": np.where(n_sel > 0, track, 0.0),
        "wind_true_e": mean(log.wind_true[..., 0]),
        "wind_true_n": mean(log.wind_true[..., 1]),
        "wind_est_e": mean(log.wind_est[..., 0]),
        "wind_est_n": mean(log.wind_est[..., 1]),
    }
