"""The YOLO training set: images, label files that parse, a manifest that counts them."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from sim_fleet.render.training_set import (
    CLASS_NAMES, TrainingSetConfig, sample_frame, write_training_set)

SIZE = (320, 180)


def read_labels(path) -> np.ndarray:
    rows = [line.split() for line in path.read_text().splitlines()]
    assert all(len(row) == 5 for row in rows), path
    return np.array(rows, dtype=float).reshape(-1, 5)


def test_writes_images_labels_and_a_manifest(tmp_path):
    manifest = write_training_set(tmp_path, 4, seed=5, image_size=SIZE, val_fraction=0.25)
    images = {split: sorted((tmp_path / "images" / split).glob("*.jpg"))
              for split in ("train", "val")}
    assert len(images["train"]) == 3 and len(images["val"]) == 1
    total = dict.fromkeys(CLASS_NAMES, 0)
    for split, paths in images.items():
        for path in paths:
            img = cv2.imread(str(path))
            assert img is not None and img.shape == (SIZE[1], SIZE[0], 3)
            labels = read_labels(tmp_path / "labels" / split / f"{path.stem}.txt")
            assert np.all(labels[:, 0] == labels[:, 0].round())
            assert np.all((labels[:, 0] >= 0) & (labels[:, 0] < len(CLASS_NAMES)))
            assert np.all((labels[:, 1:] >= 0.0) & (labels[:, 1:] <= 1.0))
            assert np.all(labels[:, 3:] > 0.0)
            for c in labels[:, 0].astype(int):
                total[CLASS_NAMES[c]] += 1
    assert sum(total.values()) > 0
    written = json.loads((tmp_path / "dataset.json").read_text())
    assert written == manifest and written["names"] == list(CLASS_NAMES)
    counted = {name: sum(written["counts"][s]["boxes"][name] for s in ("train", "val"))
               for name in CLASS_NAMES}
    assert counted == total


def test_frames_depend_only_on_seed_and_index():
    config = TrainingSetConfig()
    a_img, a_labels, _ = sample_frame(np.random.default_rng([7, 2]), config, SIZE)
    b_img, b_labels, _ = sample_frame(np.random.default_rng([7, 2]), config, SIZE)
    assert np.array_equal(a_img, b_img) and np.array_equal(a_labels, b_labels)
    c_img, _, _ = sample_frame(np.random.default_rng([7, 3]), config, SIZE)
    assert not np.array_equal(a_img, c_img)


def test_a_vehicle_clipped_to_one_pixel_at_the_frame_edge_renders():
    # This frame once crashed OpenCV: a 1x1 patch next to a scalar is read as a scalar.
    image, _, _ = sample_frame(np.random.default_rng([0, 1186]),
                            TrainingSetConfig(altitude_m=(50.0, 150.0)), (1280, 720))
    assert image.shape == (720, 1280, 3) and image.dtype == np.uint8


def test_hidden_vehicles_are_not_labelled():
    # Dense trees over the lanes: a strict rule drops boxes that a lax one keeps.
    base = TrainingSetConfig(trees_per_km=(400.0, 400.0), mean_gap_m=(3.0, 3.0))
    strict = sample_frame(np.random.default_rng(1), base, SIZE)[1]
    lax = sample_frame(np.random.default_rng(1),
                       TrainingSetConfig(trees_per_km=(400.0, 400.0), mean_gap_m=(3.0, 3.0),
                                         min_visible_fraction=0.0), SIZE)[1]
    assert len(lax) > len(strict) > 0


def test_config_names_a_bad_value():
    with pytest.raises(ValueError, match="min_visible_fraction"):
        TrainingSetConfig(min_visible_fraction=1.5)
    with pytest.raises(ValueError, match="class_mix"):
        TrainingSetConfig(class_mix=(("plane", 1.0),))
