"""A plain port of the reference ``BYTETracker.update`` (one object per track, lists).

It is the test oracle for ``perception.bytetrack``: it keeps the reference's structure and
order of operations, with the conventions that ``perception.bytetrack`` documents (a score
equal to the high threshold counts as high, continuous IoU), and solves each assignment as
``lap.lapjv(cost, extend_cost=True, cost_limit=thresh)`` does, on the extended matrix.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from perception.bytetrack import ByteTrackParams
from perception.kalman import KalmanXYAH, xyah_to_xyxy, xyxy_to_xyah

NEW, TRACKED, LOST, REMOVED = range(4)


class STrack:
    def __init__(self, xyxy, score, class_id):
        self.xyxy = np.asarray(xyxy, dtype=float)
        self.score, self.class_id = score, class_id
        self.mean = self.cov = None
        self.is_activated, self.state, self.track_id = False, NEW, 0
        self.tracklet_len = self.frame_id = self.start_frame = 0

    @property
    def tlbr(self):
        if self.mean is None:
            return self.xyxy.copy()
        return xyah_to_xyxy(self.mean[None, :4])[0]

    def activate(self, kf, frame_id, track_id):
        self.track_id = track_id
        self.mean, self.cov = kf.initiate(xyxy_to_xyah(self.xyxy[None])[0])
        self.tracklet_len, self.state = 0, TRACKED
        self.is_activated = frame_id == 1
        self.frame_id = self.start_frame = frame_id

    def update(self, kf, det, frame_id, refind):
        self.frame_id = frame_id
        self.tracklet_len = 0 if refind else self.tracklet_len + 1
        self.mean, self.cov = kf.update(self.mean, self.cov, xyxy_to_xyah(det.xyxy[None])[0])
        self.state, self.is_activated = TRACKED, True
        self.score, self.class_id = det.score, det.class_id


def iou_distance(a, b):
    cost = np.ones((len(a), len(b)))
    for i, ta in enumerate(a):
        for j, tb in enumerate(b):
            p, q = ta.tlbr, tb.tlbr
            iw = max(0.0, min(p[2], q[2]) - max(p[0], q[0]))
            ih = max(0.0, min(p[3], q[3]) - max(p[1], q[1]))
            union = (p[2] - p[0]) * (p[3] - p[1]) + (q[2] - q[0]) * (q[3] - q[1]) - iw * ih
            cost[i, j] = 1.0 - (iw * ih / union if union > 0 else 0.0)
    return cost


def fuse_score(cost, dets):
    if cost.size == 0:
        return cost
    return 1.0 - (1.0 - cost) * np.array([d.score for d in dets])[None, :]


def linear_assignment(cost, thresh):
    n, m = cost.shape
    if n == 0 or m == 0:
        return [], list(range(n)), list(range(m))
    ext = np.full((n + m, n + m), thresh / 2.0)
    ext[n:, m:] = 0.0
    ext[:n, :m] = cost
    rows, cols = linear_sum_assignment(ext)
    matches = [(r, c) for r, c in zip(rows, cols, strict=True) if r < n and c < m]
    mr = {r for r, _ in matches}
    mc = {c for _, c in matches}
    return matches, [r for r in range(n) if r not in mr], [c for c in range(m) if c not in mc]


class ReferenceByteTrack:
    def __init__(self, params: ByteTrackParams):
        self.p, self.kf = params, KalmanXYAH()
        self.tracked, self.lost = [], []
        self.frame_id, self.next_id = 0, 1

    def update(self, xyxy, scores, classes):
        p, kf = self.p, self.kf
        self.frame_id += 1
        fid = self.frame_id
        activated, refind, lost, removed = [], [], [], []
        dets = [STrack(b, s, c) for b, s, c in zip(xyxy, scores, classes, strict=True)]
        high = [d for d in dets if d.score >= p.track_high_thresh]
        low = [d for d in dets if p.track_low_thresh < d.score < p.track_high_thresh]

        unconfirmed = [t for t in self.tracked if not t.is_activated]
        confirmed = [t for t in self.tracked if t.is_activated]
        pool = confirmed + [t for t in self.lost if t not in confirmed]
        for t in pool:
            mean = t.mean.copy()
            if t.state != TRACKED:
                mean[7] = 0.0
            t.mean, t.cov = kf.predict(mean, t.cov)

        cost = iou_distance(pool, high)
        if p.fuse_score:
            cost = fuse_score(cost, high)
        matches, u_track, u_det = linear_assignment(cost, p.match_thresh)
        for it, idet in matches:
            track = pool[it]
            was_tracked = track.state == TRACKED
            track.update(kf, high[idet], fid, refind=not was_tracked)
            (activated if was_tracked else refind).append(track)

        r_tracked = [pool[i] for i in u_track if pool[i].state == TRACKED]
        matches, u_track, _ = linear_assignment(iou_distance(r_tracked, low), p.low_match_thresh)
        for it, idet in matches:
            r_tracked[it].update(kf, low[idet], fid, refind=False)
            activated.append(r_tracked[it])
        for it in u_track:
            r_tracked[it].state = LOST
            lost.append(r_tracked[it])

        rest = [high[i] for i in u_det]
        cost = iou_distance(unconfirmed, rest)
        if p.fuse_score:
            cost = fuse_score(cost, rest)
        matches, u_unconf, u_det = linear_assignment(cost, p.unconfirmed_match_thresh)
        for it, idet in matches:
            unconfirmed[it].update(kf, rest[idet], fid, refind=False)
            activated.append(unconfirmed[it])
        for it in u_unconf:
            unconfirmed[it].state = REMOVED
            removed.append(unconfirmed[it])

        for i in u_det:
            if rest[i].score >= p.new_track_thresh:
                rest[i].activate(kf, fid, self.next_id)
                self.next_id += 1
                activated.append(rest[i])
        for t in self.lost:
            if t.state == LOST and fid - t.frame_id > p.max_frames_lost:
                t.state = REMOVED
                removed.append(t)

        tracked = [t for t in self.tracked if t.state == TRACKED]
        tracked += [t for t in activated + refind if t not in tracked]
        self.lost = [t for t in self.lost if t not in tracked and t not in removed] + lost
        self.tracked, self.lost = remove_duplicates(tracked, self.lost, p.duplicate_thresh)
        out = sorted((t for t in self.tracked if t.is_activated), key=lambda t: t.track_id)
        return [(t.track_id, t.tlbr, t.score, t.class_id, t.tracklet_len) for t in out]


def remove_duplicates(a, b, thresh):
    pdist = iou_distance(a, b)
    dupa, dupb = set(), set()
    for i, j in zip(*np.nonzero(pdist < thresh), strict=True):
        if a[i].frame_id - a[i].start_frame > b[j].frame_id - b[j].start_frame:
            dupb.add(j)
        else:
            dupa.add(i)
    return ([t for i, t in enumerate(a) if i not in dupa],
            [t for i, t in enumerate(b) if i not in dupb])
