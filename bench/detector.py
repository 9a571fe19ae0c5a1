"""Detector speed: ms per frame of the bundled model at 640 and 1280 px and tiled 4K, and the
detector's share of the agent's per-frame time (detector + ByteTrack + kinematics).

Frames are rendered by ``sim_fleet.training_set`` (a 4K camera at the sim's altitudes) at the
size each case runs on; ByteTrack and kinematics get the bundled model's own detections of a
4K frame, moved along a constant velocity per frame (tracking cost depends on the count of
boxes, not on where they come from; the busiest frame's are used). Run from the repository
root:

    .venv/bin/python -m bench.detector [--threads 2] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.detections import Detections
from perception.factory import BUNDLED_MODEL
from perception.kinematics import KinematicsEstimator, box_ground_points
from perception.onnx_detector import DetectorParams, OnnxDetector, TileGrid
from sim_fleet.training_set import TrainingSetConfig, sample_frame

SEED = 4242  # not a training seed
CAMERA = CameraSpec(3840, 2160, 84.0)
FRAME_S = 0.1


def time_detector(detector: OnnxDetector, frames: list[np.ndarray], repeats: int
                  ) -> tuple[float, int]:
    """Best-of-``repeats`` mean ms per frame, and detections on the last frame."""
    detector.detect(frames[0])  # warm-up: allocations, thread pools
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in frames:
            detections = detector.detect(frame)
        best = min(best, (time.perf_counter() - start) / len(frames))
    return 1e3 * best, len(detections)


def time_tracking(detections: Detections, n_frames: int) -> float:
    """ms per frame of ByteTrack + ground mapping + kinematics on ``detections`` drifting."""
    camera = NadirCamera(CAMERA, Pose(0.0, 0.0, 111.0, 0.0))
    rng = np.random.default_rng(SEED)
    velocity = rng.normal(0.0, 4.0, (len(detections), 2))
    tracker, kinematics = ByteTrack(ByteTrackParams()), KinematicsEstimator()
    start = time.perf_counter()
    for k in range(n_frames):
        shift = np.tile(velocity * k, 2)
        frame = Detections(np.clip(detections.xyxy + shift, 0, [3840, 2160] * 2),
                           detections.confidence, detections.class_id)
        tracks = tracker.update(frame)
        kinematics.update((k + 1) * FRAME_S, tracks.track_id,
                          box_ground_points(tracks.xyxy, camera))
    return 1e3 * (time.perf_counter() - start) / n_frames


def main(threads: int, repeats: int, n_frames: int) -> None:
    config = TrainingSetConfig(altitude_m=(100.0, 120.0))
    rngs = [np.random.default_rng([SEED, i]) for i in range(n_frames)]
    hd = [sample_frame(np.random.default_rng([SEED, i]), config, (1280, 720))[0]
          for i in range(n_frames)]
    uhd = [sample_frame(rng, config, (3840, 2160))[0] for rng in rngs]
    cases = [("1280x720 frame at 640 px", DetectorParams(input_size_px=640), hd),
             ("1280x720 frame at 1280 px", DetectorParams(), hd),
             ("3840x2160 frame at 1280 px", DetectorParams(), uhd),
             ("3840x2160 frame, 2x2 tiles at 1280 px", DetectorParams(tiles=TileGrid(2, 2)),
              uhd)]
    print(f"bundled model {BUNDLED_MODEL.name}, {threads} ONNX Runtime threads, "
          f"best of {repeats} over {n_frames} frames")
    figures = {}
    for name, params, frames in cases:
        detector = OnnxDetector(BUNDLED_MODEL, params, threads=threads)
        ms, count = time_detector(detector, frames, repeats)
        figures[name] = ms
        print(f"  {name:40s} {ms:7.1f} ms/frame  ({count} vehicles on the last frame, "
              f"providers {','.join(detector.providers)})")
    detector = OnnxDetector(BUNDLED_MODEL, threads=threads)
    detections = max((detector.detect(frame) for frame in uhd), key=len)  # the busiest frame
    track_ms = time_tracking(detections, 300)
    print(f"  ByteTrack + kinematics, {len(detections)} vehicles: {track_ms:.2f} ms/frame")
    for name in ("3840x2160 frame at 1280 px", "3840x2160 frame, 2x2 tiles at 1280 px"):
        ms = figures[name]
        print(f"  detector share of the per-frame agent time, {name}: "
              f"{100 * ms / (ms + track_ms):.1f} %")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="ONNX Runtime intra-op threads")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=4, help="rendered frames per case")
    args = parser.parse_args()
    main(args.threads, args.repeats, args.frames)
