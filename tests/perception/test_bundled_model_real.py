"""The bundled model on real pixels: a real drone tile it was not trained on, and noise.

The real tile is tile 6 of the CATS-Lab Madison set (``drone_vehicles_madison`` in the
workplace's shared data; training holds tiles 2 and 6 out), read in place. Floors sit a little
under what the shipped model reaches (its ``vehicles.json``, ``evaluation_real``), so a model
that regresses on real footage fails here.
"""

from __future__ import annotations

import numpy as np
import pytest
from shared_data import shared_data

from perception.detections import Detections
from perception.factory import BUNDLED_MODEL
from perception.onnx_detector import OnnxDetector
from perception.train.dataset import labels_to_xyxy, read_real_set, read_rgb
from perception.train.evaluate import FrameTruth, evaluate

REAL_SET = shared_data() / "drone_vehicles_madison"
HELD_OUT_TILE = "6"
FLOORS = {"given": (0.95, 0.95), "unknown": (0.93, 0.93)}  # recall, precision at IoU 0.5


@pytest.fixture(scope="module")
def tile():
    if not (REAL_SET / "images").is_dir():
        pytest.skip(f"the real drone frames are not at {REAL_SET} (set SKYRELAY_SHARED_DATA)")
    return read_real_set(REAL_SET, {HELD_OUT_TILE})


def scores(samples, gsd_known: bool):
    detector = OnnxDetector(BUNDLED_MODEL, threads=2)
    predictions, truths = [], []
    for sample in samples:
        image = read_rgb(sample.path)
        found = detector.detect(image, gsd_m_per_px=sample.gsd_m_per_px if gsd_known else None)
        # Real sets label every vehicle alike: scored class-agnostic.
        predictions.append(Detections(found.xyxy, found.confidence,
                                      np.zeros(len(found), np.int64)))
        xyxy = labels_to_xyxy(sample.labels, image.shape[1], image.shape[0])
        truths.append(FrameTruth(xyxy, np.zeros(len(xyxy), np.int64)))
    return evaluate(predictions, truths, iou_threshold=0.5, conf_threshold=0.25)


@pytest.mark.parametrize("gsd", ["given", "unknown"])
def test_the_real_held_out_tile_is_found_at_iou_half(tile, gsd):
    result = scores(tile, gsd == "given")
    assert result.n_truth >= 100, result.n_truth
    recall, precision = FLOORS[gsd]
    assert result.recall >= recall and result.precision >= precision, result


def test_noise_frames_give_at_most_a_tenth_of_a_box_each():
    detector = OnnxDetector(BUNDLED_MODEL, threads=2)
    rng = np.random.default_rng(7)
    frames = []
    for w, h in ((1920, 1080), (1280, 720), (3840, 2160), (640, 640)):
        frames += [rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
                   np.clip(rng.normal(128, 40, (h, w, 3)), 0, 255).astype(np.uint8),
                   np.repeat(rng.integers(0, 256, (h, w, 1), dtype=np.uint8), 3, axis=2)]
    boxes = [len(detector.detect(frame)) for frame in frames]
    assert sum(boxes) <= 0.1 * len(frames), boxes
