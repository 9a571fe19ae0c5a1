"""Sparse box association for trackers: the overlapping pairs of two box sets, and the
minimum-cost partial assignment on such pairs (ByteTrack's matching step)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def iou_pairs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of boxes ``a (N, 4)`` x ``b (M, 4)`` that overlap: ``(i, j, IoU > 0)``.

    A dense ``N x M`` matrix is mostly zeros on a wide image; sweeping ``b`` sorted by ``x1``
    finds the candidates whose x-ranges can meet, and only those are computed.
    """
    if len(a) == 0 or len(b) == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0)
    order = np.argsort(b[:, 0])
    b = b[order]
    size_b = b[:, 2:] - b[:, :2]
    # b meets a in x only if a.x1 - (widest b) < b.x1 < a.x2.
    lo = np.searchsorted(b[:, 0], a[:, 0] - size_b[:, 0].max(), side="right")
    counts = np.searchsorted(b[:, 0], a[:, 2]) - lo
    np.maximum(counts, 0, out=counts)
    i = np.repeat(np.arange(len(a)), counts)
    k = np.arange(i.size) + np.repeat(lo - np.cumsum(counts) + counts, counts)
    pa, pb = a[i], b[k]
    wh = np.minimum(pa[:, 2:], pb[:, 2:]) - np.maximum(pa[:, :2], pb[:, :2])
    np.maximum(wh, 0.0, out=wh)
    inter = wh[:, 0] * wh[:, 1]
    hit = np.flatnonzero(inter)
    i, k, inter = i[hit], k[hit], inter[hit]
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    union = area_a[i] + (size_b[:, 0] * size_b[:, 1])[k] - inter
    return i, order[k], inter / union


def assign(
    rows: np.ndarray, cols: np.ndarray, cost: np.ndarray, thresh: float
) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost partial assignment on the sparse pairs ``(rows, cols, cost)``.

    Pairs not listed cannot be taken, nor can pairs costing more than ``thresh``. This is
    what ``lap.lapjv(cost, extend_cost=True, cost_limit=thresh)`` solves in the reference:
    leaving a row and a column unmatched costs ``thresh``, so the optimum minimises the sum
    of ``cost - thresh`` over the pairs taken. A pair alone in its row and column is taken
    directly; the rest (components of two pairs or more) goes to the solver as one matrix.
    Returns the matched rows and columns.
    """
    feasible = cost <= thresh
    rows, cols, cost = rows[feasible], cols[feasible], cost[feasible]
    if rows.size == 0:
        return rows, cols
    row_deg = np.bincount(rows)
    col_deg = np.bincount(cols)
    alone = (row_deg[rows] == 1) & (col_deg[cols] == 1)
    if alone.all():
        return rows, cols
    rest_rows, ri = np.unique(rows[~alone], return_inverse=True)
    rest_cols, ci = np.unique(cols[~alone], return_inverse=True)
    listed = np.zeros((rest_rows.size, rest_cols.size), dtype=bool)
    listed[ri, ci] = True
    excess = np.zeros(listed.shape)
    excess[ri, ci] = cost[~alone] - thresh
    r, c = linear_sum_assignment(excess)
    taken = listed[r, c]
    return (np.concatenate([rows[alone], rest_rows[r[taken]]]),
            np.concatenate([cols[alone], rest_cols[c[taken]]]))
