"""Frames mode: rendered frames through the bundled detector give the noise model's shape."""

from __future__ import annotations

import numpy as np
import pytest

from handover.camera import CameraSpec
from perception.detections import Detections
from perception.factory import make_detector
from sim_fleet.render.frame_detections import (
    camera_gsds,
    detect_frames,
    frame_regions,
    rendered_detections,
    video_detections,
)
from sim_fleet.drones.recording import drone_frames
from sim_fleet.render.video import write_mp4
from sim_fleet.world import WorldConfig, build_world

RENDER = (960, 540)


@pytest.fixture(scope="module")
def world():
    return build_world(WorldConfig(scenario="overtaking", duration_s=3.0, seed=2))


def test_boxes_are_scaled_to_camera_pixels_and_numbered_from_one():
    seen_gsds = []

    def detect(image, gsd_m_per_px, regions):
        assert regions is None
        seen_gsds.append(gsd_m_per_px)
        h, w = image.shape[:2]
        return Detections(np.array([[0.0, 0.0, w / 4, h / 4]]), np.array([0.8]),
                          np.array([int(image[0, 0, 0])]))

    frames = [np.full((540, 960, 3), k, np.uint8) for k in (2, 7)]
    table = detect_frames(frames, detect, CameraSpec(3840, 2160, 84.0), [0.05, 0.06],
                          [None, None])
    assert table.frame.tolist() == [1, 2]
    assert table.w.tolist() == [960.0, 960.0] and table.h.tolist() == [540.0, 540.0]
    assert table.class_id.tolist() == [2.0, 7.0] and table.conf.tolist() == [0.8, 0.8]
    # A quarter-resolution frame: each of its pixels covers 4 camera pixels of ground.
    np.testing.assert_allclose(seen_gsds, [0.2, 0.24])
    with pytest.raises(ValueError, match="aspect ratios differ"):
        detect_frames([np.zeros((100, 100, 3), np.uint8)], detect, CameraSpec(3840, 2160, 84.0),
                      [0.05], [None])
    with pytest.raises(ValueError, match="frame 2 has no GSD"):
        detect_frames(frames, detect, CameraSpec(3840, 2160, 84.0), [0.05], [None])


def _recall(world, agent, table) -> float:
    gt = world.outputs[agent].gt
    found = total = 0
    for frame in np.unique(gt.frame):
        truth = gt.select((gt.frame == frame) & (gt.visibility >= 0.5))
        boxes = table.select(table.frame == frame)
        total += len(truth)
        for x, y, w, h in truth.xywh():
            cx, cy = boxes.x + boxes.w / 2, boxes.y + boxes.h / 2
            found += bool(np.any((np.abs(cx - x - w / 2) < w / 2) & (np.abs(cy - y - h / 2) < h / 2)
                                 & (boxes.w > 0.5 * w) & (boxes.w < 2 * w)))
    return found / total


def test_the_bundled_model_finds_the_rendered_vehicles_in_camera_pixels(world):
    detector = make_detector("bundled", input_size_px=max(RENDER))
    table = rendered_detections(world, "uav2", detector.detect, RENDER)
    assert set(np.unique(table.frame)) <= set(range(1, len(world.frame_times) + 1))
    assert _recall(world, "uav2", table) >= 0.9


def test_a_video_file_gives_the_detections_of_its_frames_on_its_roads(world, tmp_path):
    detector = make_detector("bundled;view=roads", input_size_px=max(RENDER))
    path = tmp_path / "uav2.mp4"
    count = write_mp4(drone_frames(world, "uav2", RENDER), path, 10.0)
    regions = frame_regions(world, "uav2", RENDER, roads_only=True)
    assert all(r is not None and len(r) == 1 for r in regions)  # one band: the corridor
    table = video_detections(path, detector.detect, world.outputs["uav2"].camera,
                             camera_gsds(world, "uav2"), regions)
    assert count == len(world.frame_times) and table.frame.max() <= count
    assert _recall(world, "uav2", table) >= 0.9
    with pytest.raises(OSError, match="cannot open video"):
        video_detections(tmp_path / "none.mp4", detector.detect, world.outputs["uav2"].camera,
                         [], [])
