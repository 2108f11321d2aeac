"""The area vector: the largest unscanned cluster and the shared heading φ toward it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from chaoswarm.algorithm.territory import CoverageGrid


@dataclass(frozen=True, slots=True)
class LargestCluster:
    """The largest 8-connected cluster of a mask (the cluster the area vector aims at)."""

    labels: NDArray[np.int32]  #: (ny, nx) 0 background, 1..k clusters (as label_clusters)
    label: int  #: 1-based label of the largest cluster (ties: lowest label)
    size_cells: int  #: its size, cells
    centroid_m: NDArray[np.float64]  #: (2,) mean of its cell centres, metres
    count: int  #: number of clusters, C_u


_EIGHT = np.ones((3, 3), dtype=bool)


def largest_cluster(
    mask: NDArray[np.bool_], origin_m: NDArray[np.float64], cell_size_m: float
) -> LargestCluster | None:
    """The largest 8-connected cluster of ``mask`` and its centroid; None if mask is empty.

    The same partition as :func:`chaoswarm.algorithm.clusters.label_clusters` (the same
    ``ndimage.label`` call with the full 3×3 structure, i.e. the paper's DBSCAN with
    eps ∈ [1, 2) cells and min_samples = 1), but only the largest cluster's centroid is
    computed, from row/column projections of its mask: about 3× cheaper on 10⁶ cells
    (9–12 ms against 30–33 ms) than centroids of every cluster. ``tests/test_engine.py`` checks it against
    label_clusters.

    Parameters
    ----------
    mask
        (ny, nx) cells to cluster (the unscanned free cells).
    origin_m
        (2,) lower-left grid corner, metres.
    cell_size_m
        Cell edge, metres.
    """
    labels, k = ndimage.label(mask, structure=_EIGHT)
    if k == 0:
        return None
    sizes = np.bincount(labels.ravel(), minlength=k + 1)
    sizes[0] = 0
    big = int(np.argmax(sizes))  # ties → lowest label, as Clusters.largest()
    n = int(sizes[big])
    sel = labels == big
    ny, nx = mask.shape
    mx = float(np.count_nonzero(sel, axis=0) @ np.arange(nx)) / n
    my = float(np.count_nonzero(sel, axis=1) @ np.arange(ny)) / n
    centroid = np.array(
        [origin_m[0] + (mx + 0.5) * cell_size_m, origin_m[1] + (my + 0.5) * cell_size_m]
    )
    return LargestCluster(labels.astype(np.int32, copy=False), big, n, centroid, int(k))


class AreaVector:
    """The shared heading φ toward the largest unscanned cluster, re-aimed every T_v.

    Parameters
    ----------
    grid
        The shared coverage grid (read only).
    """

    def __init__(self, grid: CoverageGrid) -> None:
        self.grid = grid
        #: mission time of the next re-aim, s (the engine's schedule)
        self.next_s = 0.0
        #: φ, radians; None before the first update or when all is scanned
        self.phi: float | None = None
        #: (2,) centroid of the largest unscanned cluster at the last update, metres
        self.target_m: NDArray[np.float64] | None = None
        self._clusters: LargestCluster | None = None
        #: flat cells of the last update's largest cluster (the reuse test of :meth:`update`)
        self._cells: NDArray[np.intp] | None = None

    def update(self, pos_m: NDArray[np.float64], active: NDArray[np.bool_]) -> None:
        """Re-aim φ from the active drones' centroid (pos (n, 2), metres) at the largest unscanned cluster.

        Cells only ever leave the unscanned mask, so while every cell of the last largest
        cluster L is still unscanned, L is still a whole cluster, no other can have grown
        past it or reached its size ahead of it in label order, and its size and centroid
        are unchanged: the labelling is reused (the same result, without the label pass).
        """
        g = self.grid
        cl, cells = self._clusters, self._cells
        if cl is None or cells is None or np.count_nonzero(g.visits.reshape(-1).take(cells)):
            cl = self._relabel(g.unscanned)
        if cl is None:
            self.phi = None
            self.target_m = None
            return
        self.target_m = cl.centroid_m.copy()
        if not active.any():
            return
        v = self.target_m - pos_m[active].mean(axis=0)
        if math.hypot(v[0], v[1]) > 1e-9:  # else keep the previous φ
            self.phi = math.atan2(v[1], v[0])
        elif self.phi is None:
            self.phi = 0.0

    def _relabel(self, unscanned: NDArray[np.bool_]) -> LargestCluster | None:
        """Label ``unscanned`` afresh; keep the largest cluster and its flat cells (sorted)."""
        g = self.grid
        cl = largest_cluster(unscanned, g.origin_m, g.cell_size_m)
        self._clusters = cl
        self._cells = None if cl is None else np.flatnonzero(cl.labels.reshape(-1) == cl.label)
        return cl

    def redirect_target(self) -> NDArray[np.float64] | None:
        """The unscanned cell of the largest unscanned cluster nearest to that cluster's centroid.

        Uses the clusters of the last update (≤ T_v old), restricted to cells still
        unscanned; relabels when none of them is left. The centroid itself is not used
        because a non-convex cluster's centroid can lie on scanned ground or in an
        obstacle. Returns (2,) metres, or None when nothing is left unscanned.
        """
        g = self.grid
        unsc = g.unscanned
        for attempt in range(2):
            cl, cells = self._clusters, self._cells
            if cl is None or cells is None or attempt == 1:
                cl = self._relabel(unsc)
                cells = self._cells
            if cl is None or cells is None:
                continue
            idx = cells[unsc.reshape(-1)[cells]]  # its cells still unscanned, in flat order
            if idx.size == 0:
                continue
            iy, ix = np.divmod(idx, g.nx)
            centres = g.cell_center(iy, ix)
            c = cl.centroid_m
            best = int(np.argmin(np.sum((centres - c) ** 2, axis=1)))
            return centres[best]
        return None
