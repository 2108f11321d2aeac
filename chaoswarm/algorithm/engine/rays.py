"""Look-ahead rays of the candidate headings on the coverage grid, and eq. (3)'s score."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from chaoswarm.algorithm.territory import CoverageGrid


@dataclass(frozen=True, slots=True)
class RaySample:
    """Look-ahead samples of each drone's candidate headings; arrays are (n, K)."""

    w_unscan: NDArray[np.float64]  #: reachable unscanned fraction beyond the footprint
    entry_unscanned: NDArray[np.bool_]  #: 1[unscan(k)]: the next cell beyond the footprint
    blocked: NDArray[np.float64]  #: fraction of the ray at/after the first non-free cell


def sample_rays(
    grid: CoverageGrid,
    pos_m: NDArray[np.float64],
    cand_rad: NDArray[np.float64],
    footprint_m: NDArray[np.float64],
    lookahead_m: float,
    n_samples: int,
) -> RaySample:
    """Sample each candidate heading's look-ahead ray on the coverage grid.

    Samples lie at distances (footprint + lookahead)·(s+1)/n_samples, s = 0..n_samples−1.
    A sample is *reachable* while every sample before it (and itself) is on a free cell;
    a drone that is itself off the free cells (GNSS error, drift) judges every sample on
    its own, so the rays leading back into Ω score best. Samples within the drone's own
    footprint (already scanned by it) do not count toward w_unscan.

    Parameters
    ----------
    grid
        The shared coverage grid (read only).
    pos_m
        (n, 2) positions, metres.
    cand_rad
        (n, K) candidate headings, radians.
    footprint_m
        (n,) footprint radius, metres.
    lookahead_m
        Ray length beyond the footprint edge, metres.
    n_samples
        Samples per ray.
    """
    plan = RayPlan(grid, np.asarray(footprint_m, dtype=np.float64), lookahead_m, n_samples)
    pos_m = np.asarray(pos_m, dtype=np.float64)
    return sample_planned_rays(grid, plan, pos_m, np.asarray(cand_rad, dtype=np.float64), None)


class RayPlan:
    """What :func:`sample_rays` needs that depends only on the footprints and the grid.

    Built once per engine (footprints, look-ahead and sample count are fixed), so a tick
    only evaluates the rays. ``free`` is the grid's free mask padded by ``pad`` cells of
    "not free" on every side: the shifted, truncated sample coordinates index it directly,
    with no bounds mask.
    """

    __slots__ = (
        "beyond",
        "box_hi",
        "dist_c3",
        "first",
        "first0",
        "footprint_m",
        "free",
        "grid",
        "n_beyond",
        "n_samples",
        "nxp",
        "nyp",
        "pad",
        "shift",
    )

    def __init__(
        self,
        grid: CoverageGrid,
        footprint_m: NDArray[np.float64],
        lookahead_m: float,
        n_samples: int,
    ) -> None:
        inv = 1.0 / grid.cell_size_m
        frac = (np.arange(n_samples) + 1.0) / n_samples  # (m,)
        dist_m = (footprint_m + lookahead_m)[:, None] * frac[None, :]  # (n, m)
        dist_c = dist_m * inv  # in cells
        self.grid = grid
        self.n_samples = n_samples
        self.footprint_m = footprint_m
        self.dist_c3 = dist_c[:, None, :]  # (n, 1, m)
        # Work in cell units, shifted by `pad` cells, so that truncation equals floor for
        # every sample inside the grid (saves a np.floor pass over the (n, K, m) arrays);
        # a value still negative after the shift is outside the grid whichever way it rounds.
        self.pad = pad = math.ceil(float(dist_c.max(initial=0.0))) + 2
        beyond = dist_m > footprint_m[:, None]  # (n, m); the last sample is always beyond
        self.beyond = beyond
        self.n_beyond = np.count_nonzero(beyond, axis=1)[:, None]  # (n, 1) ≥ 1
        self.first = np.argmax(beyond, axis=1)  # (n,) first sample past the footprint
        n = footprint_m.shape[0]
        self.first0 = int(self.first[0]) if n and np.all(self.first == self.first[0]) else None
        self.nxp = grid.nx + 2 * pad
        self.nyp = grid.ny + 2 * pad
        free = np.zeros((self.nyp, self.nxp), dtype=bool)
        free[pad : pad + grid.ny, pad : pad + grid.nx] = grid.free
        self.free = free.ravel()
        self.shift = pad * grid.nx + pad  # padded (row, col) → unpadded flat index
        self.box_hi = grid.origin_m + grid.cell_size_m * np.array([grid.nx, grid.ny])

    def subset(self, idx: NDArray[np.intp]) -> RayPlan:
        """The plan of drones ``idx`` (the pad follows their rays, as sample_rays would)."""
        return RayPlan.__new__(RayPlan)._from(self, idx, self.footprint_m[idx])

    def _from(self, full: RayPlan, idx: NDArray[np.intp], fp: NDArray[np.float64]) -> RayPlan:
        g = full.grid
        self.grid = g
        self.n_samples = full.n_samples
        self.footprint_m = fp
        self.dist_c3 = full.dist_c3[idx]
        pad = math.ceil(float(self.dist_c3.max(initial=0.0))) + 2
        self.beyond = full.beyond[idx]
        self.n_beyond = full.n_beyond[idx]
        self.first = full.first[idx]
        self.first0 = (
            int(self.first[0]) if idx.size and np.all(self.first == self.first[0]) else None
        )
        self.box_hi = full.box_hi
        if pad == full.pad:
            self.pad, self.nxp, self.nyp, self.free, self.shift = (
                full.pad,
                full.nxp,
                full.nyp,
                full.free,
                full.shift,
            )
        else:
            self.pad = pad
            self.nxp = g.nx + 2 * pad
            self.nyp = g.ny + 2 * pad
            free = np.zeros((self.nyp, self.nxp), dtype=bool)
            free[pad : pad + g.ny, pad : pad + g.nx] = g.free
            self.free = free.ravel()
            self.shift = pad * g.nx + pad
        return self


