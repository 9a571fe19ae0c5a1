"""HOTA (Luiten et al. 2021), computed the way TrackEval 1.3.0's ``metrics.HOTA`` computes it.

Each frame is ``(gt_ids, pred_ids, similarity)``, ``similarity[i, j]`` the IoU of gt object
``gt_ids[i]`` and prediction ``pred_ids[j]`` (``box_iou``); IDs are any hashables, unique
within a frame. HOTA needs every frame before it can match any: the accumulator keeps them.

1. Global alignment: over all frames, each (gt, pred) pair's summed per-frame "soft IoU"
   (``sim / (row sum + column sum - sim)``) over the frames either ID is in, as a
   Jaccard index of the two IDs' trajectories.
2. Per frame, one Hungarian matching maximising ``alignment * similarity``; at each
   localisation threshold alpha (0.05, 0.10, ..., 0.95) the matched pairs with
   ``similarity >= alpha`` are true positives, the rest of the frame's gt and predictions
   false negatives and false positives.
3. Per alpha: DetA = TP / (TP + FN + FP); AssA = the mean over TPs of the Jaccard index of
   their gt and pred IDs' matches (TPA / (TPA + FNA + FPA)); HOTA = sqrt(DetA * AssA);
   LocA = the mean similarity of the TPs. The reported figures are the means over alpha.

Sequences combine as TrackEval's ``combine_sequences``: counts add up, AssA and LocA are
weighted by each sequence's TPs.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

ALPHAS = np.arange(0.05, 0.99, 0.05)  # TrackEval's localisation thresholds, 19 of them
_EPS = np.finfo("float").eps
_TINY = 1e-10  # TrackEval's floor in LocA's ratio


def box_iou(gt_xywh: np.ndarray, pred_xywh: np.ndarray) -> np.ndarray:
    """IoU ``(n, m)`` of ``x, y, w, h`` boxes, with TrackEval's operations and its rule that
    an empty box or union overlaps nothing."""
    a = np.asarray(gt_xywh, dtype=float).reshape(-1, 4).copy()
    b = np.asarray(pred_xywh, dtype=float).reshape(-1, 4).copy()
    a[:, 2:] += a[:, :2]
    b[:, 2:] += b[:, :2]
    # Column by column: the same operations as TrackEval's (n, m, 4) minimum and maximum.
    width = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    height = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.maximum(width, 0) * np.maximum(height, 0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    inter[area_a <= _EPS, :] = 0
    inter[:, area_b <= _EPS] = 0
    inter[union <= _EPS] = 0
    union[union <= _EPS] = 1
    return inter / union


@dataclass(frozen=True)
class HotaSummary:
    """Per-alpha sums (arrays over ``ALPHAS``) and the figures derived from them.

    ``loc_sum``: summed similarity of the TPs; ``assa_sum``, ``assre_sum``, ``asspr_sum``: the
    TP-weighted sums of AssA, AssRe and AssPr (so that sequences add up)."""

    tp: np.ndarray
    fn: np.ndarray
    fp: np.ndarray
    loc_sum: np.ndarray
    assa_sum: np.ndarray
    assre_sum: np.ndarray
    asspr_sum: np.ndarray

    def per_alpha(self) -> dict[str, np.ndarray]:
        """TrackEval's per-alpha fields: HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA."""
        tp = self.tp
        ass = {name: total / np.maximum(1.0, tp) for name, total in
               (("AssA", self.assa_sum), ("AssRe", self.assre_sum), ("AssPr", self.asspr_sum))}
        det_a = tp / np.maximum(1.0, tp + self.fn + self.fp)
        return {
            "HOTA": np.sqrt(det_a * ass["AssA"]), "DetA": det_a, **ass,
            "DetRe": tp / np.maximum(1.0, tp + self.fn),
            "DetPr": tp / np.maximum(1.0, tp + self.fp),
            "LocA": np.maximum(_TINY, self.loc_sum) / np.maximum(_TINY, tp),
        }

    def means(self) -> dict[str, float]:
        """Each field's mean over alpha: the figures TrackEval reports."""
        return {name: float(np.mean(values)) for name, values in self.per_alpha().items()}

    @property
    def hota(self) -> float:
        return self.means()["HOTA"]


def combine_hota(summaries: Sequence[HotaSummary]) -> HotaSummary:
    """One summary over independent sequences, as TrackEval's COMBINED_SEQ row."""
    if not summaries:
        raise ValueError("combine_hota needs at least one summary")
    names = HotaSummary.__dataclass_fields__
    return HotaSummary(**{n: sum(getattr(s, n) for s in summaries) for n in names})


