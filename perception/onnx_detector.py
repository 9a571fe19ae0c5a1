"""A vehicle detector running a YOLO ONNX model with ONNX Runtime, whole-frame or tiled.

Any ultralytics detection export loads unchanged (YOLOv8 / 11 / 12 / 26, classic or
end-to-end, fixed or free input size, fp32 or fp16), and so does skyrelay's bundled model
(the classic layout, ``perception.yolo_decode``). Class names come from ``class_names`` when
given (a names file), else the model's ``names`` metadata (ultralytics writes it), else COCO's
80 when the model has 80 classes; ``class_map`` says which are vehicles when the names do not
(``perception.class_map``). A pose, segmentation, OBB or classification export is refused
with its task named.

Scale. When the frame's GSD is known (``detect(frame, gsd_m_per_px=...)``: the agent passes
the one its altitude and camera give) and the model's is (its ``gsd_m_per_px`` metadata or
``DetectorParams.model_gsd_m_per_px``), the frame reaches the model at the model's GSD (a
coarser frame stays at its own pixels while within the model's ``gsd_range_m_per_px``), in
tiles when it is too large for one run (``perception.gsd_scale``); the scale is planned
again when the frame's GSD moves by more than ``REPLAN_FACTOR``. A frame of unknown GSD is
run with its long side at ``input_size_px`` at most (a model with free ``H`` and ``W``; never
enlarged), or, with ``auto_gsd``, probed from coarse to fine until two passes read the same
GSD off its vehicles, then run at that GSD. ``last_plan`` tells what the last frame got.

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

import ast
import math
import os
from dataclasses import dataclass, replace

import numpy as np
import onnxruntime as ort

from perception.class_map import vehicle_columns
from perception.detections import Detections
from perception.gsd_scale import (
    ScalePlan, TileGrid, check_gsd, estimate_gsd, plan_scale, within_regions)
from perception.yolo_decode import (
    COCO80_NAMES,
    contained_in_other,
    decode,
    decode_end_to_end,
    dynamic_input_hw,
    letterbox,
    nms,
    parse_class_names,
    to_detections,
    to_input_tensor,
)

PREFERRED_PROVIDERS = ("TensorrtExecutionProvider", "CUDAExecutionProvider",
                       "CPUExecutionProvider")
EXPECTED_LAYOUT = ("input 1x3xHxW, output 1x(4+nc)xN or end-to-end 1xKx6 (an ultralytics "
                   "YOLO detection export)")
CUT_EDGE_PX = 2.0  # a box this close to a slice edge inside the frame was cut by it
CUT_CONTAINED_SHARE = 0.6  # a cut box with this share of its area inside another is a duplicate
END_TO_END_ROW = 6  # x1, y1, x2, y2, score, class
OTHER_TASKS = {"pose": "a pose model", "segment": "a segmentation model",
               "obb": "an oriented-box (OBB) model", "classify": "a classification model"}
# A frame of unknown GSD is probed at these factors of its unknown-GSD scale, coarse first;
# two GSDs read off vehicles agree within AUTO_GSD_TOLERANCE.
PROBE_FACTORS = (0.25, 0.5, 1.0, 2.0)
AUTO_GSD_TOLERANCE = 1.25
# The scale is planned again when the frame's GSD leaves this factor of the one it was planned
# for (a climb, a zoom): a hovering drone's altitude jitter keeps one input size, so the
# detections of two runs of one flight (the agent's, the in-process reference's) agree.
REPLAN_FACTOR = 1.1


class ModelError(ValueError):
    """The model file cannot be used; the message names the file and what was expected."""


class FrameError(ValueError):
    """The frame is not an image the detector can read."""


@dataclass(frozen=True)
class DetectorParams:
    """Thresholds of the detector. Confidences are class scores in ``[0, 1]``."""

    conf_threshold: float = 0.25  # the paper's
    iou_threshold: float = 0.45  # class-aware NMS: IoU above this suppresses the lower score
    input_size_px: int = 1280  # long side, for a model whose input size is free
    max_detections: int = 1000  # per frame, best scores first
    max_candidates: int = 30000  # boxes entering NMS, per model run
    include_motorcycles: bool = False
    tiles: TileGrid | None = None  # frames of unknown GSD: None, the whole frame in one run
    model_gsd_m_per_px: float | None = None  # the model's GSD, over its metadata
    max_input_px: int = 1920  # long side of one run of a GSD-scaled frame (free input)
    auto_gsd: bool = True  # a frame of unknown GSD: its GSD read off its vehicles
    class_map: tuple[tuple[str, str], ...] | None = None  # perception.class_map

    def __post_init__(self) -> None:
        for name in ("conf_threshold", "iou_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"detector {name} must be in [0, 1], got {value!r}")
        check_gsd("detector model_gsd_m_per_px", self.model_gsd_m_per_px)
        for name, lo in (("input_size_px", 32), ("max_detections", 1), ("max_candidates", 1),
                         ("max_input_px", 32)):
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
        self._check_task()
        self.input_hw, self.stride_px, rows, last = self._check_layout()
        self.class_names = self._class_names(class_names, rows, last)
        try:
            self._columns, self._class_ids = vehicle_columns(
                self.class_names, self.params.include_motorcycles, self.params.class_map)
        except ValueError as e:
            raise ModelError(f"{self.path}: {e}") from e
        if self._columns.size == 0:
            raise ModelError(f"{self.path}: no vehicle class among the model's classes "
                             f"{list(self.class_names)[:12]}; expected car, van, truck or bus, "
                             f"or a class map such as car=0,truck=1")
        self.model_gsd_m_per_px = self._model_gsd()
        self.coarsest_gsd_m_per_px = self._coarsest_gsd()
        self.last_plan: ScalePlan | None = None
        self._held_gsd: float | None = None  # the GSD the scale was last planned for
        self._probed_gsd: float | None = None  # the GSD last read off a frame's vehicles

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

    def _check_task(self) -> None:
        task = self.metadata.get("task", "detect").strip().lower()
        if task in OTHER_TASKS:
            raise ModelError(f"{self.path}: {OTHER_TASKS[task]} (task={task}): skyrelay needs "
                             f"a detection export (task=detect)")
        outputs = self._session.get_outputs()
        if len(outputs) == 2 and len(outputs[1].shape) == 4:
            raise ModelError(f"{self.path}: a segmentation model (2 outputs, the second "
                             f"{outputs[1].shape}, mask prototypes): skyrelay needs a detection "
                             f"export (task=detect)")
        if len(outputs) == 1 and len(outputs[0].shape) == 2 and outputs[0].shape[0] == 1:
            raise ModelError(f"{self.path}: output shape {outputs[0].shape}, a classification "
                             f"model: skyrelay needs a detection export (task=detect)")

    def _check_layout(self) -> tuple[tuple[int, int] | None, int, int | None, int | None]:
        """Input size (None: free), stride, and the output's second and third axes (None:
        free)."""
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
        rows, last = (v if isinstance(v, int) else None for v in outputs[0].shape[1:])
        return input_hw, max(stride, 1), rows, last

    def _class_names(self, names: tuple[str, ...] | None, rows: int | None,
                     last: int | None) -> tuple[str, ...]:
        """The class names, and whether the output is end-to-end (``self.end_to_end``): the
        ``end2end`` metadata says so, or rows of 6 that are not ``4 + nc`` columns."""
        if names is None and "names" in self.metadata:
            try:
                names = parse_class_names(self.metadata["names"])
            except ValueError as e:
                raise ModelError(f"{self.path}: {e}") from e
        columns = 4 + (len(names) if names is not None else len(COCO80_NAMES))
        self.end_to_end = (self.metadata.get("end2end", "").strip().lower() == "true"
                           or (last == END_TO_END_ROW and rows != columns))
        if names is None and not self.end_to_end and rows == 4 + len(COCO80_NAMES):
            names = COCO80_NAMES
        if names is None:
            raise ModelError(f"{self.path}: no 'names' metadata and output rows {rows} do not "
                             f"match COCO's 80 classes; give the class names (a names file)")
        if not self.end_to_end and rows is not None and rows != 4 + len(names):
            raise ModelError(f"{self.path}: output has {rows} rows per box; expected "
                             f"4 + {len(names)} classes = {4 + len(names)} ({EXPECTED_LAYOUT}); "
                             f"is the output transposed, or are the class names another "
                             f"model's?")
        return tuple(names)

    def _model_gsd(self) -> float | None:
        if self.params.model_gsd_m_per_px is not None:
            return float(self.params.model_gsd_m_per_px)
        text = self.metadata.get("gsd_m_per_px")
        if text is None:
            return None
        try:
            value = float(text)
            check_gsd("model metadata gsd_m_per_px", value)
        except ValueError as e:
            raise ModelError(f"{self.path}: {e}") from e
        return value

    def _coarsest_gsd(self) -> float | None:
        """The coarse end of the model's ``gsd_range_m_per_px`` metadata, the GSDs it reads
        well (frames up to it are not enlarged); None for a model without it or with a GSD of
        the user's."""
        text = self.metadata.get("gsd_range_m_per_px")
        if text is None or self.params.model_gsd_m_per_px is not None:
            return None
        try:
            lo, hi = (float(v) for v in ast.literal_eval(text))
            check_gsd("model metadata gsd_range_m_per_px", hi)
        except (ValueError, TypeError, SyntaxError) as e:
            raise ModelError(f"{self.path}: gsd_range_m_per_px metadata {text!r} is not "
                             f"[fine, coarse] m per pixel ({e})") from e
        return hi

    def detect(self, frame: np.ndarray, gsd_m_per_px: float | None = None,
               regions: tuple[tuple[int, int, int, int], ...] | None = None) -> Detections:
        """Vehicles in an RGB ``(H, W, 3)`` uint8 frame whose GSD (m per pixel) is
        ``gsd_m_per_px`` (None: unknown), looked for in ``regions`` only (``(x0, y0, x1,
        y1)`` frame pixels, ``perception.road_regions``; None: the whole frame), which
        takes a known GSD."""
        check_frame(frame)
        check_gsd("frame gsd_m_per_px", gsd_m_per_px)
        h, w = frame.shape[:2]
        p, model_gsd = self.params, self.model_gsd_m_per_px
        if gsd_m_per_px is not None and model_gsd is not None:
            held = self._held_gsd
            if held is None or not _within(gsd_m_per_px, held, REPLAN_FACTOR):
                self._held_gsd = held = gsd_m_per_px
            plan = plan_scale((w, h), held, model_gsd, self.input_hw, p.max_input_px, "given",
                              self.coarsest_gsd_m_per_px)
            if regions is not None:
                plan = within_regions(plan, regions, held, self.input_hw, p.max_input_px)
            detections = self._detect_planned(frame, plan)
        elif model_gsd is not None and p.auto_gsd and p.tiles is None:
            plan, detections = self._detect_probing(frame, model_gsd)
        else:
            plan = self._unknown_gsd_plan(w, h)
            detections = self._detect_planned(frame, plan)
        self.last_plan = plan
        return detections

    def _detect_probing(self, frame: np.ndarray, model_gsd: float
                        ) -> tuple[ScalePlan, Detections]:
        """A frame of unknown GSD: passes from coarse to fine (``PROBE_FACTORS`` of the
        unknown-GSD scale, never enlarged past the frame's own pixels) until two in a row read
        the same GSD off their vehicles (within ``AUTO_GSD_TOLERANCE``; at a wrong scale the
        model finds car parts or nothing, whose sizes do not agree), then the frame at that
        GSD. Without agreement (a frame with no vehicle, or one the model cannot read): the
        GSD agreed on the last frame that had one (frames of one camera share it), else the
        unknown-GSD plan."""
        h, w = frame.shape[:2]
        base = self._unknown_gsd_plan(w, h)
        passes: dict[float, Detections] = {}
        previous = None
        for scale in [base.scale * f for f in PROBE_FACTORS if f <= 1.0 or base.scale * f <= 1.0]:
            probe = plan_scale((w, h), scale * model_gsd, model_gsd, self.input_hw,
                               self.params.max_input_px, "probe")
            passes[scale] = self._detect_planned(frame, probe)
            # One vehicle will do: two passes must agree on it.
            estimate = estimate_gsd(passes[scale].xyxy, min_boxes=1)
            if estimate is not None and previous is not None and _agree(estimate, previous):
                self._probed_gsd = estimate
                reason = f"estimated from {len(passes[scale])} vehicles"
                break
            previous = estimate
        else:
            estimate, reason = self._probed_gsd, "estimated on an earlier frame"
        if estimate is None:
            if base.scale not in passes:
                passes[base.scale] = self._detect_planned(frame, base)
            return base, passes[base.scale]
        plan = plan_scale((w, h), estimate, model_gsd, self.input_hw, self.params.max_input_px,
                          reason, self.coarsest_gsd_m_per_px)
        near = [s for s in passes if _agree(s, plan.scale)]
        if near and len(plan.slices) == 1:  # a pass at about that scale is already done
            return replace(plan, scale=near[0]), passes[near[0]]
        return plan, self._detect_planned(frame, plan)

    def _unknown_gsd_plan(self, w: int, h: int) -> ScalePlan:
        """The whole frame (or ``params.tiles``), its long side at ``input_size_px`` at most
        for a free input, letterboxed into a fixed one."""
        if self.params.tiles is not None:
            slices = tuple(self.params.tiles.slices(w, h))
            reason = f"GSD unknown, {self.params.tiles.columns}x{self.params.tiles.rows} tiles"
            return ScalePlan(0.0, slices, reason)
        if self.input_hw is None:
            scale = min(1.0, self.params.input_size_px / max(w, h))
        else:
            scale = min(self.input_hw[0] / h, self.input_hw[1] / w)
        return ScalePlan(scale, ((0, 0, w, h),), "GSD unknown")

    def _detect_planned(self, frame: np.ndarray, plan: ScalePlan) -> Detections:
        h, w = frame.shape[:2]
        scale = plan.scale or None  # 0: each tile fills the input (legacy tiles)
        parts = [(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64),
                  np.zeros(0, dtype=bool))]  # no slice at all: no road in view
        for x0, y0, x1, y1 in plan.slices:
            xyxy, scores, ids = self._run(frame[y0:y1, x0:x1], scale)
            # Cut: touching a slice edge that is not a frame edge.
            inner = np.array([x0 > 0, y0 > 0, x1 < w, y1 < h])
            gap = np.abs(np.column_stack([xyxy[:, 0], xyxy[:, 1], x1 - x0 - xyxy[:, 2],
                                          y1 - y0 - xyxy[:, 3]]))
            cut = ((gap <= CUT_EDGE_PX) & inner).any(axis=1)
            parts.append((xyxy + [x0, y0, x0, y0], scores, ids, cut))
        boxes, scores, ids, cut = (np.concatenate(column) for column in zip(*parts, strict=True))
        keep = nms(boxes, scores, ids, self.params.iou_threshold)
        if len(plan.slices) > 1:
            keep = keep[~contained_in_other(boxes[keep], cut[keep], ids[keep],
                                            CUT_CONTAINED_SHARE)]
        keep = keep[:self.params.max_detections]
        return to_detections(boxes[keep], scores[keep], ids[keep], (w, h))

    def _run(self, image: np.ndarray, scale: float | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One model run on ``image`` at ``scale`` (None: filling the input): boxes in its
        pixels, scores, class ids (before NMS)."""
        h, w = image.shape[:2]
        long_side = self.params.input_size_px if scale is None else max(
            round(max(h, w) * scale), self.stride_px)
        hw = self.input_hw or dynamic_input_hw((h, w), long_side, self.stride_px)
        # A free input is filled (its size, on the stride, is the scale); a fixed one is
        # letterboxed at the scale, never beyond it.
        fitted, box = letterbox(image, hw, scale if self.input_hw else None)
        try:
            output = self._session.run(None, {self._input.name: to_input_tensor(fitted,
                                                                                self._dtype)})[0]
        except Exception as e:  # ONNX Runtime's own types: a graph that cannot take the input
            raise ModelError(f"{self.path}: inference on a {list(fitted.shape)} input failed "
                             f"({_first_line(e)}); expected {EXPECTED_LAYOUT}") from e
        self._check_output(output)
        if self.end_to_end:
            xyxy, scores, ids = decode_end_to_end(output[0], self._columns, self._class_ids,
                                                  self.params.conf_threshold)
        else:
            xyxy, scores, ids = decode(output[0], self._columns, self._class_ids,
                                       self.params.conf_threshold, self.params.max_candidates)
        return box.to_frame(xyxy), scores, ids

    def _check_output(self, output: np.ndarray) -> None:
        if self.end_to_end:
            if output.ndim != 3 or output.shape[0] != 1 or output.shape[2] != END_TO_END_ROW:
                raise ModelError(f"{self.path}: output shape {list(output.shape)}; expected "
                                 f"[1, K, 6] (end-to-end: x1, y1, x2, y2, score, class)")
            return
        rows = 4 + len(self.class_names)
        if output.ndim != 3 or output.shape[0] != 1 or output.shape[1] != rows:
            raise ModelError(f"{self.path}: output shape {list(output.shape)}; expected "
                             f"[1, {rows}, N] ({EXPECTED_LAYOUT})")


def _within(a: float, b: float, factor: float) -> bool:
    """Whether ``a`` and ``b`` are within ``factor`` of each other."""
    return abs(math.log(a / b)) <= math.log(factor)


def _agree(a: float, b: float) -> bool:
    return _within(a, b, AUTO_GSD_TOLERANCE)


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