def sample_planned_rays(
    grid: CoverageGrid,
    plan: RayPlan,
    pos_m: NDArray[np.float64],
    cand_rad: NDArray[np.float64],
    own_cell: NDArray[np.intp] | None,
) -> RaySample:
    """:func:`sample_rays` for a prepared plan; ``own_cell`` (n,) = grid.flat_cell_of(pos)."""
    n, k = cand_rad.shape
    m = plan.n_samples
    inv = 1.0 / grid.cell_size_m
    cs = np.empty((2, n, k))  # (cos, sin) of the candidates
    np.cos(cand_rad, out=cs[0])
    np.sin(cand_rad, out=cs[1])
    g = (pos_m - grid.origin_m) * inv + plan.pad  # (n, 2) shifted cell coordinates
    # Padded cell indices (unpadded + pad), x and y at once: in [2, n + 2·pad − 2] for a
    # drone inside the grid's box; a drone outside it is clamped onto the padding, which
    # is "not free".
    ixy = (g.T[:, :, None, None] + cs[:, :, :, None] * plan.dist_c3).astype(np.intp)
    ix, iy = ixy[0], ixy[1]  # (n, K, m) each
    inbox = (pos_m >= grid.origin_m) & (pos_m < plan.box_hi)  # (n, 2)
    all_in = np.count_nonzero(inbox) == inbox.size
    if not all_in:
        np.maximum(ix, 0, out=ix)
        np.minimum(ix, plan.nxp - 1, out=ix)
        np.maximum(iy, 0, out=iy)
        np.minimum(iy, plan.nyp - 1, out=iy)
    free = plan.free[iy * plan.nxp + ix]
    flat = iy * grid.nx + ix
    flat -= plan.shift  # the unpadded index wherever the sample is free
    unscanned = free & (grid.visits.reshape(-1).take(flat, mode="clip") == 0)
    if own_cell is None:
        own_cell = grid.flat_cell_of(pos_m)
    own_free = grid.free.reshape(-1)[own_cell]
    if not all_in:
        own_free &= inbox[:, 0] & inbox[:, 1]
    # Reachable = the prefix of free samples.
    ok = np.logical_and.accumulate(free, axis=2)
    if np.count_nonzero(own_free) != n:
        ok = np.where(own_free[:, None, None], ok, free)
    good = ok & unscanned
    first0 = plan.first0
    if first0 is not None:  # one footprint size: a slice, no mask pass
        w_unscan = np.add.reduce(good[:, :, first0:], axis=2, dtype=np.intp) / plan.n_beyond
        entry = good[:, :, first0]
    else:
        w_unscan = (
            np.add.reduce(good & plan.beyond[:, None, :], axis=2, dtype=np.intp) / plan.n_beyond
        )
        entry = np.take_along_axis(
            good, np.broadcast_to(plan.first[:, None, None], (n, k, 1)), axis=2
        )[:, :, 0]
    blocked = 1.0 - np.add.reduce(ok, axis=2, dtype=np.intp) / m
    return RaySample(w_unscan, entry, blocked)


def attractiveness(
    w_unscan: NDArray[np.float64],
    entry_unscanned: NDArray[np.bool_],
    cand_rad: NDArray[np.float64],
    psi_rad: NDArray[np.float64],
    b: float | NDArray[np.float64],
    w_head: float,
) -> NDArray[np.float64]:
    """Eq. (3): a(k) = w_unscan(k) · b^{1[unscan(k)]} + w_head · cos(θ_k − ψ_i).

    w_unscan, entry_unscanned, cand (n, K); psi (n,); b a scalar or (n, 1) per drone.
    Returns (n, K).
    """
    return w_unscan * np.where(entry_unscanned, b, 1.0) + w_head * np.cos(
        cand_rad - np.asarray(psi_rad)[:, None]
    )
