"""Detector speed and quality: ms per frame of the bundled model at 640 and 1280 px, tiled 4K
and at its own GSD, the detector's share of the agent's per-frame time (detector + ByteTrack
+ kinematics), and, with ``--real DIR`` (real labelled frames, ``images/<tile>_<frame>.jpg``),
recall, precision and ms per frame on real tiles for the bundled model and ``--user-model``
(a YOLO export) at the same threads.

Frames are rendered by ``sim_fleet.render.training_set`` (a 4K camera at the sim's altitudes) at the
size each case runs on; ByteTrack and kinematics get the bundled model's own detections of a
4K frame, moved along a constant velocity per frame (tracking cost depends on the count of
boxes, not on where they come from; the busiest frame's are used). Run from the repository
root:

    .venv/bin/python -m bench.detector [--threads 2] [--repeats 5] [--real DIR --tiles 2,6]
        [--user-model yolo11n.onnx] [--compare-model OLD.onnx]

``--compare-model`` times another model of skyrelay's layout (an earlier bundled one) in each
speed case beside the bundled one, the two alternating repeat by repeat, and scores it on the
real tiles too: figures of one process, under the same load.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from perception.bytetrack import ByteTrack, ByteTrackParams
from perception.detections import Detections
from perception.factory import BUNDLED_MODEL
from perception.kinematics import KinematicsEstimator, box_ground_points
from perception.onnx_detector import DetectorParams, OnnxDetector
from perception.gsd_scale import TileGrid
from sim_fleet.render.training_set import TrainingSetConfig, sample_frame

SEED = 4242  # not a training seed
CAMERA = CameraSpec(3840, 2160, 84.0)
FRAME_S = 0.1


def time_detector(detector: OnnxDetector, frames: list[np.ndarray], repeats: int,
                  gsds: list[float | None] | None = None) -> tuple[float, int]:
    """Best-of-``repeats`` mean ms per frame, and detections on the last frame."""
    gsds = gsds or [None] * len(frames)
    detector.detect(frames[0], gsd_m_per_px=gsds[0])  # warm-up: allocations, thread pools
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for frame, gsd in zip(frames, gsds, strict=True):
            detections = detector.detect(frame, gsd_m_per_px=gsd)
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


def real_scores(model: Path, samples, threads: int, use_gsd: bool) -> str:
    """Recall and precision at IoU 0.5 and conf 0.25, and ms per frame, on real ``samples``
    (class-agnostic: real sets label every vehicle alike)."""
    from perception.train.dataset import labels_to_xyxy, read_rgb
    from perception.train.evaluate import FrameTruth, evaluate

    detector = OnnxDetector(model, threads=threads)
    predictions, truths, seconds = [], [], 0.0
    for sample in samples:
        image = read_rgb(sample.path)
        start = time.perf_counter()
        found = detector.detect(image, gsd_m_per_px=sample.gsd_m_per_px if use_gsd else None)
        seconds += time.perf_counter() - start
        predictions.append(Detections(found.xyxy, found.confidence,
                                      np.zeros(len(found), np.int64)))
        xyxy = labels_to_xyxy(sample.labels, image.shape[1], image.shape[0])
        truths.append(FrameTruth(xyxy, np.zeros(len(xyxy), np.int64)))
    scores = evaluate(predictions, truths, 0.5, 0.25)
    return (f"recall {scores.recall:.3f}  precision {scores.precision:.3f}  AP50 "
            f"{scores.ap50:.3f}  {1e3 * seconds / len(samples):.1f} ms/frame")


def main(threads: int, repeats: int, n_frames: int, real: Path | None, tiles: set[str],
         user_model: Path | None, compare_model: Path | None = None) -> None:
    config = TrainingSetConfig(altitude_m=(100.0, 120.0))
    rngs = [np.random.default_rng([SEED, i]) for i in range(n_frames)]
    hd_rendered = [sample_frame(np.random.default_rng([SEED, i]), config, (1280, 720))
                   for i in range(n_frames)]
    hd, hd_gsds = [f[0] for f in hd_rendered], [f[2] for f in hd_rendered]
    uhd = [sample_frame(rng, config, (3840, 2160))[0] for rng in rngs]
    fixed = DetectorParams(auto_gsd=False)  # the input size the case names, whatever is seen
    cases = [("1280x720 frame at 640 px", DetectorParams(input_size_px=640, auto_gsd=False),
              hd, None),
             ("1280x720 frame at 1280 px", fixed, hd, None),
             ("1280x720 frame at the model's GSD", DetectorParams(), hd, hd_gsds),
             ("3840x2160 frame at 1280 px", fixed, uhd, None),
             ("3840x2160 frame, 2x2 tiles at 1280 px",
              DetectorParams(tiles=TileGrid(2, 2), auto_gsd=False), uhd, None)]
    print(f"bundled model {BUNDLED_MODEL.name}, {threads} ONNX Runtime threads, "
          f"best of {repeats} over {n_frames} frames")
    figures = {}
    for name, params, frames, gsds in cases:
        detector = OnnxDetector(BUNDLED_MODEL, params, threads=threads)
        if compare_model is None:
            ms, count = time_detector(detector, frames, repeats, gsds)
        else:
            other = OnnxDetector(compare_model, params, threads=threads)
            ms, other_ms = float("inf"), float("inf")
            for _ in range(repeats):  # alternating, so load from elsewhere falls on both
                one, count = time_detector(detector, frames, 1, gsds)
                ms = min(ms, one)
                other_ms = min(other_ms, time_detector(other, frames, 1, gsds)[0])
        figures[name] = ms
        print(f"  {name:40s} {ms:7.1f} ms/frame  ({count} vehicles on the last frame, "
              f"providers {','.join(detector.providers)})")
        if compare_model is not None:
            print(f"    compare model {str(compare_model):25s} {other_ms:7.1f} ms/frame")
    detector = OnnxDetector(BUNDLED_MODEL, fixed, threads=threads)
    detections = max((detector.detect(frame) for frame in uhd), key=len)  # the busiest frame
    track_ms = time_tracking(detections, 300)
    print(f"  ByteTrack + kinematics, {len(detections)} vehicles: {track_ms:.2f} ms/frame")
    for name in ("3840x2160 frame at 1280 px", "3840x2160 frame, 2x2 tiles at 1280 px"):
        ms = figures[name]
        print(f"  detector share of the per-frame agent time, {name}: "
              f"{100 * ms / (ms + track_ms):.1f} %")
    if real is None:
        print("real frames: skipped (no --real DIR)")
        return
    from perception.train.dataset import read_real_set

    samples = read_real_set(real, tiles)
    print(f"real frames: {real.name} tiles {sorted(tiles)}, {len(samples)} frames, GSD "
          f"{samples[0].gsd_m_per_px:.3f} m/px (from the boxes)")
    models = [("bundled", BUNDLED_MODEL)] + ([("user", user_model)] if user_model else []) \
        + ([("compare", compare_model)] if compare_model else [])
    for name, model in models:
        for use_gsd in (True, False):
            how = "GSD given" if use_gsd else "GSD unknown"
            print(f"  {name:8s} {how:12s} {real_scores(model, samples, threads, use_gsd)}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="ONNX Runtime intra-op threads")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=4, help="rendered frames per case")
    parser.add_argument("--real", type=Path, help="real labelled frames (YOLO, by tile)")
    parser.add_argument("--tiles", default="2,6", help="tiles of --real to score")
    parser.add_argument("--user-model", type=Path, help="a YOLO ONNX export to score beside")
    parser.add_argument("--compare-model", type=Path,
                        help="a model of skyrelay's layout to time and score beside")
    args = parser.parse_args()
    main(args.threads, args.repeats, args.frames, args.real,
         {t.strip() for t in args.tiles.split(",")}, args.user_model, args.compare_model)
