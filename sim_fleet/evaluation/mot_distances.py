"""Distance matrices for ``sim_fleet.evaluation.mot_metrics``; box tables matched frame by frame.

``iou_distance`` gives MOTChallenge image-box distances (``1 - IoU``, as py-motmetrics 1.4.0
computes them), ``euclidean_distance`` ground-plane ones; pairs too far apart to match are NaN.
``accumulate_boxes`` feeds two MOTChallenge tables to a ``MotAccumulator`` through
``iou_distance``.
"""

from __future__ import annotations

import numpy as np

from sim_fleet.evaluation.mot_metrics import MotAccumulator
from sim_fleet.evaluation.motformat import MotTable


def iou_distance(gt_xywh: np.ndarray, pred_xywh: np.ndarray, max_iou: float = 0.5) -> np.ndarray:
    """Distances ``1 - IoU`` between (n, 4) and (m, 4) ``x, y, w, h`` boxes, as an (n, m) array.

    ``max_iou`` is, as in py-motmetrics, the largest accepted distance ``1 - IoU`` (0.5: a pair
    needs IoU >= 0.5); pairs beyond it are NaN.
    """
    if not 0.0 <= max_iou <= 1.0:
        raise ValueError(f"max_iou={max_iou}, expected a distance 1 - IoU in [0, 1]")
    a = _points(gt_xywh, "gt_xywh", 4)[:, None]
    b = _points(pred_xywh, "pred_xywh", 4)[None, :]
    # Same operations as motmetrics.distances.boxiou, so the figures agree to the last bit.
    a_min, b_min = a[..., :2], b[..., :2]
    a_max, b_max = a_min + a[..., 2:], b_min + b[..., 2:]
    i_vol = np.prod(np.maximum(np.minimum(a_max, b_max) - np.maximum(a_min, b_min), 0), axis=-1)
    a_vol = np.prod(np.maximum(a_max - a_min, 0), axis=-1)
    b_vol = np.prod(np.maximum(b_max - b_min, 0), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(i_vol == 0, 0.0, i_vol / (a_vol + b_vol - i_vol))
    dist = 1.0 - iou
    return np.where(dist > max_iou, np.nan, dist)


def euclidean_distance(gt_xy: np.ndarray, pred_xy: np.ndarray, max_d: float) -> np.ndarray:
    """Euclidean distances between (n, k) and (m, k) points, NaN beyond ``max_d``.

    ``max_d`` is in the points' unit (metres for ground-frame positions).
    """
    if not (np.isfinite(max_d) and max_d > 0):
        raise ValueError(f"max_d={max_d}, expected a positive finite distance")
    a = _points(gt_xy, "gt_xy", None)
    b = _points(pred_xy, "pred_xy", None)
    if not (len(a) and len(b)):
        return np.empty((len(a), len(b)))
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"gt_xy has {a.shape[1]} coordinates, pred_xy {b.shape[1]}")
    d2 = np.sum((a[:, None] - b[None, :]) ** 2, axis=-1)
    return np.sqrt(np.where(d2 > max_d**2, np.nan, d2))


def _points(values: np.ndarray, name: str, width: int | None) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return arr.reshape(0, width or 0)
    if arr.ndim != 2 or (width is not None and arr.shape[1] != width):
        raise ValueError(f"{name} has shape {arr.shape}, expected (n, {width or 'k'})")
    return arr


def accumulate_boxes(gt: MotTable, pred: MotTable, max_iou: float = 0.5) -> MotAccumulator:
    """Match MOTChallenge tables by IoU frame by frame, as motmetrics' ``compare_to_groundtruth``
    with ``'iou', distth=max_iou``: every frame of either table in ascending order, rows in
    table order within a frame, no row filtered. Filter beforehand with ``MotTable.select``
    where a benchmark asks for it (e.g. MOT16+ gt ``conf == 0`` rows, classes, visibility).
    """
    frames = np.union1d(gt.frame, pred.frame)
    g_order = np.argsort(gt.frame, kind="stable")
    p_order = np.argsort(pred.frame, kind="stable")
    g_frame, p_frame = gt.frame[g_order], pred.frame[p_order]
    g_box, p_box = gt.xywh()[g_order], pred.xywh()[p_order]
    g_id, p_id = gt.id[g_order], pred.id[p_order]
    g_lo, g_hi = np.searchsorted(g_frame, frames), np.searchsorted(g_frame, frames, "right")
    p_lo, p_hi = np.searchsorted(p_frame, frames), np.searchsorted(p_frame, frames, "right")
    acc = MotAccumulator()
    for k, f in enumerate(frames.tolist()):
        gs, ps = slice(g_lo[k], g_hi[k]), slice(p_lo[k], p_hi[k])
        acc.update(g_id[gs], p_id[ps], iou_distance(g_box[gs], p_box[ps], max_iou), frame=f)
    return acc
