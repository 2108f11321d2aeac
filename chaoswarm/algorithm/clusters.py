"""Clusters of unscanned free cells.

The paper finds them with DBSCAN. On a regular grid of cell centres, DBSCAN with
``min_samples = 1`` and ``cell_size ≤ eps < 2·cell_size`` links exactly the cells that
touch by side or corner: every point is a core point, so a cluster is a connected
component of the eps-neighbourhood graph, and for such eps that graph is the
8-neighbourhood. :func:`scipy.ndimage.label` with a full 3×3 structure computes the same
partition in O(cells) instead of O(cells · neighbours) with a KD-tree, which keeps a
10⁶-cell grid inside the tick budget. ``tests/test_clusters.py`` checks the equivalence
against :class:`sklearn.cluster.DBSCAN` on random grids.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True, slots=True)
class Clusters:
    """Connected clusters of a boolean grid mask.

    ``labels`` is (ny, nx) with 0 for background and 1..k for clusters; ``sizes`` (k,)
    counts cells; ``centroids_m`` (k, 2) is the mean cell centre of each cluster, metres.
    """

    labels: NDArray[np.int32]
    sizes: NDArray[np.int64]
    centroids_m: NDArray[np.float64]

    @property
    def count(self) -> int:
        return int(self.sizes.shape[0])

    def largest(self) -> int | None:
        """Label (1-based) of the largest cluster, ties to the lowest label; None if empty."""
        return int(np.argmax(self.sizes)) + 1 if self.count else None


def label_clusters(
    mask: NDArray[np.bool_],
    origin_m: NDArray[np.float64],
    cell_size_m: float,
    min_cells: int = 1,
) -> Clusters:
    """Label 8-connected clusters of ``mask`` (== DBSCAN, eps ∈ [1, 2) cells, min_samples = 1).

    Parameters
    ----------
    mask
        (ny, nx) True for cells to cluster (unscanned free cells).
    origin_m
        (2,) lower-left corner of the grid, metres.
    cell_size_m
        Cell edge, metres.
    min_cells
        Clusters smaller than this are dropped as noise (1 keeps all, as DBSCAN does).
    """
    labels, k = ndimage.label(mask, structure=_EIGHT)
    if k == 0:
        return Clusters(labels.astype(np.int32), np.zeros(0, np.int64), np.zeros((0, 2)))
    flat = labels.ravel()
    sizes = np.bincount(flat, minlength=k + 1)[1:]
    ny, nx = mask.shape
    # Column and row index of every cell as float weights (what bincount converts them
    # to anyway), built by tile/repeat: a third of the cost of divmod over an arange.
    ix = np.tile(np.arange(nx, dtype=np.float64), ny)
    iy = np.repeat(np.arange(ny, dtype=np.float64), nx)
    sx = np.bincount(flat, weights=ix, minlength=k + 1)[1:]
    sy = np.bincount(flat, weights=iy, minlength=k + 1)[1:]
    cx = origin_m[0] + (sx / sizes + 0.5) * cell_size_m
    cy = origin_m[1] + (sy / sizes + 0.5) * cell_size_m
    centroids = np.stack([cx, cy], axis=1)
    if min_cells > 1:
        keep = sizes >= min_cells
        remap = np.zeros(k + 1, dtype=np.int32)
        remap[1:][keep] = np.arange(1, int(keep.sum()) + 1)
        labels = remap[labels]
        sizes, centroids = sizes[keep], centroids[keep]
    return Clusters(labels.astype(np.int32, copy=False), sizes.astype(np.int64), centroids)
