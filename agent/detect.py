"""``skyrelay detect``: run a detector on an image or a video and draw its boxes.

A quick check of a user's own model (``--model PATH.onnx``) or any detector spec of the agent
config (``--detector bundled|motion|yolo:PATH``). Images are written as an image, videos as an
MP4 of the same frame rate; each frame's count and the time per frame are printed.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from agent.cli import CliError

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}
COLOURS_BGR = {2: (0, 200, 255), 3: (255, 0, 200), 5: (0, 255, 0), 7: (255, 128, 0)}
CLASS_LABELS = {2: "car", 3: "motorcycle", 5: "bus", 7: "truck"}


def add_arguments(parser) -> None:
    parser.add_argument("source", type=Path, help="image or video file")
    parser.add_argument("--model", type=Path, help="a YOLO ONNX model (default: the bundled one)")
    parser.add_argument("--detector", help="detector spec instead of --model: bundled, motion, "
                                           "yolo:PATH.onnx")
    parser.add_argument("--out", type=Path, help="annotated image or MP4 to write")
    parser.add_argument("--conf", type=float, default=0.25, help="confidence threshold")
    parser.add_argument("--tiles", default=None, help="COLSxROWS slices, e.g. 2x2 for 4K")
    parser.add_argument("--threads", type=int, default=None, help="ONNX Runtime threads")
    parser.add_argument("--max-frames", type=int, default=None, help="stop a video after N")


def run(args) -> int:
    from perception.factory import make_detector
    from perception.onnx_detector import FrameError, ModelError

    if args.model is not None and args.detector is not None:
        raise CliError("give --model or --detector, not both")
    spec = args.detector or (f"yolo:{args.model}" if args.model else "bundled")
    try:
        detector = make_detector(spec, conf_threshold=args.conf, tiles=_tiles(args.tiles),
                                 threads=args.threads)
    except ValueError as e:  # ModelError and a bad spec
        raise CliError(str(e)) from e
    if not args.source.is_file():
        raise CliError(f"{args.source}: no such file")
    try:
        if args.source.suffix.lower() in IMAGE_SUFFIXES:
            _image(detector, args.source, args.out)
        else:
            _video(detector, args.source, args.out, args.max_frames)
    except (FrameError, ModelError) as e:
        raise CliError(f"{args.source}: {e}") from e
    return 0


def _tiles(text: str | None):
    from perception.onnx_detector import TileGrid

    if text is None:
        return None
    try:
        columns, rows = (int(v) for v in text.lower().split("x"))
        return TileGrid(columns, rows)
    except ValueError as e:
        raise CliError(f"--tiles must be COLSxROWS such as 2x2, got {text!r}") from e


def _image(detector, source: Path, out: Path | None) -> None:
    bgr = cv2.imread(str(source), cv2.IMREAD_COLOR)
    if bgr is None:
        raise CliError(f"{source}: not a readable image (expected JPEG, PNG, ...)")
    start = time.perf_counter()
    detections = detector.detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    print(f"{source}: {len(detections)} vehicles in {1000 * (time.perf_counter() - start):.0f} "
          f"ms")
    if out is not None:
        draw(bgr, detections)
        if not cv2.imwrite(str(out), bgr):
            raise CliError(f"{out}: cannot write the image (unknown suffix or folder?)")
        print(f"wrote {out}")


def _video(detector, source: Path, out: Path | None, max_frames: int | None) -> None:
    capture = cv2.VideoCapture(str(source))
    if not capture.isOpened():
        raise CliError(f"{source}: not a readable image or video")
    fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
    writer, k, total_s = None, 0, 0.0
    try:
        while max_frames is None or k < max_frames:
            ok, bgr = capture.read()
            if not ok:
                break
            start = time.perf_counter()
            detections = detector.detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            total_s += time.perf_counter() - start
            k += 1
            print(f"frame {k}: {len(detections)} vehicles")
            if out is not None:
                if writer is None:
                    h, w = bgr.shape[:2]
                    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                             (w, h))
                    if not writer.isOpened():
                        raise CliError(f"{out}: cannot write an MP4 there")
                draw(bgr, detections)
                writer.write(bgr)
    finally:
        capture.release()
        if writer is not None:
            writer.release()
    if k == 0:
        raise CliError(f"{source}: no frame could be read (not a video?)")
    print(f"{k} frames, {1000 * total_s / k:.0f} ms per frame" + (f"; wrote {out}" if out else ""))


def draw(bgr: np.ndarray, detections) -> None:
    """Boxes, class and confidence drawn on ``bgr`` in place."""
    thickness = max(1, round(max(bgr.shape[:2]) / 1000))
    for box, conf, cls in zip(detections.xyxy, detections.confidence, detections.class_id,
                              strict=True):
        x1, y1, x2, y2 = (round(float(v)) for v in box)
        colour = COLOURS_BGR.get(int(cls), (255, 255, 255))
        cv2.rectangle(bgr, (x1, y1), (x2, y2), colour, thickness)
        label = f"{CLASS_LABELS.get(int(cls), int(cls))} {conf:.2f}"
        cv2.putText(bgr, label, (x1, max(y1 - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.35 * thickness, colour, thickness, cv2.LINE_AA)
