"""Frames mode: a drone's frames through a real detector, as MOT det rows in camera pixels.

    rendered (or decoded) frames -> detector -> boxes scaled to the camera's resolution
    -> MotTable, the shape of the noise model's detections

So ``--mode frames`` feeds the same local stage and handover methods as ``--mode detections``;
only where the boxes come from differs. Frames may be smaller than the camera (4K is costly to
render and to detect on 2 cores): boxes are scaled up by ``CameraSpec.scale_from``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from handover.camera import CameraSpec
from perception.detections import Detections
from sim_fleet.motformat import MotTable
from sim_fleet.recording import drone_frames
from sim_fleet.world import World

Detect = Callable[[np.ndarray], Detections]  # RGB uint8 (H, W, 3) -> boxes in its pixels


def detect_frames(frames: Iterable[np.ndarray], detect: Detect, camera: CameraSpec,
                  on_frame: Callable[[int], None] | None = None) -> MotTable:
    """Detections of RGB ``frames`` (frame numbers from 1), boxes in ``camera`` pixels."""
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("frame", "xyxy", "conf", "class")}
    for number, image in enumerate(frames, start=1):
        found = detect(image).scaled(camera.scale_from(image.shape[1], image.shape[0]))
        columns["frame"].append(np.full(len(found), number))
        columns["xyxy"].append(found.xyxy)
        columns["conf"].append(found.confidence)
        columns["class"].append(found.class_id)
        if on_frame is not None:
            on_frame(number)
    xyxy = np.concatenate(columns["xyxy"]) if columns["xyxy"] else np.zeros((0, 4))
    frame = np.concatenate(columns["frame"]) if columns["frame"] else np.zeros(0)
    return MotTable.build(
        frame, np.full(len(frame), -1), xyxy[:, 0], xyxy[:, 1], xyxy[:, 2] - xyxy[:, 0],
        xyxy[:, 3] - xyxy[:, 1], conf=_joined(columns["conf"]),
        class_id=_joined(columns["class"]),
    )


def rendered_detections(world: World, agent: str, detect: Detect, render_size: tuple[int, int],
                        on_frame: Callable[[int], None] | None = None) -> MotTable:
    """The drone's frames rendered at ``render_size`` (width, height), then detected."""
    return detect_frames(drone_frames(world, agent, render_size), detect,
                         world.outputs[agent].camera, on_frame)


def video_detections(path: Path, detect: Detect, camera: CameraSpec) -> MotTable:
    """Detections of every frame of a video file (the fleet's per-drone MP4s)."""
    import cv2  # decoding only

    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise OSError(f"{path}: cannot open video")

    def frames():
        try:
            while True:
                ok, image = capture.read()
                if not ok:
                    return
                yield cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        finally:
            capture.release()

    return detect_frames(frames(), detect, camera)


def _joined(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)
