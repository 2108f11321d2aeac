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
    return written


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
