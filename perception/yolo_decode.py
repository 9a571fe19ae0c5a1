"""The numeric half of a YOLO detector: letterbox, decode, class-aware NMS, class names.

Two output layouts of ultralytics detection exports are read. The classic one (YOLOv8, 11,
12, 26 without ``end2end``): input ``1x3xHxW`` RGB in ``[0, 1]``, output ``1x(4+nc)xN``,
each column ``cx, cy, w, h`` in input pixels followed by ``nc`` class scores already passed
through a sigmoid. The end-to-end one (YOLOv10 and YOLO26 ``end2end`` exports, or
``nms=True``): output ``1xKx6``, each row ``x1, y1, x2, y2, score, class`` of a box already
chosen. Letterboxing follows ultralytics (keep the aspect ratio, pad equally on both sides
with grey 114), so a model exported by it sees the pixels it was trained on.

Detections come out in skyrelay's label space, the COCO ids the pipeline uses
(``perception.class_map.VEHICLE_CLASS_IDS``); the model's own classes are mapped to it
there and every other class (pedestrian, bicycle, ...) is ignored.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass

import cv2
import numpy as np

from perception.detections import Detections

PAD_GREY = 114  # ultralytics' letterbox fill
COCO80_NAMES = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich",
    "orange", "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch",
    "potted plant", "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote",
    "keyboard", "cell phone", "microwave", "oven", "toaster", "sink", "refrigerator", "book",
    "clock", "vase", "scissors", "teddy bear", "hair drier", "toothbrush")


@dataclass(frozen=True)
class Letterbox:
    """How a frame was fitted into the model input: ``input = frame * scale + pad``."""

    scale: float
    pad_x: float
    pad_y: float

    def to_frame(self, xyxy: np.ndarray) -> np.ndarray:
        """Boxes in input pixels ``(N, 4)`` back to frame pixels."""
        pad = np.array([self.pad_x, self.pad_y, self.pad_x, self.pad_y])
        return (xyxy - pad) / self.scale


def letterbox(image: np.ndarray, input_hw: tuple[int, int],
              scale: float | None = None) -> tuple[np.ndarray, Letterbox]:
    """Resize ``image (h, w, 3)`` into ``input_hw`` keeping its aspect ratio, grey padding:
    to fill it, or by ``scale`` when given (no more than fills it)."""
    h, w = image.shape[:2]
    in_h, in_w = input_hw
    scale = min(in_h / h, in_w / w, scale or math.inf)
    new_w, new_h = round(w * scale), round(h * scale)
    if (new_w, new_h) != (w, h):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    dw, dh = (in_w - new_w) / 2.0, (in_h - new_h) / 2.0
    # ultralytics' rounding: the odd pixel of padding goes to the right and bottom.
    left, top = round(dw - 0.1), round(dh - 0.1)
    out = cv2.copyMakeBorder(image, top, in_h - new_h - top, left, in_w - new_w - left,
                             cv2.BORDER_CONSTANT, value=(PAD_GREY,) * 3)
    return out, Letterbox(scale, float(left), float(top))


def dynamic_input_hw(frame_hw: tuple[int, int], long_side_px: int,
                     stride_px: int) -> tuple[int, int]:
    """Input size for a model with free H and W: the frame scaled to ``long_side_px``, each
    side rounded up to a multiple of ``stride_px`` (ultralytics' rectangular inference)."""
    h, w = frame_hw
    scale = long_side_px / max(h, w)
    return (math.ceil(round(h * scale) / stride_px) * stride_px,
            math.ceil(round(w * scale) / stride_px) * stride_px)


def to_input_tensor(image: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB to ``(1, 3, H, W)`` in ``[0, 1]``."""
    return (image.transpose(2, 0, 1)[None].astype(np.float32) / 255.0).astype(dtype, copy=False)


def parse_class_names(text: str) -> tuple[str, ...]:
    """Class names from ultralytics' ``names`` metadata: ``"{0: 'person', 1: 'bicycle'}"``
    (a Python dict literal; a list literal is accepted too). Raises ``ValueError``."""
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError) as e:
        raise ValueError(f"names metadata is not a dict literal: {text[:80]!r}") from e
    if isinstance(value, (list, tuple)):
        value = dict(enumerate(value))
    if (not isinstance(value, dict) or not value
            or not all(isinstance(k, int) and isinstance(v, str) for k, v in value.items())
            or sorted(value) != list(range(len(value)))):
        raise ValueError(f"names metadata must map 0..nc-1 to strings, got {text[:80]!r}")
    return tuple(value[k] for k in range(len(value)))


def decode(output: np.ndarray, columns: np.ndarray, class_ids: np.ndarray,
           conf_threshold: float, max_candidates: int) -> tuple[np.ndarray, np.ndarray,
                                                                 np.ndarray]:
    """One image's raw output ``(4+nc, N)`` to input-pixel boxes ``(K, 4)``, scores and class
    ids, keeping the vehicle ``columns`` scoring at least ``conf_threshold``, the
    ``max_candidates`` best of them."""
    scores = output[4 + columns]
    best = np.argmax(scores, axis=0)
    conf = scores[best, np.arange(scores.shape[1])]
    keep = np.flatnonzero(conf >= conf_threshold)
    if keep.size > max_candidates:
        keep = keep[np.argpartition(-conf[keep], max_candidates - 1)[:max_candidates]]
    cx, cy, w, h = output[:4, keep].astype(np.float64)
    xyxy = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    return xyxy, conf[keep].astype(np.float64), class_ids[best[keep]]


def decode_end_to_end(output: np.ndarray, columns: np.ndarray, class_ids: np.ndarray,
                      conf_threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One image's end-to-end output ``(K, 6)`` (``x1 y1 x2 y2 score class``) to input-pixel
    boxes, scores and skyrelay class ids of the vehicle ``columns`` (model class indices)."""
    rows = output[np.isfinite(output).all(axis=1)].astype(np.float64)
    model_class = np.rint(rows[:, 5]).astype(np.int64)
    lookup = dict(zip(columns.tolist(), class_ids.tolist(), strict=True))
    keep = (rows[:, 4] >= conf_threshold) & np.isin(model_class, columns)
    ids = np.array([lookup[c] for c in model_class[keep].tolist()], np.int64)
    return rows[keep, :4], rows[keep, 4], ids


def nms(xyxy: np.ndarray, scores: np.ndarray, class_ids: np.ndarray,
        iou_threshold: float) -> np.ndarray:
    """Greedy class-aware non-maximum suppression; indices kept, best score first.

    Classes are separated by shifting each class's boxes to its own region of the plane
    (ultralytics' trick), so one pass treats every class at once.
    """
    if len(xyxy) == 0:
        return np.empty(0, np.int64)
    span = float(np.abs(xyxy).max()) * 2.0 + 1.0
    boxes = xyxy + (class_ids.astype(np.float64) * span)[:, None]
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    order = np.argsort(-scores, kind="stable")
    keep = []
    while order.size:
        i, rest = order[0], order[1:]
        keep.append(i)
        wh = (np.minimum(boxes[i, 2:], boxes[rest, 2:])
              - np.maximum(boxes[i, :2], boxes[rest, :2])).clip(min=0.0)
        inter = wh[:, 0] * wh[:, 1]
        iou = inter / np.maximum(area[i] + area[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.array(keep, np.int64)


def contained_in_other(xyxy: np.ndarray, candidates: np.ndarray, class_ids: np.ndarray,
                       min_share: float) -> np.ndarray:
    """Mask of the ``candidates`` boxes with at least ``min_share`` of their area inside a
    larger box of the same class (a vehicle cut by a tile edge, seen whole in the next)."""
    out = np.zeros(len(xyxy), bool)
    area = np.prod(xyxy[:, 2:] - xyxy[:, :2], axis=1)
    for i in np.flatnonzero(candidates):
        wh = (np.minimum(xyxy[i, 2:], xyxy[:, 2:])
              - np.maximum(xyxy[i, :2], xyxy[:, :2])).clip(min=0.0)
        share = wh[:, 0] * wh[:, 1] / max(area[i], 1e-12)
        other = (class_ids == class_ids[i]) & (area > area[i])
        out[i] = bool(np.any(share[other] >= min_share))
    return out


def to_detections(xyxy: np.ndarray, scores: np.ndarray, class_ids: np.ndarray,
                  frame_wh: tuple[int, int]) -> Detections:
    """Clip frame-pixel boxes to the frame and drop those left without area."""
    w, h = frame_wh
    xyxy = np.clip(xyxy, 0.0, [w, h, w, h])
    solid = (xyxy[:, 2] > xyxy[:, 0]) & (xyxy[:, 3] > xyxy[:, 1])
    return Detections(xyxy[solid], np.clip(scores[solid], 0.0, 1.0), class_ids[solid])
