"""ByteTrack: identity through motion, crossings, gaps and weak detections; the reference."""

from __future__ import annotations


import numpy as np
import pytest
from bytetrack_reference import ReferenceByteTrack
from track_frames import box, dets, run

from perception.box_pairs import assign, iou_pairs
from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.detections import Detections
from shared_data import shared_data

MOT_TUD = shared_data() / "mot_tud"


def test_single_object_moving_linearly_keeps_one_id():
    outs = run(ByteTrack(), [dets([box(50 + 6 * t, 100 + 2 * t)]) for t in range(60)])
    assert all(len(o) == 1 for o in outs)
    assert {int(o.track_id[0]) for o in outs} == {1}
    last = outs[-1]
    np.testing.assert_allclose(last.xyxy[0], box(50 + 6 * 59, 100 + 2 * 59), atol=1.0)
    assert last.tracklet_len[0] == 59 and last.det_index[0] == 0


def test_two_crossing_objects_keep_their_ids():
    frames = [dets([box(100 + 8 * t, 200), box(500 - 8 * t, 230)]) for t in range(50)]
    outs = run(ByteTrack(), frames)
    first, last = outs[0], outs[-1]
    left_id = first.track_id[np.argmin(first.xyxy[:, 0])]
    # After the crossing the object that started on the left is on the right.
    assert last.track_id[np.argmax(last.xyxy[:, 0])] == left_id
    assert all(len(o) == 2 for o in outs)
    assert {int(i) for o in outs for i in o.track_id} == {1, 2}


def gap_run(gap, track_buffer=30):
    tracker = ByteTrack(ByteTrackParams(track_buffer=track_buffer))
    frames = [dets([] if 20 <= t < 20 + gap else [box(50 + 5 * t, 100)]) for t in range(40 + gap)]
    return run(tracker, frames)


def test_short_gap_is_recovered_with_the_same_id():
    outs = gap_run(gap=8)
    assert all(len(outs[t]) == 0 for t in range(20, 28))  # lost tracks are not output
    ids = {int(o.track_id[0]) for o in outs if len(o)}
    assert ids == {1}
    assert outs[28].tracklet_len[0] == 0  # re-found: the tracklet restarts


def test_gap_longer_than_the_buffer_gives_a_new_id():
    outs = gap_run(gap=8, track_buffer=5)
    assert int(outs[19].track_id[0]) == 1
    assert len(outs[28]) == 0  # a new track is unconfirmed on its first frame
    assert int(outs[29].track_id[0]) == 2


@pytest.mark.parametrize(("gap", "ids"), [(5, [1, 1]), (6, [1, 2])])
def test_a_lost_track_lives_exactly_max_frames_lost(gap, ids):
    # Last seen on frame 20: still matched on frame 20 + 5, removed after it.
    outs = gap_run(gap=gap, track_buffer=5)
    assert [int(outs[19].track_id[0]), int(outs[21 + gap].track_id[0])] == ids


def test_a_lost_duplicate_of_a_tracked_track_is_removed():
    """Two boxes on one object start two tracks; the one that loses it is a duplicate."""
    tracker = ByteTrack()
    a, a_twin = box(100, 100), box(102, 101)
    assert tracker.update(dets([a, a_twin])).track_id.tolist() == [1, 2]
    for _ in range(3):
        assert tracker.update(dets([a])).track_id.tolist() == [1]
    # Track 2 was removed, not kept lost: the twin box starts a new, unconfirmed track.
    assert tracker.update(dets([a, a_twin])).track_id.tolist() == [1]
    assert tracker.update(dets([a, a_twin])).track_id.tolist() == [1, 3]


def test_buffer_scales_with_frame_rate():
    assert ByteTrackParams(track_buffer=30, frame_rate=60).max_frames_lost == 60
    assert ByteTrackParams(track_buffer=30, frame_rate=10).max_frames_lost == 10


