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
* ``metrics/*`` scalars: coverage (claimed, true), energy, wind-estimate error, track error.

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
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # ENU: x east, y north, z up
    rec.log(
        "world/territory",
        rr.LineStrips3D(
            [np.column_stack([r, np.zeros(len(r))]) for r in s.rings()], colors=[[0, 0, 0]]
        ),
        static=True,
    )
    if len(s.obstacles):
        h = OBSTACLE_HEIGHT_M
        rec.log(
            "world/obstacles",
            rr.Cylinders3D(
                lengths=np.full(len(s.obstacles), h),
                radii=s.obstacles[:, 2],
                centers=np.column_stack([s.obstacles[:, :2], np.full(len(s.obstacles), h / 2)]),
                colors=[[138, 109, 75]],
                fill_mode="solid",
            ),
            static=True,
        )
    t = s.t_s
    times = [rr.TimeColumn("mission", duration=t)]
    # the coverage grid, a textured quad on the ground
    ny, nx = s.free.shape
    x0, y0 = s.grid_origin_m
    x1, y1 = x0 + nx * s.cell_size_m, y0 + ny * s.cell_size_m
    quad = dict(
        vertex_positions=[[x0, y1, 0.0], [x1, y1, 0.0], [x1, y0, 0.0], [x0, y0, 0.0]],
        triangle_indices=[[0, 1, 2], [0, 2, 3]],
        vertex_texcoords=[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
    )
    for k in np.unique(np.linspace(0, s.n_ticks - 1, COVERAGE_FRAMES).round().astype(int)):
        rec.set_time("mission", duration=float(t[k]))
        rec.log("world/coverage", rr.Mesh3D(albedo_texture=_coverage_rgb(s, k), **quad))
    rec.reset_time()
    # drones: pose, body, tracks
    n = s.n_drones
    colors = np.array(
        [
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
        ]
    )[np.arange(n) % 10]
    for i in range(n):
        base = f"world/drones/{i}"
        cols = {"translation": s.pos_true[:, i].astype(np.float64)}
        if s.attitude_xyzw is not None:
            cols["quaternion"] = s.attitude_xyzw[:, i].astype(np.float64)
        else:  # the grid plant has no attitude: yaw along the ground track
            half = 0.5 * s.heading_rad[:, i].astype(np.float64)
            z = np.zeros_like(half)
            cols["quaternion"] = np.column_stack([z, z, np.sin(half), np.cos(half)])
        rec.send_columns(base, indexes=times, columns=rr.Transform3D.columns(**cols))
        rec.log(
            f"{base}/body",
            rr.Boxes3D(half_sizes=[[0.7, 0.7, 0.2]], colors=[colors[i]], fill_mode="solid"),
            static=True,
        )
        rec.log(
            f"world/tracks/{i}/true",
            rr.LineStrips3D([s.pos_true[:, i]], colors=[colors[i]], radii=[0.4]),
            static=True,
        )
        if s.pos_reported is not None:
            rep = np.column_stack([s.pos_reported[:, i], s.pos_true[:, i, 2]])
            rec.log(
                f"world/tracks/{i}/reported",
                rr.LineStrips3D([rep], colors=[colors[i] // 2], radii=[0.2]),
                static=True,
            )
    if s.wind_true is not None:
        # one arrow per drone per tick: the mean wind, 4 m of arrow per m/s
        vec = np.repeat(
            np.column_stack([s.wind_true, np.zeros(len(t))])[:, None, :] * 4.0, n, axis=1
        )
        rec.send_columns(
            "world/wind",
            indexes=times,
            columns=rr.Arrows3D.columns(
                origins=s.pos_true.reshape(-1, 3).astype(np.float64), vectors=vec.reshape(-1, 3)
            ).partition(np.full(len(t), n)),
        )
    scalars = {"coverage": s.coverage, "energy_wh": s.energy_wh.sum(axis=1).astype(np.float64)}
    if s.true_coverage is not None:
        scalars["true_coverage"] = s.true_coverage
    if s.wind_true is not None and s.wind_est is not None:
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


__all__ = ["COVERAGE_FRAMES", "log_run"]
