"""The detector named in the agent config: ``"bundled" | "motion" | "yolo:PATH.onnx"``.

``bundled`` is skyrelay's own model (``perception/model/``), ``yolo:PATH`` any ultralytics
YOLO11 / YOLOv8 detection export, ``motion`` the weight-free background subtraction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from perception.detections import Detections
from perception.motion_detector import MotionDetector, MotionParams
from perception.onnx_detector import DetectorParams, OnnxDetector, TileGrid

BUNDLED_MODEL = Path(__file__).resolve().parent / "model" / "vehicles.onnx"
SPEC_FORMS = "'bundled', 'motion' or 'yolo:PATH.onnx'"


class Detector(Protocol):
    def detect(self, frame: np.ndarray) -> Detections:
        """Vehicles in one RGB ``(H, W, 3)`` uint8 frame."""


def make_detector(spec: str, *, conf_threshold: float = 0.25, tiles: TileGrid | None = None,
                  input_size_px: int | None = None, threads: int | None = None,
                  providers: list[str] | None = None,
                  motion: MotionParams | None = None) -> Detector:
    """Build the detector ``spec`` names; ``ValueError`` names a bad spec, ``ModelError`` a
    bad model file. ``conf_threshold``, ``tiles``, ``input_size_px`` (long side, for a model
    whose input size is free; None: 1280), ``threads`` and ``providers`` apply to the ONNX
    detectors, ``motion`` to the motion detector."""
    if not isinstance(spec, str):
        raise TypeError(f"detector spec must be a string, {SPEC_FORMS}; got {spec!r}")
    kind, _, path = spec.strip().partition(":")
    if kind == "motion" and not path:
        return MotionDetector(motion or MotionParams())
    sized = {} if input_size_px is None else {"input_size_px": input_size_px}
    params = DetectorParams(conf_threshold=conf_threshold, tiles=tiles, **sized)
    if kind == "bundled" and not path:
        return OnnxDetector(BUNDLED_MODEL, params, threads=threads, providers=providers)
    if kind == "yolo" and path.strip():
        return OnnxDetector(Path(path.strip()).expanduser(), params, threads=threads,
                            providers=providers)
    raise ValueError(f"detector spec {spec!r} is not one of {SPEC_FORMS}")
