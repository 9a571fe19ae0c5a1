"""Which ground-truth vehicle each local track followed, from per-frame box overlap.

The method under test never sees this: it is computed from the simulator's ground truth after
the run, for scoring only.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from sim_fleet.evaluation.local_tracking import DroneTracks
from sim_fleet.evaluation.mot_distances import iou_distance
from sim_fleet.evaluation.motformat import MotTable

MATCH_MAX_DISTANCE = 0.5  # 1 - IoU: a track row follows a gt box it overlaps with IoU >= 0.5


@dataclass
class TrackTruth:
    """Per drone: each local track's vehicle (majority of its matched frames) and time span."""

    vehicle_of: dict[int, int] = field(default_factory=dict)
    span: dict[int, tuple[float, float]] = field(default_factory=dict)  # track -> (first, last) t
    vehicle_first_seen: dict[int, float] = field(default_factory=dict)  # from the gt

    def tracks_of(self, vehicle: int) -> list[int]:
        """The vehicle's tracks on this drone, by start time."""
        ids = [tid for tid, v in self.vehicle_of.items() if v == vehicle]
        return sorted(ids, key=lambda tid: self.span[tid][0])


def match_tracks_to_truth(
    tracks: DroneTracks, gt: MotTable, gt_to_vehicle: dict[int, int], frame_times: np.ndarray
) -> TrackTruth:
    truth = TrackTruth()
    votes: dict[int, Counter] = defaultdict(Counter)
    gt_order = np.argsort(gt.frame, kind="stable")
    gt_frames = gt.frame[gt_order]
    tr_order = np.argsort(tracks.frame, kind="stable")
    tr_frames = tracks.frame[tr_order]
    gt_xywh = gt.xywh()  # once: the table is large, a frame's rows few
    for tid, t in zip(tracks.track_id, tracks.t):
        first, last = truth.span.get(int(tid), (float(t), float(t)))
        truth.span[int(tid)] = (min(first, float(t)), max(last, float(t)))
    for k in range(1, len(frame_times) + 1):
        g = gt_order[np.searchsorted(gt_frames, k):np.searchsorted(gt_frames, k, side="right")]
        for row in g:
            vehicle = gt_to_vehicle[int(gt.id[row])]
            truth.vehicle_first_seen.setdefault(vehicle, float(frame_times[k - 1]))
        p = tr_order[np.searchsorted(tr_frames, k):np.searchsorted(tr_frames, k, side="right")]
        if len(g) == 0 or len(p) == 0:
            continue
        pred_xywh = tracks.xyxy[p].copy()
        pred_xywh[:, 2:] -= pred_xywh[:, :2]
        dist = iou_distance(gt_xywh[g], pred_xywh, MATCH_MAX_DISTANCE)
        rows, cols = linear_sum_assignment(np.where(np.isfinite(dist), dist, 1e6))
        for r, c in zip(rows, cols):
            if np.isfinite(dist[r, c]):
                votes[int(tracks.track_id[p[c]])][gt_to_vehicle[int(gt.id[g[r]])]] += 1
    truth.vehicle_of = {tid: counter.most_common(1)[0][0] for tid, counter in votes.items()}
    return truth
