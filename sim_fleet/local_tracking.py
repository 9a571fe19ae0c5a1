"""One drone's local stage, as its agent runs it: detections -> ByteTrack -> ground -> kinematics.

Rows flagged ``coasted`` are tracks ByteTrack lost a frame or two ago, at their predicted
boxes with their last motion: they are output (scored by the global MOT metrics) but they are
no observation: the engine, the ground-truth matching and the trajectories get ``seen()``.

The harness runs it once per drone and shares the result between all handover methods, so the
methods differ only in how they hand IDs over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handover.camera import CameraSpec, NadirCamera
from handover.engine import Observation
from perception.bytetrack import ByteTrackParams, drone_video_tracker
from perception.detections import Detections
from perception.kinematics import KinematicsEstimator, KinematicsParams, box_ground_points
from sim_fleet.drones import PoseTrack
from sim_fleet.motformat import MotTable


@dataclass(frozen=True, eq=False)
class DroneTracks:
    """Local tracks of one drone, one row per track per frame (frames from 1): the confirmed
    tracks seen on the frame, then those coasted over it."""

    drone_id: str
    frame: np.ndarray  # (N,) int64
    t: np.ndarray  # (N,) float64, s
    track_id: np.ndarray  # (N,) int64
    xyxy: np.ndarray  # (N, 4) float64, pixels
    x: np.ndarray  # ground metres
    y: np.ndarray
    speed: np.ndarray  # m/s
    heading: np.ndarray  # rad
    moving: np.ndarray  # bool
    estimated: np.ndarray  # bool: speed and heading come from an estimate
    coasted: np.ndarray  # bool: not seen on the frame, its predicted box (ByteTrack.coasted)

    def seen(self) -> DroneTracks:
        """The rows of tracks seen on their frame (no coasted ones)."""
        keep = ~self.coasted
        return DroneTracks(self.drone_id, *(getattr(self, name)[keep] for name in _COLUMNS))

    def observations_by_time(self) -> dict[float, list[Observation]]:
        """The engine's input: every frame's observations (coasted rows are none), keyed by
        frame time."""
        out: dict[float, list[Observation]] = {}
        for i in np.flatnonzero(~self.coasted):
            out.setdefault(float(self.t[i]), []).append(Observation(
                int(self.track_id[i]), float(self.x[i]), float(self.y[i]), float(self.speed[i]),
                float(self.heading[i]), bool(self.moving[i]), bool(self.estimated[i]),
            ))
        return out


_COLUMNS = ("frame", "t", "track_id", "xyxy", "x", "y", "speed", "heading", "moving", "estimated",
            "coasted")


def detections_of_frame(det: MotTable, rows: np.ndarray) -> Detections:
    """MOT det rows (x, y, w, h, conf, class) to a ``Detections``."""
    sel = det.select(rows)
    conf = np.clip(sel.conf, 0.0, 1.0)
    return Detections.from_xywh(sel.xywh(), conf, sel.class_id.astype(np.int64))


def track_drone(
    drone_id: str,
    camera: CameraSpec,
    poses: PoseTrack,
    det: MotTable,
    frame_rate_hz: float,
    tracker: ByteTrackParams | None = None,
    kinematics: KinematicsParams | None = None,
) -> DroneTracks:
    """Run the drone's local stage over its detections; ``poses.t[k]`` is frame ``k + 1``."""
    bytetrack = drone_video_tracker(frame_rate_hz, tracker)
    motion = KinematicsEstimator(kinematics or KinematicsParams())
    order = np.argsort(det.frame, kind="stable")
    bounds = np.searchsorted(det.frame[order], np.arange(1, len(poses.t) + 2))
    image_size = (camera.width_px, camera.height_px)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in _COLUMNS}
    for k, t in enumerate(poses.t):
        rows = order[bounds[k]:bounds[k + 1]]
        tracks = bytetrack.update(detections_of_frame(det, rows))
        coasted = bytetrack.coasted(image_size)
        camera_k = NadirCamera(camera, poses.pose(k))
        ground = box_ground_points(tracks.xyxy, camera_k)
        state = motion.update(float(t), tracks.track_id, ground)
        coasted = coasted.subset(motion.fresh(coasted.track_id, bytetrack.params.coast_s))
        parts = ((tracks, ground, state, False),  # coasted: the motion of the last update
                 (coasted, box_ground_points(coasted.xyxy, camera_k),
                  motion.last(coasted.track_id), True))
        for part, xy, kin, flag in parts:
            n = len(part)
            for name, values in (
                ("frame", np.full(n, k + 1)), ("t", np.full(n, float(t))),
                ("track_id", part.track_id), ("xyxy", part.xyxy), ("x", xy[:, 0]),
                ("y", xy[:, 1]), ("speed", kin.speed_mps), ("heading", kin.heading_rad),
                ("moving", kin.moving), ("estimated", kin.estimated),
                ("coasted", np.full(n, flag)),
            ):
                columns[name].append(values)
    joined = {
        k: np.concatenate(v) if v else np.zeros((0, 4) if k == "xyxy" else 0)
        for k, v in columns.items()
    }
    return DroneTracks(drone_id, **joined)