class HotaAccumulator:
    """Collects frames (in any order: only rounding depends on it), then ``summarize``."""

    def __init__(self) -> None:
        self._gt_index: dict[Hashable, int] = {}
        self._pred_index: dict[Hashable, int] = {}
        self._frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def update(self, gt_ids: Sequence[Hashable], pred_ids: Sequence[Hashable],
               similarity: np.ndarray) -> None:
        sim = np.asarray(similarity, dtype=float).reshape(len(gt_ids), len(pred_ids))
        if len(set(gt_ids)) != len(gt_ids) or len(set(pred_ids)) != len(pred_ids):
            raise ValueError("HOTA frame: IDs must be unique within a frame")
        if not np.all((sim >= 0.0) & (sim <= 1.0)):
            raise ValueError("HOTA frame: similarities must lie in [0, 1]")
        gt = np.array([self._gt_index.setdefault(i, len(self._gt_index)) for i in gt_ids],
                      dtype=np.int64)
        pred = np.array([self._pred_index.setdefault(i, len(self._pred_index))
                         for i in pred_ids], dtype=np.int64)
        self._frames.append((gt, pred, sim))

    def summarize(self) -> HotaSummary:
        # Pairs are keyed ``gt * n_pred + pred`` and kept sparse: an eval has thousands of
        # IDs on each side, of which few pairs ever overlap.
        n_pred = len(self._pred_index)
        gt_count = np.bincount(_joined(f[0] for f in self._frames), minlength=len(self._gt_index))
        pred_count = np.bincount(_joined(f[1] for f in self._frames), minlength=n_pred)
        alignment = self._global_alignment(n_pred, gt_count, pred_count)
        n_gt_dets = sum(len(f[0]) for f in self._frames)
        n_pred_dets = sum(len(f[1]) for f in self._frames)
        # Each frame's Hungarian matching does not depend on alpha: match once, keep the
        # matched pairs and their similarities, then threshold them at every alpha.
        keys_parts, sim_parts = [], []
        for gt, pred, sim in self._frames:
            if len(gt) == 0 or len(pred) == 0:
                continue
            keys = gt[:, None] * n_pred + pred[None, :]
            score = np.zeros_like(sim)
            overlap = sim > 0
            score[overlap] = np.array([alignment.get(k, 0.0) for k in keys[overlap].tolist()])
            rows, cols = linear_sum_assignment(-(score * sim))
            keys_parts.append(keys[rows, cols])
            sim_parts.append(sim[rows, cols])
        matched_keys, matched_sim = _joined(keys_parts), _joined(sim_parts, float)
        n_alpha = len(ALPHAS)
        tp, loc = np.zeros(n_alpha), np.zeros(n_alpha)
        sums = np.zeros((3, n_alpha))  # AssA, AssRe, AssPr, each weighted by its TPs
        for a, alpha in enumerate(ALPHAS):
            ok = matched_sim >= alpha - _EPS
            tp[a] = np.count_nonzero(ok)
            loc[a] = matched_sim[ok].sum()
            keys, count = np.unique(matched_keys[ok], return_counts=True)
            gc, pc = gt_count[keys // n_pred], pred_count[keys % n_pred]
            for i, den in enumerate((gc + pc - count, gc, pc)):
                sums[i, a] = np.sum(count * (count / np.maximum(1, den)))
        fn, fp = n_gt_dets - tp, n_pred_dets - tp
        return HotaSummary(tp, fn, fp, loc, *sums)

    def _global_alignment(self, n_pred: int, gt_count: np.ndarray, pred_count: np.ndarray
                          ) -> dict[int, float]:
        """Each overlapping pair's alignment score (pairs that never overlap score 0)."""
        keys, soft_parts = [], []
        for gt, pred, sim in self._frames:
            denom = sim.sum(0)[None, :] + sim.sum(1)[:, None] - sim
            soft = np.zeros_like(sim)
            mask = denom > 0 + _EPS
            soft[mask] = sim[mask] / denom[mask]
            keep = soft > 0
            keys.append((gt[:, None] * n_pred + pred[None, :])[keep])
            soft_parts.append(soft[keep])
        flat = _joined(keys)
        pairs, inverse = np.unique(flat, return_inverse=True)
        # bincount adds in input (frame) order, as TrackEval's per-frame += does.
        potential = np.bincount(inverse, weights=_joined(soft_parts, float), minlength=len(pairs))
        score = potential / (gt_count[pairs // n_pred] + pred_count[pairs % n_pred] - potential)
        return dict(zip(pairs.tolist(), score.tolist()))


def _joined(parts, dtype=np.int64) -> np.ndarray:
    parts = list(parts)
    return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(0, dtype)
