"""The motion detector on rendered frames of a drifting, yawing drone over moving traffic."""

from __future__ import annotations

import numpy as np
import pytest

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.road import RoadFrame
from perception.motion_detector import MotionDetector, MotionParams, pose_warp
from sim_fleet.render.frames import NadirRenderer, RenderStyle, vehicle_boxes
from sim_fleet.render.scene import generate_scene
from sim_fleet.traffic.trajectories import TrajectoryTable

SPEC = CameraSpec(3840, 2160, 84.0)
SIZE = (960, 540)  # the detector's working width: no resampling noise in the test
ROAD = RoadFrame(np.array([[-300.0, 0.0], [300.0, 0.0]]), 14.0)
FRAME_S = 0.2
N_FRAMES = 10
# (x at t = 0 m, lane offset m, speed m/s, colour); the last one is parked.
VEHICLES = ((-40.0, -5.25, 14.0, (230, 230, 230)), (-10.0, -1.75, 11.0, (40, 40, 45)),
            (35.0, 1.75, -12.0, (180, 30, 30)), (60.0, 5.25, -9.0, (40, 70, 160)),
            (5.0, -5.25, 0.0, (235, 235, 235)))


def traffic(t: float) -> TrajectoryTable:
    n = len(VEHICLES)
    x = [x0 + v * t for x0, _, v, _ in VEHICLES]
    return TrajectoryTable(
        t=np.full(n, t), vehicle_id=np.arange(n), x=x, y=[d for _, d, _, _ in VEHICLES],
        heading=[0.0 if v >= 0 else np.pi for _, _, v, _ in VEHICLES], speed=np.zeros(n),
        length=np.full(n, 4.5), width=np.full(n, 1.8), vehicle_class=np.array(["car"] * n),
        lane=np.zeros(n, np.int64), colour=np.array([c for *_, c in VEHICLES], np.uint8))


def poses() -> list[Pose]:
    """Hover drift of a few decimetres and a fraction of a degree of yaw per frame."""
    rng = np.random.default_rng(11)
    steps = np.cumsum(rng.normal(0.0, [0.4, 0.4, 0.0, 0.006], (N_FRAMES, 4)), axis=0)
    return [Pose(2.0 + dx, 1.0 + dy, 111.0, 0.5 * np.pi + yaw) for dx, dy, _, yaw in steps]


@pytest.fixture(scope="module")
def sequence():
    scene = generate_scene(ROAD, np.random.default_rng(2), trees_per_km=30.0, overhang_m=0.0)
    renderer = NadirRenderer(scene, RenderStyle(cloud_count=0), 5, cache_entries=2)
    cameras = [NadirCamera(SPEC, pose) for pose in poses()]
    frames = [renderer.render(c, traffic(k * FRAME_S), k * FRAME_S, SIZE)
              for k, c in enumerate(cameras)]
    truth = [vehicle_boxes(c, traffic(k * FRAME_S), SIZE)[0] for k, c in enumerate(cameras)]
    return frames, truth, cameras


def run(detector: MotionDetector, frames, cameras=None):
    out = []
    for k, image in enumerate(frames):
        warp = None
        if cameras is not None and k > 0:
            scale = np.diag([SIZE[0] / SPEC.width_px, SIZE[1] / SPEC.height_px])
            full = pose_warp(cameras[k - 1], cameras[k])
            # pose_warp is in camera pixels; the frames are rendered at SIZE.
            warp = np.column_stack([scale @ full[:, :2] @ np.linalg.inv(scale),
                                    scale @ full[:, 2]])
        out.append(detector.detect(image, warp))
    return out


def score(detections, truth, start: int = 3) -> tuple[float, float, bool]:
    """Recall of the moving vehicles (a detection centre within 3 m, 14 px, of theirs),
    false positives per frame, and whether the parked one was ever detected."""
    hits = moving = false = 0
    parked_seen = False
    for det, boxes in zip(detections[start:], truth[start:], strict=True):
        centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
        dist = np.hypot(*(det.centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
        near = dist < 14.0
        hits += int(near[:, :-1].any(axis=0).sum())
        moving += len(centres) - 1
        false += int((~near.any(axis=1)).sum())
        parked_seen |= bool(near[:, -1].any())
    return hits / moving, false / (len(truth) - start), parked_seen


@pytest.mark.parametrize("registration", ["features", "ecc"])
def test_moving_vehicles_are_found_under_a_drifting_camera(sequence, registration):
    frames, truth, _ = sequence
    detections = run(MotionDetector(MotionParams(registration=registration)), frames)
    recall, false_per_frame, parked = score(detections, truth)
    assert recall >= 0.9, recall
    assert false_per_frame <= 1.0, false_per_frame
    # ECC leaves a fraction of a pixel of misalignment: the parked car's edges sometimes show.
    assert registration == "ecc" or not parked


def test_the_telemetry_pose_registers_as_well(sequence):
    frames, truth, cameras = sequence
    detections = run(MotionDetector(MotionParams(registration="none")), frames, cameras)
    recall, false_per_frame, parked = score(detections, truth)
    assert recall >= 0.9 and false_per_frame <= 1.0 and not parked, (recall, false_per_frame)


def test_without_registration_the_drift_makes_false_detections(sequence):
    frames, truth, _ = sequence
    detections = run(MotionDetector(MotionParams(registration="none")), frames)
    _, false_per_frame, _ = score(detections, truth)
    assert false_per_frame > 3.0, false_per_frame


def test_the_first_frames_only_learn_and_params_name_bad_values(sequence):
    frames, _, _ = sequence
    detector = MotionDetector(MotionParams(warmup_frames=3))
    assert [len(detector.detect(f)) for f in frames[:2]] == [0, 0]
    with pytest.raises(ValueError, match="registration"):
        MotionParams(registration="magic")
    with pytest.raises(ValueError, match="learning_rate"):
        MotionParams(learning_rate=0.0)
