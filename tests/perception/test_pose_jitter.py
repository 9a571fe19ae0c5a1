"""The pose-jitter filter: a frame's rigid error fit on its tracks, a running mean applied."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover.camera import CameraSpec, NadirCamera, Pose
from perception.detections import Detections
from perception.local_stage import LocalStage
from perception.pose_jitter import PoseJitterFilter, PoseJitterParams, StabilizedCamera

SPEC = CameraSpec(3840, 2160, 84.0)
POSE = Pose(100.0, 50.0, 120.0, 0.3)
RATE_HZ = 10.0


def _turned(points, yaw, centre=(POSE.x, POSE.y)):
    c = np.asarray(centre)
    s, k = math.sin(yaw), math.cos(yaw)
    q = np.asarray(points) - c
    return np.column_stack([k * q[:, 0] - s * q[:, 1], s * q[:, 0] + k * q[:, 1]]) + c


def _spread_points(n=12, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([POSE.x, POSE.y]) + rng.uniform(-90.0, 90.0, (n, 2))


def test_a_frames_rotation_is_taken_out_where_the_tracks_agree():
    # Without the running mean (a long time constant: all of the fit is applied), the frame's
    # points land on their predictions to the prior's shrinkage (twelve tracks 20-127 m from
    # the drone with 0.2 m of noise, against the 0.3-degree prior: 2.2 %).
    jitter = PoseJitterFilter(PoseJitterParams(time_constant_s=1e6))
    camera = NadirCamera(SPEC, POSE)
    predicted = _spread_points()
    measured = _turned(predicted, math.radians(0.3))
    jitter.mapper(0.0, camera, measured, predicted)  # the first frame fits nothing
    mapper = jitter.mapper(0.1, camera, measured, predicted)
    assert mapper.yaw_rad == pytest.approx(-math.radians(0.3), rel=0.03)
    assert np.abs(mapper.correct(measured) - predicted).max() < 0.02
    # Pixels go through the same correction.
    uv = np.array([[10.0, 20.0], [1900.0, 1000.0]])
    np.testing.assert_allclose(mapper.pixel_to_ground(uv),
                               mapper.correct(camera.pixel_to_ground(uv)))


def test_the_running_mean_applies_the_share_of_its_time_constant():
    jitter = PoseJitterFilter(PoseJitterParams(time_constant_s=0.5))
    camera = NadirCamera(SPEC, POSE)
    predicted = _spread_points()
    measured = _turned(predicted, math.radians(-0.4))
    jitter.mapper(0.0, camera, measured, predicted)
    mapper = jitter.mapper(0.1, camera, measured, predicted)
    # The fit (shrunk 2.2 % by the prior, as above), times e^-0.2.
    assert mapper.yaw_rad == pytest.approx(math.radians(0.4) * math.exp(-0.2), rel=0.03)


def test_too_few_tracks_or_a_filter_turned_off_move_nothing():
    camera = NadirCamera(SPEC, POSE)
    predicted = _spread_points(2)
    measured = _turned(predicted, 0.01)
    few = PoseJitterFilter()
    off = PoseJitterFilter(PoseJitterParams(time_constant_s=0.0))
    for t in (0.0, 0.1, 0.2):
        assert few.mapper(t, camera, measured, predicted).yaw_rad == 0.0
    many = _spread_points()
    for t in (0.0, 0.1):
        assert off.mapper(t, camera, _turned(many, 0.01), many).yaw_rad == 0.0
    # Tracks without a prediction take no part.
    nan = np.full_like(many, np.nan)
    lone = PoseJitterFilter()
    for t in (0.0, 0.1):
        assert lone.mapper(t, camera, _turned(many, 0.01), nan).yaw_rad == 0.0


def test_a_track_far_from_its_prediction_is_left_out_of_the_fit():
    jitter = PoseJitterFilter(PoseJitterParams(time_constant_s=1e6))
    camera = NadirCamera(SPEC, POSE)
    predicted = _spread_points()
    measured = _turned(predicted, math.radians(0.2))
    measured[0] += (6.0, -4.0)  # a swap onto the next car
    jitter.mapper(0.0, camera, measured, predicted)
    mapper = jitter.mapper(0.1, camera, measured, predicted)
    assert np.abs(mapper.correct(measured)[1:] - predicted[1:]).max() < 0.01


def test_a_few_tracks_in_a_short_cluster_barely_turn_the_frame():
    # Three cars 4 m apart with 0.1 m of noise: their rotation is noise, and the prior keeps
    # it near the jitter's size instead of the tens of degrees an exact fit could give.
    rng = np.random.default_rng(3)
    jitter = PoseJitterFilter(PoseJitterParams(time_constant_s=1e6))
    camera = NadirCamera(SPEC, POSE)
    predicted = np.array([[160.0, 50.0], [164.0, 50.0], [168.0, 50.0]])
    measured = predicted + rng.normal(0.0, 0.1, predicted.shape)
    jitter.mapper(0.0, camera, measured, predicted)
    assert abs(jitter.mapper(0.1, camera, measured, predicted).yaw_rad) < math.radians(0.5)


def _vehicle_frames(yaw_jitter_deg: float, seed: int, frames: int = 60):
    """Ten vehicles driving straight at 10-20 m/s under a hovering drone whose telemetry yaw
    jitters (white) by ``yaw_jitter_deg``: per frame, the boxes seen with the true pose and
    the believed pose."""
    rng = np.random.default_rng(seed)
    true = NadirCamera(SPEC, POSE)
    start = np.array([POSE.x, POSE.y]) + np.column_stack(
        [rng.uniform(-100.0, -40.0, 10), rng.uniform(-60.0, 60.0, 10)])
    speed = rng.uniform(10.0, 20.0, 10)
    for k in range(frames):
        t = k / RATE_HZ
        centres = true.ground_to_pixel(start + np.column_stack([speed * t, np.zeros(10)]))
        boxes = np.column_stack([centres - 20.0, centres + 20.0])
        believed = Pose(POSE.x, POSE.y, POSE.altitude_m,
                        POSE.yaw_rad + math.radians(yaw_jitter_deg) * rng.standard_normal())
        yield t, Detections(boxes, np.full(10, 0.9), np.full(10, 2)), believed


def _sideways_wobble(stage: LocalStage, frames, settled_s: float = 1.5) -> float:
    """The RMS of the vehicles' ground y about each one's median (they drive straight along
    x), once the tracks have a second of history."""
    ys: dict[int, list[float]] = {}
    for t, dets, pose in frames:
        for o in stage.step(t, dets, pose).observations:
            if t >= settled_s:
                ys.setdefault(o.local_id, []).append(o.y)
    off = np.concatenate([np.asarray(v) - np.median(v) for v in ys.values()])
    return float(np.sqrt(np.mean(off ** 2)))


def test_the_local_stage_takes_a_compass_jitter_out_of_its_ground_tracks():
    seeds = (1, 2, 3)
    off = np.mean([_sideways_wobble(LocalStage(SPEC, RATE_HZ, pose_jitter=PoseJitterParams(
        time_constant_s=0.0)), _vehicle_frames(0.3, seed)) for seed in seeds])
    on = np.mean([_sideways_wobble(LocalStage(SPEC, RATE_HZ), _vehicle_frames(0.3, seed))
                  for seed in seeds])
    assert off > 0.12  # 0.3 degrees at 40-110 m from the drone
    assert on < off / 1.5
    # With an exact pose the filter has nothing to take out and adds next to nothing.
    assert _sideways_wobble(LocalStage(SPEC, RATE_HZ), _vehicle_frames(0.0, 1)) < 0.001


def test_a_stabilized_camera_without_correction_is_the_camera():
    camera = NadirCamera(SPEC, POSE)
    uv = np.array([[0.0, 0.0], [3839.0, 2159.0]])
    np.testing.assert_array_equal(StabilizedCamera(camera).pixel_to_ground(uv),
                                  camera.pixel_to_ground(uv))


@pytest.mark.parametrize("field, value", [("time_constant_s", -1.0), ("point_noise_m", 0.0),
                                          ("yaw_jitter_deg", math.nan), ("min_tracks", 0),
                                          ("outlier_m", True)])
def test_bad_params_name_the_field_and_value(field, value):
    with pytest.raises(ValueError, match=f"pose jitter {field} .*{value!r}"):
        PoseJitterParams(**{field: value})
