"""The agent's local stage, one frame at a time: detections -> ByteTrack -> ground -> kinematics.

It is the per-frame form of ``sim_fleet.local_tracking.track_drone`` (same tracker, same ground
mapping through the pose at the frame, same kinematics, same coasted tracks), so an agent
replaying a det file gives the engine the observations the in-process run gives it and writes
the rows that run scores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.engine import Observation
from perception.bytetrack import ByteTrackParams, TrackSet, drone_video_tracker
from perception.detections import Detections
from perception.kinematics import (
    KinematicsEstimator,
    KinematicsParams,
    KinematicState,
    box_ground_points,
)


@dataclass(frozen=True, eq=False)
class LocalTracks:
    """One frame's tracks: the confirmed ones seen (the engine's observations) and their
    boxes (px), then those coasted over the frame (``ByteTrack.coasted``: predicted box, last
    motion), which are output only and never observations."""

    observations: list[Observation]
    xyxy: np.ndarray  # (n, 4)
    coasted: list[Observation]
    coasted_xyxy: np.ndarray  # (m, 4)


def _observations(tracks: TrackSet, ground: np.ndarray, state: KinematicState
                  ) -> list[Observation]:
    return [
        Observation(int(i), float(x), float(y), float(v), float(h), bool(m), bool(e))
        for i, x, y, v, h, m, e in zip(
            tracks.track_id, ground[:, 0], ground[:, 1], state.speed_mps, state.heading_rad,
            state.moving, state.estimated)
    ]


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
        coasted = self._tracker.coasted((self.camera.width_px, self.camera.height_px))
        camera = NadirCamera(self.camera, pose)
        ground = box_ground_points(tracks.xyxy, camera)
        state = self._motion.update(float(t), tracks.track_id, ground)
        coasted = coasted.subset(self._motion.fresh(coasted.track_id,
                                                    self._tracker.params.coast_s))
        return LocalTracks(
            _observations(tracks, ground, state), np.asarray(tracks.xyxy, dtype=float),
            _observations(coasted, box_ground_points(coasted.xyxy, camera),
                          self._motion.last(coasted.track_id)),
            np.asarray(coasted.xyxy, dtype=float))
