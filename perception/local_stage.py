"""The agent's local stage, one frame at a time: detections -> ByteTrack -> ground (the pose's
jitter taken out) -> kinematics.

ByteTrack matches boxes in pixels; each frame's ground points go through the telemetry pose,
turned by what its tracks show of that pose's frame-to-frame jitter
(``perception.pose_jitter``); on the ground the stage knows where each vehicle could have
driven, so a track re-found off its vehicle's course is split off as a new track (a swap onto
the next car, in a jam or at the frame edge) before the engine sees it.

``sim_fleet.evaluation.local_tracking.track_drone`` runs it over a whole det file, so an agent
replaying that file gives the engine the observations the in-process run gives it and writes
the rows that run scores.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handover.camera import CameraSpec, NadirCamera, Pose
from handover.records import Observation
from handover.identity import IdentityParams
from perception.bytetrack import ByteTrackParams, TrackSet
from perception.drone_tracker import drone_video_tracker
from perception.detections import Detections
from perception.kinematics import (
    KinematicsEstimator,
    KinematicsParams,
    KinematicState,
    box_ground_points,
)
from perception.pose_jitter import PoseJitterFilter, PoseJitterParams, StabilizedCamera


@dataclass(frozen=True, eq=False)
class LocalTracks:
    """One frame's tracks: the confirmed ones seen (the engine's observations) and their
    boxes (px); then, output only and never observations, those coasted over the frame
    (``ByteTrack.coasted``: predicted box, last motion) and the first boxes of the tracks this
    frame confirmed, which belong to the frame before (``ByteTrack.born``; ground point
    through that frame's pose, this frame's motion)."""

    observations: list[Observation]
    xyxy: np.ndarray  # (n, 4)
    coasted: list[Observation]
    coasted_xyxy: np.ndarray  # (m, 4)
    born: list[Observation]
    born_xyxy: np.ndarray  # (b, 4)


def _observations(tracks: TrackSet, ground: np.ndarray, state: KinematicState
                  ) -> list[Observation]:
    return [
        Observation(int(i), float(x), float(y), float(v), float(h), bool(m), bool(e))
        for i, x, y, v, h, m, e in zip(
            tracks.track_id, ground[:, 0], ground[:, 1], state.speed_mps, state.heading_rad,
            state.moving, state.estimated)
    ]


# The paper's k = 10 observations at its 10 Hz: one second of track at any frame rate (at
# 30 fps ten observations span a third of it, and the speed and heading are three times
# noisier).
KINEMATICS_WINDOW_S = 1.0
_EDGE_PX = 2.0  # a box this near the image's edge may be cut


class LocalStage:
    """``split_tracks``: split a track where it may have changed vehicles (one lost young,
    one re-found off course), for an engine that continues broken tracks; without it each
    split would cost the vehicle its ID. Both rules are the identity policy's
    (``IdentityParams.young_frames``, ``changed_vehicle``): ``identity``, an agent's from its
    swarm file's ``[handover]``."""

    def __init__(self, camera: CameraSpec, frame_rate_hz: float,
                 tracker: ByteTrackParams | None = None,
                 kinematics: KinematicsParams | None = None, split_tracks: bool = True,
                 identity: IdentityParams | None = None,
                 pose_jitter: PoseJitterParams | None = None) -> None:
        self.camera = camera
        self.split_tracks = split_tracks
        self._identity = identity or IdentityParams()
        young_frames = self._identity.young_frames(frame_rate_hz) if split_tracks else 0
        self._tracker = drone_video_tracker(frame_rate_hz, tracker, young_frames=young_frames,
                                            image_size=(camera.width_px, camera.height_px))
        self._motion = KinematicsEstimator(kinematics or KinematicsParams(
            window=max(1, round(KINEMATICS_WINDOW_S * frame_rate_hz))))
        self._jitter = PoseJitterFilter(pose_jitter)
        # the last frame's camera and boxes
        self._before: tuple[StabilizedCamera, np.ndarray] | None = None

    def _restart_jumps(self, t: float, tracks: TrackSet, ground: np.ndarray) -> TrackSet:
        """A track re-found this frame where its vehicle could not have driven meanwhile
        took another vehicle (in a jam, at the frame edge): that one gets a new track, which
        the engine hands over or continues like any other."""
        refound = np.flatnonzero(tracks.tracklet_len == 0)
        if refound.size == 0 or not self.split_tracks:
            return tracks
        off, gap = self._motion.off_course(t, tracks.track_id[refound], ground[refound])
        jumped = refound[self._identity.changed_vehicle(off, gap)]
        if jumped.size == 0:
            return tracks
        ids = tracks.track_id.copy()
        ids[jumped] = self._tracker.restart(ids[jumped])
        return replace(tracks, track_id=ids)

    def _stabilized(self, t: float, camera: NadirCamera, tracks: TrackSet,
                    ground: np.ndarray) -> StabilizedCamera:
        """The frame's camera with its pose jitter taken out (``perception.pose_jitter``), fit
        on the tracks followed on from the frame before (a re-found one may be another car)
        whose boxes are whole (a cut box's centre moves as the vehicle drives in or out)."""
        p = self._jitter.params
        predicted = self._motion.extrapolated(t, tracks.track_id, p.span_s, p.max_gap_s)
        xyxy = np.asarray(tracks.xyxy, dtype=float).reshape(-1, 4)
        whole = ((xyxy[:, :2] > _EDGE_PX).all(axis=1)
                 & (xyxy[:, 2] < self.camera.width_px - _EDGE_PX)
                 & (xyxy[:, 3] < self.camera.height_px - _EDGE_PX))
        predicted[(tracks.tracklet_len == 0) | ~whole] = np.nan
        return self._jitter.mapper(t, camera, ground, predicted)

    def step(self, t: float, detections: Detections, pose: Pose) -> LocalTracks:
        """Track the frame at data time ``t`` (s), mapping to ground through ``pose``."""
        tracks = self._tracker.update(detections)
        nadir = NadirCamera(self.camera, pose)
        measured = box_ground_points(tracks.xyxy, nadir)
        camera = self._stabilized(t, nadir, tracks, measured)
        ground = camera.correct(measured)
        tracks = self._restart_jumps(t, tracks, ground)
        coasted = self._tracker.coasted((self.camera.width_px, self.camera.height_px))
        state = self._motion.update(float(t), tracks.track_id, ground)
        coasted = coasted.subset(self._motion.fresh(coasted.track_id,
                                                    self._tracker.params.coast_s))
        # On the first frame every track is confirmed at once: none is born late.
        camera_before, shown_before = self._before or (camera, np.zeros((0, 4)))
        born = self._tracker.born(shown_before)
        self._before = camera, np.vstack([tracks.xyxy, coasted.xyxy])
        return LocalTracks(
            _observations(tracks, ground, state), np.asarray(tracks.xyxy, dtype=float),
            _observations(coasted, box_ground_points(coasted.xyxy, camera),
                          self._motion.last(coasted.track_id)),
            np.asarray(coasted.xyxy, dtype=float),
            _observations(born, box_ground_points(born.xyxy, camera_before),
                          self._motion.last(born.track_id)),
            np.asarray(born.xyxy, dtype=float))
