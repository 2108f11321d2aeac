"""Heatmaps and degradation curves of a sweep (PNG, matplotlib Agg)."""

from __future__ import annotations

import itertools
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chaoswarm.evaluation.stats import MeanCI, mean_ci
from chaoswarm.evaluation.sweep.report import _order
from chaoswarm.evaluation.sweep.spec import SweepPoint, SweepSpec, _fmt, _unit
from chaoswarm.evaluation.sweep.table import ALPHA, _both, _Table


def _slug(path: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", path)


@dataclass(frozen=True)
class _Grid:
    """The rows of a sweep indexed for plotting: which points sit at which axis values."""

    spec: SweepSpec
    tab: _Table
    index_of: dict[int, tuple[int, ...]]  #: point -> index of its value on every axis
    modes: list[str]

    @property
    def both(self) -> bool:
        return _both(self.modes)

    def pts_at(self, fix: dict[int, int]) -> list[int]:
        """Points whose value index on axis k is ``fix[k]`` for every k given."""
        return [i for i, ix in self.index_of.items() if all(ix[k] == v for k, v in fix.items())]


def sweep_plots(
    out_dir: Path, spec: SweepSpec, points: Sequence[SweepPoint], rows: list[dict[str, Any]]
) -> list[Path]:
    """heatmap_<a>__<b>.png per pair of axes, curve_<axis>.png per axis; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")

    out_dir = Path(out_dir)
    index_of = {
        p.index: tuple(a.values.index(v) for a, (_, v) in zip(spec.axes, p.values, strict=True))
        for p in points
    }
    g = _Grid(spec, _Table(rows, points), index_of, [m.value for m in spec.modes])
    written = [
        _heatmap(g, ia, ib, out_dir) for ia, ib in itertools.combinations(range(len(spec.axes)), 2)
    ]
    written += [_curve(g, ia, out_dir) for ia in range(len(spec.axes))]
    from chaoswarm.evaluation.plots import search_plots  # POD vs C, time to coverage: pooled

    written += search_plots(out_dir, rows, g.modes, spec.name)
    return written


def _heatmap_cells(
    g: _Grid, ia: int, ib: int
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Mean coverage per mode, paired mean difference and its significance, per cell."""
    from chaoswarm.evaluation.stats import mann_whitney

    shape = (len(g.spec.axes[ia].values), len(g.spec.axes[ib].values))
    means = {m: np.full(shape, np.nan) for m in g.modes}
    diff = np.full(shape, np.nan)
    star = np.zeros(shape, dtype=bool)
    for r, c in itertools.product(range(shape[0]), range(shape[1])):
        pts = g.pts_at({ia: r, ib: c})
        for m in g.modes:
            ci = mean_ci(g.tab.values(pts, m, "coverage"))
            means[m][r, c] = np.nan if ci.mean is None else ci.mean
        if g.both:
            a, f = g.tab.paired(pts)
            if a.size:
                diff[r, c] = float(np.mean(a - f))
                star[r, c] = a.size >= 2 and mann_whitney(a, f).p < ALPHA
    return means, diff, star


def _heatmap(g: _Grid, ia: int, ib: int, out_dir: Path) -> Path:
    import matplotlib.pyplot as plt

    from chaoswarm.core.files import save_figure_atomic

    A, B = g.spec.axes[ia], g.spec.axes[ib]
    means, diff, star = _heatmap_cells(g, ia, ib)
    panels: list[tuple[str, np.ndarray, str]] = [(m, means[m], "mode") for m in g.modes]
    if g.both:
        panels.append(("adaptive − fixed", diff, "diff"))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(3.6 * len(panels) + 0.6, 3.2 + 0.18 * len(A.values)), squeeze=False
    )
    finite = [v for m in g.modes for v in means[m].ravel() if np.isfinite(v)]
    # The mode panels share one scale spanning their range, so small differences show.
    vmin = 100 * min(finite) if finite else 0.0
    vmax = 100 * max(finite) if finite else 1.0
    vmax = vmax if vmax > vmin else vmin + 1.0
    for ax, (title, mat, kind) in zip(axes[0], panels, strict=True):
        _panel(fig, ax, mat, star if kind == "diff" else None, vmin, vmax)
        ax.set_xticks(range(len(B.values)), [_fmt(v) for v in B.values], fontsize=7)
        ax.set_yticks(range(len(A.values)), [_fmt(v) for v in A.values], fontsize=7)
        ax.set_xlabel(B.path)
        ax.set_ylabel(A.path)
        ax.set_title(title, fontsize=9)
    fig.suptitle(f"{g.spec.name}: coverage over {A.path} × {B.path}", fontsize=10)
    fig.tight_layout()
    name = f"heatmap_{_slug(A.path)}__{_slug(B.path)}.png"
    path = save_figure_atomic(out_dir / name, fig, overwrite=True)
    plt.close(fig)
    return path