def test_low_score_detections_continue_a_track_but_never_start_one():
    tracker = ByteTrack()
    for t in range(25):
        strong = [box(50 + 5 * t, 100)]
        weak_only = [box(400, 300 + 3 * t)]
        score = 0.9 if t < 5 else 0.3  # the first object fades to a weak score
        out = tracker.update(dets(strong + weak_only, [score, 0.3]))
        assert out.track_id.tolist() == [1], t
        assert out.score[0] == pytest.approx(score)
    # Below track_low_thresh a detection is ignored: the track goes lost.
    assert len(tracker.update(dets([box(175, 100)], [0.05]))) == 0


def test_unconfirmed_single_frame_false_positive_is_never_output():
    tracker = ByteTrack()
    outs = []
    for t in range(12):
        boxes = [box(50 + 5 * t, 100)]
        if t == 4:
            boxes.append(box(300, 300))  # one-frame false positive
        if t >= 6:
            boxes.append(box(500, 100 + 4 * t))  # a real newcomer
        outs.append(tracker.update(dets(boxes)))
    seen = {int(i) for o in outs for i in o.track_id}
    assert 2 not in seen  # the false positive got id 2 but never came out
    assert len(outs[6]) == 1  # the newcomer is unconfirmed on its first frame
    assert outs[7].track_id.tolist() == [1, 3]


def test_all_first_frame_tracks_are_confirmed_at_once():
    out = ByteTrack().update(dets([box(50, 100), box(300, 100)]))
    assert out.track_id.tolist() == [1, 2]


def test_new_track_needs_new_track_thresh():
    tracker = ByteTrack()
    tracker.update(dets([box(50, 100)], [0.55]))  # high (>= 0.5) but below 0.6
    assert len(tracker.update(dets([box(50, 100)], [0.9]))) == 0
    assert tracker.update(dets([box(50, 100)], [0.9])).track_id.tolist() == [1]


def test_ids_are_per_instance():
    a, b = ByteTrack(), ByteTrack()
    frame = dets([box(50, 100), box(300, 100)])
    a.update(frame)
    assert a.update(frame).track_id.tolist() == [1, 2]
    assert b.update(frame).track_id.tolist() == [1, 2]


def test_track_takes_the_class_and_score_of_its_last_detection():
    tracker = ByteTrack()
    tracker.update(dets([box(50, 100)], [0.9], [3]))
    out = tracker.update(dets([box(52, 100)], [0.7], [5]))
    assert out.class_id.tolist() == [5] and out.score.tolist() == [0.7]


def test_zero_height_boxes_are_ignored():
    out = ByteTrack().update(dets([[10, 10, 50, 10], box(200, 200)]))
    assert out.det_index.tolist() == [1]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"track_high_thresh": 1.5}, "track_high_thresh must be in"),
        ({"match_thresh": -0.1}, "match_thresh must be in"),
        ({"low_match_thresh": float("nan")}, "low_match_thresh"),
        ({"track_low_thresh": 0.6}, "track_low_thresh 0.6 must be below"),
        ({"new_track_thresh": 0.4}, "new_track_thresh 0.4 must be at least"),
        ({"track_buffer": -1}, "track_buffer must be a non-negative int, got -1"),
        ({"track_buffer": 2.5}, "got 2.5"),
        ({"frame_rate": 0.0}, "frame_rate must be positive, got 0.0"),
        ({"duplicate_thresh": 2}, "duplicate_thresh"),
        ({"match_thresh": 1.0}, r"match_thresh must be in \[0, 1\), got 1.0"),
        ({"coast_frames": -1}, "coast_frames must be a non-negative int, got -1"),
        ({"coast_frames": True}, "coast_frames must be a non-negative int, got True"),
        ({"young_frames": -2}, "young_frames must be a non-negative int, got -2"),
    ],
)
def test_params_are_validated(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ByteTrackParams(**kwargs)
    with pytest.raises(TypeError, match="fuse_score"):
        ByteTrackParams(fuse_score=1)


def dense_iou(a, b):
    out = np.zeros((len(a), len(b)))
    for i, p in enumerate(a):
        for j, q in enumerate(b):
            iw = max(0.0, min(p[2], q[2]) - max(p[0], q[0]))
            ih = max(0.0, min(p[3], q[3]) - max(p[1], q[1]))
            union = (p[2] - p[0]) * (p[3] - p[1]) + (q[2] - q[0]) * (q[3] - q[1]) - iw * ih
            out[i, j] = iw * ih / union if union > 0 else 0.0
    return out


def test_iou_pairs_by_hand():
    a = np.array([[0, 0, 10, 10], [0, 0, 0, 0]], dtype=float)
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10], [10, 0, 20, 10]], dtype=float)
    i, j, iou = iou_pairs(a, b)
    assert sorted(zip(i.tolist(), j.tolist(), iou.tolist())) == [(0, 0, 50 / 150), (0, 2, 1.0)]
    assert all(x.size == 0 for x in iou_pairs(a, b[:0]))


