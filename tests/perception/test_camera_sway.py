"""The camera sway taken out of ByteTrack's predictions (``perception.camera_sway``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from track_frames import box, dets, run

from perception.camera_sway import CameraSway
from perception.drone_tracker import drone_video_tracker

CENTRE = (1920.0, 1080.0)
SIZE = (3840.0, 2160.0)


def swaying_frames(seed: int = 0, frames: int = 60):
    """Six cars seen from 250 m (38 x 16 px, 11 px a frame at 10 Hz), 1 000-1 700 px from
    the centre of a 4K frame that turns by a random walk of 0.2 degrees a frame (a hovering
    drone's yaw), each box jittered by 1.5 px."""
    rng = np.random.default_rng(seed)
    start = np.array([[300.0, 300.0], [300.0, 1900.0], [3000.0, 250.0], [2900.0, 1850.0],
                      [400.0, 1080.0], [3300.0, 1000.0]])
    theta, out = 0.0, []
    for k in range(frames):
        theta += math.radians(0.2) * rng.standard_normal()
        c, s = math.cos(theta), math.sin(theta)
        rel = start + np.array([11.0 * k, 0.0]) - CENTRE
        seen = np.column_stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]])
        seen += np.array(CENTRE) + 1.5 * rng.standard_normal(seen.shape)
        out.append(dets([box(x, y, 38.0, 16.0) for x, y in seen]))
    return out


def track_count(tracker) -> int:
    return len({int(i) for o in run(tracker, swaying_frames()) for i in o.track_id})


def test_small_cars_in_a_swaying_frame_keep_one_track_each():
    assert track_count(drone_video_tracker(10.0, image_size=SIZE)) == 6
    # Predicted in pixels alone, a box turned half its height off misses its detection.
    assert track_count(drone_video_tracker(10.0)) > 12


def test_the_rotation_of_a_frame_is_fit_from_the_boxes_nearest_the_predictions():
    sway = CameraSway(CENTRE)
    predicted = np.array([box(x, y, 38.0, 16.0) for x, y in
                          [(300.0, 300.0), (3500.0, 1900.0), (400.0, 1800.0), (3400.0, 200.0)]])
    theta = math.radians(0.25)
    mean = np.zeros((4, 8))
    mean[:, 0] = (predicted[:, 0] + predicted[:, 2]) / 2
    mean[:, 1] = (predicted[:, 1] + predicted[:, 3]) / 2
    turned = sway.turn(mean, theta)
    detected = np.array([box(x, y, 38.0, 16.0) for x, y in turned[:, :2]])
    # The prior of a frame's sway shrinks the fit a little; four far boxes say almost all.
    assert sway.rotation(predicted, detected) == pytest.approx(theta, rel=0.05)
    assert sway.rotation(predicted, detected[:0]) == 0.0
    # A detection further than the gate is no pair: nothing to turn by.
    assert sway.rotation(predicted[:1], detected[:1] + 200.0) == 0.0


def test_a_bad_sway_parameter_is_named():
    with pytest.raises(ValueError, match="sway_deg"):
        CameraSway(CENTRE, sway_deg=0.0)
