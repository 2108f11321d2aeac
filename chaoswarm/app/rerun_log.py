"""A run as a rerun recording (``--rerun FILE.rrd``; rerun-sdk is the ``[viz]`` extra).

Entities (timeline ``mission``, seconds):

* ``world/territory`` the rings of Ω on the ground, ``world/obstacles`` cylinders as tall
  as the obstacles the physics plant builds;
* ``world/coverage`` the coverage grid as a textured quad on the ground plane (scanned:
  green; on the physics plant claimed but not truly scanned: orange), updated at most
  :data:`COVERAGE_FRAMES` times;
* ``world/drones/<i>`` each drone's pose (position and, on the physics plant, attitude)
  with a body box under it, ``world/tracks/<i>`` its true track (and ``reported``),
  ``world/wind`` the mean wind at each drone (physics);
* ``metrics/*`` scalars: coverage (claimed, true), energy, wind (true, estimated, the
  estimate's error), track error.

Everything time-varying goes through ``send_columns``, one call per entity, so a 30 min
mission logs in seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chaoswarm.app.series import RunSeries
from chaoswarm.core.files import atomic_write

COVERAGE_FRAMES = 60  #: coverage-texture updates in a recording, at most
OBSTACLE_HEIGHT_M = 60.0  #: drawn height of the obstacle cylinders (the physics default)


def _coverage_rgb(s: RunSeries, k: int) -> np.ndarray:
    """(ny, nx, 3) uint8, north up (row 0 = the northernmost cells)."""
    claimed = s.coverage_at(k)
    rgb = np.full((*s.free.shape, 3), 235, dtype=np.uint8)
    rgb[~s.free] = (90, 90, 90)
    rgb[claimed] = (127, 201, 127)
    if s.first_scan_true is not None:
        rgb[claimed & ~s.coverage_at(k, true=True)] = (253, 174, 97)
    return rgb[::-1].copy()


def log_run(s: RunSeries, path: Path, *, overwrite: bool = False) -> Path:
    """Write ``s`` as a rerun recording to ``path`` atomically.

    Raises
    ------
    ResultExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    import rerun as rr

    def write(tmp: Path) -> None:
        rec = rr.RecordingStream("chaoswarm", recording_id=f"{s.meta['scenario']}-{s.meta['seed']}")
        rec.save(tmp)
        _log(rr, rec, s)
        rec.flush()
        rec.disconnect()

    return atomic_write(Path(path), write, overwrite=overwrite)


def _log(rr, rec, s: RunSeries) -> None:
    times = [rr.TimeColumn("mission", duration=s.t_s)]
    _log_map(rr, rec, s)
    _log_coverage(rr, rec, s)
    _log_drones(rr, rec, s, times)
    _log_series(rr, rec, s, times)


def _log_map(rr, rec, s: RunSeries) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # ENU: x east, z up
    strips = [np.column_stack([r, np.zeros(len(r))]) for r in s.rings()]
    rec.log("world/territory", rr.LineStrips3D(strips, colors=[[0, 0, 0]]), static=True)
    if len(s.obstacles):
        h, m = OBSTACLE_HEIGHT_M, len(s.obstacles)
        cylinders = rr.Cylinders3D(
            lengths=np.full(m, h),
            radii=s.obstacles[:, 2],
            centers=np.column_stack([s.obstacles[:, :2], np.full(m, h / 2)]),
            colors=[[138, 109, 75]],
            fill_mode="solid",
        )
        rec.log("world/obstacles", cylinders, static=True)


