"""Frames mode: a drone's frames through a real detector, as MOT det rows in camera pixels.

    rendered (or decoded) frames, each with its GSD -> detector -> boxes scaled to the
    camera's resolution -> MotTable, the shape of the noise model's detections

So ``--mode frames`` feeds the same local stage and handover methods as ``--mode detections``;
only where the boxes come from differs. Frames may be smaller than the camera (4K is costly to
render and to detect on 2 cores): boxes are scaled up by ``CameraSpec.scale_from``. Each
frame's GSD comes from its drone's pose, as an agent's comes from its telemetry, so the
detector sees vehicles at its model's scale (``perception.gsd_scale``); that GSD, and where in
the frame the roads are (``perception.road_regions``), come from its believed pose (what its
telemetry reports), as an agent's do.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from handover.camera import CameraSpec, NadirCamera
from perception.detections import Detections
from perception.road_regions import Region, road_area, road_regions
from sim_fleet.evaluation.motformat import MotTable
from sim_fleet.drones.recording import drone_frames
from sim_fleet.world import World

# RGB uint8 (H, W, 3) and its GSD (m per pixel) -> boxes in its pixels
Detect = Callable[..., Detections]


def camera_gsds(world: World, agent: str) -> list[float]:
    """The GSD of each of the drone's frames at the camera's resolution (m per pixel), from
    the altitude its telemetry reports (its believed pose), as its agent has it: a barometer
    a metre off moves a fleet video's input size, and with it the detections."""
    spec, poses = world.outputs[agent].camera, world.believed_poses[agent]
    return [NadirCamera(spec, poses.pose(k)).gsd_m for k in range(len(world.frame_times))]


def frame_regions(world: World, agent: str, frame_wh: tuple[int, int], roads_only: bool
                  ) -> list[tuple[Region, ...] | None]:
    """Where the drone's agent looks for vehicles in each of its ``frame_wh`` frames: with
    ``roads_only``, the roads, placed by its believed pose; else everywhere (None)."""
    if not roads_only:
        return [None] * len(world.frame_times)
    spec, poses = world.outputs[agent].camera, world.believed_poses[agent]
    area = road_area(world.swarm.map)
    return [road_regions(area, NadirCamera(spec, poses.pose(k)), frame_wh)
            for k in range(len(world.frame_times))]


def detect_frames(frames: Iterable[np.ndarray], detect: Detect, camera: CameraSpec,
                  gsds: list[float], regions: list[tuple[Region, ...] | None],
                  on_frame: Callable[[int], None] | None = None) -> MotTable:
    """Detections of RGB ``frames`` (frame numbers from 1) whose GSDs at the camera's
    resolution are ``gsds``, looked for in ``regions`` (``frame_regions``), boxes in
    ``camera`` pixels."""
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("frame", "xyxy", "conf", "class")}
    for number, image in enumerate(frames, start=1):
        if number > min(len(gsds), len(regions)):
            raise ValueError(f"frame {number} has no GSD or regions: {len(gsds)} GSDs, "
                             f"{len(regions)} regions given")
        scale = camera.scale_from(image.shape[1], image.shape[0])
        found = detect(image, gsd_m_per_px=gsds[number - 1] * scale,
                       regions=regions[number - 1]).scaled(scale)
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
                        roads_only: bool = False,
                        on_frame: Callable[[int], None] | None = None) -> MotTable:
    """The drone's frames rendered at ``render_size`` (width, height), then detected (on
    the roads only with ``roads_only``)."""
    return detect_frames(drone_frames(world, agent, render_size), detect,
                         world.outputs[agent].camera, camera_gsds(world, agent),
                         frame_regions(world, agent, render_size, roads_only), on_frame)


def video_detections(path: Path, detect: Detect, camera: CameraSpec, gsds: list[float],
                     regions: list[tuple[Region, ...] | None],
                     on_frame: Callable[[int], None] | None = None) -> MotTable:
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

    return detect_frames(frames(), detect, camera, gsds, regions, on_frame)


def _joined(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)