def _panel(fig: Any, ax: Any, mat: np.ndarray, star: np.ndarray | None, vmin: float,
           vmax: float) -> None:  # fmt: skip
    """One heatmap panel: a mode's mean coverage, or (with ``star``) the difference."""
    diff = star is not None
    lim = vmax
    if diff:
        lim = 100 * np.nanmax(np.abs(mat)) if np.any(np.isfinite(mat)) else 1.0
        lim = lim or 1.0
        im = ax.imshow(100 * mat, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim)
        label = "Δ coverage (pp)"
    else:
        im = ax.imshow(100 * mat, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax)
        label = "mean coverage (%)"
    fig.colorbar(im, ax=ax, shrink=0.85, label=label)
    for r, c in itertools.product(range(mat.shape[0]), range(mat.shape[1])):
        if not np.isfinite(mat[r, c]):
            continue
        d = 1 if not diff or lim >= 1.0 else 2
        txt = f"{100 * mat[r, c]:{'+' if diff else ''}.{d}f}"
        if diff and star[r, c]:
            txt += "*"
        v = 100 * mat[r, c]
        dark = abs(v) > 0.6 * lim if diff else v < vmin + 0.35 * (vmax - vmin)
        ax.text(c, r, txt, ha="center", va="center", fontsize=7, color="w" if dark else "k")


def _band(cis: Sequence[MeanCI]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, low and high of each interval in percent (NaN where undefined)."""
    nan = np.nan
    y = np.array([nan if c.mean is None else 100 * c.mean for c in cis])
    lo = np.array([nan if c.lo is None else 100 * c.lo for c in cis])
    hi = np.array([nan if c.hi is None else 100 * c.hi for c in cis])
    return y, lo, hi


def _curve(g: _Grid, ia: int, out_dir: Path) -> Path:
    import matplotlib.pyplot as plt

    from chaoswarm.core.files import save_figure_atomic

    A = g.spec.axes[ia]
    order = _order(A)
    xs = np.array([A.values[i] for i in order], dtype=float) if A.numeric else np.arange(len(order))
    nrows = 2 if g.both else 1
    fig, axes = plt.subplots(nrows, 1, figsize=(6.0, 3.2 * nrows), sharex=True, squeeze=False)
    ax = axes[0][0]
    for m in g.modes:
        y, lo, hi = _band([mean_ci(g.tab.values(g.pts_at({ia: i}), m, "coverage")) for i in order])
        (line,) = ax.plot(xs, y, "o-", label=m)
        ax.fill_between(xs, lo, hi, alpha=0.2, color=line.get_color())
    ax.set_ylabel("mean coverage (%), 95% CI")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{g.spec.name}: coverage vs {A.path} (averaged over the other axes)", fontsize=9)
    if g.both:
        ax2 = axes[1][0]
        cis = []
        for i in order:
            a, f = g.tab.paired(g.pts_at({ia: i}))
            cis.append(mean_ci(a - f))
        y, lo, hi = _band(cis)
        ax2.axhline(0.0, color="0.4", lw=0.8)
        ax2.plot(xs, y, "o-", color="C3", label="adaptive − fixed (paired)")
        ax2.fill_between(xs, lo, hi, alpha=0.2, color="C3")
        ax2.set_ylabel("Δ coverage (pp), 95% CI")
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=8)
    bottom = axes[-1][0]
    unit = _unit(A.path).strip()
    bottom.set_xlabel(f"{A.path} ({unit})" if unit else A.path)
    if not A.numeric:
        bottom.set_xticks(xs, [_fmt(A.values[i]) for i in order])
    fig.tight_layout()
    path = save_figure_atomic(out_dir / f"curve_{_slug(A.path)}.png", fig, overwrite=True)
    plt.close(fig)
    return path
