"""Pareto fronts of objective rows, all minimised: which rows are non-dominated, how crowded each is,
and the archive truncations (crowding, nearest neighbour, hypervolume contribution) the
multi-objective searches share.
"""

from __future__ import annotations

import numpy as np


def non_dominated(objectives) -> np.ndarray:
    """Mask of the Pareto non-dominated rows of objectives (k, M), all minimised.

    Of identical rows only the first is kept. Rows with non-finite entries
    are never non-dominated.
    """
    f = np.asarray(objectives, dtype=float)
    finite = np.all(np.isfinite(f), axis=1)
    keep = finite.copy()
    idx = np.flatnonzero(finite)
    if idx.size:
        g = f[idx]
        le = np.all(g[:, None, :] <= g[None, :, :], axis=2)  # le[i, j]: g_i <= g_j
        lt = np.any(g[:, None, :] < g[None, :, :], axis=2)
        earlier = np.arange(idx.size)[:, None] < np.arange(idx.size)[None, :]
        beaten = np.any(le & (lt | earlier), axis=0)  # j weakly dominated by some i
        keep[idx[beaten]] = False
    return keep


def crowding_distance(objectives) -> np.ndarray:
    """Crowding distance of each row of objectives (k, M) [Deb et al. 2002], shape (k,).

    Per objective, the gap between a point's neighbours divided by that
    objective's spread, summed over objectives; the extreme points of every
    objective get +inf. Sums are independent of the objectives' units.
    """
    f = np.asarray(objectives, dtype=float)
    k, m = f.shape
    if k <= 2:
        return np.full(k, np.inf)
    distance = np.zeros(k)
    order = np.argsort(f, axis=0, kind='stable')
    for j in range(m):
        column = f[order[:, j], j]
        spread = column[-1] - column[0]
        distance[order[0, j]] = np.inf
        distance[order[-1, j]] = np.inf
        if spread > 0:
            distance[order[1:-1, j]] += (column[2:] - column[:-2]) / spread
    return distance


def _truncate(objectives: np.ndarray, size: int) -> np.ndarray:
    """Indices of the rows kept when removing the most crowded row, one at a time, down to size."""
    kept = np.arange(objectives.shape[0])
    while kept.size > size:
        distance = crowding_distance(objectives[kept])
        kept = np.delete(kept, int(np.argmin(distance)))
    return kept


def _truncate_hypervolume(objectives: np.ndarray, size: int) -> np.ndarray:
    """Indices of the rows of two mutually non-dominated objectives (k, 2) kept when removing,
    one at a time, the row of least exclusive hypervolume contribution, down to size.

    Sorted by the first objective, an inner row's contribution is the rectangle between it and
    its two neighbours, ``(f1[i+1] - f1[i]) (f2[i-1] - f2[i])``, which needs no reference point;
    the two ends (each minimising an objective) are never removed, but for an archive of one,
    which keeps the first. As SMS-EMOA's selection (Beume, Naujoks and Emmerich 2007), exact
    and greedy.
    """
    k = objectives.shape[0]
    if k <= size:
        return np.arange(k)
    order = np.lexsort((objectives[:, 1], objectives[:, 0]))
    f1, f2 = objectives[order, 0], objectives[order, 1]
    alive = list(range(k))  # positions in order, kept sorted
    while len(alive) > max(size, 2):
        a = np.asarray(alive)
        contribution = (f1[a[2:]] - f1[a[1:-1]]) * (f2[a[:-2]] - f2[a[1:-1]])
        del alive[1 + int(np.argmin(contribution))]
    return np.sort(order[alive[:size]])


def _truncate_nearest(objectives: np.ndarray, size: int) -> np.ndarray:
    """Indices of the rows kept when removing, one at a time, the row closest to its
    nearest neighbour (ties: to its second nearest), down to size.

    Distances are Euclidean after scaling each objective by its spread in
    ``objectives``; the rows that minimise some objective are never removed.
    """
    k, m = objectives.shape
    if k <= size:
        return np.arange(k)
    spread = objectives.max(axis=0) - objectives.min(axis=0)
    f = objectives / np.where(spread > 0, spread, 1.0)
    dist = np.sqrt(np.sum((f[:, None, :] - f[None, :, :]) ** 2, axis=2))
    np.fill_diagonal(dist, np.inf)
    protected = np.zeros(k, dtype=bool)
    protected[np.argmin(objectives, axis=0)] = True
    alive = np.ones(k, dtype=bool)
    for _ in range(k - size):
        near = np.partition(dist, 1, axis=1)[:, :2]  # nearest and second nearest
        near[~alive | protected] = np.inf
        victim = int(np.lexsort((near[:, 1], near[:, 0]))[0])
        alive[victim] = False
        dist[victim, :] = np.inf
        dist[:, victim] = np.inf
    return np.flatnonzero(alive)
