"""ByteTrack: identity through motion, crossings, gaps and weak detections; the reference."""

from __future__ import annotations


import numpy as np
import pytest
from bytetrack_reference import ReferenceByteTrack

from perception.box_pairs import assign, iou_pairs
from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.drone_tracker import drone_video_tracker
from perception.detections import Detections
from perception.kalman import KalmanXYAH
from shared_data import shared_data

MOT_TUD = shared_data() / "mot_tud"


def box(cx, cy, w=40.0, h=80.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(boxes, scores=None, classes=None):
    if not boxes:
        return Detections.empty()
    scores = [0.9] * len(boxes) if scores is None else scores
    classes = [0] * len(boxes) if classes is None else classes
    return Detections(np.array(boxes, dtype=float), np.array(scores), np.array(classes))


def run(tracker, frames):
    return [tracker.update(f) for f in frames]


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


def edge_entry_frames():
    """A car (87 x 37 px, 35 px/frame) driving in at the left image edge, as the noise model
    gives it: first cut to a square box, then whole, with a few pixels of jitter."""
    frames = [dets([[0.0, 1008.0, 50.0, 1055.0]]), dets([[1.0, 1017.0, 88.0, 1053.0]]),
              dets([[37.0, 1027.0, 119.0, 1071.0]], [0.56])]
    jitter = [3.0, -2.0, 1.0, -3.0, 2.0, 0.0, -1.0, 3.0]
    for k in range(3, 20):
        x, e = 35.0 * k - 30.0, jitter[k % len(jitter)]
        frames.append(dets([[x + e, 1030.0 - e, x + 87.0 - e, 1067.0 + e]]))
    return frames


def test_drone_tracker_keeps_a_vehicle_that_drives_in_at_the_frame_edge():
    outs = run(drone_video_tracker(10.0), edge_entry_frames())
    assert all(len(o) == 1 for o in outs[1:])
    assert {int(i) for o in outs for i in o.track_id} == {1}
    assert outs[-1].xyxy[0, 2] - outs[-1].xyxy[0, 0] == pytest.approx(87.0, abs=6.0)


def test_reference_aspect_noise_loses_that_vehicle():
    # What the drone tracker's aspect and height settings fix: the cut first box sticks.
    params = ByteTrackParams(frame_rate=10.0, track_buffer=60, fuse_score=False,
                             predict_unconfirmed=True)
    tracker = ByteTrack(params, KalmanXYAH(initial_velocity_weight=1.0))
    ids = {int(i) for o in run(tracker, edge_entry_frames()) for i in o.track_id}
    assert len(ids) > 1


IMAGE = (1000.0, 600.0)


def coast_run(frames, coast_frames):
    """Each frame's (tracked, coasted) sets of a tracker coasting up to ``coast_frames``."""
    tracker = ByteTrack(ByteTrackParams(coast_frames=coast_frames))
    return [(tracker.update(f), tracker.coasted(IMAGE)) for f in frames]


def moving(t):
    return box(100 + 10 * t, 300)


def test_coasting_bridges_a_one_frame_miss_at_the_predicted_box():
    frames = [dets([moving(t)]) for t in range(10)] + [dets([])] + [dets([moving(11)])]
    outs = coast_run(frames, coast_frames=1)
    tracked, coasted = outs[10]
    assert len(tracked) == 0
    assert coasted.track_id.tolist() == [1] and coasted.det_index.tolist() == [-1]
    # The Kalman prediction of where the box moved on to, not its last position.
    np.testing.assert_allclose(coasted.xyxy[0], moving(10), atol=2.0)
    assert outs[11][0].track_id.tolist() == [1] and len(outs[11][1]) == 0
    assert all(len(c) == 0 for _, c in outs[:10])  # nothing coasts while it is seen


def test_coasting_stops_after_coast_frames_and_is_off_by_default():
    frames = [dets([moving(t)]) for t in range(10)] + [dets([])] * 4
    coasted = [len(c) for _, c in coast_run(frames, coast_frames=2)[10:]]
    assert coasted == [1, 1, 0, 0]
    assert all(len(c) == 0 for _, c in coast_run(frames, coast_frames=0))


def test_no_coasted_box_outside_the_image():
    # Driving out at the right edge (x 1000) and lost there: its predicted boxes cross it.
    tracker = ByteTrack(ByteTrackParams(coast_frames=3))
    for t in range(10):
        tracker.update(dets([box(745 + 20 * t, 300)]))
    coasted, unbounded = [], []
    for _ in range(3):
        tracker.update(dets([]))
        coasted.append(tracker.coasted(IMAGE))
        unbounded.append(tracker.coasted((1e6, 1e6)))
    assert [len(c) for c in unbounded] == [1, 1, 1]
    inside = [bool(c.xyxy[0, 2] <= IMAGE[0]) for c in unbounded]
    assert inside[0] and not inside[-1]
    assert [len(c) for c in coasted] == [int(i) for i in inside]


def test_no_coasted_box_on_a_vehicle_re_found_under_a_new_track():
    # Track 1 is lost; the vehicle comes back beside its prediction, too far to be matched
    # (IoU < 0.2), and starts track 2, shown from its second frame: track 1 stops coasting.
    frames = [dets([moving(t)]) for t in range(10)] + [dets([])]
    frames += [dets([box(100 + 10 * t + 34, 300)]) for t in (11, 12)]
    outs = coast_run(frames, coast_frames=5)
    assert outs[11][0].track_id.tolist() == [] and outs[11][1].track_id.tolist() == [1]
    tracked, coasted = outs[12]
    assert tracked.track_id.tolist() == [2] and len(coasted) == 0


def test_the_drone_tracker_coasts_a_few_frames():
    assert drone_video_tracker(10.0).params.coast_frames == 3


def car(t, speed_px=50.0, y=1030.0):
    """A car seen from above, 87 x 36 px, driving right at ``speed_px`` a frame (2.6 m at
    19 px/m: 94 km/h at 10 Hz)."""
    return [200.0 + speed_px * t, y, 287.0 + speed_px * t, y + 36.0]


def test_the_drone_tracker_confirms_a_fast_car_on_its_second_frame():
    frames = [dets([car(t)]) for t in range(6)]
    outs = run(drone_video_tracker(10.0), frames)
    assert [o.track_id.tolist() for o in outs] == [[1]] * 6  # frame 1 confirms at once
    late = drone_video_tracker(10.0)
    late.update(dets([]))  # not the first frame: new tracks need confirming
    assert [o.track_id.tolist() for o in run(late, frames)][:2] == [[], [1]]
    # The reference's IoU > 0.3 never pairs the first two boxes (IoU 0.27): no track at all.
    strict = ByteTrack(ByteTrackParams(frame_rate=10.0, fuse_score=False,
                                       predict_unconfirmed=True), KalmanXYAH(1.0))
    strict.update(dets([]))
    assert all(len(o) == 0 for o in run(strict, frames))


def young_lost_run(young_frames, seen):
    """A car seen on ``seen`` frames, missed for two, then a detection where it should be."""
    tracker = ByteTrack(ByteTrackParams(young_frames=young_frames, coast_frames=3))
    tracker.update(dets([]))
    outs = run(tracker, [dets([car(t, 10.0)]) for t in range(seen)] + [dets([])] * 2
               + [dets([car(t, 10.0)]) for t in (seen + 2, seen + 3)])
    return outs, tracker


@pytest.mark.parametrize(("young_frames", "seen", "ids"),
                         [(0, 3, [1]), (5, 3, [2]), (5, 8, [1])])
def test_a_track_lost_young_is_never_re_found(young_frames, seen, ids):
    outs, _ = young_lost_run(young_frames, seen)
    assert outs[-1].track_id.tolist() == ids


def test_a_track_lost_young_still_coasts_and_never_displaces_its_successor():
    tracker = ByteTrack(ByteTrackParams(young_frames=5, coast_frames=2))
    tracker.update(dets([]))
    run(tracker, [dets([car(0, 0.0)])] * 3)  # a standing car
    tracker.update(dets([]))
    assert tracker.coasted((4000.0, 2000.0)).track_id.tolist() == [1]
    # It is seen again on track 1's box and starts track 2, which keeps it: the older lost
    # track on the same box would otherwise remove the younger tracked one as its duplicate.
    outs = run(tracker, [dets([car(0, 0.0)])] * 3)
    assert [o.track_id.tolist() for o in outs] == [[], [2], [2]]


def test_born_gives_a_confirmed_tracks_first_box_a_frame_late():
    tracker = drone_video_tracker(10.0)
    tracker.update(dets([car(0)]))  # frame 1: confirmed at once, never born late
    assert len(tracker.born(np.zeros((0, 4)))) == 0
    first = car(0, y=1200.0)
    tracker.update(dets([car(1), first]))  # a second car starts, unconfirmed
    assert len(tracker.born(np.zeros((0, 4)))) == 0
    tracker.update(dets([car(2), car(1, y=1200.0)]))
    born = tracker.born(np.array([car(1)]))
    assert born.track_id.tolist() == [2] and born.det_index.tolist() == [-1]
    np.testing.assert_allclose(born.xyxy[0], first)
    # Where the frame before showed a box on it already (a lost track coasting), none.
    tracker.update(dets([car(3), car(2, y=1200.0), car(0, y=1400.0)]))
    tracker.update(dets([car(4), car(3, y=1200.0), car(1, y=1400.0)]))
    assert len(tracker.born(np.array([car(0, y=1395.0)]))) == 0


def test_the_drone_tracker_never_re_finds_a_track_lost_in_its_first_second():
    assert drone_video_tracker(10.0).params.young_frames == 10


def test_restart_gives_new_ids_and_forgets_the_velocity():
    tracker = ByteTrack(ByteTrackParams(young_frames=5, coast_frames=2))
    run(tracker, [dets([car(t, 10.0), car(t, 10.0, y=1200.0)]) for t in range(8)])
    assert tracker.restart(np.array([1])).tolist() == [3]
    out = tracker.update(dets([car(8, 10.0, y=1200.0), car(8, 10.0)]))
    assert out.track_id.tolist() == [2, 3]  # still in ID order
    # No velocity: a standing prediction, not the old track's 10 px a frame.
    tracker.update(dets([car(8, 10.0, y=1200.0)]))
    np.testing.assert_allclose(tracker.coasted((4000.0, 2000.0)).xyxy[0], car(8, 10.0),
                               atol=6.0)
