"""``skyrelay detect``: run a detector on an image, a folder of images or a video.

A quick check of a user's own model (``--model PATH.onnx``) or any detector spec of the agent
config (``--detector bundled|motion|yolo:PATH``), and a batch tool: ``--save-txt DIR`` writes
one ``<image stem>.txt`` per image (``<stem>_<frame>.txt`` per frame of a video) of
ultralytics' ``cls cx cy w h conf`` lines normalised to the image, ``cls`` being skyrelay's
class id (COCO's: 2 car, 3 motorcycle, 5 bus, 7 truck); ``--json`` prints one JSON object per
image or frame instead of the summary lines; ``--out`` draws the boxes (an image, a folder of
images, or an MP4 of the same frame rate).

Scale: ``--gsd`` (m per pixel) or ``--altitude`` with ``--hfov`` give the frames' ground
sampling distance, and the detector scales them to its model's; without them it estimates the
GSD from the vehicles of a first pass. Each image's line says which scale it used.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from agent.command import CliError

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}
COLOURS_BGR = {2: (0, 200, 255), 3: (255, 0, 200), 5: (0, 255, 0), 7: (255, 128, 0)}
CLASS_LABELS = {2: "car", 3: "motorcycle", 5: "bus", 7: "truck"}
PROGRESS_WIDTH = 30


def add_arguments(parser) -> None:
    parser.add_argument("source", type=Path, help="image, folder of images, or video file")
    parser.add_argument("--model", type=Path, help="a YOLO ONNX model (default: the bundled one)")
    parser.add_argument("--detector", help="detector spec instead of --model: bundled, motion, "
                                           "yolo:PATH.onnx[;classes=...;gsd=...]")
    parser.add_argument("--out", type=Path,
                        help="annotated image (a folder for a folder of images) or MP4 to write")
    parser.add_argument("--save-txt", type=Path, metavar="DIR",
                        help="write <stem>.txt per image: cls cx cy w h conf, normalised")
    parser.add_argument("--json", action="store_true", help="print the boxes as JSON lines")
    parser.add_argument("--conf", type=float, default=0.25, help="confidence threshold")
    parser.add_argument("--gsd", type=float, metavar="M_PER_PX",
                        help="ground sampling distance of the frames")
    parser.add_argument("--altitude", type=float, metavar="M",
                        help="camera height above the ground (with --hfov, instead of --gsd)")
    parser.add_argument("--hfov", type=float, metavar="DEG",
                        help="horizontal field of view of the camera (with --altitude)")
    parser.add_argument("--classes", metavar="MAP",
                        help="model classes that are vehicles, e.g. car=2,truck=7")
    parser.add_argument("--names", type=Path, metavar="FILE",
                        help="the model's class names, one a line (replaces its metadata)")
    parser.add_argument("--model-gsd", type=float, metavar="M_PER_PX",
                        help="GSD the model was trained at (over its metadata)")
    parser.add_argument("--tiles", default=None,
                        help="COLSxROWS slices for frames of unknown GSD, e.g. 2x2 for 4K")
    parser.add_argument("--threads", type=int, default=None, help="ONNX Runtime threads")
    parser.add_argument("--max-frames", type=int, default=None, help="stop a video after N")


def run(args) -> int:
    detector = _detector(args)
    gsd_of = _gsd_rule(args)
    source: Path = args.source
    if source.is_dir():
        images = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not images:
            raise CliError(f"{source}: no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in it")
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
        frames = ((p.stem, _read_image(p), _image_sink(args.out / p.name) if args.out else None)
                  for p in images)
        _detect_all(detector, frames, gsd_of, args, len(images))
    elif not source.is_file():
        raise CliError(f"{source}: no such file or folder")
    elif source.suffix.lower() in IMAGE_SUFFIXES:
        sink = _image_sink(args.out) if args.out else None
        _detect_all(detector, [(source.stem, _read_image(source), sink)], gsd_of, args, 1)
    else:
        _video(detector, source, gsd_of, args)
    return 0


def _detector(args):
    from perception.factory import ModelOptions, make_detector

    if args.model is not None and args.detector is not None:
        raise CliError("give --model or --detector, not both")
    spec = args.detector or (f"yolo:{args.model}" if args.model else "bundled")
    try:
        options = None
        if args.classes is not None or args.names is not None or args.model_gsd is not None:
            options = ModelOptions.parse(args.classes, args.model_gsd, args.names)
        return make_detector(spec, conf_threshold=args.conf, tiles=_tiles(args.tiles),
                             threads=args.threads, model=options)
    except ValueError as e:  # ModelError, ClassMapError, a bad spec or value
        raise CliError(str(e)) from e


def _gsd_rule(args):
    """``gsd_of(width_px)``: the GSD of a frame that wide (None: unknown)."""
    from handover.camera import CameraSpec, NadirCamera, Pose

    if args.gsd is not None and (args.altitude is not None or args.hfov is not None):
        raise CliError("give --gsd or --altitude with --hfov, not both")
    if args.gsd is not None:
        if not 0.0 < args.gsd < 10.0:
            raise CliError(f"--gsd must be in (0, 10) m per pixel, got {args.gsd}")
        return lambda width: args.gsd
    if (args.altitude is None) != (args.hfov is None):
        raise CliError("--altitude and --hfov go together")
    if args.altitude is None:
        return lambda width: None
    if not args.altitude > 0.0 or not 0.0 < args.hfov < 180.0:
        raise CliError(f"--altitude must be positive and --hfov in (0, 180), got "
                       f"{args.altitude} and {args.hfov}")
    return lambda width: NadirCamera(CameraSpec(width, width, args.hfov),
                                     Pose(0.0, 0.0, args.altitude)).gsd_m


def _tiles(text: str | None):
    from perception.gsd_scale import TileGrid

    if text is None:
        return None
    try:
        columns, rows = (int(v) for v in text.lower().split("x"))
        return TileGrid(columns, rows)
    except ValueError as e:
        raise CliError(f"--tiles must be COLSxROWS such as 2x2, got {text!r}") from e


def _read_image(path: Path) -> np.ndarray | None:
    """BGR pixels, or None for a file that is not a readable image (reported, skipped)."""
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def _image_sink(out: Path):
    def write(bgr: np.ndarray) -> None:
        if not cv2.imwrite(str(out), bgr):
            raise CliError(f"{out}: cannot write the image (unknown suffix or folder?)")
    return write


def _detect_all(detector, frames, gsd_of, args, total: int) -> None:
    """Detect ``frames`` (``(name, bgr or None, sink of the drawn frame or None)``); an
    unreadable one is reported and skipped, and the run fails if none could be read."""
    from perception.onnx_detector import FrameError, ModelError

    done = skipped = 0
    seconds = 0.0
    progress = _Progress(total, quiet=total <= 1 or args.json)
    for name, bgr, sink in frames:
        if bgr is None:
            skipped += 1
            progress.message(f"{name}: not a readable image, skipped")
            continue
        start = time.perf_counter()
        try:
            detections = detector.detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
                                         gsd_m_per_px=gsd_of(bgr.shape[1]))
        except (FrameError, ModelError) as e:
            raise CliError(f"{name}: {e}") from e
        seconds += time.perf_counter() - start
        done += 1
        _report(detector, name, bgr, detections, args, progress, 1000 * (time.perf_counter()
                                                                          - start))
        if sink is not None:
            sink(draw(bgr, detections))
        progress.step()
    progress.close()
    if done == 0:
        raise CliError(f"{args.source}: no readable image" + (f" ({skipped} skipped)"
                                                              if skipped else ""))
    if total > 1 and not args.json:
        print(f"{done} images, {1000 * seconds / done:.0f} ms per image"
              + (f", {skipped} unreadable skipped" if skipped else ""))


def _report(detector, name: str, bgr: np.ndarray, detections, args, progress,
            ms: float) -> None:
    plan = getattr(detector, "last_plan", None)
    if args.save_txt is not None:
        write_txt(args.save_txt / f"{name}.txt", detections, bgr.shape[1], bgr.shape[0])
    if args.json:
        print(json.dumps(_as_json(name, detections, plan)), flush=True)
    else:
        scale = f", {plan.describe()}" if plan is not None else ""
        progress.message(f"{name}: {len(detections)} vehicles in {ms:.0f} ms{scale}")


def _as_json(name: str, detections, plan) -> dict:
    return {"image": name,
            "scale": None if plan is None else round(plan.scale, 4),
            "tiles": None if plan is None else len(plan.slices),
            "boxes": [{"xyxy": [round(float(v), 1) for v in box], "conf": round(float(c), 4),
                       "class_id": int(k), "class": CLASS_LABELS.get(int(k), str(int(k)))}
                      for box, c, k in zip(detections.xyxy, detections.confidence,
                                           detections.class_id, strict=True)]}


def write_txt(path: Path, detections, width: int, height: int) -> None:
    """ultralytics' ``--save-txt --save-conf`` lines: ``cls cx cy w h conf`` normalised."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for (x1, y1, x2, y2), conf, cls in zip(detections.xyxy, detections.confidence,
                                           detections.class_id, strict=True):
        lines.append(f"{int(cls)} {(x1 + x2) / 2 / width:.6f} {(y1 + y2) / 2 / height:.6f} "
                     f"{(x2 - x1) / width:.6f} {(y2 - y1) / height:.6f} {conf:.4f}")
    path.write_text("".join(line + "\n" for line in lines))


