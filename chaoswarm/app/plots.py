"""PNG plots of a mission (matplotlib, Agg backend: headless)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon

from chaoswarm.core.files import save_figure_atomic
from chaoswarm.mission.result import MissionResult


def _draw_territory(ax, r: MissionResult) -> None:
    for i, ring in enumerate(r.arrays.outline):
        ax.add_patch(Polygon(ring, closed=True, fill=False, ec="k" if i == 0 else "0.3", lw=1.2))
    for cx, cy, rad in r.arrays.obstacles:
        ax.add_patch(Circle((cx, cy), rad, fc="0.35", ec="k", alpha=0.85))


def coverage_map(r: MissionResult, ax=None, *, visits=None, title: str | None = None):
    """Scanned / unscanned free cells with obstacles and true trajectories."""
    own = ax is None
    if own:
        _, ax = plt.subplots(figsize=(7, 5.5))
    visits = r.arrays.visits if visits is None else visits
    ny, nx = visits.shape
    img = np.full((ny, nx), np.nan)
    img[r.arrays.free] = np.minimum(visits[r.arrays.free], 4)
    x0, y0 = r.arrays.grid_origin_m
    ext = (x0, x0 + nx * r.arrays.cell_size_m, y0, y0 + ny * r.arrays.cell_size_m)
    cmap = plt.get_cmap("YlGn", 5).with_extremes(bad="white")
    im = ax.imshow(
        img, origin="lower", extent=ext, cmap=cmap, vmin=-0.5, vmax=4.5, interpolation="nearest"
    )
    cb = ax.figure.colorbar(im, ax=ax, ticks=range(5), shrink=0.8)
    cb.set_label("scan events per cell (4 = 4+)")
    _draw_territory(ax, r)
    if r.arrays.trajectory_m.size:
        for i in range(r.arrays.trajectory_m.shape[1]):
            xy = r.arrays.trajectory_m[:, i, :2]
            ax.plot(xy[:, 0], xy[:, 1], lw=0.9, label=f"drone {i}")
            ax.plot(xy[0, 0], xy[0, 1], "o", ms=4, color="k")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title or f"{r.scenario} · {r.mode} · coverage {100 * r.coverage:.1f}%")
    if r.arrays.trajectory_m.shape[1] <= 10:
        ax.legend(loc="upper right", fontsize=7)
    return ax.figure if own else None


def coverage_vs_time(r: MissionResult):
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(r.time_s, 100 * r.coverage_series, label="coverage (claimed)")
    if "true_coverage" in r.series:
        ax.plot(
            r.time_s[: len(r.series["true_coverage"])],
            100 * r.series["true_coverage"],
            label="true",
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("coverage of free cells (%)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{r.scenario} · {r.mode}")
    fig.tight_layout()
    return fig


def theta_vs_time(r: MissionResult):
    """θ(t), each parameter normalised to its Table 2 range so all ten share one axis."""
    from chaoswarm.algorithm.params import BOUNDS_BY_SYMBOL

    fig, ax = plt.subplots(figsize=(7, 4))
    if r.theta_series:
        t = [row["t_s"] for row in r.theta_series]
        for sym, (lo, hi) in BOUNDS_BY_SYMBOL.items():
            v = np.array([row[sym] for row in r.theta_series])
            ax.step(t, (v - lo) / (hi - lo), where="post", label=sym)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("θ, fraction of Table 2 range")
    ax.legend(ncol=5, fontsize=7, loc="upper center")
    ax.grid(alpha=0.3)
    ax.set_title(f"parameter trajectory θ(t) · {r.mode}")
    fig.tight_layout()
    return fig


def save_figures(
    r: MissionResult,
    out_dir: Path,
    makers: Sequence[tuple[str, Callable[[MissionResult], Any]]],
    *,
    overwrite: bool,
) -> list[Path]:
    """Draw each ``(file name, figure maker)`` of ``makers`` for ``r`` into ``out_dir``.

    Each figure is written atomically and closed even when saving fails (a long
    session must not pile up open figures); returns the written paths, in order.
    """
    out_dir = Path(out_dir)
    written = []
    for name, make in makers:
        fig = make(r)
        try:
            written.append(save_figure_atomic(out_dir / name, fig, overwrite=overwrite))
        finally:
            plt.close(fig)
    return written


def save_mission_plots(r: MissionResult, out_dir: Path, *, overwrite: bool = False) -> list[Path]:
    """Write coverage_map.png, coverage_vs_time.png and theta.png; return the paths."""
    makers = (
        ("coverage_map.png", coverage_map),
        ("coverage_vs_time.png", coverage_vs_time),
        ("theta.png", theta_vs_time),
    )
    return save_figures(r, out_dir, makers, overwrite=overwrite)
