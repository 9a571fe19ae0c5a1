"""The bundled model finds the vehicles of frames rendered with a seed it was not trained on,
each frame at its GSD (as frames mode and the agents run it)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perception.factory import BUNDLED_MODEL
from perception.onnx_detector import OnnxDetector
from perception.train.evaluate import FrameTruth, evaluate
from perception.class_map import VEHICLE_CLASS_IDS
from sim_fleet.render.training_set import CLASS_NAMES, TrainingSetConfig, sample_frame

TEST_SEED = 90210  # training used seed 0 (see perception/model/vehicles.json)
N_FRAMES = 10
SIZE = (1280, 720)  # a 4K camera at the size the detector letterboxes 4K frames to


@pytest.fixture(scope="module")
def scored():
    detector = OnnxDetector(BUNDLED_MODEL, threads=2)
    coco = np.array([VEHICLE_CLASS_IDS[name] for name in CLASS_NAMES])
    predictions, truths = [], []
    for i in range(N_FRAMES):
        # The sim's altitudes (default 80..150 m; the sim flies at ~111 m).
        image, labels, gsd = sample_frame(np.random.default_rng([TEST_SEED, i]),
                                          TrainingSetConfig(), SIZE)
        w, h = SIZE
        xyxy = np.column_stack([(labels[:, 1] - labels[:, 3] / 2) * w,
                                (labels[:, 2] - labels[:, 4] / 2) * h,
                                (labels[:, 1] + labels[:, 3] / 2) * w,
                                (labels[:, 2] + labels[:, 4] / 2) * h]).reshape(-1, 4)
        predictions.append(detector.detect(image, gsd_m_per_px=gsd))
        truths.append(FrameTruth(xyxy, coco[labels[:, 0].astype(int)]))
    return evaluate(predictions, truths, iou_threshold=0.5, conf_threshold=0.25)


def test_finds_95_percent_of_the_vehicles_at_iou_half(scored):
    assert scored.n_truth >= 100, scored.n_truth  # enough vehicles for the share to mean much
    assert scored.recall >= 0.95, scored
    assert scored.precision >= 0.9, scored


# Class-wise AP50 floors (COCO ids: 2 car and van, 5 bus, 7 truck), a little below what the
# bundled model reaches on these renders (0.996, 0.931, 0.897). Its real crops teach where
# a vehicle is, never its class (the real set labels every vehicle alike), so buses and
# trucks come from the renders alone; before that the model read them at 0.64 and 0.41.
CLASS_AP50_FLOORS = {2: 0.95, 5: 0.85, 7: 0.8}


def test_classes_come_out_right_often_enough(scored):
    ap = scored.per_class_ap50
    assert all(ap[c] >= floor for c, floor in CLASS_AP50_FLOORS.items()), ap


def test_model_is_small_and_its_facts_are_written_down():
    assert BUNDLED_MODEL.stat().st_size < 4e6
    facts = json.loads(BUNDLED_MODEL.with_suffix(".json").read_text())
    assert facts["class_names"] == list(CLASS_NAMES)
    assert facts["evaluation"]["recall"] >= 0.9  # held-out renders, 35-150 m
    assert facts["evaluation_real"]["recall"] >= 0.95  # the real test tile
    assert facts["evaluation_real"]["precision"] >= 0.95
    detector = OnnxDetector(BUNDLED_MODEL)
    assert detector.class_names == CLASS_NAMES and detector.input_hw is None