def _log_coverage(rr, rec, s: RunSeries) -> None:
    """The coverage grid as a texture on a ground quad, at most COVERAGE_FRAMES updates."""
    ny, nx = s.free.shape
    x0, y0 = s.grid_origin_m
    x1, y1 = x0 + nx * s.cell_size_m, y0 + ny * s.cell_size_m
    quad = dict(
        vertex_positions=[[x0, y1, 0.0], [x1, y1, 0.0], [x1, y0, 0.0], [x0, y0, 0.0]],
        triangle_indices=[[0, 1, 2], [0, 2, 3]],
        vertex_texcoords=[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],  # (0, 0): north-west
    )
    for k in np.unique(np.linspace(0, s.n_ticks - 1, COVERAGE_FRAMES).round().astype(int)):
        rec.set_time("mission", duration=float(s.t_s[k]))
        rec.log("world/coverage", rr.Mesh3D(albedo_texture=_coverage_rgb(s, k), **quad))
    rec.reset_time()


def _log_drones(rr, rec, s: RunSeries, times: list) -> None:
    """Pose per tick, a body box, and the true (and reported) track of every drone."""
    for i in range(s.n_drones):
        color = _COLORS[i % len(_COLORS)]
        base = f"world/drones/{i}"
        if s.attitude_xyzw is not None:
            quat = s.attitude_xyzw[:, i].astype(np.float64)
        else:  # the grid plant has no attitude: yaw along the ground track
            half = 0.5 * s.heading_rad[:, i].astype(np.float64)
            zero = np.zeros_like(half)
            quat = np.column_stack([zero, zero, np.sin(half), np.cos(half)])
        pose = rr.Transform3D.columns(
            translation=s.pos_true[:, i].astype(np.float64), quaternion=quat
        )
        rec.send_columns(base, indexes=times, columns=pose)
        body = rr.Boxes3D(half_sizes=[[0.7, 0.7, 0.2]], colors=[color], fill_mode="solid")
        rec.log(f"{base}/body", body, static=True)
        track = rr.LineStrips3D([s.pos_true[:, i]], colors=[color], radii=[0.4])
        rec.log(f"world/tracks/{i}/true", track, static=True)
        if s.pos_reported is not None:
            rep = np.column_stack([s.pos_reported[:, i], s.pos_true[:, i, 2]])
            track = rr.LineStrips3D([rep], colors=[[c // 2 for c in color]], radii=[0.2])
            rec.log(f"world/tracks/{i}/reported", track, static=True)


def _log_series(rr, rec, s: RunSeries, times: list) -> None:
    """The wind at every drone (4 m of arrow per m/s) and the scalar metrics."""
    t, n = s.t_s, s.n_drones
    if s.wind_true is not None:
        vec = np.column_stack([s.wind_true, np.zeros(len(t))])[:, None, :] * 4.0
        arrows = rr.Arrows3D.columns(
            origins=s.pos_true.reshape(-1, 3).astype(np.float64),
            vectors=np.repeat(vec, n, axis=1).reshape(-1, 3),
        )
        rec.send_columns("world/wind", indexes=times, columns=arrows.partition(np.full(len(t), n)))
    scalars = {"coverage": s.coverage, "energy_wh": s.energy_wh.sum(axis=1)}
    if s.true_coverage is not None:
        scalars["true_coverage"] = s.true_coverage
    if s.wind_true is not None and s.wind_est is not None:
        scalars["wind_true_mps"] = np.linalg.norm(s.wind_true, axis=1)
        scalars["wind_estimate_mps"] = np.linalg.norm(s.wind_est, axis=1)
        scalars["wind_estimate_error_mps"] = np.linalg.norm(s.wind_est - s.wind_true, axis=1)
    if s.track_error_deg is not None:
        scalars["track_error_deg"] = s.track_error_deg
    for name, v in scalars.items():
        v = np.asarray(v, dtype=np.float64)[: len(t)]
        rec.send_columns(
            f"metrics/{name}",
            indexes=[rr.TimeColumn("mission", duration=t[: len(v)])],
            columns=rr.Scalars.columns(scalars=v),
        )


_COLORS = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
]  # fmt: skip  (matplotlib's tab10, as in the animation)


__all__ = ["COVERAGE_FRAMES", "log_run"]