@pytest.mark.parametrize("seed", range(5))
def test_iou_pairs_finds_every_overlap(seed):
    rng = np.random.default_rng(seed)
    def boxes(n):
        xy = rng.uniform(0, 300, (n, 2))
        return np.hstack([xy, xy + rng.uniform(0, 80, (n, 2))])
    a, b = boxes(40), boxes(30)
    dense = dense_iou(a, b)
    i, j, iou = iou_pairs(a, b)
    assert set(zip(i.tolist(), j.tolist())) == set(zip(*np.nonzero(dense > 0)))
    np.testing.assert_allclose(iou, dense[i, j])


def brute_force_assignment(cost, thresh):
    """The least sum of (cost - thresh) over all partial matchings, by enumeration."""
    n, m = cost.shape
    best = 0.0
    def walk(i, used, total):
        nonlocal best
        if i == n:
            best = min(best, total)
            return
        walk(i + 1, used, total)
        for j in range(m):
            if j not in used and cost[i, j] <= thresh:
                walk(i + 1, used | {j}, total + cost[i, j] - thresh)
    walk(0, frozenset(), 0.0)
    return best


def dense_assign(cost, thresh):
    r, c = np.nonzero(np.ones_like(cost, dtype=bool))
    return assign(r, c, cost[r, c], thresh)


def test_assign_drops_pairs_above_the_threshold_and_is_optimal():
    rows, cols = dense_assign(np.array([[0.1, 0.2], [0.15, 0.9]]), 0.8)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 1), (1, 0)]
    rows, cols = dense_assign(np.array([[0.85, 0.9]]), 0.8)
    assert rows.size == 0 and cols.size == 0
    # lapjv's cost_limit: one cheap pair beats two pairs that each cost almost the limit.
    rows, cols = dense_assign(np.array([[0.0, 0.75], [0.75, 1.0]]), 0.8)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 0)]


def test_assign_matches_brute_force_on_random_sparse_costs():
    rng = np.random.default_rng(11)
    for _ in range(300):
        n, m = rng.integers(0, 6, 2)
        cost = rng.random((n, m))
        cost[rng.random((n, m)) < 0.5] = 1.0  # no overlap
        rows, cols = dense_assign(cost, 0.8)
        assert len(set(rows.tolist())) == rows.size and len(set(cols.tolist())) == cols.size
        assert (cost[rows, cols] <= 0.8).all()
        assert np.sum(cost[rows, cols] - 0.8) == pytest.approx(brute_force_assignment(cost, 0.8))


