"""The agent's local stage, one frame at a time: detections -> ByteTrack -> ground -> kinematics.

It is the per-frame form of ``sim_fleet.local_tracking.track_drone`` (same tracker, same ground
mapping through the pose at the frame, same kinematics), so an agent replaying a det file gives
the engine the observations the in-process run gives it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.engine import Observation
from perception.bytetrack import ByteTrackParams, drone_video_tracker
from perception.detections import Detections
from perception.kinematics import KinematicsEstimator, KinematicsParams, box_ground_points


@dataclass(frozen=True, eq=False)
class LocalTracks:
    """The confirmed tracks of one frame: the engine's observations and their boxes (px)."""

    observations: list[Observation]
    xyxy: np.ndarray  # (n, 4)


class LocalStage:
    def __init__(self, camera: CameraSpec, frame_rate_hz: float,
                 tracker: ByteTrackParams | None = None,
                 kinematics: KinematicsParams | None = None) -> None:
        self.camera = camera
        self._tracker = drone_video_tracker(frame_rate_hz, tracker)
        self._motion = KinematicsEstimator(kinematics or KinematicsParams())

    def step(self, t: float, detections: Detections, pose: Pose) -> LocalTracks:
        """Track the frame at data time ``t`` (s), mapping to ground through ``pose``."""
        tracks = self._tracker.update(detections)
        if len(tracks) == 0:
            self._motion.update(float(t), np.zeros(0, np.int64), np.zeros((0, 2)))
            return LocalTracks([], np.zeros((0, 4)))
        ground = box_ground_points(tracks.xyxy, NadirCamera(self.camera, pose))
        state = self._motion.update(float(t), tracks.track_id, ground)
        observations = [
            Observation(int(i), float(x), float(y), float(v), float(h), bool(m), bool(e))
            for i, x, y, v, h, m, e in zip(
                tracks.track_id, ground[:, 0], ground[:, 1], state.speed_mps, state.heading_rad,
                state.moving, state.estimated)
        ]
        return LocalTracks(observations, np.asarray(tracks.xyxy, dtype=float))
