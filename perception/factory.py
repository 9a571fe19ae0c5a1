"""The detector named in the agent config: ``"bundled" | "motion" | "yolo:PATH.onnx"``.

``bundled`` is skyrelay's own model (``perception/model/``), ``yolo:PATH`` any ultralytics
detection export, ``motion`` the weight-free background subtraction. An ONNX spec takes
options after ``;``, the same as ``skyrelay detect``'s flags::

    yolo:visdrone.onnx;classes=car=3,van=4,truck=5,bus=8;gsd=0.04;names=names.txt

``classes``: which model classes are which vehicles (``perception.class_map``); ``gsd``: the
ground sampling distance (m per pixel) the model was trained at; ``names``: a names file
replacing the model's class names (a path relative to the working directory); ``view``:
``frame`` (default: the whole frame) or ``roads`` (an agent looks only where its road map
has roads, ``perception.road_regions``: about half the pixels over a corridor, and nothing
on a road the map lacks).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from perception.class_map import ClassMapError, parse_class_map, read_names_file
from perception.detections import Detections
from perception.motion_detector import MotionDetector, MotionParams
from perception.onnx_detector import DetectorParams, OnnxDetector
from perception.gsd_scale import TileGrid

BUNDLED_MODEL = Path(__file__).resolve().parent / "model" / "vehicles.onnx"
SPEC_FORMS = "'bundled', 'motion' or 'yolo:PATH.onnx' (ONNX ones with ;classes=...;gsd=...)"
SPEC_OPTIONS = ("classes", "gsd", "names", "view")
VIEWS = ("frame", "roads")


class Detector(Protocol):
    def detect(self, frame: np.ndarray, gsd_m_per_px: float | None = None,
               regions: tuple[tuple[int, int, int, int], ...] | None = None) -> Detections:
        """Vehicles in one RGB ``(H, W, 3)`` uint8 frame of that GSD (None: unknown), in
        ``regions`` of it (``perception.road_regions``; None: the whole frame)."""


@dataclass(frozen=True)
class ModelOptions:
    """What a user says of their model that its file does not: class map, GSD, names, and
    whether it looks at the roads only."""

    class_map: tuple[tuple[str, str], ...] | None = None
    gsd_m_per_px: float | None = None
    names: tuple[str, ...] | None = None
    roads_only: bool = False

    @classmethod
    def parse(cls, classes: str | None = None, gsd: str | float | None = None,
              names: str | Path | None = None, view: str | None = None) -> ModelOptions:
        """From the text of ``--classes``, ``--model-gsd`` and ``--names`` (or the spec's
        options, ``view`` too); ``ValueError`` names a bad one."""
        if view is not None and view not in VIEWS:
            raise ValueError(f"detector view must be one of {', '.join(VIEWS)}, got {view!r}")
        class_map = parse_class_map(classes) if classes is not None else None
        try:
            gsd_value = float(gsd) if gsd is not None else None
        except ValueError as e:
            raise ValueError(f"model gsd must be metres per pixel such as 0.05, got "
                             f"{gsd!r}") from e
        return cls(class_map, gsd_value,
                   read_names_file(Path(names)) if names is not None else None,
                   view == "roads")


def split_spec(spec: str) -> tuple[str, str, ModelOptions]:
    """``"yolo:m.onnx;gsd=0.05"`` -> ``("yolo", "m.onnx", ModelOptions(gsd_m_per_px=0.05))``."""
    head, *options = (part.strip() for part in spec.strip().split(";"))
    kind, _, path = head.partition(":")
    found: dict[str, str] = {}
    for option in options:
        key, sep, value = (s.strip() for s in option.partition("="))
        if not sep or key not in SPEC_OPTIONS or key in found:
            raise ValueError(f"detector spec {spec!r}: option {option!r} is not one of "
                             f"{', '.join(k + '=...' for k in SPEC_OPTIONS)} (each once)")
        found[key] = value
    if options and kind == "motion":
        raise ValueError(f"detector spec {spec!r}: the motion detector takes no options")
    return kind, path.strip(), ModelOptions.parse(found.get("classes"), found.get("gsd"),
                                                  found.get("names"), found.get("view"))


def looks_at_roads(spec: str) -> bool:
    """Whether a (valid) detector spec says ``view=roads``: its caller then passes the
    regions of its roads to ``detect`` (``perception.road_regions``)."""
    return split_spec(spec)[2].roads_only


def make_detector(spec: str, *, conf_threshold: float = 0.25, tiles: TileGrid | None = None,
                  input_size_px: int | None = None, threads: int | None = None,
                  providers: list[str] | None = None, motion: MotionParams | None = None,
                  model: ModelOptions | None = None) -> Detector:
    """Build the detector ``spec`` names; ``ValueError`` names a bad spec or option,
    ``ModelError`` a bad model file. ``conf_threshold``, ``tiles``, ``input_size_px`` (long
    side of a frame of unknown GSD, for a model whose input size is free; None: 1280),
    ``threads``, ``providers`` and ``model`` (over the spec's own options) apply to the ONNX
    detectors, ``motion`` to the motion detector."""
    if not isinstance(spec, str):
        raise TypeError(f"detector spec must be a string, {SPEC_FORMS}; got {spec!r}")
    try:
        kind, path, options = split_spec(spec)
    except ClassMapError as e:
        raise ValueError(f"detector spec {spec!r}: {e}") from e
    options = model or options
    if kind == "motion" and not path:
        return MotionDetector(motion or MotionParams())
    sized = {} if input_size_px is None else {"input_size_px": input_size_px}
    params = DetectorParams(conf_threshold=conf_threshold, tiles=tiles,
                            model_gsd_m_per_px=options.gsd_m_per_px,
                            class_map=options.class_map, **sized)
    if kind == "bundled" and not path:
        return OnnxDetector(BUNDLED_MODEL, params, threads=threads, providers=providers,
                            class_names=options.names)
    if kind == "yolo" and path:
        return OnnxDetector(Path(path).expanduser(), params, threads=threads,
                            providers=providers, class_names=options.names)
    raise ValueError(f"detector spec {spec!r} is not one of {SPEC_FORMS}")
