"""PNG figures of the evaluation outputs (matplotlib, Agg backend: headless).

They live beside the tables they illustrate, not in the app: ``run_experiment(...,
plots=True)`` and friends write a complete result folder (report.md links these
figures), and evaluation may not import the app layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from chaoswarm.core.files import save_figure_atomic


def plot_coverage_band(
    ax, rows: list[dict], *, label: str, ls: str = "-", alpha: float = 0.25
) -> None:
    """Mean coverage (%) vs time over ``rows`` (their 1 s ``coverage_series``) with a 95% t-band."""
    from chaoswarm.evaluation.stats import t_half_width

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
        half = t_half_width(a.std(axis=0, ddof=1), len(a))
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
    written += search_plots(out_dir, ok, modes, rep.scenario)
    return written


def search_plots(out_dir: Path, rows: list[dict], modes: Sequence[str], title: str) -> list[Path]:
    """pod_vs_c.png (with people) and time_to_coverage.png of finished ``rows``, per mode.

    POD against C, one point per trial, beside Koopman's random search 1 − e^(−C) and the
    ideal parallel sweep min(C, 1); the median time to each coverage level over the trials
    that reached it, with the interquartile range, labelled with how many reached it.
    """
    ok = [r for r in rows if r.get("status") == "ok" and r.get("coverage_factor") is not None]
    written: list[Path] = []
    if ok and any(r.get("pod") is not None for r in ok):
        written.append(_pod_vs_c(Path(out_dir), ok, modes, title))
    if ok:
        written.append(_time_to_coverage(Path(out_dir), ok, modes, title))
    return written


def _pod_vs_c(out_dir: Path, ok: list[dict], modes: Sequence[str], title: str) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    c_max = max(1.5, 1.1 * max(r["coverage_factor"] for r in ok))
    c = np.linspace(0.0, c_max, 200)
    ax.plot(c, 100 * (1 - np.exp(-c)), "k--", lw=1, label="random search 1 − e^(−C)")
    ax.plot(c, 100 * np.minimum(c, 1.0), "k:", lw=1, label="parallel sweep min(C, 1)")
    for m in modes:
        sub = [r for r in ok if r["mode"] == m and r.get("pod") is not None]
        x = [r["coverage_factor"] for r in sub]
        ax.scatter(x, [100 * r["pod"] for r in sub], s=14, alpha=0.7, label=f"{m} (n={len(sub)})")
    ax.set_xlabel("coverage factor C = swept area / free area")
    ax.set_ylabel("POD: people found (%)")
    ax.set_title(f"{title}: POD against C", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = save_figure_atomic(out_dir / "pod_vs_c.png", fig, overwrite=True)
    plt.close(fig)
    return path


def _time_to_coverage(out_dir: Path, ok: list[dict], modes: Sequence[str], title: str) -> Path:
    from chaoswarm.evaluation.experiment import TIME_TO_COVERAGE

    fig, ax = plt.subplots(figsize=(6, 4))
    for j, m in enumerate(modes):
        sub = [r for r in ok if r["mode"] == m]
        for i, (level, col) in enumerate(TIME_TO_COVERAGE):
            t = np.array([r[col] for r in sub if r.get(col) is not None], dtype=float)
            x = 100 * level + (j - (len(modes) - 1) / 2) * 0.6  # modes side by side
            med = float(np.median(t)) if t.size else 0.0
            if t.size:
                q1, q3 = np.percentile(t, [25, 75])
                err = [[med - q1], [q3 - med]]
                lab = m if i == 0 else None
                ax.errorbar(x, med, yerr=err, fmt="o", capsize=3, color=f"C{j}", label=lab)
            ax.annotate(
                f"{t.size}/{len(sub)}",
                (x, med),
                fontsize=6,
                xytext=(3, 3),
                textcoords="offset points",
                color=f"C{j}",
            )
    ax.set_xlabel("true coverage level (%)")
    ax.set_ylabel("time to reach it (s): median, IQR")
    ax.set_title(f"{title}: time to coverage (k/n trials reached it)", fontsize=9)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = save_figure_atomic(out_dir / "time_to_coverage.png", fig, overwrite=True)
    plt.close(fig)
    return path


def compare_plot(out_dir: Path, rows: list[dict[str, Any]], modes: Sequence[str]) -> Path:
    """coverage_vs_time.png of a grid-vs-physics comparison: one band per plant and mode."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for plant, ls in (("grid", "-"), ("physics", "--")):
        for m in modes:
            sub = [
                r
                for r in rows
                if r.get("status") == "ok" and r["plant"] == plant and r["mode"] == m
            ]
            plot_coverage_band(ax, sub, label=f"{plant} · {m}", ls=ls, alpha=0.15)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean coverage (%), 95% CI")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("coverage vs time: grid against physics")
    fig.tight_layout()
    path = save_figure_atomic(Path(out_dir) / "coverage_vs_time.png", fig, overwrite=True)
    plt.close(fig)
    return path


def fitness_plot(history: Sequence[dict[str, float]], out_dir: Path) -> Path:
    """fitness.png of the GA: best-so-far and population-mean fitness per generation."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    gens = [r["generation"] for r in history]
    ax.plot(gens, [r["best_so_far"] for r in history], label="best so far")
    ax.plot(gens, [r["mean"] for r in history], label="population mean", alpha=0.7)
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness F, eq. (5) (lower is better)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = save_figure_atomic(Path(out_dir) / "fitness.png", fig, overwrite=True)
    plt.close(fig)
    return path
