"""A vehicle detector running a YOLO ONNX model with ONNX Runtime, whole-frame or tiled.

Any ultralytics YOLO11 / YOLOv8 detection export loads unchanged, and so does skyrelay's
bundled model (same layout, ``perception.yolo_decode``). The model's input size comes from
its input shape; a model with free ``H`` and ``W`` gets the frame scaled to
``input_size_px`` on its long side, padded to a multiple of its stride. Class names come from
the model's ``names`` metadata (ultralytics writes it), or ``class_names`` when given, or
COCO's 80 when the model has 80 classes and no names.

Tiling (4K frames, small vehicles): the frame is cut into ``columns x rows`` slices that
overlap by ``overlap_px``, each is letterboxed to the model input, and the boxes of all slices
are merged by class-aware NMS; a box cut by a slice edge inside the frame is dropped when a
box of the same class in a neighbouring slice holds most of it.

Errors::

    ValueError
    +-- ModelError   the model file is missing, not ONNX, or not in the expected layout
    +-- FrameError   the frame is not an RGB uint8 image
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import onnxruntime as ort

from perception.detections import Detections
from perception.yolo_decode import (
    COCO80_NAMES,
    contained_in_other,
    decode,
    dynamic_input_hw,
    letterbox,
    nms,
    parse_class_names,
    to_detections,
    to_input_tensor,
    vehicle_columns,
)

PREFERRED_PROVIDERS = ("TensorrtExecutionProvider", "CUDAExecutionProvider",
                       "CPUExecutionProvider")
EXPECTED_LAYOUT = "input 1x3xHxW, output 1x(4+nc)xN (an ultralytics YOLO detection export)"
CUT_EDGE_PX = 2.0  # a box this close to a slice edge inside the frame was cut by it
CUT_CONTAINED_SHARE = 0.6  # a cut box with this share of its area inside another is a duplicate


class ModelError(ValueError):
    """The model file cannot be used; the message names the file and what was expected."""


class FrameError(ValueError):
    """The frame is not an image the detector can read."""


@dataclass(frozen=True)
class TileGrid:
    """``columns x rows`` slices of the frame overlapping by ``overlap_px`` frame pixels
    (choose it above the longest vehicle, so each is whole in some slice)."""

    columns: int = 2
    rows: int = 2
    overlap_px: int = 256

    def __post_init__(self) -> None:
        for name in ("columns", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and 1 <= value <= 16):
                raise ValueError(f"tile grid {name} must be an int in 1..16, got {value!r}")
        if isinstance(self.overlap_px, bool) or not (
                isinstance(self.overlap_px, int) and self.overlap_px >= 0):
            raise ValueError(f"tile grid overlap_px must be an int >= 0, got {self.overlap_px!r}")

    def slices(self, width: int, height: int) -> list[tuple[int, int, int, int]]:
        """Slices ``(x0, y0, x1, y1)`` covering a ``width x height`` frame."""
        xs = _spans(width, self.columns, self.overlap_px)
        ys = _spans(height, self.rows, self.overlap_px)
        return [(x0, y0, x1, y1) for y0, y1 in ys for x0, x1 in xs]


def _spans(length: int, count: int, overlap: int) -> list[tuple[int, int]]:
    size = min(length, math.ceil((length + (count - 1) * overlap) / count))
    if count == 1:
        return [(0, length)]
    starts = [round(i * (length - size) / (count - 1)) for i in range(count)]
    return [(s, s + size) for s in starts]


@dataclass(frozen=True)
class DetectorParams:
    """Thresholds of the detector. Confidences are class scores in ``[0, 1]``."""

    conf_threshold: float = 0.25  # the paper's
    iou_threshold: float = 0.45  # class-aware NMS: IoU above this suppresses the lower score
    input_size_px: int = 1280  # long side, for a model whose input size is free
    max_detections: int = 1000  # per frame, best scores first
    max_candidates: int = 30000  # boxes entering NMS, per model run
    include_motorcycles: bool = False
    tiles: TileGrid | None = None  # None: the whole frame in one run

    def __post_init__(self) -> None:
        for name in ("conf_threshold", "iou_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"detector {name} must be in [0, 1], got {value!r}")
        for name, lo in (("input_size_px", 32), ("max_detections", 1), ("max_candidates", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= lo):
                raise ValueError(f"detector {name} must be an int >= {lo}, got {value!r}")
        if self.tiles is not None and not isinstance(self.tiles, TileGrid):
            raise ValueError(f"detector tiles must be a TileGrid or None, got {self.tiles!r}")


def select_providers(available: list[str] | None = None) -> list[str]:
    """TensorRT, then CUDA, then CPU: those of them this ONNX Runtime build has."""
    available = ort.get_available_providers() if available is None else available
    return [p for p in PREFERRED_PROVIDERS if p in available] or ["CPUExecutionProvider"]


class OnnxDetector:
    """``detect(frame_rgb) -> Detections`` in frame pixels, class ids those of
    ``perception.yolo_decode.VEHICLE_CLASS_IDS``.

    ``threads``: ONNX Runtime intra-op threads (None: its default, all cores).
    ``providers``: execution providers in order of preference (None: ``select_providers()``).
    ``class_names``: overrides the model's ``names`` metadata.
    """

    def __init__(self, model_path: str | os.PathLike[str], params: DetectorParams | None = None,
                 *, threads: int | None = None, providers: list[str] | None = None,
                 class_names: tuple[str, ...] | None = None) -> None:
        self.params = params if params is not None else DetectorParams()
        self.path = os.fspath(model_path)
        if threads is not None and (isinstance(threads, bool) or not (
                isinstance(threads, int) and threads >= 1)):
            raise ValueError(f"detector threads must be an int >= 1 or None, got {threads!r}")
        self._session = self._open(threads, providers)
        self.providers = tuple(self._session.get_providers())
        self.metadata = dict(self._session.get_modelmeta().custom_metadata_map)
        self._input = self._session.get_inputs()[0]
        self._dtype = np.float16 if self._input.type == "tensor(float16)" else np.float32
        self.input_hw, self.stride_px, n_outputs = self._check_layout()
        self.class_names = self._class_names(class_names, n_outputs)
        self._columns, self._class_ids = vehicle_columns(self.class_names,
                                                         self.params.include_motorcycles)
        if self._columns.size == 0:
            raise ModelError(f"{self.path}: no vehicle class among the model's classes "
                             f"{list(self.class_names)[:12]}; expected car, van, truck or bus")

    def _open(self, threads: int | None, providers: list[str] | None) -> ort.InferenceSession:
        if not os.path.isfile(self.path):
            raise ModelError(f"{self.path}: no such model file; expected an ONNX model with "
                             f"{EXPECTED_LAYOUT}")
        options = ort.SessionOptions()
        if threads is not None:
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
        try:
            return ort.InferenceSession(self.path, options,
                                        providers=providers or select_providers())
        except Exception as e:  # ONNX Runtime raises its own unrelated types for bad files
            raise ModelError(f"{self.path}: not a loadable ONNX model ({_first_line(e)}); "
                             f"expected {EXPECTED_LAYOUT}") from e

    def _check_layout(self) -> tuple[tuple[int, int] | None, int, int | None]:
        """Input size (None: free), stride, and the output's ``4+nc`` when fixed."""
        inputs, outputs = self._session.get_inputs(), self._session.get_outputs()
        shape = list(self._input.shape)
        channels_ok = len(shape) == 4 and (shape[1] == 3 or not isinstance(shape[1], int))
        if len(inputs) != 1 or not channels_ok:
            raise ModelError(f"{self.path}: input shape {[i.shape for i in inputs]}; expected "
                             f"{EXPECTED_LAYOUT}")
        if len(outputs) != 1 or len(outputs[0].shape) != 3:
            raise ModelError(f"{self.path}: output shapes {[o.shape for o in outputs]}; expected "
                             f"{EXPECTED_LAYOUT}")
        h, w = shape[2], shape[3]
        input_hw = (h, w) if isinstance(h, int) and isinstance(w, int) else None
        try:
            stride = int(self.metadata.get("stride", 32))
        except ValueError:
            stride = 32
        rows = outputs[0].shape[1]
        return input_hw, max(stride, 1), rows if isinstance(rows, int) else None

    def _class_names(self, names: tuple[str, ...] | None, rows: int | None) -> tuple[str, ...]:
        if names is None and "names" in self.metadata:
            try:
                names = parse_class_names(self.metadata["names"])
            except ValueError as e:
                raise ModelError(f"{self.path}: {e}") from e
        if names is None and rows == 4 + len(COCO80_NAMES):
            names = COCO80_NAMES
        if names is None:
            raise ModelError(f"{self.path}: no 'names' metadata and output rows {rows} do not "
                             f"match COCO's 80 classes; pass class_names")
        if rows is not None and rows != 4 + len(names):
            raise ModelError(f"{self.path}: output has {rows} rows per box; expected "
                             f"4 + {len(names)} classes = {4 + len(names)} ({EXPECTED_LAYOUT}; "
                             f"an export with nms=True gives 1xKx6: export without it)")
        return tuple(names)

    def detect(self, frame: np.ndarray) -> Detections:
        """Vehicles in an RGB ``(H, W, 3)`` uint8 frame."""
        check_frame(frame)
        h, w = frame.shape[:2]
        p = self.params
        if p.tiles is None:
            boxes, scores, ids = self._run(frame)
            keep = nms(boxes, scores, ids, p.iou_threshold)
        else:
            boxes, scores, ids, cut = self._run_tiles(frame, p.tiles)
            keep = nms(boxes, scores, ids, p.iou_threshold)
            keep = keep[~contained_in_other(boxes[keep], cut[keep], ids[keep],
                                            CUT_CONTAINED_SHARE)]
        keep = keep[:p.max_detections]
        return to_detections(boxes[keep], scores[keep], ids[keep], (w, h))

    def _run(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One model run on ``image``: boxes in its pixels, scores, class ids (before NMS)."""
        hw = self.input_hw or dynamic_input_hw(image.shape[:2], self.params.input_size_px,
                                               self.stride_px)
        fitted, box = letterbox(image, hw)
        try:
            output = self._session.run(None, {self._input.name: to_input_tensor(fitted,
                                                                                self._dtype)})[0]
        except Exception as e:  # ONNX Runtime's own types: a graph that cannot take the input
            raise ModelError(f"{self.path}: inference on a {list(fitted.shape)} input failed "
                             f"({_first_line(e)}); expected {EXPECTED_LAYOUT}") from e
        self._check_output(output)
        xyxy, scores, ids = decode(output[0], self._columns, self._class_ids,
                                   self.params.conf_threshold, self.params.max_candidates)
        return box.to_frame(xyxy), scores, ids

    def _run_tiles(self, frame: np.ndarray, grid: TileGrid):
        h, w = frame.shape[:2]
        parts = []
        for x0, y0, x1, y1 in grid.slices(w, h):
            xyxy, scores, ids = self._run(frame[y0:y1, x0:x1])
            # Cut: touching a slice edge that is not a frame edge.
            inner = np.array([x0 > 0, y0 > 0, x1 < w, y1 < h])
            gap = np.abs(np.column_stack([xyxy[:, 0], xyxy[:, 1], x1 - x0 - xyxy[:, 2],
                                          y1 - y0 - xyxy[:, 3]]))
            cut = ((gap <= CUT_EDGE_PX) & inner).any(axis=1)
            parts.append((xyxy + [x0, y0, x0, y0], scores, ids, cut))
        return tuple(np.concatenate(column) for column in zip(*parts, strict=True))

    def _check_output(self, output: np.ndarray) -> None:
        rows = 4 + len(self.class_names)
        if output.ndim != 3 or output.shape[0] != 1 or output.shape[1] != rows:
            raise ModelError(f"{self.path}: output shape {list(output.shape)}; expected "
                             f"[1, {rows}, N] ({EXPECTED_LAYOUT})")


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def check_frame(frame: object) -> None:
    """Raise ``FrameError`` unless ``frame`` is an ``(H, W, 3)`` uint8 array."""
    if not isinstance(frame, np.ndarray):
        raise FrameError(f"frame must be an (H, W, 3) uint8 RGB array, got "
                         f"{type(frame).__name__} (an unreadable image file gives None)")
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3 or frame.size == 0:
        raise FrameError(f"frame must be an (H, W, 3) uint8 RGB array, got shape "
                         f"{frame.shape} dtype {frame.dtype}")
