"""Ground points, Eq. 10 speed on real timestamps, heading, and the stop/move hysteresis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover.camera import CameraSpec, NadirCamera, Pose
from perception.kinematics import (
    Homography,
    KinematicsEstimator,
    KinematicsParams,
    box_ground_points,
)


def drive(estimator, times, positions, track_id=1):
    return [estimator.update(t, np.array([track_id]), np.array([p])) for t, p in
            zip(times, positions, strict=True)]


def test_constant_10_mps_is_36_kmh_with_its_heading():
    heading = math.radians(30.0)
    times = np.arange(30) * 0.1
    positions = 10.0 * times[:, None] * [math.cos(heading), math.sin(heading)] + [5.0, -3.0]
    states = drive(KinematicsEstimator(KinematicsParams(window=5)), times, positions)
    assert not states[0].estimated[0] and states[0].speed_mps[0] == 0.0
    for s in states[1:]:
        assert s.estimated[0] and s.moving[0]
        assert s.speed_mps[0] == pytest.approx(10.0)
        assert s.speed_kmh[0] == pytest.approx(36.0)
        assert s.heading_rad[0] == pytest.approx(heading)


def test_dropped_frames_do_not_bias_the_speed():
    times = np.array([0.0, 0.1, 0.2, 0.5, 0.6, 1.1, 1.2, 1.3, 1.9])  # irregular gaps
    positions = np.column_stack([-10.0 * times, np.zeros_like(times)])  # 10 m/s westwards
    states = drive(KinematicsEstimator(KinematicsParams(window=3)), times, positions)
    for s in states[1:]:
        assert s.speed_mps[0] == pytest.approx(10.0)
        assert s.heading_rad[0] == pytest.approx(math.pi)


def test_speed_uses_the_last_k_observations_only():
    est = KinematicsEstimator(KinematicsParams(window=2))
    times = np.arange(10) * 0.5
    # Parked for 6 observations, then 4 m/s north: after 2 moving steps the window is clean.
    y = np.concatenate([np.zeros(6), 4.0 * 0.5 * np.arange(1, 5)])
    states = drive(est, times, np.column_stack([np.zeros(10), y]))
    assert states[7].speed_mps[0] == pytest.approx(4.0)
    assert states[9].speed_mps[0] == pytest.approx(4.0)
    assert states[6].speed_mps[0] == pytest.approx(2.0)  # half the window still parked


def speed_profile_run(speeds_kmh, dt=0.1, window=1):
    params = KinematicsParams(window=window, stop_speed_kmh=3.0, move_speed_kmh=6.0)
    est = KinematicsEstimator(params)
    x = np.concatenate([[0.0], np.cumsum(np.asarray(speeds_kmh) / 3.6 * dt)])
    times = np.arange(len(x)) * dt
    states = drive(est, times, np.column_stack([x, np.zeros_like(x)]))
    return np.array([s.moving[0] for s in states[1:]])


def test_status_has_hysteresis_between_the_thresholds():
    creep = [2.5, 6.5] * 10  # crosses both thresholds every step: a plain threshold flickers
    moving = speed_profile_run([20.0] * 5 + creep[1:] + [0.5] * 5)
    transitions = np.flatnonzero(np.diff(moving.astype(int)))
    assert moving[0]
    assert not moving[-1]
    # Creeping between 3 and 6 km/h once stopped, or once moving, changes nothing.
    moving = speed_profile_run([20.0] * 5 + [4.5, 5.5] * 10 + [0.5] * 5 + [4.5, 5.5] * 10
                               + [20.0] * 3)
    transitions = np.flatnonzero(np.diff(moving.astype(int)))
    assert len(transitions) == 2, transitions
    assert moving[:25].all() and not moving[25:50].any() and moving[50:].all()


def test_oscillating_speed_does_not_flicker_with_a_window():
    # Speed alternating 2.5 / 6.5 km/h each frame averages 4.5 km/h over a window.
    moving = speed_profile_run([20.0] * 10 + [2.5, 6.5] * 20, window=4)
    assert moving.all()
    moving = speed_profile_run([0.0] * 10 + [2.5, 6.5] * 20, window=4)
    assert not moving[10:].any()


def test_heading_is_held_while_stopped():
    est = KinematicsEstimator(KinematicsParams(window=2))
    rng = np.random.default_rng(0)
    t = 0.0
    for i in range(5):  # 10 m/s north-east
        est.update(t, [4], [[i * 0.707, i * 0.707]])
        t += 0.1
    states = []
    for _ in range(20):  # parked with 3 cm of jitter: displacement direction is noise
        xy = [[2.83 + rng.normal(0, 0.03), 2.83 + rng.normal(0, 0.03)]]
        states.append(est.update(t, [4], xy))
        t += 0.1
    moving = np.array([s.moving[0] for s in states])
    headings = np.array([s.heading_rad[0] for s in states])
    stop = int(np.argmin(moving))
    assert stop <= 3 and not moving[stop:].any()
    np.testing.assert_array_equal(headings[stop:], headings[stop - 1])
    assert headings[stop - 1] == pytest.approx(math.pi / 4, abs=0.05)


def test_tracks_unseen_for_too_long_are_forgotten():
    est = KinematicsEstimator(KinematicsParams(forget_after_s=1.0))
    est.update(0.0, [1, 2], [[0, 0], [5, 5]])
    est.update(0.5, [1, 2], [[1, 0], [5, 6]])
    est.update(1.4, [1], [[2, 0]])
    assert len(est) == 2  # track 2 last seen 0.9 s ago
    state = est.update(1.6, [1], [[3, 0]])
    assert len(est) == 1
    assert state.track_id.tolist() == [1]
    assert not est.update(1.7, [2], [[5, 7]]).estimated[0]  # back as a new track


def test_rows_follow_the_order_of_the_ids():
    est = KinematicsEstimator()
    est.update(0.0, [7, 3], [[0, 0], [0, 0]])
    s = est.update(1.0, [3, 7], [[0, 2], [1, 0]])
    assert s.track_id.tolist() == [3, 7]
    np.testing.assert_allclose(s.speed_mps, [2.0, 1.0])
    np.testing.assert_allclose(s.heading_rad, [math.pi / 2, 0.0])
    assert len(est.update(2.0, np.array([], dtype=np.int64), np.empty((0, 2)))) == 0


@pytest.mark.parametrize(
    ("t", "ids", "xy", "message"),
    [
        (0.0, [1], [[0, 0]], "time must increase"),
        (2.0, [1, 1], [[0, 0], [1, 1]], "unique"),
        (2.0, [1, 2], [[0, 0]], "2 track ids but 1 points"),
        (2.0, [1], [[np.nan, 0]], "finite"),
        (2.0, [1.5], [[0, 0]], "int array"),
        (float("nan"), [1], [[0, 0]], "time must increase"),
    ],
)
def test_update_inputs_are_validated(t, ids, xy, message):
    est = KinematicsEstimator()
    est.update(1.0, [1], [[0, 0]])
    with pytest.raises(ValueError, match=message):
        est.update(t, np.array(ids), np.array(xy, dtype=float))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"window": 0}, "window must be an int >= 1, got 0"),
        ({"window": 2.0}, "got 2.0"),
        ({"stop_speed_kmh": 0.0}, "stop_speed_kmh must be positive"),
        ({"stop_speed_kmh": 5.0, "move_speed_kmh": 5.0}, "must exceed stop_speed_kmh 5.0"),
        ({"forget_after_s": -1.0}, "forget_after_s must be positive, got -1.0"),
    ],
)
def test_params_are_validated(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KinematicsParams(**kwargs)


def camera(yaw=0.0):
    return NadirCamera(CameraSpec(1000, 800, 90.0), Pose(100.0, 200.0, 50.0, yaw))


def test_nadir_ground_points_are_box_centres():
    cam = camera()
    gsd = cam.gsd_m  # 2 * 50 * tan(45 deg) / 1000 = 0.1 m/px
    assert gsd == pytest.approx(0.1)
    boxes = np.array([[480, 380, 520, 420], [580, 380, 620, 420], [480, 280, 520, 320]])
    ground = box_ground_points(boxes, cam)
    # Centre of the image under the drone; +100 px right is east, -100 px up is north.
    np.testing.assert_allclose(ground, [[100, 200], [110, 200], [100, 210]])
    # Facing east (yaw 90 deg clockwise from north): image right points south.
    ground = box_ground_points(boxes[1:2], camera(math.pi / 2))
    np.testing.assert_allclose(ground, [[100, 190]], atol=1e-9)


def test_homography_equal_to_the_nadir_camera_maps_the_same():
    cam = camera(0.4)
    # Three pixels fix the affine map of a nadir camera; build it as a homography.
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    g = cam.pixel_to_ground(uv)
    h = np.array([[*(g[1] - g[0]), 0.0], [*(g[2] - g[0]), 0.0], [*g[0], 1.0]]).T
    hom = Homography(h)
    pix = np.random.default_rng(1).uniform(0, 1000, (20, 2))
    np.testing.assert_allclose(hom.pixel_to_ground(pix), cam.pixel_to_ground(pix), atol=1e-9)
    boxes = np.hstack([pix, pix + 30])
    np.testing.assert_allclose(box_ground_points(boxes, hom), box_ground_points(boxes, cam),
                               atol=1e-9)


def test_homography_round_trip_with_perspective():
    h = np.array([[0.05, 0.01, -20.0], [0.002, 0.08, -35.0], [1e-5, 4e-4, 1.0]])
    hom = Homography(h)
    pix = np.random.default_rng(2).uniform(0, 1000, (50, 2))
    ground = hom.pixel_to_ground(pix)
    np.testing.assert_allclose(hom.ground_to_pixel(ground), pix, atol=1e-6)
    manual = (h @ np.array([*pix[0], 1.0]))
    np.testing.assert_allclose(ground[0], manual[:2] / manual[2])


@pytest.mark.parametrize(
    ("matrix", "message"),
    [
        (np.eye(2), "3x3"),
        ([[1, 0, 0], [0, np.inf, 0], [0, 0, 1]], "finite"),
        ([[1, 2, 3], [2, 4, 6], [0, 0, 1]], "invertible"),
        ([[1, 0, 0], [0, 1, 0], [0, 0, 1e-20]], "invertible"),
    ],
)
def test_homography_is_validated(matrix, message):
    with pytest.raises(ValueError, match=message):
        Homography(np.array(matrix, dtype=float))


def test_points_on_the_horizon_are_refused():
    hom = Homography(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0.01, -0.5]]))
    assert np.isfinite(hom.pixel_to_ground([[3.0, 49.0]])).all()
    with pytest.raises(ValueError, match=r"pixel \[3.0, 50.0\] maps to infinity"):
        hom.pixel_to_ground([[3.0, 49.0], [3.0, 50.0]])


def test_last_gives_each_tracks_state_of_its_last_update_and_adds_no_sample():
    estimator = KinematicsEstimator(KinematicsParams(window=5))
    times = np.arange(5) * 0.1
    drive(estimator, times, np.column_stack([10.0 * times, np.zeros(5)]), track_id=1)
    estimator.update(0.5, np.array([2]), np.array([[50.0, 0.0]]))  # track 2 seen once
    state = estimator.last([2, 1])
    assert state.track_id.tolist() == [2, 1]
    assert state.estimated.tolist() == [False, True] and state.moving.tolist() == [True, True]
    assert state.speed_mps.tolist() == pytest.approx([0.0, 10.0])
    assert state.heading_rad[1] == pytest.approx(0.0)
    # Track 1, seen again where the 10 m/s it kept puts it, still goes 10 m/s: last() took
    # no sample at t 0.5 (one at its old place would have slowed it down).
    again = estimator.update(0.6, np.array([1]), np.array([[6.0, 0.0]]))
    assert again.speed_mps[0] == pytest.approx(10.0)
    assert len(estimator.last([])) == 0
    with pytest.raises(ValueError, match=r"no state for tracks \[7\]"):
        estimator.last([1, 7])


def test_fresh_tells_which_tracks_were_seen_lately_in_data_time():
    estimator = KinematicsEstimator(KinematicsParams(forget_after_s=2.0))
    estimator.update(0.0, np.array([1, 2]), np.array([[0.0, 0.0], [9.0, 0.0]]))
    estimator.update(0.1, np.array([2]), np.array([[10.0, 0.0]]))
    estimator.update(0.4, np.array([2]), np.array([[13.0, 0.0]]))
    assert estimator.fresh([1, 2, 3], 0.35).tolist() == [False, True, False]
    assert estimator.fresh([1], 0.45).tolist() == [True]
    estimator.update(3.0, np.zeros(0, np.int64), np.zeros((0, 2)))  # frames skipped
    assert estimator.fresh([1, 2], 10.0).tolist() == [False, False]  # forgotten


def test_off_course_is_across_the_heading_for_a_moving_track_and_any_way_for_a_stopped_one():
    estimator = KinematicsEstimator(KinematicsParams(window=5))
    for t in np.arange(10) * 0.1:  # track 1 east at 10 m/s, track 2 standing at the origin
        estimator.update(t, np.array([1, 2]), np.array([[10.0 * t, 0.0], [0.0, 0.0]]))
    # 1 s after the last sighting (t 0.9): track 1 is expected at x 19; 4 m ahead of that
    # (it sped up) is on course, 3 m to the side is not; track 2 moved 3 m along x.
    off, gap = estimator.off_course(1.9, [1, 1, 2, 3], [[23.0, 0.0], [19.0, 3.0], [3.0, 0.0],
                                                         [0.0, 0.0]])
    np.testing.assert_allclose(off[:3], [0.0, 3.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(gap[:3], [1.0, 1.0, 1.0])
    assert math.isnan(off[3]) and math.isnan(gap[3])  # never seen: no course to be off
