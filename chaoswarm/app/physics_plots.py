"""PNG plots of a physics-plant mission (matplotlib, Agg backend: headless).

``chaoswarm run`` reaches :func:`save_physics_plots` through the ``chaoswarm.app.plots`` entry
point ``physics`` after the grid-style plots (coverage map, coverage over time, θ(t)),
so this module adds only what the physics plant knows:

* ``trajectories.png``: true trajectories in 3-D (obstacles as cylinders) and from the top,
  with crashes and drone losses marked;
* ``coverage_true_vs_claimed.png``: the coverage map as the swarm claims it (from the GNSS
  positions it received) beside the ground truth (from the true positions);
* ``wind_estimate.png``: the onboard wind estimate against the wind applied by the physics
  (means over the flying drones), east and north;
* ``altitude_track.png``: mean true altitude and the track error over time.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from chaoswarm.app.plots import coverage_map, save_figures
from chaoswarm.mission.result import MissionResult

__all__ = [
    "altitude_track_figure",
    "coverage_true_vs_claimed_figure",
    "save_physics_plots",
    "trajectories_figure",
    "wind_estimate_figure",
]

_MARK_KINDS = {"crash": "x", "drone_loss": "s", "battery_empty": "v"}


def _position_at(r: MissionResult, drone: int, t_s: float) -> NDArray[np.float64] | None:
    """The drone's logged true position nearest to ``t_s`` (None without a trajectory)."""
    if r.arrays.trajectory_m.size == 0:
        return None
    j = int(np.argmin(np.abs(r.arrays.trajectory_t_s - t_s)))
    return r.arrays.trajectory_m[j, drone]


def trajectories_figure(r: MissionResult):
    """True trajectories: a 3-D view (obstacle cylinders to the flight altitude) and the top view."""
    fig = plt.figure(figsize=(13, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    traj = r.arrays.trajectory_m
    n = traj.shape[1] if traj.ndim == 3 else 0
    z_top = float(np.nanmax(traj[..., 2])) * 1.1 if traj.size else 30.0
    theta = np.linspace(0.0, 2.0 * np.pi, 40)
    for cx, cy, rad in r.arrays.obstacles:
        xs, ys = cx + rad * np.cos(theta), cy + rad * np.sin(theta)
        for z in (0.0, z_top):
            ax3.plot(xs, ys, np.full_like(xs, z), color="0.4", lw=0.6)
        for k in range(0, theta.size, 5):
            ax3.plot([xs[k], xs[k]], [ys[k], ys[k]], [0.0, z_top], color="0.6", lw=0.4)
    for ring in r.arrays.outline[:1]:
        xy = np.asarray(ring)
        ax3.plot(xy[:, 0], xy[:, 1], np.zeros(len(xy)), color="k", lw=0.8)
    for i in range(n):
        (line,) = ax3.plot(traj[:, i, 0], traj[:, i, 1], traj[:, i, 2], lw=0.9, label=f"drone {i}")
        ax2.plot(traj[:, i, 0], traj[:, i, 1], lw=0.9, color=line.get_color(), label=f"drone {i}")
        ax2.plot(traj[0, i, 0], traj[0, i, 1], "o", ms=4, color="k")
    for e in r.events:
        marker = _MARK_KINDS.get(e.kind)
        if marker is None or e.drone is None:
            continue
        p = _position_at(r, e.drone, e.t_s)
        if p is None:
            continue
        ax3.scatter([p[0]], [p[1]], [p[2]], marker=marker, color="r", s=40)
        ax2.plot(p[0], p[1], marker, color="r", ms=8, label=f"{e.kind} (drone {e.drone})")
    from chaoswarm.app.plots import _draw_territory

    _draw_territory(ax2, r)
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("up (m)")
    ax3.set_zlim(0.0, z_top)
    ax3.set_title("true trajectories (3-D)")
    ax2.set_aspect("equal")
    ax2.set_xlabel("east (m)")
    ax2.set_ylabel("north (m)")
    ax2.set_title("from the top")
    if n <= 10:
        ax2.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{r.scenario} · {r.mode} · physics plant · seed {r.seed}")
    fig.tight_layout()
    return fig


def coverage_true_vs_claimed_figure(r: MissionResult):
    """Claimed coverage (reported positions) beside the ground truth (true positions)."""
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.5))
    claimed = r.extra.get("claimed_coverage", r.coverage)
    coverage_map(
        r,
        axes[0],
        visits=r.arrays.visits,
        title=f"claimed (GNSS after the downlink): {100 * claimed:.1f}%",
    )
    if r.arrays.true_visits is not None:
        true = r.extra.get("true_coverage", float("nan"))
        false = r.extra.get("false_claimed", float("nan"))
        coverage_map(
            r,
            axes[1],
            visits=r.arrays.true_visits,
            title=f"true (ground truth): {100 * true:.1f}%  ·  falsely claimed {100 * false:.2f}%",
        )
    else:
        axes[1].set_axis_off()
        axes[1].set_title("no ground-truth coverage in this result")
    fig.tight_layout()
    return fig


def _series(r: MissionResult, key: str) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    y = r.series.get(key)
    if y is None:
        return None
    y = np.asarray(y, dtype=np.float64)
    return r.time_s[: y.size], y


def wind_estimate_figure(r: MissionResult):
    """Onboard wind estimate against the applied wind (means over the flying drones)."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, comp in zip(axes, ("e", "n"), strict=True):
        for key, style, label in (
            (f"wind_true_{comp}", "-", "true (applied by the physics)"),
            (f"wind_est_{comp}", "--", "onboard estimate (Kalman filter)"),
        ):
            s = _series(r, key)
            if s is not None:
                ax.plot(*s, style, label=label)
        ax.set_ylabel(f"wind {'east' if comp == 'e' else 'north'} (m/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    err = r.extra.get("wind_estimate_error_mps")
    axes[0].set_title(
        "wind estimate"
        + (f" · RMS error, 2nd half: {err:.2f} m/s" if isinstance(err, int | float) else "")
    )
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    return fig


def altitude_track_figure(r: MissionResult):
    """Mean true altitude and the track error (all counted samples) over time."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    s = _series(r, "altitude_m_mean")
    if s is not None:
        axes[0].plot(*s)
    axes[0].set_ylabel("mean altitude (m)")
    axes[0].grid(alpha=0.3)
    s = _series(r, "track_error_deg")
    if s is not None:
        axes[1].plot(*s, lw=0.8)
    steady = r.extra.get("track_error_deg")
    every = r.extra.get("track_error_all_deg")
    if isinstance(steady, int | float) and isinstance(every, int | float):
        axes[1].set_title(
            f"RMS track error: {every:.1f}° over all samples, {steady:.2f}° in steady flight",
            fontsize=9,
        )
    axes[1].set_ylabel("track error (deg, RMS over drones)")
    axes[1].set_xlabel("time (s)")
    axes[1].grid(alpha=0.3)
    fig.tight_layout()
    return fig


def save_physics_plots(r: MissionResult, out_dir: Path, *, overwrite: bool = True) -> list[Path]:
    """Write the four physics PNGs of the module docstring into ``out_dir``; return the paths."""
    makers = (
        ("trajectories.png", trajectories_figure),
        ("coverage_true_vs_claimed.png", coverage_true_vs_claimed_figure),
        ("wind_estimate.png", wind_estimate_figure),
        ("altitude_track.png", altitude_track_figure),
    )
    return save_figures(r, out_dir, makers, overwrite=overwrite)
