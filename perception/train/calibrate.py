"""Calibration of a trained model on held-out frames: the GSD it is run at, and its scores.

Two choices that training does not make. The GSD: the model is trained on a range of GSDs,
and the detector scales every frame to one of them (``perception.gsd_scale``); the coarser
it is, the fewer pixels a frame costs, so the coarsest candidate whose best F1 is within
``F1_TOLERANCE`` of the best one is taken, a candidate's F1 being that of its worse held-out
set (renders are easy where real frames are not: by the mean, the renders outvoted the real
tile, docs/perception.md "A long resumed stretch"); frames up to the coarsest candidate within
``RANGE_F1_TOLERANCE`` are left at their own pixels (the coarse end of the model's
``gsd_range_m_per_px``: enlarging costs the square of the factor). The scores: a
CenterNet's peak scores are not probabilities, and the confidence that gives the best F1
need not be the detector's default 0.25; the exported scores are raised to the power that
maps the best-F1 confidence to 0.25 (monotonic, so AP and every ranking stay the same).

Scored class-agnostic at IoU 0.5 (real sets label every vehicle alike).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.detections import Detections
from perception.onnx_detector import DetectorParams, OnnxDetector
from perception.train.dataset import Sample, labels_to_xyxy, read_rgb
from perception.train.evaluate import match

CANDIDATE_GSDS_M_PER_PX = (0.08, 0.1, 0.12, 0.14, 0.16, 0.2)
F1_TOLERANCE = 0.005
# Frames up to the coarsest GSD within this of the best F1 are read at their own pixels.
RANGE_F1_TOLERANCE = 0.02
DEFAULT_CONF = 0.25  # DetectorParams' default
LOWEST_CONF = 0.02  # predictions scored below this are not considered
IOU_THRESHOLD = 0.5


@dataclass(frozen=True)
class Calibration:
    """The chosen GSD and score power, with the best F1 and its confidence at each GSD."""

    gsd_m_per_px: float
    coarsest_gsd_m_per_px: float
    score_power: float
    best_f1_by_gsd: dict[float, tuple[float, float]]  # gsd -> (worse set's F1, confidence)


def best_f1(predictions: list[Detections], truth_boxes: list[np.ndarray]
            ) -> tuple[float, float]:
    """The best F1 over confidence thresholds and the threshold that gives it."""
    scores, hits = [], []
    for found, truth in zip(predictions, truth_boxes, strict=True):
        scores.append(found.confidence)
        hits.append(match(found.xyxy, found.confidence, truth, IOU_THRESHOLD))
    score, hit = np.concatenate(scores), np.concatenate(hits)
    n_truth = sum(len(t) for t in truth_boxes)
    if score.size == 0 or n_truth == 0:
        return 0.0, DEFAULT_CONF
    order = np.argsort(-score, kind="stable")
    tp = np.cumsum(hit[order])
    f1 = 2.0 * tp / (np.arange(1, len(order) + 1) + n_truth)
    k = int(np.argmax(f1))
    return float(f1[k]), float(score[order][k])


def predict(model: Path, samples: list[Sample], gsd_m_per_px: float, threads: int
            ) -> tuple[list[Detections], list[np.ndarray]]:
    """Every prediction above ``LOWEST_CONF`` of ``model`` run at ``gsd_m_per_px`` on
    ``samples`` (each at its own GSD), and the truth boxes."""
    params = DetectorParams(conf_threshold=LOWEST_CONF, model_gsd_m_per_px=gsd_m_per_px)
    detector = OnnxDetector(model, params, threads=threads)
    predictions, truths = [], []
    for sample in samples:
        image = read_rgb(sample.path)
        predictions.append(detector.detect(image, gsd_m_per_px=sample.gsd_m_per_px))
        truths.append(labels_to_xyxy(sample.labels, image.shape[1], image.shape[0]))
    return predictions, truths


def calibrate(model: Path, sets: list[list[Sample]], threads: int,
              candidates: tuple[float, ...] = CANDIDATE_GSDS_M_PER_PX) -> Calibration:
    """Calibrate ``model`` (exported with scores to the power 1) on held-out ``sets`` (renders,
    real tiles: each candidate scored by its worse set)."""
    by_gsd = {}
    for gsd in candidates:
        per_set = [best_f1(*predict(model, samples, gsd, threads)) for samples in sets]
        # One threshold for all sets: the geometric mean of theirs.
        threshold = math.exp(float(np.mean([math.log(max(t, 1e-6)) for _, t in per_set])))
        by_gsd[gsd] = (round(min(f1 for f1, _ in per_set), 4), round(threshold, 4))
    chosen, coarsest = choose_gsd({g: f1 for g, (f1, _) in by_gsd.items()})
    threshold = by_gsd[chosen][1]
    power = math.log(DEFAULT_CONF) / math.log(min(max(threshold, 1e-3), 0.999))
    return Calibration(chosen, coarsest, round(power, 4), by_gsd)


def choose_gsd(f1_by_gsd: dict[float, float]) -> tuple[float, float]:
    """The GSD to run frames at and the coarsest read at their own pixels: the coarsest
    candidates within ``F1_TOLERANCE`` and ``RANGE_F1_TOLERANCE`` of the best F1."""
    best = max(f1_by_gsd.values())
    chosen = max(g for g, f1 in f1_by_gsd.items() if f1 >= best - F1_TOLERANCE)
    coarsest = max(g for g, f1 in f1_by_gsd.items() if f1 >= best - RANGE_F1_TOLERANCE)
    return chosen, coarsest
