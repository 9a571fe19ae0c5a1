"""Boxes and detection frames for the ByteTrack tests."""

from __future__ import annotations

import numpy as np

from perception.detections import Detections


def box(cx, cy, w=40.0, h=80.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(boxes, scores=None, classes=None):
    if not boxes:
        return Detections.empty()
    scores = [0.9] * len(boxes) if scores is None else scores
    classes = [0] * len(boxes) if classes is None else classes
    return Detections(np.array(boxes, dtype=float), np.array(scores), np.array(classes))


def run(tracker, frames):
    return [tracker.update(f) for f in frames]
