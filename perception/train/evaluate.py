"""Detection quality against ground truth: AP50 and recall at a confidence threshold.

Matching is COCO's greedy rule: predictions in descending score take the unmatched ground-truth
box they overlap most, if that IoU reaches the threshold. AP is the area under the precision
envelope (all-point interpolation, VOC 2010 on). Class-agnostic unless classes are given, then
per class and averaged over the classes present in the ground truth.
numpy only, so tests and the CLI can score any detector.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.detections import Detections


@dataclass(frozen=True)
class FrameTruth:
    """Ground-truth boxes ``(K, 4)`` of one frame and their class ids ``(K,)``."""

    xyxy: np.ndarray
    class_id: np.ndarray


@dataclass(frozen=True)
class Scores:
    ap50: float  # class-agnostic
    recall: float  # share of ground-truth boxes matched by a prediction >= conf_threshold
    precision: float  # share of predictions >= conf_threshold that match
    per_class_ap50: dict[int, float]
    n_truth: int


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    wh = (np.minimum(a[:, None, 2:], b[None, :, 2:])
          - np.maximum(a[:, None, :2], b[None, :, :2])).clip(min=0.0)
    inter = wh[..., 0] * wh[..., 1]
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-12)


def match(pred_xyxy: np.ndarray, pred_scores: np.ndarray, truth_xyxy: np.ndarray,
          iou_threshold: float) -> np.ndarray:
    """Whether each prediction (in the given order) is a true positive."""
    tp = np.zeros(len(pred_xyxy), bool)
    if len(pred_xyxy) == 0 or len(truth_xyxy) == 0:
        return tp
    iou = iou_matrix(pred_xyxy, truth_xyxy)
    taken = np.zeros(len(truth_xyxy), bool)
    for i in np.argsort(-pred_scores, kind="stable"):
        candidates = np.where(taken, -1.0, iou[i])
        j = int(np.argmax(candidates))
        if candidates[j] >= iou_threshold:
            tp[i] = taken[j] = True
    return tp


def average_precision(scores: np.ndarray, tp: np.ndarray, n_truth: int) -> float:
    if n_truth == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    hits = np.cumsum(tp[order])
    recall = np.concatenate([[0.0], hits / n_truth, [hits[-1] / n_truth if len(hits) else 0.0]])
    precision = np.concatenate([[1.0], hits / np.arange(1, len(hits) + 1), [0.0]])
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    return float(np.sum(np.diff(recall) * envelope[1:]))


def evaluate(predictions: list[Detections], truths: list[FrameTruth], iou_threshold: float = 0.5,
             conf_threshold: float = 0.25) -> Scores:
    """Score per-frame ``predictions`` against ``truths`` (same order, same class ids)."""
    if len(predictions) != len(truths):
        raise ValueError(f"evaluate got {len(predictions)} predicted frames for "
                         f"{len(truths)} truth frames")

    def pooled(cls: int | None) -> tuple[np.ndarray, np.ndarray, int]:
        scores, tps, n = [], [], 0
        for det, truth in zip(predictions, truths, strict=True):
            p = np.ones(len(det), bool) if cls is None else det.class_id == cls
            t = np.ones(len(truth.xyxy), bool) if cls is None else truth.class_id == cls
            scores.append(det.confidence[p])
            tps.append(match(det.xyxy[p], det.confidence[p], truth.xyxy[t], iou_threshold))
            n += int(t.sum())
        return np.concatenate(scores), np.concatenate(tps), n

    scores, tp, n = pooled(None)
    confident = scores >= conf_threshold
    # Recall at the threshold: matching only among the confident predictions.
    hits = sum(int(match(d.xyxy[d.confidence >= conf_threshold],
                         d.confidence[d.confidence >= conf_threshold], t.xyxy,
                         iou_threshold).sum()) for d, t in zip(predictions, truths, strict=True))
    classes = sorted({int(c) for t in truths for c in t.class_id})
    return Scores(ap50=average_precision(scores, tp, n),
                  recall=hits / n if n else float("nan"),
                  precision=hits / int(confident.sum()) if confident.any() else float("nan"),
                  per_class_ap50={c: average_precision(*pooled(c)) for c in classes},
                  n_truth=n)
