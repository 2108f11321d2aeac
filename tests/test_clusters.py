"""label_clusters is DBSCAN(eps = 1.5 cells, min_samples = 1) on the cell centres.

Why they agree: with min_samples = 1 every point is a core point, so a DBSCAN cluster is
a connected component of the eps-neighbourhood graph. On a square lattice of pitch c the
centre distances are c (side), √2·c ≈ 1.41 c (corner) and ≥ 2c otherwise, so for
eps = 1.5 c the graph is exactly the 8-neighbourhood graph that ``ndimage.label`` with a
3 × 3 structure labels.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from sklearn.cluster import DBSCAN

from chaoswarm.algorithm.clusters import label_clusters


def _centres(mask: np.ndarray, origin: np.ndarray, cell: float) -> np.ndarray:
    iy, ix = np.nonzero(mask)
    return np.stack([origin[0] + (ix + 0.5) * cell, origin[1] + (iy + 0.5) * cell], axis=1)


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """True if label vectors a and b induce the same partition (up to relabelling)."""
    pairs = {(int(x), int(y)) for x, y in zip(a, b, strict=True)}
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


@settings(max_examples=60, deadline=None)
@given(
    mask=arrays(np.bool_, st.tuples(st.integers(1, 12), st.integers(1, 12))),
    cell=st.sampled_from([0.5, 1.0, 2.0, 7.3]),
    ox=st.floats(-100, 100),
    oy=st.floats(-100, 100),
)
def test_equals_sklearn_dbscan(mask: np.ndarray, cell: float, ox: float, oy: float) -> None:
    origin = np.array([ox, oy])
    cl = label_clusters(mask, origin, cell)
    n = int(mask.sum())
    if n == 0:
        assert cl.count == 0 and not cl.labels.any()
        return
    pts = _centres(mask, origin, cell)
    db = DBSCAN(eps=1.5 * cell, min_samples=1).fit_predict(pts)
    ours = cl.labels[np.nonzero(mask)]
    assert np.all(ours >= 1)  # every masked cell is in a cluster (no noise at min_samples=1)
    assert not cl.labels[~mask].any()  # background stays 0
    assert cl.count == len(set(db.tolist()))
    assert _same_partition(ours, db)
    # sizes and centroids agree cluster by cluster
    for lab in range(1, cl.count + 1):
        members = ours == lab
        assert cl.sizes[lab - 1] == members.sum()
        np.testing.assert_allclose(cl.centroids_m[lab - 1], pts[members].mean(axis=0), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(
    mask=arrays(np.bool_, st.tuples(st.integers(1, 10), st.integers(1, 10))),
    min_cells=st.integers(1, 6),
)
def test_min_cells_drops_small_clusters_only(mask: np.ndarray, min_cells: int) -> None:
    full = label_clusters(mask, np.zeros(2), 1.0)
    kept = label_clusters(mask, np.zeros(2), 1.0, min_cells=min_cells)
    assert np.array_equal(np.sort(kept.sizes), np.sort(full.sizes[full.sizes >= min_cells]))
    assert kept.labels.max(initial=0) == kept.count  # labels stay 1..k, contiguous
    # a cell keeps a label iff its full cluster is big enough
    big = np.isin(full.labels, np.flatnonzero(full.sizes >= min_cells) + 1)
    assert np.array_equal(kept.labels > 0, big)


def test_corner_touch_is_one_cluster_gap_is_two() -> None:
    """Two 2×2 blobs meeting at one corner are one cluster (√2 c < 1.5 c); with an
    empty column between them (centre gap 2 c > 1.5 c) they are two."""
    touch = np.zeros((4, 4), bool)
    touch[0:2, 0:2] = True
    touch[2:4, 2:4] = True
    cl = label_clusters(touch, np.zeros(2), 10.0)
    assert cl.count == 1
    assert cl.sizes.tolist() == [8]
    np.testing.assert_allclose(cl.centroids_m[0], [20.0, 20.0])  # centre of the 4×4 block

    gap = np.zeros((2, 5), bool)
    gap[:, 0:2] = True
    gap[:, 3:5] = True
    cl = label_clusters(gap, np.array([100.0, -50.0]), 10.0)
    assert cl.count == 2
    assert sorted(cl.sizes.tolist()) == [4, 4]
    # centroids in metres: columns 0-1 -> x = 100 + 10; columns 3-4 -> x = 100 + 40
    xs = sorted(cl.centroids_m[:, 0].tolist())
    assert xs == pytest.approx([110.0, 140.0])
    assert cl.centroids_m[:, 1] == pytest.approx([-40.0, -40.0])
    assert cl.largest() == 1  # tie -> lowest label
