"""A frame's camera sway, taken out of the tracker's predictions before it associates.

A hovering drone yaws by a fraction of a degree from one frame to the next, and its image
turns about its centre with it: 0.2 degrees move a box 1 900 px from the centre of a 4K
frame by 6-7 px, at any altitude. ByteTrack predicts each box at constant velocity in pixels
and matches it to the detections by overlap; a car 100 px long barely notices, but from
250 m a car is about 40 x 16 px, and a box moved by half its height misses its detection:
its track breaks every few frames (the arterial's west view, 58 tracks for one car in
50 s). The telemetry's yaw cannot take the sway out, as its noise is as large as the sway
(``compass_jitter_deg``); the frame itself can: the rotation that turns the predicted
boxes onto the detections nearest them.

``CameraSway.rotation`` fits that rotation about the image centre (a MAP fit with a prior of
the sway's size, so a frame of few or central tracks turns little), on the tracks matched on
the frame before and the detections nearest them, both ways; pairs left further than
``outlier_px`` off after a first fit (a queue's next car, a swap) are dropped. ``ByteTrack``
then turns every track's predicted box by it (``ByteTrack.sway``). A shift is not fitted: a
queue braking together would read as one, and the drone's own drift moves its image about a
pixel a frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class CameraSway:
    """``centre``: the image centre (px). ``sway_deg``: the prior, a frame's rotation against
    the frame before. ``point_noise_px``: a predicted centre's error without sway (detector,
    accelerations). ``gate``: a detection further than this many times the predicted box's
    short side (but at least ``min_gate_px``) from a prediction is not its pair.
    ``outlier_px``: a pair further than this off after the first fit takes no part in the
    second."""

    centre: tuple[float, float]
    sway_deg: float = 0.2
    point_noise_px: float = 2.0
    gate: float = 1.0
    min_gate_px: float = 12.0
    outlier_px: float = 5.0

    def __post_init__(self) -> None:
        for name in ("sway_deg", "point_noise_px", "gate", "min_gate_px", "outlier_px"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"camera sway {name} must be positive and finite, got "
                                 f"{value!r}")

    def rotation(self, predicted: np.ndarray, detected: np.ndarray) -> float:
        """The frame's rotation (rad, counter-clockwise in pixel axes) that turns the
        ``predicted`` boxes ``(T, 4)`` xyxy onto the ``detected`` ones ``(D, 4)``."""
        if len(predicted) == 0 or len(detected) == 0:
            return 0.0
        p, d = _centres(predicted), _centres(detected)
        short_side = np.minimum(predicted[:, 2] - predicted[:, 0],
                                predicted[:, 3] - predicted[:, 1])
        gap, nearest = cKDTree(d).query(p)  # each prediction's nearest detection ...
        back = cKDTree(p).query(d)[1]  # ... and each detection's nearest prediction
        paired = (back[nearest] == np.arange(len(p))) & (
            gap < np.maximum(self.gate * short_side, self.min_gate_px))
        if not paired.any():
            return 0.0
        arm = p[paired] - self.centre  # from the centre to each prediction
        shift = d[nearest[paired]] - p[paired]
        theta = self._fit(arm, shift)
        off = np.hypot(*(shift - theta * np.column_stack([-arm[:, 1], arm[:, 0]])).T)
        kept = off < self.outlier_px
        return self._fit(arm[kept], shift[kept]) if kept.any() else 0.0

    def _fit(self, arm: np.ndarray, shift: np.ndarray) -> float:
        """Least squares of ``shift ~ theta * perp(arm)`` with a normal prior on theta."""
        prior = (self.point_noise_px / math.radians(self.sway_deg)) ** 2
        turned = arm[:, 0] * shift[:, 1] - arm[:, 1] * shift[:, 0]
        return float(turned.sum() / ((arm ** 2).sum() + prior))

    def turn(self, mean: np.ndarray, theta: float) -> np.ndarray:
        """Kalman means ``(N, 8)`` (``cx, cy, a, h`` and their velocities) turned by
        ``theta`` about the centre: the box centres and their velocities."""
        if theta == 0.0 or len(mean) == 0:
            return mean
        cos, sin = math.cos(theta), math.sin(theta)
        out = mean.copy()
        cx, cy = mean[:, 0] - self.centre[0], mean[:, 1] - self.centre[1]
        out[:, 0] = self.centre[0] + cos * cx - sin * cy
        out[:, 1] = self.centre[1] + sin * cx + cos * cy
        out[:, 4] = cos * mean[:, 4] - sin * mean[:, 5]
        out[:, 5] = sin * mean[:, 4] + cos * mean[:, 5]
        return out


def _centres(xyxy: np.ndarray) -> np.ndarray:
    return np.column_stack([(xyxy[:, 0] + xyxy[:, 2]) / 2.0, (xyxy[:, 1] + xyxy[:, 3]) / 2.0])
