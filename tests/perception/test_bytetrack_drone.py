"""ByteTrack on drone video: the drone tracker's settings, coasting, young tracks, late first
boxes and restarts."""

from __future__ import annotations

import numpy as np
import pytest
from track_frames import box, dets, run

from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.drone_tracker import drone_video_tracker
from perception.kalman import KalmanXYAH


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
