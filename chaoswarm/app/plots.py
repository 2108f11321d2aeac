"""PNG plots of a mission (matplotlib, Agg backend: headless)."""

from __future__ import annotations

from pathlib import Path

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


def save_mission_plots(r: MissionResult, out_dir: Path, *, overwrite: bool = False) -> list[Path]:
    """Write coverage_map.png, coverage_vs_time.png and theta.png; return the paths."""
    out_dir = Path(out_dir)
    written = []
    for name, make in (
        ("coverage_map.png", coverage_map),
        ("coverage_vs_time.png", coverage_vs_time),
        ("theta.png", theta_vs_time),
    ):
        fig = make(r)
        written.append(save_figure_atomic(out_dir / name, fig, overwrite=overwrite))
        plt.close(fig)
    return written


def plot_coverage_band(
    ax, rows: list[dict], *, label: str, ls: str = "-", alpha: float = 0.25
) -> None:
    """Mean coverage (%) vs time over ``rows`` (their 1 s ``coverage_series``) with a 95% t-band."""
    from scipy import stats as sps

    series = [
        np.array(r["coverage_series"].split(), dtype=float)
        for r in rows
        if r.get("coverage_series")
    ]
    if not series:
        return
    n_t = min(len(s) for s in series)
    a = 100 * np.stack([s[:n_t] for s in series])
    mean = a.mean(axis=0)
    t = np.arange(n_t, dtype=float)
    ax.plot(t, mean, ls, label=f"{label} (n={len(a)})")
    if len(a) > 1:
        half = sps.t.ppf(0.975, len(a) - 1) * a.std(axis=0, ddof=1) / np.sqrt(len(a))
        ax.fill_between(t, mean - half, mean + half, alpha=alpha)


def experiment_plots(out_dir: Path, rows: list[dict], rep) -> list[Path]:
    """Box plots per metric and mode, the coverage histogram and mean coverage vs time with a 95% band."""

    out_dir = Path(out_dir)
    ok = [r for r in rows if r.get("status") == "ok"]
    modes = list(rep.modes)
    written: list[Path] = []
    metrics = [
        ("coverage", 100, "coverage (%)"),
        ("region_coverage", 100, "region coverage (%)"),
        ("distance_m", 1, "distance (m)"),
        ("energy_wh", 1, "energy (Wh)"),
        ("redundancy", 100, "redundant scan (%)"),
    ]
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.6))
    for ax, (k, scale, label) in zip(axes, metrics, strict=True):
        data = [[scale * r[k] for r in ok if r["mode"] == m] for m in modes]
        ax.boxplot(data, tick_labels=modes, showmeans=True)
        ax.set_title(label, fontsize=9)
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{rep.scenario}: {rep.trials} trials per mode ({rep.plant} plant)")
    fig.tight_layout()
    written.append(save_figure_atomic(out_dir / "metrics_box.png", fig, overwrite=True))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    edges = np.linspace(0, 100, 11)
    for m in modes:
        ax.hist([100 * r["coverage"] for r in ok if r["mode"] == m], bins=edges, alpha=0.5, label=m)
    ax.set_xlabel("coverage (%)")
    ax.set_ylabel("trials")
    ax.legend()
    ax.set_title("coverage distribution (Table 5 bins)")
    fig.tight_layout()
    written.append(save_figure_atomic(out_dir / "coverage_hist.png", fig, overwrite=True))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for m in modes:
        plot_coverage_band(ax, [r for r in ok if r["mode"] == m], label=m)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean coverage (%), 95% CI")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    written.append(save_figure_atomic(out_dir / "coverage_vs_time.png", fig, overwrite=True))
    plt.close(fig)
    return written