def random_scene(rng, n_frames=40, n_objects=14):
    """Moving boxes with noise, misses, twins, weak scores, births, deaths, false positives."""
    start = rng.integers(0, n_frames // 2, n_objects)
    end = start + rng.integers(5, n_frames, n_objects)
    pos = rng.uniform([0, 0], [800, 600], (n_objects, 2))
    vel = rng.normal(0, 4, (n_objects, 2))
    size = rng.uniform([20, 30], [60, 90], (n_objects, 2))
    twinned = rng.random(n_objects) < 0.3
    for t in range(n_frames):
        alive = (start <= t) & (t < end) & (rng.random(n_objects) < 0.85)
        centre = pos[alive] + vel[alive] * t + rng.normal(0, 1.5, (alive.sum(), 2))
        wh = size[alive] * rng.normal(1, 0.03, (alive.sum(), 2))
        # Some objects often get a second box (no NMS): duplicate tracks come and go.
        twin = twinned[alive] & (rng.random(len(centre)) < 0.7)
        n_fp = rng.poisson(1.0)
        centre = np.vstack([centre, centre[twin] + rng.normal(0, 1.5, (twin.sum(), 2)),
                            rng.uniform([0, 0], [800, 600], (n_fp, 2))])
        wh = np.vstack([wh, wh[twin], rng.uniform([20, 30], [60, 90], (n_fp, 2))])
        xyxy = np.hstack([centre - wh / 2, centre + wh / 2])
        score = np.where(rng.random(len(xyxy)) < 0.7, rng.uniform(0.5, 1, len(xyxy)),
                         rng.uniform(0.0, 0.5, len(xyxy)))
        yield Detections(xyxy, score, rng.integers(0, 3, len(xyxy)))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("fuse", [True, False])
def test_same_output_as_a_plain_port_of_the_reference(seed, fuse):
    params = ByteTrackParams(track_buffer=10, fuse_score=fuse)
    ours, ref = ByteTrack(params), ReferenceByteTrack(params)
    for t, frame in enumerate(random_scene(np.random.default_rng(seed))):
        out = ours.update(frame)
        expected = ref.update(frame.xyxy, frame.confidence, frame.class_id)
        assert out.track_id.tolist() == [e[0] for e in expected], t
        if expected:
            np.testing.assert_allclose(out.xyxy, [e[1] for e in expected], atol=1e-6)
            assert out.score.tolist() == [e[2] for e in expected]
            assert out.class_id.tolist() == [e[3] for e in expected]
            assert out.tracklet_len.tolist() == [e[4] for e in expected]
        # det_index points at the detection the track matched on this frame.
        matched = frame.xyxy[out.det_index]
        assert all(dense_iou(out.xyxy[k:k + 1], matched[k:k + 1])[0, 0] > 0.3
                   for k in range(len(out)))


def read_mot(path):
    rows = np.loadtxt(path, delimiter=",")
    return rows[:, 0].astype(int), rows[:, 1].astype(int), rows[:, 2:6]


# TUD-Campus walks people side by side through long occlusions, so IoU alone mixes some up.
@pytest.mark.parametrize(("sequence", "min_purity"), [("TUD-Campus", 0.85),
                                                      ("TUD-Stadtmitte", 0.97)])
def test_behaviour_on_a_mot_sequence(sequence, min_purity):
    """Ground-truth boxes with seeded noise, misses and scores as detections."""
    frame_of, gt_id, xywh = read_mot(MOT_TUD / sequence / "gt.txt")
    rng = np.random.default_rng(7)
    params = ByteTrackParams(frame_rate=25.0)
    tracker = ByteTrack(params)
    owner: dict[int, list[int]] = {}  # track id -> the ground-truth id it covered, per frame
    frames_of: dict[int, list[int]] = {}
    covered = total = 0
    for f in range(1, frame_of.max() + 1):
        sel = frame_of == f
        keep = rng.random(sel.sum()) < 0.9
        boxes = xywh[sel][keep] + rng.normal(0, 1.0, (keep.sum(), 4))
        out = tracker.update(Detections.from_xywh(boxes, rng.uniform(0.3, 1.0, keep.sum())))
        total += sel.sum()
        covered += len(out)
        assert len(set(out.track_id.tolist())) == len(out)
        for tid, di in zip(out.track_id.tolist(), out.det_index.tolist(), strict=True):
            owner.setdefault(tid, []).append(int(gt_id[sel][keep][di]))
            frames_of.setdefault(tid, []).append(f)
    n_objects = len(np.unique(gt_id))
    assert n_objects // 2 <= len(owner) <= 2 * n_objects
    # An id never comes back after its track was removed (lost beyond the buffer).
    longest_gap = max(int(np.diff(v).max(initial=1)) for v in frames_of.values())
    assert longest_gap <= params.max_frames_lost + 1
    # Share of track boxes on the object their track covers most: low means id switches.
    purity = sum(max(np.bincount(v)) for v in owner.values()) / sum(map(len, owner.values()))
    assert purity > min_purity
    assert covered / total > 0.7