def _video(detector, source: Path, gsd_of, args) -> None:
    capture = cv2.VideoCapture(str(source))
    if not capture.isOpened():
        raise CliError(f"{source}: not a readable image, folder or video")
    fps = capture.get(cv2.CAP_PROP_FPS) or 30.0
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    total = min(count, args.max_frames) if args.max_frames else count
    writer = None

    def frames():
        nonlocal writer
        k = 0
        while args.max_frames is None or k < args.max_frames:
            ok, bgr = capture.read()
            if not ok:
                return
            k += 1
            if args.out is not None and writer is None:
                writer = _mp4_writer(args.out, fps, bgr.shape[1], bgr.shape[0])
            yield f"{source.stem}_{k}", bgr, writer.write if writer is not None else None

    try:
        _detect_all(detector, frames(), gsd_of, args, max(total, 2))
    finally:
        capture.release()
        if writer is not None:
            writer.release()
    if args.out is not None:
        print(f"wrote {args.out}")


def _mp4_writer(out: Path, fps: float, width: int, height: int):
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    if not writer.isOpened():
        raise CliError(f"{out}: cannot write an MP4 there")
    return writer


class _Progress:
    """A progress bar on stderr for folders and videos; messages go to stdout above it."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.done, self.quiet = total, 0, quiet or not sys.stderr.isatty()
        self._start = time.monotonic()

    def message(self, text: str) -> None:
        if not self.quiet:
            sys.stderr.write("\r\033[K")
        print(text, flush=True)
        self._draw()

    def step(self) -> None:
        self.done += 1
        self._draw()

    def _draw(self) -> None:
        if self.quiet:
            return
        share = min(self.done / max(self.total, 1), 1.0)
        bar = "#" * round(share * PROGRESS_WIDTH)
        rate = self.done / max(time.monotonic() - self._start, 1e-9)
        sys.stderr.write(f"\r[{bar:<{PROGRESS_WIDTH}}] {self.done}/{self.total} "
                         f"{rate:.1f}/s")
        sys.stderr.flush()

    def close(self) -> None:
        if not self.quiet:
            sys.stderr.write("\n")


def draw(bgr: np.ndarray, detections) -> np.ndarray:
    """Boxes, class and confidence drawn on ``bgr`` in place (returned too)."""
    thickness = max(1, round(max(bgr.shape[:2]) / 1000))
    for box, conf, cls in zip(detections.xyxy, detections.confidence, detections.class_id,
                              strict=True):
        x1, y1, x2, y2 = (round(float(v)) for v in box)
        colour = COLOURS_BGR.get(int(cls), (255, 255, 255))
        cv2.rectangle(bgr, (x1, y1), (x2, y2), colour, thickness)
        label = f"{CLASS_LABELS.get(int(cls), int(cls))} {conf:.2f}"
        cv2.putText(bgr, label, (x1, max(y1 - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.35 * thickness, colour, thickness, cv2.LINE_AA)
    return bgr
