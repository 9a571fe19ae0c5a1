"""One frame's detections, one column per field.

Boxes are pixels ``(x1, y1, x2, y2)`` with ``x2 >= x1`` and ``y2 >= y1``; confidences are in
``[0, 1]``; class ids are integers (the detector's label space). The columns are copied and
made read-only on construction, so a ``Detections`` never changes after it is checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


def _readonly(values: ArrayLike, dtype: type) -> np.ndarray:
    array = np.array(values, dtype=dtype)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Detections:
    """``xyxy (N, 4) float64``, ``confidence (N,) float64``, ``class_id (N,) int64``."""

    xyxy: np.ndarray
    confidence: np.ndarray
    class_id: np.ndarray

    def __post_init__(self) -> None:
        xyxy = _readonly(self.xyxy, np.float64)
        if xyxy.size == 0:
            xyxy = xyxy.reshape(0, 4)
        confidence = _readonly(self.confidence, np.float64)
        class_id = np.asarray(self.class_id)
        if class_id.size and not np.issubdtype(class_id.dtype, np.integer):
            raise ValueError(f"detections class_id must be integers, got dtype {class_id.dtype}")
        class_id = _readonly(class_id, np.int64)
        object.__setattr__(self, "xyxy", xyxy)
        object.__setattr__(self, "confidence", confidence)
        object.__setattr__(self, "class_id", class_id)
        self._check()

    def _check(self) -> None:
        xyxy, confidence, class_id = self.xyxy, self.confidence, self.class_id
        if xyxy.ndim != 2 or xyxy.shape[1] != 4:
            raise ValueError(f"detections xyxy must have shape (N, 4), got {xyxy.shape}")
        n = xyxy.shape[0]
        if confidence.shape != (n,):
            raise ValueError(
                f"detections confidence must have shape ({n},), got {confidence.shape}"
            )
        if class_id.shape != (n,):
            raise ValueError(f"detections class_id must have shape ({n},), got {class_id.shape}")
        bad = ~np.isfinite(xyxy).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"detection {i} has a non-finite box {xyxy[i].tolist()}")
        bad = (xyxy[:, 2] < xyxy[:, 0]) | (xyxy[:, 3] < xyxy[:, 1])
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"detection {i} box {xyxy[i].tolist()} has x2 < x1 or y2 < y1")
        bad = ~((confidence >= 0.0) & (confidence <= 1.0))  # also catches NaN
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"detection {i} confidence must be in [0, 1], got {float(confidence[i])!r}"
            )

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.empty((0, 4)), np.empty(0), np.empty(0, dtype=np.int64))

    @classmethod
    def from_xywh(
        cls, xywh: ArrayLike, confidence: ArrayLike, class_id: ArrayLike | None = None
    ) -> Detections:
        """Build from top-left corner and size ``(x, y, w, h)`` rows (MOTChallenge, COCO)."""
        boxes = np.array(xywh, dtype=np.float64).reshape(-1, 4)
        boxes[:, 2:] += boxes[:, :2]
        if class_id is None:
            class_id = np.zeros(len(boxes), dtype=np.int64)
        return cls(boxes, confidence, class_id)

    def __len__(self) -> int:
        return self.xyxy.shape[0]

    def __getitem__(self, index: ArrayLike | slice) -> Detections:
        """Select rows by boolean mask, integer index array or slice."""
        if isinstance(index, slice):
            return Detections(self.xyxy[index], self.confidence[index], self.class_id[index])
        index = np.asarray(index)
        if index.ndim == 0 and np.issubdtype(index.dtype, np.integer):
            index = index.reshape(1)
        if index.dtype == np.bool_:
            if index.shape != (len(self),):
                raise IndexError(f"mask must have shape ({len(self)},), got {index.shape}")
        elif index.size == 0:
            index = index.astype(np.int64)
        elif not np.issubdtype(index.dtype, np.integer) or index.ndim != 1:
            raise IndexError(f"index must be a 1-D bool mask or int array, got {index.dtype}")
        return Detections(self.xyxy[index], self.confidence[index], self.class_id[index])

    def scaled(self, factor: float) -> Detections:
        """The same detections with boxes in pixels ``factor`` times finer."""
        return Detections(self.xyxy * factor, self.confidence, self.class_id)

    @property
    def xywh(self) -> np.ndarray:
        """Top-left corner and size ``(x1, y1, w, h)``, shape ``(N, 4)``."""
        return np.concatenate([self.xyxy[:, :2], self.xyxy[:, 2:] - self.xyxy[:, :2]], axis=1)

    @property
    def centres(self) -> np.ndarray:
        """Box centres ``(cx, cy)``, shape ``(N, 2)``."""
        return 0.5 * (self.xyxy[:, :2] + self.xyxy[:, 2:])
