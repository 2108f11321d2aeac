"""The per-tick series of a run, kept compactly in ``series.npz`` for replays and maps.

:class:`SeriesRecorder` wraps the plant a mission flies (through ``run_mission``'s
``plant_factory``, as :mod:`chaoswarm.mission.replay` does), so nothing in the loop
changes: it keeps each tick's observation and truth. :func:`build_series` then rebuilds
the first-scan tick of every cell by marking fresh coverage grids exactly as the loop
does, and :func:`save_series` / :func:`load_series` write and read ``series.npz``
(``np.savez_compressed``; loaded with ``allow_pickle=False``: plain arrays only).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from chaoswarm.core.files import atomic_write
from chaoswarm.core.plant import Commands, Observation, Truth
from chaoswarm.mission.replay import PlantWrapper

#: Format tag inside series.npz; a reader refuses other versions.
SERIES_VERSION = 1


@dataclass
class SeriesRecorder(PlantWrapper):
    """A plant that keeps every observation and true state, and otherwise is ``inner``."""

    obs: list[Observation] = field(default_factory=list)
    truths: list[Truth] = field(default_factory=list)
    attitude: list[NDArray[np.float64]] = field(default_factory=list)

    def _record(self, obs: Observation) -> None:
        # Copies: a plant may hand out views of buffers it reuses on the next tick.
        self.obs.append(
            dataclasses.replace(
                obs,
                **{
                    k: np.array(getattr(obs, k))
                    for k in ("pos_m", "heading_rad", "active", "reporting", "energy_wh")
                },
            )
        )
        t = self.inner.truth()
        self.truths.append(Truth(np.array(t.pos_m), np.array(t.vel_mps), np.array(t.active)))
        # The physics plant's body attitude; reading it never changes the physics
        # (sim3d.multirotor.Swarm.state). Grid plants have none.
        swarm = getattr(self.inner, "_swarm", None)
        if swarm is not None:
            self.attitude.append(np.asarray(swarm.state()[2], dtype=np.float32))

    def observe(self) -> Observation:
        obs = self.inner.observe()
        if not self.obs:  # the loop's first look, at t = 0
            self._record(obs)
        return obs

    def step(self, commands: Commands, dt_s: float) -> Observation:
        obs = self.inner.step(commands, dt_s)
        self._record(obs)
        return obs


@dataclass
class RunSeries:
    """Everything a replay draws, per mission tick (T ticks, n drones, a ny × nx grid).

    Positions are local ENU metres; ``first_scan`` is the tick a cell was first scanned
    (−1: never). Optional arrays are ``None`` where the plant has no such thing (the grid
    plant reports the truth, so it has no separate reported track, wind or attitude).
    """

    meta: dict[str, Any]  #: scenario, mode, plant, seed, tick_s, models, geo (origin, crs) ...
    t_s: NDArray[np.float64]  #: (T,)
    pos_true: NDArray[np.float32]  #: (T, n, 3)
    heading_rad: NDArray[np.float32]  #: (T, n) true ground-track heading, 0 = east, CCW
    active: NDArray[np.bool_]  #: (T, n)
    energy_wh: NDArray[np.float32]  #: (T, n)
    coverage: NDArray[np.float64]  #: (T,) claimed coverage fraction
    first_scan: NDArray[np.int32]  #: (ny, nx) claimed
    free: NDArray[np.bool_]  #: (ny, nx)
    grid_origin_m: NDArray[np.float64]  #: (2,) lower-left corner of cell (0, 0)
    cell_size_m: float
    rings_xy: NDArray[np.float64]  #: (K, 2) the rings of Ω (outer first), concatenated
    ring_len: NDArray[np.int64]  #: (R,) the number of points of each ring
    obstacles: NDArray[np.float64]  #: (m, 3) cx, cy, r
    pos_reported: NDArray[np.float32] | None = None  #: (T, n, 2)
    true_coverage: NDArray[np.float64] | None = None  #: (T,)
    first_scan_true: NDArray[np.int32] | None = None  #: (ny, nx)
    wind_true: NDArray[np.float64] | None = None  #: (T, 2) mean over flying drones, m/s E, N
    wind_est: NDArray[np.float64] | None = None  #: (T, 2)
    track_error_deg: NDArray[np.float64] | None = None  #: (T,)
    attitude_xyzw: NDArray[np.float32] | None = None  #: (T, n, 4) body quaternion

    @property
    def n_ticks(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def n_drones(self) -> int:
        return int(self.pos_true.shape[1])

    def rings(self) -> list[NDArray[np.float64]]:
        """The rings of Ω, outer first, each (k, 2)."""
        ends = np.cumsum(self.ring_len)
        return [self.rings_xy[e - n : e] for e, n in zip(ends, self.ring_len, strict=True)]

    def coverage_at(self, k: int, true: bool = False) -> NDArray[np.bool_]:
        """(ny, nx) cells scanned by tick ``k``."""
        fs = self.first_scan_true if true and self.first_scan_true is not None else self.first_scan
        return (fs >= 0) & (fs <= k)


def _first_scan(setup: Any, positions: list[NDArray[np.float64]], masks: list[NDArray[np.bool_]]):
    """First-scan tick per cell, marking a fresh grid tick by tick as the mission loop does."""
    from chaoswarm.algorithm.territory import CoverageGrid

    sc = setup.scenario
    grid = CoverageGrid(setup.territory, sc.territory.cell_size_m, setup.fleet.n)
    first = np.full((grid.ny, grid.nx), -1, dtype=np.int32)
    radius = setup.fleet.scan_radius_m
    for k, (p, m) in enumerate(zip(positions, masks, strict=True)):
        if grid.mark(p, radius, m):
            first[grid.scanned & (first < 0)] = k
    return grid, first


def build_series(result: Any, recorder: SeriesRecorder, setup: Any, geo: dict | None) -> RunSeries:
    """The :class:`RunSeries` of a mission flown through ``recorder``.

    Raises
    ------
    RuntimeError
        The replayed claimed coverage differs from the mission's (the recorder missed a tick).
    """
    obs, truths = recorder.obs, recorder.truths
    T = len(obs)
    pos_true = np.stack([t.pos_m for t in truths])
    vel = np.stack([t.vel_mps for t in truths])
    rep_heading = np.stack([o.heading_rad for o in obs])
    speed = np.hypot(vel[..., 0], vel[..., 1])
    # The true ground track where the drone moves; what it reports while it hovers.
    heading = np.where(speed > 0.2, np.arctan2(vel[..., 1], vel[..., 0]), rep_heading)
    grid, first = _first_scan(setup, [o.pos_m for o in obs], [o.active & o.reporting for o in obs])
    if not np.array_equal(grid.visits, result.arrays.visits):
        raise RuntimeError("the recorded observations do not reproduce the mission's coverage")
    physics = not recorder.observes_truth
    first_true = None
    if physics:
        _, first_true = _first_scan(
            setup, [t.pos_m[:, :2] for t in truths], [t.active for t in truths]
        )
    ps = result.series
    pair = lambda a, b: np.column_stack([ps[a], ps[b]]) if a in ps and b in ps else None
    rings = [np.asarray(r, dtype=np.float64) for r in result.arrays.outline]
    sc = setup.scenario
    meta = {
        "version": SERIES_VERSION,
        "scenario": result.scenario,
        "mode": result.mode,
        "plant": result.plant,
        "seed": int(result.seed),
        "tick_s": float(sc.mission.tick_s),
        "duration_s": float(result.duration_s),
        "models": list(setup.fleet.model),
        "scan_radius_m": [float(r) for r in setup.fleet.scan_radius_m],
        "altitude_m": float(setup.altitude_m),
        "trajectory_every": int(sc.mission.trajectory_every),
        "geo": geo,
    }
    return RunSeries(
        meta=meta,
        t_s=np.asarray(result.time_s[:T], dtype=np.float64),
        pos_true=pos_true.astype(np.float32),
        heading_rad=heading.astype(np.float32),
        active=np.stack([t.active for t in truths]),
        energy_wh=np.stack([o.energy_wh for o in obs]).astype(np.float32),
        coverage=np.asarray(result.coverage_series[:T], dtype=np.float64),
        first_scan=first,
        free=result.arrays.free.copy(),
        grid_origin_m=np.asarray(result.arrays.grid_origin_m, dtype=np.float64),
        cell_size_m=float(result.arrays.cell_size_m),
        rings_xy=np.concatenate(rings),
        ring_len=np.array([len(r) for r in rings], dtype=np.int64),
        obstacles=np.array(result.arrays.obstacles, dtype=np.float64).reshape(-1, 3),
        pos_reported=np.stack([o.pos_m for o in obs]).astype(np.float32) if physics else None,
        true_coverage=np.asarray(ps["true_coverage"][:T]) if "true_coverage" in ps else None,
        first_scan_true=first_true,
        wind_true=pair("wind_true_e", "wind_true_n"),
        wind_est=pair("wind_est_e", "wind_est_n"),
        track_error_deg=np.asarray(ps["track_error_deg"]) if "track_error_deg" in ps else None,
        attitude_xyzw=np.stack(recorder.attitude) if len(recorder.attitude) == T else None,
    )


_ARRAYS = (
    "t_s",
    "pos_true",
    "heading_rad",
    "active",
    "energy_wh",
    "coverage",
    "first_scan",
    "free",
    "grid_origin_m",
    "rings_xy",
    "ring_len",
    "obstacles",
)
_OPTIONAL = (
    "pos_reported",
    "true_coverage",
    "first_scan_true",
    "wind_true",
    "wind_est",
    "track_error_deg",
    "attitude_xyzw",
)


def save_series(path: Path, s: RunSeries, *, overwrite: bool = False) -> Path:
    """Write ``s`` to ``path`` (series.npz) atomically; the metadata as a JSON string array."""
    arrays: dict[str, Any] = {k: getattr(s, k) for k in _ARRAYS}
    arrays.update({k: getattr(s, k) for k in _OPTIONAL if getattr(s, k) is not None})
    arrays["cell_size_m"] = np.float64(s.cell_size_m)
    arrays["meta_json"] = np.array(json.dumps(s.meta))

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: savez would append .npz to a bare path
            np.savez_compressed(f, **arrays)

    return atomic_write(Path(path), write, overwrite=overwrite)


def load_series(path: Path) -> RunSeries:
    """Read a series.npz written by :func:`save_series` (never unpickles).

    Raises
    ------
    ChaoswarmError
        The file is missing, not an npz, or of another format version.
    """
    from chaoswarm.core.errors import ChaoswarmError

    path = Path(path)
    if not path.is_file():
        raise ChaoswarmError(
            f"{path} not found: the run folder has no series (rerun with this version)"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise ChaoswarmError(f"{path}: not a readable series.npz ({e})") from None
    meta = json.loads(str(data.pop("meta_json")))
    if meta.get("version") != SERIES_VERSION:
        raise ChaoswarmError(
            f"{path}: series version {meta.get('version')}, expected {SERIES_VERSION}"
        )
    cell = float(data.pop("cell_size_m"))
    return RunSeries(meta=meta, cell_size_m=cell, **data)


__all__ = ["RunSeries", "SeriesRecorder", "build_series", "load_series", "save_series"]
