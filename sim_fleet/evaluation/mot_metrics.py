"""CLEAR MOT and identity (IDF1) metrics, computed the way py-motmetrics 1.4.0 computes them.

The core knows nothing of boxes: each frame is ``(gt_ids, pred_ids, dist)`` where ``dist[i, j]``
is the distance between ground-truth object ``gt_ids[i]`` and prediction ``pred_ids[j]``, NaN or
inf where the pair may not match. IDs are any hashables (ints, strings), unique within a frame.
``iou_distance`` gives MOTChallenge image-box distances, ``euclidean_distance`` ground-plane ones
(both in ``sim_fleet.evaluation.mot_distances``, with ``accumulate_boxes``; re-exported here).

Per frame (Bernardin & Stiefelhagen 2008, as ``motmetrics.MOTAccumulator.update``):
1. an object keeps the prediction it was last matched to, if that one is present and allowed
   (objects in input order, the first claimant of a prediction wins);
2. the rest are matched by min-cost assignment: most pairs first, then least total distance;
   a match to another prediction than the object's last one is an ID switch;
3. unmatched objects are misses, unmatched predictions false positives.
Identity metrics (Ristani et al. 2016) match gt IDs to predicted IDs once, globally, maximising
the frames in which a matched pair is present together within the threshold.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csgraph

MOSTLY_TRACKED_RATIO = 0.8  # tracked share of an object's frames for "mostly tracked" (>=)
MOSTLY_LOST_RATIO = 0.2  # tracked share below which an object is "mostly lost"
_NEVER, _TRACKED, _LOST = 0, 1, 2  # per-object state for fragmentation counting
_COUNTED = ("num_frames", "num_matches", "num_switches", "num_transfer", "num_ascend")
_COUNTED += ("num_migrate", "num_false_positives", "num_misses", "num_fragmentations")


@dataclass(frozen=True)
class MotSummary:
    """Counts over all frames (ints) and the rates derived from them (floats, NaN when 0/0).

    Names are py-motmetrics'. ``mota`` is at most 1 and may be negative; ``motp`` is the mean
    distance of matched pairs (``1 - IoU`` for boxes, metres for ground points: lower is
    better); ``precision``, ``recall``, ``idp``, ``idr``, ``idf1`` are fractions in [0, 1].
    """

    num_frames: int
    num_objects: int  # ground-truth appearances, summed over frames
    num_predictions: int  # prediction appearances, summed over frames
    num_unique_objects: int
    num_matches: int  # matches that are not ID switches
    num_switches: int
    num_transfer: int  # a prediction taken over by another object
    num_ascend: int  # a switch to a prediction never matched before
    num_migrate: int  # a transfer to an object never matched before
    num_false_positives: int
    num_misses: int
    num_fragmentations: int  # tracked -> missed -> tracked again, per object
    mostly_tracked: int
    partially_tracked: int
    mostly_lost: int
    idtp: int
    total_distance: float  # sum of the distances of all matched pairs
    num_detections: int = field(init=False)  # matches plus switches
    idfp: int = field(init=False)
    idfn: int = field(init=False)
    mota: float = field(init=False)
    motp: float = field(init=False)
    precision: float = field(init=False)
    recall: float = field(init=False)
    idp: float = field(init=False)
    idr: float = field(init=False)
    idf1: float = field(init=False)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.init and getattr(self, f.name) < 0:
                raise ValueError(f"MotSummary.{f.name}={getattr(self, f.name)} is negative")
        det = self.num_matches + self.num_switches
        errors = self.num_misses + self.num_switches + self.num_false_positives
        derived = {
            "num_detections": det,
            "idfp": self.num_predictions - self.idtp,
            "idfn": self.num_objects - self.idtp,
            "mota": 1.0 - _ratio(errors, self.num_objects),
            "motp": _ratio(self.total_distance, det),
            "precision": _ratio(det, det + self.num_false_positives),
            "recall": _ratio(det, self.num_objects),
            "idp": _ratio(self.idtp, self.num_predictions),
            "idr": _ratio(self.idtp, self.num_objects),
            "idf1": _ratio(2 * self.idtp, self.num_objects + self.num_predictions),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)


def _ratio(num: float, den: float) -> float:
    # As motmetrics' quiet_divide: 0/0 is NaN, x/0 is inf (MOTA of FPs on no objects: -inf).
    if den:
        return num / den
    return float("inf") if num else float("nan")


def combine_summaries(summaries: Sequence[MotSummary]) -> MotSummary:
    """One summary over independent sequences, as motmetrics' OVERALL row.

    Counts add up (each sequence keeps its own identity matching); rates follow from the sums.
    """
    if not summaries:
        raise ValueError("combine_summaries needs at least one summary")
    names = [f.name for f in fields(MotSummary) if f.init]
    return MotSummary(**{n: sum(getattr(s, n) for s in summaries) for n in names})


class MotAccumulator:
    """Feeds frames one at a time, in time order, and keeps what ``summarize`` needs.

    Only the matching itself runs per frame; appearance counts, fragmentations and identity
    co-occurrences are buffered and folded in every ``flush_frames`` frames, vectorised. State
    stays O(distinct IDs + distinct co-occurring gt/pred ID pairs), not O(frames).
    """

    def __init__(self, flush_frames: int = 4096) -> None:
        if flush_frames < 1:
            raise ValueError(f"flush_frames={flush_frames}, expected >= 1")
        self._flush_frames = flush_frames
        self._gt_code: dict[Hashable, int] = {}
        self._pred_code: dict[Hashable, int] = {}
        self._last_frame: Hashable | None = None
        self._count = dict.fromkeys(_COUNTED, 0)
        self._total_distance = 0.0
        # Matching state: per gt code the pred code it was last matched to, per pred code the
        # gt code that last took it in an assignment (-1: none; as motmetrics' m and res_m).
        self._match = np.empty(0, np.int64)
        self._res_match = np.empty(0, np.int64)
        # Pred code -> its column in the current frame; the extra last slot stays -1, so that
        # indexing with "no previous match" (-1) reads -1.
        self._column = np.full(1, -1, np.int64)
        self._arange = np.arange(0, dtype=np.int64)
        # Folded per-code counts and fragmentation state, then the buffer of unfolded frames.
        self._gt_freq = np.empty(0, np.int64)
        self._tracked = np.empty(0, np.int64)
        self._fm_state = np.empty(0, np.int8)
        self._pred_freq = np.empty(0, np.int64)
        self._pair_keys = np.empty(0, np.int64)  # gt << 32 | pred, sorted
        self._pair_counts = np.empty(0, np.int64)
        self._buf: tuple[list, ...] = ([], [], [], [], [])  # o, h, finite, tracked rows, dists

    @property
    def num_frames(self) -> int:
        return self._count["num_frames"]

    def update(
        self,
        gt_ids: Sequence[Hashable],
        pred_ids: Sequence[Hashable],
        dist: np.ndarray,
        frame: Hashable | None = None,
    ) -> None:
        """Add one frame; ``dist`` is (len(gt_ids), len(pred_ids)), NaN/inf = may not match.

        ``frame``, when given, must sort after the previous frame's key (any comparable key,
        e.g. an int or a ``(drone, frame)`` tuple). Raises ValueError for a wrong shape, a
        negative distance, an ID repeated within the frame or a key out of order; the
        accumulator is left unchanged then.
        """
        gt_list = _as_list(gt_ids)
        pred_list = _as_list(pred_ids)
        n, m = len(gt_list), len(pred_list)
        d = np.asarray(dist, dtype=float)
        if d.size == 0:
            d = d.reshape(n, m)
        self._check(gt_list, pred_list, d, frame)
        o = self._encode(self._gt_code, gt_list)
        h = self._encode(self._pred_code, pred_list)
        self._reserve(m)
        self._count["num_frames"] += 1
        if frame is not None:
            self._last_frame = frame
        finite = np.isfinite(d)
        rows = cols = self._arange[:0]
        if n and m:
            rows, cols = self._keep_matches(o, h, finite)
            if len(rows) < min(n, m):
                rows, cols = self._assign_rest(o, h, d, finite, rows, cols)
        self._count["num_misses"] += n - len(rows)
        self._count["num_false_positives"] += m - len(rows)
        for buf, value in zip(self._buf, (o, h, finite, rows, d[rows, cols])):
            buf.append(value)
        if len(self._buf[0]) >= self._flush_frames:
            self._flush()

    def _check(self, gt: list, pred: list, d: np.ndarray, frame: Hashable | None) -> None:
        if d.shape != (len(gt), len(pred)):
            raise ValueError(f"dist has shape {d.shape}, expected ({len(gt)}, {len(pred)})")
        if (d < 0).any():
            raise ValueError(f"dist has a negative value {d[d < 0][0]}")
        for name, ids in (("gt_ids", gt), ("pred_ids", pred)):
            if len(set(ids)) != len(ids):
                raise ValueError(f"{name} repeats an ID within the frame: {ids}")
        if frame is not None and self._last_frame is not None:
            try:
                in_order = bool(frame > self._last_frame)
            except TypeError:
                in_order = False
            if not in_order:
                raise ValueError(f"frame {frame!r} does not sort after {self._last_frame!r}")

    @staticmethod
    def _encode(codes: dict[Hashable, int], ids: list) -> np.ndarray:
        out = list(map(codes.get, ids))
        if None in out:
            out = [codes.setdefault(i, len(codes)) for i in ids]
        return np.array(out, dtype=np.int64)

    def _reserve(self, n_pred_frame: int) -> None:
        n_gt, n_pred = len(self._gt_code), len(self._pred_code)
        if n_gt > len(self._match):
            size = max(n_gt, 2 * len(self._match), 64)
            self._match = _grown(self._match, size, -1)
        if n_pred > len(self._res_match):
            size = max(n_pred, 2 * len(self._res_match), 64)
            self._res_match = _grown(self._res_match, size, -1)
            self._column = np.full(size + 1, -1, np.int64)
        if n_pred_frame > len(self._arange):
            self._arange = np.arange(max(n_pred_frame, 2 * len(self._arange)), dtype=np.int64)

    def _keep_matches(self, o, h, finite) -> tuple[np.ndarray, np.ndarray]:
        self._column[h] = self._arange[: len(h)]
        col = self._column[self._match[o]]
        self._column[h] = -1
        rows = np.flatnonzero(col >= 0)
        cols = col[rows]
        allowed = finite[rows, cols]
        rows, cols = rows[allowed], cols[allowed]
        if len(set(cols.tolist())) < len(cols):
            # Two objects last matched to the same prediction: the first in input order keeps it.
            _, first = np.unique(cols, return_index=True)
            first.sort()
            rows, cols = rows[first], cols[first]
        self._count["num_matches"] += len(rows)
        return rows, cols

    def _assign_rest(self, o, h, d, finite, rows, cols) -> tuple[np.ndarray, np.ndarray]:
        valid = finite.copy()
        valid[rows, :] = False
        valid[:, cols] = False
        if not valid.any():
            return rows, cols
        # The whole matrix with taken rows/columns disallowed, priced as motmetrics.lap does
        # (each disallowed pair costs more than any set of allowed ones), so ties break alike.
        big = 2 * min(d.shape) * (np.abs(d[valid]).max() + 1) + 1
        r, c = linear_sum_assignment(np.where(valid, d, big))
        keep = valid[r, c]
        r, c = r[keep], c[keep]
        oo, hh = o[r], h[c]
        prev = self._match[oo]
        last_gt = self._res_match[hh]
        # A pred with no res_match was never matched (step 1 only re-takes assigned pairs),
        # an object with no match never matched: motmetrics' hypHistory and last_match.
        switch = (prev >= 0) & (prev != hh)
        transfer = (last_gt >= 0) & (last_gt != oo)
        self._count["num_switches"] += int(switch.sum())
        self._count["num_matches"] += int((~switch).sum())
        self._count["num_ascend"] += int(np.count_nonzero(switch & (last_gt < 0)))
        self._count["num_transfer"] += int(transfer.sum())
        self._count["num_migrate"] += int(np.count_nonzero(transfer & (prev < 0)))
        self._match[oo] = hh
        self._res_match[hh] = oo
        return np.concatenate([rows, r]), np.concatenate([cols, c])

    def _flush(self) -> None:
        """Fold the buffered frames into per-code counts and identity co-occurrences."""
        if not self._buf[0]:
            return
        o_list, h_list, fin_list, row_list, dist_list = self._buf
        n_k = np.array([len(x) for x in o_list])
        m_k = np.array([len(x) for x in h_list])
        o_all, h_all = np.concatenate(o_list), np.concatenate(h_list)
        o_off, h_off = np.cumsum(n_k) - n_k, np.cumsum(m_k) - m_k
        n_gt, n_pred = len(self._gt_code), len(self._pred_code)
        tracked = np.zeros(len(o_all), bool)
        tracked[np.concatenate(row_list) + np.repeat(o_off, [len(r) for r in row_list])] = True
        self._gt_freq = _grown(self._gt_freq, n_gt, 0) + np.bincount(o_all, minlength=n_gt)
        self._pred_freq = _grown(self._pred_freq, n_pred, 0) + np.bincount(h_all, minlength=n_pred)
        self._tracked = _grown(self._tracked, n_gt, 0) + np.bincount(o_all[tracked], minlength=n_gt)
        self._fm_state = _grown(self._fm_state, n_gt, _NEVER)
        self._count["num_fragmentations"] += _fragmentations(o_all, tracked, self._fm_state)
        self._total_distance += float(np.concatenate(dist_list).sum())
        # Allowed pairs: flat positions in the concatenated per-frame matrices -> (gt, pred).
        sizes = n_k * m_k
        starts = np.cumsum(sizes) - sizes
        p = np.flatnonzero(np.concatenate([f.ravel() for f in fin_list]))
        k = np.searchsorted(starts, p, "right") - 1
        i, j = np.divmod(p - starts[k], m_k[k])
        keys = np.concatenate([self._pair_keys, (o_all[o_off[k] + i] << 32) | h_all[h_off[k] + j]])
        weights = np.concatenate([self._pair_counts, np.ones(len(p), np.int64)])
        self._pair_keys, inverse = np.unique(keys, return_inverse=True)
        self._pair_counts = np.bincount(inverse, weights=weights).astype(np.int64)
        self._buf = ([], [], [], [], [])

    def _identity_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._pair_keys >> 32, self._pair_keys & 0xFFFFFFFF, self._pair_counts


def _fragmentations(o: np.ndarray, tracked: np.ndarray, state: np.ndarray) -> int:
    """Tracked -> missed -> tracked runs in (object, tracked) events given in time order.

    ``state`` holds each object's state before the events (never tracked, tracked, lost
    after being tracked) and is updated in place, so batches chain exactly.
    """
    if not len(o):
        return 0
    order = np.argsort(o, kind="stable")
    o, t = o[order], tracked[order]
    first = np.r_[True, o[1:] != o[:-1]]
    starts = np.flatnonzero(first)
    before = np.cumsum(t) - t  # tracked events before each event, then within its object
    before -= np.repeat(before[starts], np.diff(np.r_[starts, len(o)]))
    ever = (before > 0) | (state[o] != _NEVER)
    lost = np.empty(len(o), bool)  # lost just before the event
    lost[1:] = ~t[:-1] & ever[:-1]
    lost[first] = state[o[first]] == _LOST
    last = np.r_[starts[1:] - 1, len(o) - 1]
    state[o[last]] = np.where(t[last], _TRACKED, np.where(ever[last], _LOST, _NEVER))
    return int(np.count_nonzero(t & lost))


def _as_list(ids: Sequence[Hashable]) -> list:
    return ids.tolist() if isinstance(ids, np.ndarray) else list(ids)


def _grown(a: np.ndarray, size: int, fill: int) -> np.ndarray:
    if size <= len(a):
        return a
    out = np.full(size, fill, dtype=a.dtype)
    out[: len(a)] = a
    return out


def summarize(acc: MotAccumulator) -> MotSummary:
    """All metrics of the frames fed to ``acc`` so far."""
    acc._flush()
    n_gt = len(acc._gt_code)
    freq = acc._gt_freq
    ratio = acc._tracked / np.maximum(freq, 1)
    mostly_tracked = int(np.count_nonzero(ratio >= MOSTLY_TRACKED_RATIO))
    mostly_lost = int(np.count_nonzero(ratio < MOSTLY_LOST_RATIO))
    return MotSummary(
        **acc._count,
        num_objects=int(freq.sum()),
        num_predictions=int(acc._pred_freq.sum()),
        num_unique_objects=n_gt,
        mostly_tracked=mostly_tracked,
        partially_tracked=n_gt - mostly_tracked - mostly_lost,
        mostly_lost=mostly_lost,
        idtp=_identity_true_positives(*acc._identity_pairs()),
        total_distance=acc._total_distance,
    )


def _identity_true_positives(gt: np.ndarray, pred: np.ndarray, counts: np.ndarray) -> int:
    """Largest total co-occurrence count over one-to-one gt-ID / pred-ID pairings.

    The bipartite graph splits into connected components solved one by one, so thousands of
    IDs never make one dense matrix.
    """
    if not len(counts):
        return 0
    n_gt, n_pred = int(gt.max()) + 1, int(pred.max()) + 1
    graph = sparse.coo_matrix((counts, (gt, pred + n_gt)), shape=(n_gt + n_pred,) * 2)
    _, label = csgraph.connected_components(graph, directed=False)
    comp = label[gt]
    order = np.argsort(comp, kind="stable")
    gt, pred, counts, comp = gt[order], pred[order], counts[order], comp[order]
    starts = np.flatnonzero(np.r_[True, comp[1:] != comp[:-1]])
    ends = np.r_[starts[1:], len(comp)]
    single = ends - starts == 1
    total = int(counts[starts[single]].sum())
    for s, e in zip(starts[~single], ends[~single]):
        g_unique, g_row = np.unique(gt[s:e], return_inverse=True)
        p_unique, p_col = np.unique(pred[s:e], return_inverse=True)
        weight = np.zeros((len(g_unique), len(p_unique)), np.int64)
        weight[g_row, p_col] = counts[s:e]
        r, c = linear_sum_assignment(weight, maximize=True)
        total += int(weight[r, c].sum())
    return total


FrameInput = tuple[Hashable, Sequence[Hashable], Sequence[Hashable], np.ndarray]


def accumulate(frames: Iterable[FrameInput]) -> MotAccumulator:
    """An accumulator fed ``(key, gt_ids, pred_ids, dist)`` frames in ascending key order.

    The order the frames come in does not matter; keys must be distinct and comparable.
    """
    acc = MotAccumulator()
    for key, gt_ids, pred_ids, dist in sorted(frames, key=lambda f: f[0]):
        acc.update(gt_ids, pred_ids, dist, frame=key)
    return acc


_MOVED_TO_DISTANCES = frozenset({"iou_distance", "euclidean_distance", "accumulate_boxes"})


def __getattr__(name: str) -> Any:
    # A lazy re-export: sim_fleet.evaluation.mot_distances imports this module, so an eager
    # import here would fail whenever mot_distances is imported first.
    if name in _MOVED_TO_DISTANCES:
        from sim_fleet.evaluation import mot_distances

        return getattr(mot_distances, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
